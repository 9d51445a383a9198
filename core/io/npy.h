/* npy.h — NumPy .npy and .npz reading and writing.
 * Reads npy header versions 1.0, 2.0 and 3.0; dtypes <f4 <f8 <i4 <u4 <i8 <u8 |u1 |b1 <f2 <u2
 * (also '=' and '<' spellings numpy emits for little-endian); C or Fortran order (Fortran data is transposed
 * to C order on load, so e3g_array data is always C order). npz: stored or deflated entries,
 * zip64 entries included. Object arrays ('|O', pickled) are never unpickled: the npz reader lists
 * them as skipped and e3g_npz_get does not return them.
 * Writing: npy version 1.0 (2.0 when the header needs it), C order; npz stored or deflated,
 * with fixed timestamps so the same arrays give byte-identical files; written to a temporary name
 * and renamed. Errors name the file, the array and what was expected. */
#ifndef E3G_NPY_H
#define E3G_NPY_H

#include "e3g.h"

typedef enum {
    E3G_F4, E3G_F8, E3G_I4, E3G_U4, E3G_I8, E3G_U8, E3G_U1, E3G_B1,
    E3G_F2,                /* IEEE half: data holds the bit patterns (uint16_t) */
    E3G_U2
} e3g_dtype;

#define E3G_MAX_DIMS 8

typedef struct e3g_array {
    char name[256];        /* npz key without ".npy"; for a lone .npy the file's base name */
    e3g_dtype dtype;
    int ndim;
    int64_t shape[E3G_MAX_DIMS];
    int64_t count;         /* product of shape (1 for ndim 0) */
    void *data;            /* count * e3g_dtype_size(dtype) bytes, C order, little-endian; owned */
} e3g_array;

/* IEEE half (E3G_F2 data) from and to double. Decoding is exact (every half is a double);
 * encoding rounds once to nearest even, beyond the half range to +-inf, and keeps NaN a NaN. */
double e3g_half_to_double(uint16_t h);
uint16_t e3g_half_from_double(double x);

size_t e3g_dtype_size(e3g_dtype t);
const char *e3g_dtype_name(e3g_dtype t); /* "<f4", ... */

/* Free the data of one array (not the struct). */
void e3g_array_free(e3g_array *a);
/* Allocates a zeroed array. shape has ndim entries. */
void e3g_array_init(e3g_array *a, const char *name, e3g_dtype t, int ndim, const int64_t *shape);

/* Parses .npy bytes; `file` and `name` are only used in error messages. */
int e3g_npy_parse(const void *buf, size_t n, const char *file, const char *name, e3g_array *out,
                  e3g_err *err);
/* Serialises to .npy bytes (malloc'd). */
int e3g_npy_serialize(const e3g_array *a, void **buf, size_t *n, e3g_err *err);

int e3g_npy_load(const char *path, e3g_array *out, e3g_err *err);
int e3g_npy_save(const char *path, const e3g_array *a, e3g_err *err);

/* A set of named arrays: what an .npz holds. */
typedef struct e3g_npz {
    char path[4096];       /* file it was loaded from ("" when built in memory) */
    int count;
    e3g_array *arrays;
    int skipped_count;     /* entries not loaded (object arrays) */
    char **skipped;        /* their names */
} e3g_npz;

e3g_npz *e3g_npz_new(void);
void e3g_npz_free(e3g_npz *z);
/* Loads every entry; from a memory buffer (path used in messages) or a file. */
int e3g_npz_parse(const void *buf, size_t n, const char *path, e3g_npz **out, e3g_err *err);
int e3g_npz_load(const char *path, e3g_npz **out, e3g_err *err);
/* Writes atomically; deflate = 0 stores, 1 deflates. Entry order is the order added. */
int e3g_npz_save(const e3g_npz *z, const char *path, int deflate, e3g_err *err);

/* Lookup; NULL if absent. */
const e3g_array *e3g_npz_get(const e3g_npz *z, const char *name);
int e3g_npz_has(const e3g_npz *z, const char *name);

/* Adds a copy (or takes ownership with _take: a->data is moved, a is zeroed) under a->name,
 * replacing an existing entry of that name. */
void e3g_npz_add(e3g_npz *z, const e3g_array *a);
void e3g_npz_take(e3g_npz *z, e3g_array *a);
/* Convenience: adds from a C buffer of doubles converted to dtype t (E3G_F4, E3G_F8, E3G_F2
 * (rounded to nearest even, beyond the half range: +-inf) or an integer type, values rounded
 * toward zero and saturated), or from int32 / uint8 buffers. */
void e3g_npz_add_f64(e3g_npz *z, const char *name, e3g_dtype t, const double *data, int ndim,
                     const int64_t *shape);
void e3g_npz_add_i32(e3g_npz *z, const char *name, const int32_t *data, int ndim,
                     const int64_t *shape);
void e3g_npz_add_u8(e3g_npz *z, const char *name, const uint8_t *data, int ndim,
                    const int64_t *shape);

/* Typed, shape-checked fetches that convert to a fresh malloc'd buffer. In `shape`, -1 means any
 * extent (the actual shape is written back into shape). ndim must match exactly. Any numeric
 * dtype converts (a float array fetched as int must hold whole numbers); <f2 converts exactly
 * to its float value (every half is a float), <u2 as the integer. Errors like
 * "model.npz: array 'weights': expected shape (10475,55), got (10475,54)". Missing arrays are
 * errors naming the file and the key. */
int e3g_npz_get_f64(const e3g_npz *z, const char *name, int ndim, int64_t *shape, double **out,
                    e3g_err *err);
int e3g_npz_get_f32(const e3g_npz *z, const char *name, int ndim, int64_t *shape, float **out,
                    e3g_err *err);
int e3g_npz_get_i32(const e3g_npz *z, const char *name, int ndim, int64_t *shape, int32_t **out,
                    e3g_err *err);
int e3g_npz_get_i64(const e3g_npz *z, const char *name, int ndim, int64_t *shape, int64_t **out,
                    e3g_err *err);

#endif

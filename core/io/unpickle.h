/* unpickle.h — a restricted reader of Python pickles (protocols 2-5) for SMPL-X fits such as
 * THuman2.0's smplx_param.pkl: it builds a small value tree of None, bool, int, float, str,
 * bytes, list, tuple, dict and numpy ndarray, and executes and imports nothing. The only globals it
 * knows are the ones numpy's own pickling emits for arrays, dtypes and scalars
 * (numpy[._]core.multiarray._reconstruct / scalar, numpy[._]core.numeric._frombuffer, numpy.ndarray,
 * numpy.dtype), _codecs.encode(str, 'latin1') and bytes() (how protocol 2 spells bytes); each is
 * interpreted here, never called. Anything else is an error naming the module.attribute. */
#ifndef E3G_UNPICKLE_H
#define E3G_UNPICKLE_H

#include "e3g.h"

typedef enum {
    E3G_PY_NONE, E3G_PY_BOOL, E3G_PY_INT, E3G_PY_FLOAT, E3G_PY_STR, E3G_PY_BYTES,
    E3G_PY_LIST, E3G_PY_TUPLE, E3G_PY_DICT, E3G_PY_NDARRAY,
    E3G_PY_INTERNAL /* a numpy class or dtype mid-construction; never in a finished tree */
} e3g_py_type;

#define E3G_PY_MAXDIM 16

/* One value. Read-only for callers; owned by its e3g_pickle (nodes may be shared, as the memo
 * lets a pickle refer to one object twice). */
typedef struct e3g_pyval e3g_pyval;
struct e3g_pyval {
    e3g_py_type type;
    int64_t i;           /* BOOL, INT (ints beyond 64 bits are rejected) */
    double f;            /* FLOAT */
    char *s;             /* STR (UTF-8, NUL-terminated), BYTES (also NUL-terminated) */
    size_t len;          /* STR / BYTES length in bytes */
    int n;               /* LIST / TUPLE items; DICT pairs */
    e3g_pyval **items;   /* LIST / TUPLE: n items; DICT: key0, value0, key1, value1, ... */
    /* NDARRAY: values converted to double, C order whatever the pickle's order */
    int ndim;
    int64_t shape[E3G_PY_MAXDIM];
    int64_t count;       /* product of shape */
    char dtype[8];       /* numpy's kind and size with byte order: "<f4", ">f8", "<i8", "|b1" */
    double *data;
    int internal;        /* E3G_PY_INTERNAL: which (see unpickle.c) */
};

typedef struct e3g_pickle e3g_pickle;

/* Parses a whole pickle. name is used in messages ("file.pkl: byte 123: ..."). Limits: at most
 * max(64 MiB, 16 x the input size) of memory for values, stack depth 1e6, memo index < 2^22,
 * array rank <= 16. */
int e3g_unpickle(const void *buf, size_t n, const char *name, e3g_pickle **out, e3g_err *err);
int e3g_unpickle_file(const char *path, e3g_pickle **out, e3g_err *err);
void e3g_pickle_free(e3g_pickle *p);
const e3g_pyval *e3g_pickle_root(const e3g_pickle *p);

/* Value under a str key of a dict, or NULL. */
const e3g_pyval *e3g_py_dict_get(const e3g_pyval *dict, const char *key);
/* Numbers of an ndarray (any shape, flattened C order), a list/tuple of numbers, or one number,
 * into out (at most cap). Returns the count, or -1 if v holds anything else. */
int64_t e3g_py_numbers(const e3g_pyval *v, double *out, int64_t cap);

#endif

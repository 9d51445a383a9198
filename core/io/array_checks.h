/* array_checks.h — the value checks every artifact loader shares (core/body's anchors.h,
 * uvmap.h, skin_volume.h, dense.h): finite values within a range, whole-number indices within a
 * range, rows that sum to 1, orthonormal right-handed 3x3 frames. Each names the file, the array (npz key)
 * and the first offending entry: "bake/anchors.npz: array 'part': entry 7 = 9: expected 0..3".
 * e3g_npz_check_layout checks an npz's key set and dtypes; shapes are checked by the typed
 * fetches of npy.h. */
#ifndef E3G_ARRAY_CHECKS_H
#define E3G_ARRAY_CHECKS_H

#include "e3g.h"
#include "npy.h"

#include <stdint.h>

/* One key of an npz layout: its name, dtype, and whether it may be absent. */
typedef struct e3g_npz_key {
    const char *name;
    e3g_dtype dtype;
    int optional;
} e3g_npz_key;

/* z holds every required key of keys[0..n) with exactly its dtype, and no key outside the list:
 * "F: missing array 'K'", "F: array 'K': dtype <f4, expected <f8", "F: unexpected array 'K'
 * (expected position, uv, ...)". Shapes are left to the typed fetches. */
int e3g_npz_check_layout(const e3g_npz *z, const char *path, const e3g_npz_key *keys, int n,
                         e3g_err *err);

/* Every a[i] finite and lo <= a[i] <= hi (pass -INFINITY / INFINITY for no bound). */
int e3g_check_f64(const char *path, const char *key, const double *a, int64_t n, double lo,
                  double hi, e3g_err *err);
int e3g_check_f32(const char *path, const char *key, const float *a, int64_t n, double lo,
                  double hi, e3g_err *err);
/* Every a[i] in lo..hi. */
int e3g_check_i32(const char *path, const char *key, const int32_t *a, int64_t n, int64_t lo,
                  int64_t hi, e3g_err *err);
/* Each of the rows rows of width w sums to 1 within tol. */
int e3g_check_rows_sum1(const char *path, const char *key, const double *a, int64_t rows, int w,
                        double tol, e3g_err *err);
int e3g_check_rows_sum1_f32(const char *path, const char *key, const float *a, int64_t rows,
                            int w, double tol, e3g_err *err);
/* Each of the n 3x3 row-major blocks has orthonormal rows within tol and determinant +1. */
int e3g_check_frames(const char *path, const char *key, const double *a, int64_t n, double tol,
                     e3g_err *err);

#endif

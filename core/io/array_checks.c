/* array_checks.c — the value checks the artifact loaders share (array_checks.h).
 * Pure loops over plain arrays; no file access, no npz knowledge beyond the names in messages. */
#include "array_checks.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

int e3g_npz_check_layout(const e3g_npz *z, const char *path, const e3g_npz_key *keys, int n,
                         e3g_err *err)
{
    for (int k = 0; k < n; k++) {
        const e3g_array *a = e3g_npz_get(z, keys[k].name);
        if (!a && !keys[k].optional)
            return e3g_fail(err, "%s: missing array '%s'", path, keys[k].name);
        if (a && a->dtype != keys[k].dtype)
            return e3g_fail(err, "%s: array '%s': dtype %s, expected %s", path, keys[k].name,
                            e3g_dtype_name(a->dtype), e3g_dtype_name(keys[k].dtype));
    }
    for (int i = 0; i < z->count; i++) {
        int known = 0;
        for (int k = 0; k < n && !known; k++) known = strcmp(z->arrays[i].name, keys[k].name) == 0;
        if (!known) {
            char list[1024];
            size_t len = 0;
            list[0] = 0;
            for (int k = 0; k < n && len < sizeof list; k++)
                len += (size_t)snprintf(list + len, sizeof list - len, "%s%s", k ? ", " : "",
                                        keys[k].name);
            return e3g_fail(err, "%s: unexpected array '%s' (expected %s)", path,
                            z->arrays[i].name, list);
        }
    }
    return 0;
}

int e3g_check_f64(const char *path, const char *key, const double *a, int64_t n, double lo,
                  double hi, e3g_err *err)
{
    for (int64_t i = 0; i < n; i++)
        if (!isfinite(a[i]) || !(a[i] >= lo && a[i] <= hi))
            return e3g_fail(err, "%s: array '%s': entry %lld = %g: expected a finite value in "
                                 "[%g, %g]", path, key, (long long)i, a[i], lo, hi);
    return 0;
}

int e3g_check_f32(const char *path, const char *key, const float *a, int64_t n, double lo,
                  double hi, e3g_err *err)
{
    for (int64_t i = 0; i < n; i++)
        if (!isfinite(a[i]) || !(a[i] >= lo && a[i] <= hi))
            return e3g_fail(err, "%s: array '%s': entry %lld = %g: expected a finite value in "
                                 "[%g, %g]", path, key, (long long)i, (double)a[i], lo, hi);
    return 0;
}

int e3g_check_i32(const char *path, const char *key, const int32_t *a, int64_t n, int64_t lo,
                  int64_t hi, e3g_err *err)
{
    for (int64_t i = 0; i < n; i++)
        if (a[i] < lo || a[i] > hi)
            return e3g_fail(err, "%s: array '%s': entry %lld = %d: expected %lld..%lld", path, key,
                            (long long)i, a[i], (long long)lo, (long long)hi);
    return 0;
}

int e3g_check_rows_sum1(const char *path, const char *key, const double *a, int64_t rows, int w,
                        double tol, e3g_err *err)
{
    for (int64_t r = 0; r < rows; r++) {
        double s = 0;
        for (int q = 0; q < w; q++) s += a[r * w + q];
        if (!(fabs(s - 1) <= tol))
            return e3g_fail(err, "%s: array '%s': row %lld sums to %.9g: expected 1 within %g",
                            path, key, (long long)r, s, tol);
    }
    return 0;
}

int e3g_check_rows_sum1_f32(const char *path, const char *key, const float *a, int64_t rows,
                            int w, double tol, e3g_err *err)
{
    for (int64_t r = 0; r < rows; r++) {
        double s = 0;
        for (int q = 0; q < w; q++) s += a[r * w + q];
        if (!(fabs(s - 1) <= tol))
            return e3g_fail(err, "%s: array '%s': row %lld sums to %.9g: expected 1 within %g",
                            path, key, (long long)r, s, tol);
    }
    return 0;
}

int e3g_check_frames(const char *path, const char *key, const double *a, int64_t n, double tol,
                     e3g_err *err)
{
    for (int64_t m = 0; m < n; m++) {
        const double *F = a + 9 * m;
        double orth = 0;
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) {
                double d = F[3 * i] * F[3 * j] + F[3 * i + 1] * F[3 * j + 1] +
                           F[3 * i + 2] * F[3 * j + 2];
                orth = fmax(orth, fabs(d - (i == j)));
            }
        double det = F[0] * (F[4] * F[8] - F[5] * F[7]) - F[1] * (F[3] * F[8] - F[5] * F[6]) +
                     F[2] * (F[3] * F[7] - F[4] * F[6]);
        if (!(orth <= tol) || !(fabs(det - 1) <= tol))
            return e3g_fail(err, "%s: array '%s': frame %lld: |F F^T - I| = %.3g, det = %.9g: "
                                 "expected orthonormal rows within %g and det +1", path, key,
                            (long long)m, orth, det, tol);
    }
    return 0;
}

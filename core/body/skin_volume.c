/* skin_volume.c — the skinning volume (skin_volume.h): voxel positions, trilinear sampling with
 * border padding (and its gradient), and bake/skin_volume.npz (validating loader, writer). Does not bake the volume
 * (bake/volume_bake.c) or pick per-Gaussian weights (skinning.c). */
#include "skin_volume.h"

#include "array_checks.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define WEIGHT_SUM_TOL 1e-4

e3g_skin_volume *e3g_skin_volume_alloc(int d, int h, int w)
{
    e3g_skin_volume *v = e3g_calloc(1, sizeof *v);
    v->d = d;
    v->h = h;
    v->w = w;
    v->weights = e3g_calloc((size_t)d * h * w * E3G_SKIN_JOINTS, sizeof *v->weights);
    return v;
}

void e3g_skin_volume_free(e3g_skin_volume *v)
{
    if (!v)
        return;
    free(v->weights);
    free(v);
}

void e3g_skin_volume_voxel(const e3g_skin_volume *v, int i, int j, int k, double p[3])
{
    double f[3] = {(double)k / (v->w - 1), (double)j / (v->h - 1), (double)i / (v->d - 1)};
    for (int a = 0; a < 3; a++)
        p[a] = v->bbox_min[a] + (v->bbox_max[a] - v->bbox_min[a]) * f[a];
}

/* Continuous index along one axis of n samples, clamped (border padding): lower cell index and
 * the fraction toward the next. */
static void axis_cell(double x, double lo, double hi, int n, int *i0, double *t)
{
    double f = (x - lo) / (hi - lo) * (n - 1);
    if (!(f > 0)) f = 0; /* also NaN */
    if (f > n - 1) f = n - 1;
    int i = (int)floor(f);
    if (i > n - 2) i = n - 2;
    *i0 = i;
    *t = f - i;
}

void e3g_skin_volume_sample(const e3g_skin_volume *v, const double p[3], double out[55])
{
    int ix, iy, iz;
    double tx, ty, tz;
    axis_cell(p[0], v->bbox_min[0], v->bbox_max[0], v->w, &ix, &tx);
    axis_cell(p[1], v->bbox_min[1], v->bbox_max[1], v->h, &iy, &ty);
    axis_cell(p[2], v->bbox_min[2], v->bbox_max[2], v->d, &iz, &tz);
    memset(out, 0, E3G_SKIN_JOINTS * sizeof *out);
    for (int c = 0; c < 8; c++) {
        int dz = c >> 2, dy = (c >> 1) & 1, dx = c & 1;
        double wgt = (dz ? tz : 1 - tz) * (dy ? ty : 1 - ty) * (dx ? tx : 1 - tx);
        const float *row = v->weights +
            (((size_t)(iz + dz) * v->h + (iy + dy)) * v->w + (ix + dx)) * E3G_SKIN_JOINTS;
        for (int j = 0; j < E3G_SKIN_JOINTS; j++)
            out[j] += wgt * row[j];
    }
}

/* As axis_cell, plus d(t)/dx: (n-1)/(hi-lo) strictly inside the box, 0 where the border clamps
 * (at or beyond either face, and for NaN). */
static void axis_cell_grad(double x, double lo, double hi, int n, int *i0, double *t, double *dt)
{
    double f = (x - lo) / (hi - lo) * (n - 1);
    *dt = f > 0 && f < n - 1 ? (n - 1) / (hi - lo) : 0.0;
    axis_cell(x, lo, hi, n, i0, t);
}

void e3g_skin_volume_sample_grad(const e3g_skin_volume *v, const double p[3], double out[55],
                                 double jac[3 * 55])
{
    int ix, iy, iz;
    double tx, ty, tz, gx, gy, gz;
    axis_cell_grad(p[0], v->bbox_min[0], v->bbox_max[0], v->w, &ix, &tx, &gx);
    axis_cell_grad(p[1], v->bbox_min[1], v->bbox_max[1], v->h, &iy, &ty, &gy);
    axis_cell_grad(p[2], v->bbox_min[2], v->bbox_max[2], v->d, &iz, &tz, &gz);
    memset(out, 0, E3G_SKIN_JOINTS * sizeof *out);
    memset(jac, 0, 3 * E3G_SKIN_JOINTS * sizeof *jac);
    for (int c = 0; c < 8; c++) {
        int dz = c >> 2, dy = (c >> 1) & 1, dx = c & 1;
        /* The same corner weight as e3g_skin_volume_sample, and its partials. */
        double wz = dz ? tz : 1 - tz, wy = dy ? ty : 1 - ty, wx = dx ? tx : 1 - tx;
        double sz = dz ? gz : -gz, sy = dy ? gy : -gy, sx = dx ? gx : -gx;
        double wgt = wz * wy * wx, d[3] = {wz * wy * sx, wz * sy * wx, sz * wy * wx};
        const float *row = v->weights +
            (((size_t)(iz + dz) * v->h + (iy + dy)) * v->w + (ix + dx)) * E3G_SKIN_JOINTS;
        for (int j = 0; j < E3G_SKIN_JOINTS; j++) {
            out[j] += wgt * row[j];
            for (int a = 0; a < 3; a++)
                jac[a * E3G_SKIN_JOINTS + j] += d[a] * row[j];
        }
    }
}

static const e3g_npz_key layout[] = {
    {"weights", E3G_F4, 0}, {"bbox_min", E3G_F8, 0}, {"bbox_max", E3G_F8, 0},
};

int e3g_skin_volume_check(const e3g_skin_volume *v, const char *path, e3g_err *err)
{
    if (v->d < 2 || v->h < 2 || v->w < 2 || v->d > E3G_SKIN_VOLUME_MAX_SIDE ||
        v->h > E3G_SKIN_VOLUME_MAX_SIDE || v->w > E3G_SKIN_VOLUME_MAX_SIDE)
        return e3g_fail(err, "%s: array 'weights': expected extents 2..%d on (D,H,W), got (%d,%d,"
                        "%d,55)", path, E3G_SKIN_VOLUME_MAX_SIDE, v->d, v->h, v->w);
    for (int a = 0; a < 3; a++)
        if (!(v->bbox_max[a] > v->bbox_min[a]) || !isfinite(v->bbox_max[a] - v->bbox_min[a]))
            return e3g_fail(err, "%s: arrays 'bbox_min', 'bbox_max': expected finite max > min on "
                                 "axis %d, got %g..%g", path, a, v->bbox_min[a], v->bbox_max[a]);
    int64_t rows = (int64_t)v->d * v->h * v->w;
    if (e3g_check_f32(path, "weights", v->weights, rows * E3G_SKIN_JOINTS, 0, INFINITY, err) ||
        e3g_check_rows_sum1_f32(path, "weights", v->weights, rows, E3G_SKIN_JOINTS,
                                WEIGHT_SUM_TOL, err))
        return -1;
    return 0;
}

int e3g_skin_volume_to_npz(const e3g_skin_volume *v, e3g_npz **out, e3g_err *err)
{
    *out = NULL;
    if (e3g_skin_volume_check(v, "skin volume", err)) return -1;
    e3g_npz *z = e3g_npz_new();
    int64_t shape[4] = {v->d, v->h, v->w, E3G_SKIN_JOINTS}, three = 3;
    e3g_array a;
    e3g_array_init(&a, "weights", E3G_F4, 4, shape);
    memcpy(a.data, v->weights, (size_t)a.count * sizeof(float));
    e3g_npz_take(z, &a);
    e3g_npz_add_f64(z, "bbox_min", E3G_F8, v->bbox_min, 1, &three);
    e3g_npz_add_f64(z, "bbox_max", E3G_F8, v->bbox_max, 1, &three);
    *out = z;
    return 0;
}

int e3g_skin_volume_save(const e3g_skin_volume *v, const char *path, e3g_err *err)
{
    if (e3g_skin_volume_check(v, path, err)) return -1;
    e3g_npz *z = NULL;
    if (e3g_skin_volume_to_npz(v, &z, err)) return -1;
    int rc = e3g_npz_save(z, path, 1, err);
    e3g_npz_free(z);
    return rc;
}

int e3g_skin_volume_from_npz(const e3g_npz *z, e3g_skin_volume **out, e3g_err *err)
{
    const char *path = z->path[0] ? z->path : "skin volume";
    *out = NULL;
    if (e3g_npz_check_layout(z, path, layout, (int)E3G_ARRAY_LEN(layout), err)) return -1;
    int64_t ws[4] = {-1, -1, -1, E3G_SKIN_JOINTS}, three = 3;
    float *w = NULL;
    double *lo = NULL, *hi = NULL;
    if (e3g_npz_get_f32(z, "weights", 4, ws, &w, err) ||
        e3g_npz_get_f64(z, "bbox_min", 1, &three, &lo, err) ||
        e3g_npz_get_f64(z, "bbox_max", 1, (three = 3, &three), &hi, err))
        goto fail;
    if (ws[0] < 2 || ws[1] < 2 || ws[2] < 2 || ws[0] > E3G_SKIN_VOLUME_MAX_SIDE ||
        ws[1] > E3G_SKIN_VOLUME_MAX_SIDE || ws[2] > E3G_SKIN_VOLUME_MAX_SIDE) {
        e3g_fail(err, "%s: array 'weights': expected extents 2..%d on (D,H,W), got (%lld,%lld,"
                 "%lld,55)", path, E3G_SKIN_VOLUME_MAX_SIDE, (long long)ws[0], (long long)ws[1],
                 (long long)ws[2]);
        goto fail;
    }
    e3g_skin_volume *v = e3g_calloc(1, sizeof *v);
    v->d = (int)ws[0];
    v->h = (int)ws[1];
    v->w = (int)ws[2];
    v->weights = w;
    memcpy(v->bbox_min, lo, sizeof v->bbox_min);
    memcpy(v->bbox_max, hi, sizeof v->bbox_max);
    free(lo);
    free(hi);
    if (e3g_skin_volume_check(v, path, err)) {
        e3g_skin_volume_free(v);
        return -1;
    }
    *out = v;
    return 0;
fail:
    free(w);
    free(lo);
    free(hi);
    return -1;
}

int e3g_skin_volume_load(const char *path, e3g_skin_volume **out, e3g_err *err)
{
    e3g_npz *z = NULL;
    *out = NULL;
    if (e3g_npz_load(path, &z, err))
        return -1;
    int rc = e3g_skin_volume_from_npz(z, out, err);
    e3g_npz_free(z);
    return rc;
}

/* skinning.c — per-Gaussian skinning weights (volume trilinear for body, triangle weights for
 * face and hands) and the skinning volume's npz form (skinning.h). Does not bake the volume:
 * bake/volume.c does, with the KNN of knn.h. */
#include "skinning.h"
#include "body.h"
#include "threads.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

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

int e3g_skin_volume_to_npz(const e3g_skin_volume *v, e3g_npz **out, e3g_err *err)
{
    (void)err;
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

static int check_volume(const e3g_skin_volume *v, const char *path, e3g_err *err)
{
    for (int a = 0; a < 3; a++)
        if (!(v->bbox_max[a] > v->bbox_min[a]) || !isfinite(v->bbox_max[a] - v->bbox_min[a]))
            return e3g_fail(err, "%s: bbox_min/bbox_max: expected finite max > min on axis %d",
                            path, a);
    size_t n = (size_t)v->d * v->h * v->w * E3G_SKIN_JOINTS;
    for (size_t i = 0; i < n; i++)
        if (!(v->weights[i] >= 0) || !isfinite(v->weights[i]))
            return e3g_fail(err, "%s: array 'weights': expected finite values >= 0, got %g at "
                            "flat index %zu", path, (double)v->weights[i], i);
    return 0;
}

int e3g_skin_volume_from_npz(const e3g_npz *z, e3g_skin_volume **out, e3g_err *err)
{
    const char *path = z->path[0] ? z->path : "skin volume";
    int64_t ws[4] = {-1, -1, -1, E3G_SKIN_JOINTS}, three = 3;
    float *w = NULL;
    double *lo = NULL, *hi = NULL;
    if (e3g_npz_get_f32(z, "weights", 4, ws, &w, err) ||
        e3g_npz_get_f64(z, "bbox_min", 1, &three, &lo, err) ||
        e3g_npz_get_f64(z, "bbox_max", 1, (three = 3, &three), &hi, err))
        goto fail;
    if (ws[0] < 2 || ws[1] < 2 || ws[2] < 2 || ws[0] > 4096 || ws[1] > 4096 || ws[2] > 4096) {
        e3g_fail(err, "%s: array 'weights': expected extents 2..4096 on (D,H,W), got (%lld,%lld,"
                 "%lld,55)", path, (long long)ws[0], (long long)ws[1], (long long)ws[2]);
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
    if (check_volume(v, path, err)) {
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
    if (e3g_npz_load(path, &z, err))
        return -1;
    int rc = e3g_skin_volume_from_npz(z, out, err);
    e3g_npz_free(z);
    return rc;
}

typedef struct weights_job {
    const e3g_skin_volume *v;
    const double *pos, *tri;
    const int32_t *part;
    double *out;
} weights_job;

static void weights_chunk(void *ctx, int64_t begin, int64_t end, int64_t chunk)
{
    (void)chunk;
    weights_job *J = ctx;
    for (int64_t g = begin; g < end; g++) {
        double *o = J->out + g * E3G_SKIN_JOINTS;
        if (J->part[g] == E3G_PART_BODY)
            e3g_skin_volume_sample(J->v, J->pos + 3 * g, o);
        else
            memcpy(o, J->tri + g * E3G_SKIN_JOINTS, E3G_SKIN_JOINTS * sizeof *o);
    }
}

int e3g_skin_weights(const e3g_skin_volume *v, const double *pos, const int32_t *part,
                     const double *tri_weights, int64_t n, double *out, e3g_err *err)
{
    for (int64_t g = 0; g < n; g++)
        if (part[g] < E3G_PART_BODY || part[g] > E3G_PART_RHAND)
            return e3g_fail(err, "skinning weights: Gaussian %lld: part label %d, expected 0..3",
                            (long long)g, part[g]);
    weights_job J = {v, pos, tri_weights, part, out};
    e3g_parallel_for(n, 1024, weights_chunk, &J);
    return 0;
}

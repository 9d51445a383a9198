/* anchors.c — bake/anchors.npz to and from e3g_anchors (anchors.h): the writer in the file's key
 * order and the validating loader. Does not compute anchors (core/body/dense.c does), their
 * skinning weights (skinning.c) or scales (scales.c). */
#include "anchors.h"

#include "array_checks.h"
#include "body.h"
#include "skinning.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define FRAME_TOL 1e-6
#define WEIGHT_SUM_TOL 1e-4

e3g_anchors *e3g_anchors_alloc(int m)
{
    e3g_anchors *a = e3g_calloc(1, sizeof *a);
    size_t M = (size_t)m;
    a->m = m;
    a->position = e3g_malloc(M * 3 * sizeof *a->position);
    a->uv = e3g_malloc(M * 2 * sizeof *a->uv);
    a->frame = e3g_malloc(M * 9 * sizeof *a->frame);
    a->part = e3g_malloc(M * sizeof *a->part);
    a->face = e3g_malloc(M * sizeof *a->face);
    a->weights = e3g_malloc(M * E3G_SKIN_JOINTS * sizeof *a->weights);
    a->scale = e3g_malloc(M * sizeof *a->scale);
    return a;
}

void e3g_anchors_free(e3g_anchors *a)
{
    if (!a) return;
    free(a->position);
    free(a->uv);
    free(a->frame);
    free(a->part);
    free(a->face);
    free(a->weights);
    free(a->scale);
    free(a);
}

int e3g_anchors_check(const e3g_anchors *a, const char *path, e3g_err *err)
{
    int64_t M = a->m;
    if (M < 1) return e3g_fail(err, "%s: %lld anchors: expected at least 1", path, (long long)M);
    if (e3g_check_f64(path, "position", a->position, 3 * M, -INFINITY, INFINITY, err) ||
        e3g_check_f64(path, "uv", a->uv, 2 * M, -INFINITY, INFINITY, err) ||
        e3g_check_f64(path, "frame", a->frame, 9 * M, -INFINITY, INFINITY, err) ||
        e3g_check_frames(path, "frame", a->frame, M, FRAME_TOL, err) ||
        e3g_check_i32(path, "part", a->part, M, E3G_PART_BODY, E3G_PART_RHAND, err) ||
        e3g_check_i32(path, "face", a->face, M, 0, M - 1, err) ||
        e3g_check_f64(path, "weights", a->weights, E3G_SKIN_JOINTS * M, 0, INFINITY, err) ||
        e3g_check_rows_sum1(path, "weights", a->weights, M, E3G_SKIN_JOINTS, WEIGHT_SUM_TOL,
                            err))
        return -1;
    for (int64_t i = 0; i < M; i++)
        if (!(a->scale[i] > 0) || !isfinite(a->scale[i]))
            return e3g_fail(err, "%s: array 'scale': entry %lld = %g: expected a finite value "
                                 "> 0", path, (long long)i, a->scale[i]);
    return 0;
}

int e3g_anchors_to_npz(const e3g_anchors *a, e3g_npz **out, e3g_err *err)
{
    *out = NULL;
    if (e3g_anchors_check(a, "anchors", err)) return -1;
    int64_t m = a->m;
    int64_t s3[2] = {m, 3}, s2[2] = {m, 2}, s9[3] = {m, 3, 3}, s55[2] = {m, E3G_SKIN_JOINTS};
    e3g_npz *z = e3g_npz_new();
    e3g_npz_add_f64(z, "position", E3G_F8, a->position, 2, s3);
    e3g_npz_add_f64(z, "uv", E3G_F8, a->uv, 2, s2);
    e3g_npz_add_f64(z, "frame", E3G_F8, a->frame, 3, s9);
    e3g_npz_add_i32(z, "part", a->part, 1, &m);
    e3g_npz_add_i32(z, "face", a->face, 1, &m);
    e3g_npz_add_f64(z, "weights", E3G_F8, a->weights, 2, s55);
    e3g_npz_add_f64(z, "scale", E3G_F8, a->scale, 1, &m);
    *out = z;
    return 0;
}

int e3g_anchors_save(const e3g_anchors *a, const char *path, e3g_err *err)
{
    if (e3g_anchors_check(a, path, err)) return -1;
    e3g_npz *z = NULL;
    if (e3g_anchors_to_npz(a, &z, err)) return -1;
    int rc = e3g_npz_save(z, path, 1, err);
    e3g_npz_free(z);
    return rc;
}

static const e3g_npz_key layout[] = {
    {"position", E3G_F8, 0}, {"uv", E3G_F8, 0}, {"frame", E3G_F8, 0}, {"part", E3G_I4, 0},
    {"face", E3G_I4, 0}, {"weights", E3G_F8, 0}, {"scale", E3G_F8, 0},
};

int e3g_anchors_from_npz(const e3g_npz *z, e3g_anchors **out, e3g_err *err)
{
    const char *path = z->path[0] ? z->path : "anchors";
    *out = NULL;
    if (e3g_npz_check_layout(z, path, layout, (int)E3G_ARRAY_LEN(layout), err)) return -1;
    e3g_anchors *a = e3g_calloc(1, sizeof *a);
    int64_t s3[2] = {-1, 3};
    if (e3g_npz_get_f64(z, "position", 2, s3, &a->position, err)) goto fail;
    if (s3[0] < 1 || s3[0] > INT32_MAX) {
        e3g_fail(err, "%s: array 'position': %lld rows: expected at least 1", path,
                 (long long)s3[0]);
        goto fail;
    }
    int64_t M = a->m = (int)s3[0];
    int64_t s2[2] = {M, 2}, s9[3] = {M, 3, 3}, sp[1] = {M}, sf[1] = {M},
            sw[2] = {M, E3G_SKIN_JOINTS}, ss[1] = {M};
    if (e3g_npz_get_f64(z, "uv", 2, s2, &a->uv, err) ||
        e3g_npz_get_f64(z, "frame", 3, s9, &a->frame, err) ||
        e3g_npz_get_i32(z, "part", 1, sp, &a->part, err) ||
        e3g_npz_get_i32(z, "face", 1, sf, &a->face, err) ||
        e3g_npz_get_f64(z, "weights", 2, sw, &a->weights, err) ||
        e3g_npz_get_f64(z, "scale", 1, ss, &a->scale, err) ||
        e3g_anchors_check(a, path, err))
        goto fail;
    *out = a;
    return 0;
fail:
    e3g_anchors_free(a);
    return -1;
}

int e3g_anchors_load(const char *path, e3g_anchors **out, e3g_err *err)
{
    e3g_npz *z = NULL;
    *out = NULL;
    if (e3g_npz_load(path, &z, err)) return -1;
    int rc = e3g_anchors_from_npz(z, out, err);
    e3g_npz_free(z);
    return rc;
}

/* uvmap.c — the UV map struct and bake/uvmap.npz (uvmap.h): allocation, the validating loader
 * and the writer. Does not bake the map: bake/uvmap_bake.c traces it with Embree. */
#include "uvmap.h"

#include "array_checks.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define BARY_TOL 1e-9
#define BARY_SUM_TOL 1e-6

void e3g_uvmap_texel_uv(int h, int w, int j, int i, double uv[2])
{
    uv[0] = (i + 0.5) / w;
    uv[1] = (j + 0.5) / h;
}

e3g_uvmap *e3g_uvmap_alloc(int h, int w)
{
    e3g_uvmap *m = e3g_calloc(1, sizeof *m);
    size_t n = (size_t)h * w;
    m->h = h;
    m->w = w;
    m->face = e3g_malloc(n * sizeof *m->face);
    m->bary = e3g_malloc(n * 3 * sizeof *m->bary);
    m->position = e3g_malloc(n * 3 * sizeof *m->position);
    m->covered = e3g_malloc(n);
    return m;
}

void e3g_uvmap_free(e3g_uvmap *m)
{
    if (!m)
        return;
    free(m->face);
    free(m->bary);
    free(m->position);
    free(m->covered);
    free(m);
}

int e3g_uvmap_check(const e3g_uvmap *m, int64_t nfaces, const char *path, e3g_err *err)
{
    if (m->h < 1 || m->w < 1 || m->h > E3G_UVMAP_MAX_SIDE || m->w > E3G_UVMAP_MAX_SIDE)
        return e3g_fail(err, "%s: array 'face': shape (%d,%d): expected 1..%d per side", path,
                        m->h, m->w, E3G_UVMAP_MAX_SIDE);
    int64_t n = (int64_t)m->h * m->w;
    int64_t hi = nfaces > 0 ? nfaces - 1 : INT32_MAX;
    if (e3g_check_i32(path, "face", m->face, n, 0, hi, err) ||
        e3g_check_f64(path, "bary", m->bary, 3 * n, -BARY_TOL, 1 + BARY_TOL, err) ||
        e3g_check_rows_sum1(path, "bary", m->bary, n, 3, BARY_SUM_TOL, err))
        return -1;
    if (e3g_check_f64(path, "position", m->position, 3 * n, -INFINITY, INFINITY, err)) return -1;
    for (int64_t i = 0; i < n; i++)
        if (m->covered[i] > 1)
            return e3g_fail(err, "%s: array 'covered': entry %lld = %d: expected 0 or 1", path,
                            (long long)i, m->covered[i]);
    return 0;
}

int e3g_uvmap_to_npz(const e3g_uvmap *m, e3g_npz **out, e3g_err *err)
{
    *out = NULL;
    if (e3g_uvmap_check(m, 0, "uv map", err)) return -1;
    e3g_npz *z = e3g_npz_new();
    int64_t s2[2] = {m->h, m->w}, s3[3] = {m->h, m->w, 3};
    e3g_npz_add_i32(z, "face", m->face, 2, s2);
    e3g_npz_add_f64(z, "bary", E3G_F8, m->bary, 3, s3);
    e3g_npz_add_f64(z, "position", E3G_F8, m->position, 3, s3);
    e3g_npz_add_u8(z, "covered", m->covered, 2, s2);
    *out = z;
    return 0;
}

int e3g_uvmap_save(const e3g_uvmap *m, const char *path, e3g_err *err)
{
    if (e3g_uvmap_check(m, 0, path, err)) return -1;
    e3g_npz *z = NULL;
    if (e3g_uvmap_to_npz(m, &z, err)) return -1;
    int rc = e3g_npz_save(z, path, 1, err);
    e3g_npz_free(z);
    return rc;
}

static const e3g_npz_key layout[] = {
    {"face", E3G_I4, 0}, {"bary", E3G_F8, 0}, {"position", E3G_F8, 0}, {"covered", E3G_U1, 0},
};

/* covered through the u8 view of the array (npy.h has no typed u8 fetch). */
static int get_covered(const e3g_npz *z, const char *path, int h, int w, uint8_t **out,
                       e3g_err *err)
{
    const e3g_array *a = e3g_npz_get(z, "covered");
    if (a->ndim != 2 || a->shape[0] != h || a->shape[1] != w)
        return e3g_fail(err, "%s: array 'covered': expected shape (%d,%d), the shape of 'face'",
                        path, h, w);
    *out = e3g_malloc((size_t)h * w);
    memcpy(*out, a->data, (size_t)h * w);
    return 0;
}

int e3g_uvmap_from_npz(const e3g_npz *z, int64_t nfaces, e3g_uvmap **out, e3g_err *err)
{
    const char *path = z->path[0] ? z->path : "uv map";
    *out = NULL;
    if (e3g_npz_check_layout(z, path, layout, (int)E3G_ARRAY_LEN(layout), err)) return -1;
    e3g_uvmap *m = e3g_calloc(1, sizeof *m);
    int64_t s2[2] = {-1, -1};
    if (e3g_npz_get_i32(z, "face", 2, s2, &m->face, err)) goto fail;
    if (s2[0] < 1 || s2[1] < 1 || s2[0] > E3G_UVMAP_MAX_SIDE || s2[1] > E3G_UVMAP_MAX_SIDE) {
        e3g_fail(err, "%s: array 'face': shape (%lld,%lld): expected 1..%d per side", path,
                 (long long)s2[0], (long long)s2[1], E3G_UVMAP_MAX_SIDE);
        goto fail;
    }
    m->h = (int)s2[0];
    m->w = (int)s2[1];
    int64_t sb[3] = {m->h, m->w, 3}, sp[3] = {m->h, m->w, 3};
    if (e3g_npz_get_f64(z, "bary", 3, sb, &m->bary, err) ||
        e3g_npz_get_f64(z, "position", 3, sp, &m->position, err) ||
        get_covered(z, path, m->h, m->w, &m->covered, err) ||
        e3g_uvmap_check(m, nfaces, path, err))
        goto fail;
    *out = m;
    return 0;
fail:
    e3g_uvmap_free(m);
    return -1;
}

int e3g_uvmap_load(const char *path, int64_t nfaces, e3g_uvmap **out, e3g_err *err)
{
    e3g_npz *z = NULL;
    *out = NULL;
    if (e3g_npz_load(path, &z, err)) return -1;
    int rc = e3g_uvmap_from_npz(z, nfaces, out, err);
    e3g_npz_free(z);
    return rc;
}

/* avatar.c — the avatar file (avatar.h) to and from e3g_avatar: the checks of its layout, the
 * writer in the file's key order and the validating loader. Does not decode or pose anything
 * (train/ decodes, deform.h poses). The float bounds that are images of activations computed in
 * float32 (the code's clip, the rgb affine map, the rotation's pi/2) are checked with a slack of
 * 1e-6, so float rounding of a value at the bound is accepted. */
#include "avatar.h"

#include "array_checks.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define AVATAR_CLIP 2.0
#define FLOAT_SLACK 1e-6
#define HASH_BYTES 16

e3g_avatar *e3g_avatar_alloc(int c, int h, int w, int64_t n)
{
    e3g_avatar *a = e3g_calloc(1, sizeof *a);
    size_t N = n > 0 ? (size_t)n : 0;
    size_t numel = c > 0 && h > 0 && w > 0 ? (size_t)c * (size_t)h * (size_t)w : 0;
    a->c = c, a->h = h, a->w = w, a->n = n;
    a->code = e3g_calloc(numel ? numel : 1, sizeof *a->code);
    a->position = e3g_calloc(N ? 3 * N : 1, sizeof *a->position);
    a->opacity = e3g_calloc(N ? N : 1, sizeof *a->opacity);
    a->rgb = e3g_calloc(N ? 3 * N : 1, sizeof *a->rgb);
    a->scale_factor = e3g_calloc(N ? 3 * N : 1, sizeof *a->scale_factor);
    a->rotation = e3g_calloc(N ? 3 * N : 1, sizeof *a->rotation);
    return a;
}

void e3g_avatar_free(e3g_avatar *a)
{
    if (!a) return;
    free(a->code);
    free(a->position);
    free(a->opacity);
    free(a->rgb);
    free(a->scale_factor);
    free(a->rotation);
    free(a);
}

int e3g_avatar_check(const e3g_avatar *a, const char *path, e3g_err *err)
{
    if (a->c < 2 || a->c % 2 || a->h < 1 || a->w < 1)
        return e3g_fail(err, "%s: array 'code': extents (%d,%d,%d): expected an even number of "
                             "channels C >= 2 and H, W >= 1", path, a->c, a->h, a->w);
    if (a->n < 1)
        return e3g_fail(err, "%s: array 'position': %lld Gaussians: expected at least 1", path,
                        (long long)a->n);
    int64_t N = a->n, numel = (int64_t)a->c * a->h * a->w;
    const double pi2 = M_PI / 2;
    if (e3g_check_f32(path, "code", a->code, numel, -AVATAR_CLIP - FLOAT_SLACK,
                      AVATAR_CLIP + FLOAT_SLACK, err) ||
        e3g_check_f32(path, "position", a->position, 3 * N, -INFINITY, INFINITY, err) ||
        e3g_check_f32(path, "opacity", a->opacity, N, 0, 1, err) ||
        e3g_check_f32(path, "rgb", a->rgb, 3 * N, -0.001 - FLOAT_SLACK, 1.001 + FLOAT_SLACK,
                      err) ||
        e3g_check_f32(path, "scale_factor", a->scale_factor, 3 * N, -1, 1, err) ||
        e3g_check_f32(path, "rotation", a->rotation, 3 * N, -pi2 - FLOAT_SLACK,
                      pi2 + FLOAT_SLACK, err))
        return -1;
    return 0;
}

/* Adds a float32 array copied from data under name. */
static void add_f32(e3g_npz *z, const char *name, const float *data, int ndim,
                    const int64_t *shape)
{
    e3g_array x;
    e3g_array_init(&x, name, E3G_F4, ndim, shape);
    if (x.count) memcpy(x.data, data, (size_t)x.count * sizeof(float));
    e3g_npz_take(z, &x);
}

int e3g_avatar_to_npz(const e3g_avatar *a, e3g_npz **out, e3g_err *err)
{
    *out = NULL;
    if (e3g_avatar_check(a, "avatar", err)) return -1;
    int64_t sc[3] = {a->c, a->h, a->w}, s3[2] = {a->n, 3}, s1[1] = {a->n}, sh[1] = {HASH_BYTES};
    uint8_t hash[HASH_BYTES];
    e3g_hash_pack(a->template_hash, hash);
    e3g_npz *z = e3g_npz_new();
    add_f32(z, "code", a->code, 3, sc);
    add_f32(z, "position", a->position, 2, s3);
    add_f32(z, "opacity", a->opacity, 1, s1);
    add_f32(z, "rgb", a->rgb, 2, s3);
    add_f32(z, "scale_factor", a->scale_factor, 2, s3);
    add_f32(z, "rotation", a->rotation, 2, s3);
    e3g_npz_add_u8(z, "template_hash", hash, 1, sh);
    *out = z;
    return 0;
}

int e3g_avatar_save(const e3g_avatar *a, const char *path, e3g_err *err)
{
    if (e3g_avatar_check(a, path, err)) return -1;
    e3g_npz *z = NULL;
    if (e3g_avatar_to_npz(a, &z, err)) return -1;
    int rc = e3g_npz_save(z, path, 1, err);
    e3g_npz_free(z);
    return rc;
}

static const e3g_npz_key layout[] = {
    {"code", E3G_F4, 0},     {"position", E3G_F4, 0},     {"opacity", E3G_F4, 0},
    {"rgb", E3G_F4, 0},      {"scale_factor", E3G_F4, 0}, {"rotation", E3G_F4, 0},
    {"template_hash", E3G_U1, 0},
};

int e3g_avatar_from_npz(const e3g_npz *z, const char *path, const e3g_hash128 *expect_hash,
                        int64_t expect_n, e3g_avatar **out, e3g_err *err)
{
    *out = NULL;
    path = path ? path : z->path[0] ? z->path : "avatar";
    if (e3g_npz_check_layout(z, path, layout, (int)E3G_ARRAY_LEN(layout), err)) return -1;
    e3g_avatar *a = e3g_calloc(1, sizeof *a);
    int32_t *hash = NULL;
    int64_t sc[3] = {-1, -1, -1}, sp[2] = {-1, 3};
    if (e3g_npz_get_f32(z, "code", 3, sc, &a->code, err)) goto fail;
    if (sc[0] > INT32_MAX || sc[1] > INT32_MAX || sc[2] > INT32_MAX) {
        e3g_fail(err, "%s: array 'code': extents (%lld,%lld,%lld) are too large", path,
                 (long long)sc[0], (long long)sc[1], (long long)sc[2]);
        goto fail;
    }
    a->c = (int)sc[0], a->h = (int)sc[1], a->w = (int)sc[2];
    if (e3g_npz_get_f32(z, "position", 2, sp, &a->position, err)) goto fail;
    int64_t N = a->n = sp[0];
    int64_t s1[1] = {N}, s3[2] = {N, 3}, sh[1] = {HASH_BYTES};
    if (e3g_npz_get_f32(z, "opacity", 1, s1, &a->opacity, err) ||
        e3g_npz_get_f32(z, "rgb", 2, s3, &a->rgb, err) ||
        e3g_npz_get_f32(z, "scale_factor", 2, s3, &a->scale_factor, err) ||
        e3g_npz_get_f32(z, "rotation", 2, s3, &a->rotation, err) ||
        e3g_npz_get_i32(z, "template_hash", 1, sh, &hash, err))
        goto fail;
    if (e3g_hash_from_i32(hash, &a->template_hash) != 0) {
        e3g_fail(err, "%s: array 'template_hash': expected 16 byte values (0..255)", path);
        goto fail;
    }
    if (e3g_avatar_check(a, path, err)) goto fail;
    if (expect_n > 0 && N != expect_n) {
        e3g_fail(err, "%s: array 'position': %lld Gaussians, expected %lld (one per anchor of "
                      "the template)", path, (long long)N, (long long)expect_n);
        goto fail;
    }
    if (expect_hash && !e3g_hash_eq(*expect_hash, a->template_hash)) {
        char got[33], want[33];
        e3g_hash_hex(a->template_hash, got);
        e3g_hash_hex(*expect_hash, want);
        e3g_fail(err, "%s: array 'template_hash': %s, expected %s (the avatar was decoded on "
                      "another template)", path, got, want);
        goto fail;
    }
    free(hash);
    *out = a;
    return 0;
fail:
    free(hash);
    e3g_avatar_free(a);
    return -1;
}

int e3g_avatar_load(const char *path, const e3g_hash128 *expect_hash, int64_t expect_n,
                    e3g_avatar **out, e3g_err *err)
{
    e3g_npz *z = NULL;
    *out = NULL;
    if (e3g_npz_load(path, &z, err)) return -1;
    int rc = e3g_avatar_from_npz(z, path, expect_hash, expect_n, out, err);
    e3g_npz_free(z);
    return rc;
}

/* test_avatar.c — the avatar file through core/body/avatar.h: save then load gives the same
 * arrays bit for bit (values at the layout's bounds included), the template hash is stored as the
 * bytes of its hex string, every check (missing key, dtype, shape, odd channels, each range,
 * non-finite values, unexpected key, expected hash and Gaussian count) fails naming the file and
 * the key, a failed save writes nothing, and numpy reads the file as the header says. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "avatar.h"
#include "testartifact.h"
#include "testutil.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#define C 4
#define H 3
#define W 5
#define N 7

static const e3g_hash128 template_hash = {0x0123456789abcdefull, 0xfedcba9876543210ull};

/* A valid avatar with random values inside the ranges and a few exactly at the bounds, as the
 * activations compute them in float32. */
static e3g_avatar *sample_avatar(void)
{
    t_rng r;
    t_rng_seed(&r, 11);
    e3g_avatar *a = e3g_avatar_alloc(C, H, W, N);
    for (int i = 0; i < C * H * W; i++) a->code[i] = (float)t_urange(&r, -2, 2);
    a->code[0] = 2.0f, a->code[1] = -2.0f;
    for (int i = 0; i < N; i++) {
        a->opacity[i] = (float)t_urand(&r);
        for (int q = 0; q < 3; q++) {
            a->position[3 * i + q] = (float)t_urange(&r, -1, 1);
            a->rgb[3 * i + q] = (float)t_urand(&r) * 1.002f - 0.001f;
            a->scale_factor[3 * i + q] = (float)t_urange(&r, -1, 1);
            a->rotation[3 * i + q] = (float)t_urange(&r, -M_PI / 2, M_PI / 2);
        }
    }
    a->opacity[0] = 0, a->opacity[1] = 1;
    a->rgb[0] = 1.0f * 1.002f - 0.001f, a->rgb[1] = -0.001f;
    a->scale_factor[0] = -1, a->scale_factor[1] = 1;
    a->rotation[0] = (float)(M_PI / 2), a->rotation[1] = -(float)(M_PI / 2);
    a->template_hash = template_hash;
    return a;
}

static void assert_same(const e3g_avatar *a, const e3g_avatar *b)
{
    assert_int_equal(b->c, a->c);
    assert_int_equal(b->h, a->h);
    assert_int_equal(b->w, a->w);
    assert_int_equal(b->n, a->n);
    size_t n3 = (size_t)a->n * 3 * sizeof(float);
    assert_memory_equal(a->code, b->code, (size_t)a->c * a->h * a->w * sizeof(float));
    assert_memory_equal(a->position, b->position, n3);
    assert_memory_equal(a->opacity, b->opacity, (size_t)a->n * sizeof(float));
    assert_memory_equal(a->rgb, b->rgb, n3);
    assert_memory_equal(a->scale_factor, b->scale_factor, n3);
    assert_memory_equal(a->rotation, b->rotation, n3);
    assert_true(e3g_hash_eq(a->template_hash, b->template_hash));
}

static void test_round_trip(void **state)
{
    (void)state;
    e3g_avatar *a = sample_avatar(), *b = NULL;
    e3g_err err = {{0}};
    const char *path = t_path(t_scratch(), "avatar.npz");
    if (e3g_avatar_save(a, path, &err)) fail_msg("%s", err.msg);
    if (e3g_avatar_load(path, &template_hash, N, &b, &err)) fail_msg("%s", err.msg);
    assert_same(a, b);
    e3g_avatar_free(b);
    if (e3g_avatar_load(path, NULL, 0, &b, &err)) fail_msg("%s", err.msg);
    assert_same(a, b);
    e3g_avatar_free(b);

    /* the file: keys in the header's order, the hash as the bytes of its hex string */
    e3g_npz *z = NULL;
    if (e3g_npz_load(path, &z, &err)) fail_msg("%s", err.msg);
    static const char *const keys[] = {"code", "position", "opacity", "rgb", "scale_factor",
                                       "rotation", "template_hash"};
    assert_int_equal(z->count, 7);
    for (int k = 0; k < 7; k++) assert_string_equal(z->arrays[k].name, keys[k]);
    char hex[33];
    e3g_hash_hex(template_hash, hex);
    const uint8_t *hb = e3g_npz_get(z, "template_hash")->data;
    for (int i = 0; i < 16; i++) {
        unsigned v;
        assert_int_equal(sscanf(hex + 2 * i, "%2x", &v), 1);
        assert_int_equal(hb[i], v);
    }
    e3g_npz_free(z);
    e3g_avatar_free(a);
}

/* The loader under test, as testartifact.h's t_load_fn; ctx: the expected count (or NULL). */
static int load(const char *path, const void *ctx, e3g_err *err)
{
    e3g_avatar *b = NULL;
    int rc = e3g_avatar_load(path, NULL, ctx ? *(const int64_t *)ctx : 0, &b, err);
    if (rc) assert_null(b);
    e3g_avatar_free(b);
    return rc;
}

static int load_hash(const char *path, const void *ctx, e3g_err *err)
{
    e3g_avatar *b = NULL;
    int rc = e3g_avatar_load(path, ctx, 0, &b, err);
    if (rc) assert_null(b);
    e3g_avatar_free(b);
    return rc;
}

/* An f32 array of name and shape filled with value; free with e3g_array_free. */
static e3g_array f32_array(const char *name, int ndim, const int64_t *shape, float value)
{
    e3g_array x;
    e3g_array_init(&x, name, E3G_F4, ndim, shape);
    for (int64_t i = 0; i < x.count; i++) ((float *)x.data)[i] = value;
    return x;
}

static void expect_variant(const e3g_npz *z, e3g_array x, const char *key, const char *also)
{
    t_expect_load_error(t_npz_variant(z, NULL, &x), load, NULL, key, also);
    e3g_array_free(&x);
}

static void test_load_errors(void **state)
{
    (void)state;
    e3g_avatar *a = sample_avatar();
    e3g_err err = {{0}};
    e3g_npz *z = NULL;
    assert_int_equal(e3g_avatar_to_npz(a, &z, &err), 0);
    t_expect_each_key_missing(z, load, NULL);

    /* dtypes, shapes, extents */
    int64_t s3[2] = {N, 3}, s4[2] = {N, 4}, s1m[1] = {N - 1}, s2[2] = {N, 2},
            sodd[3] = {3, H, W}, s0[3] = {0, H, W}, s15[1] = {15}, s16[1] = {16}, sp0[2] = {0, 3};
    e3g_array x = t_f64_array("position", 2, s3, 0); /* <f8 instead of <f4 */
    t_expect_load_error(t_npz_variant(z, NULL, &x), load, NULL, "'position'",
                        "dtype <f8, expected <f4");
    e3g_array_free(&x);
    x = f32_array("template_hash", 1, s16, 0);
    t_expect_load_error(t_npz_variant(z, NULL, &x), load, NULL, "'template_hash'",
                        "dtype <f4, expected |u1");
    e3g_array_free(&x);
    expect_variant(z, f32_array("rgb", 2, s4, 0.5f), "'rgb'", "shape");
    expect_variant(z, f32_array("opacity", 1, s1m, 0.5f), "'opacity'", "shape");
    expect_variant(z, f32_array("position", 2, s2, 0), "'position'", "shape");
    expect_variant(z, f32_array("code", 3, sodd, 0), "'code'", "even");
    expect_variant(z, f32_array("code", 3, s0, 0), "'code'", "even");
    expect_variant(z, f32_array("extra", 1, s1m, 0), "'extra'", "unexpected");
    e3g_array hx;
    e3g_array_init(&hx, "template_hash", E3G_U1, 1, s15);
    t_expect_load_error(t_npz_variant(z, NULL, &hx), load, NULL, "'template_hash'",
                        "expected shape (16,)");
    e3g_array_free(&hx);
    /* no Gaussians: every per-Gaussian array empty */
    e3g_npz *e = t_npz_variant(z, NULL, NULL);
    x = f32_array("position", 2, sp0, 0), e3g_npz_take(e, &x);
    x = f32_array("opacity", 1, sp0, 0), e3g_npz_take(e, &x);
    x = f32_array("rgb", 2, sp0, 0), e3g_npz_take(e, &x);
    x = f32_array("scale_factor", 2, sp0, 0), e3g_npz_take(e, &x);
    x = f32_array("rotation", 2, sp0, 0), e3g_npz_take(e, &x);
    t_expect_load_error(e, load, NULL, "'position'", "0 Gaussians: expected at least 1");

    /* one entry changed: each range of the header, and non-finite values */
    const struct {
        const char *key;
        int64_t i;
        double value;
        const char *also;
    } one[] = {
        {"code", 5, 2.001, "entry 5 = 2.001"},
        {"code", 6, -2.001, "entry 6"},
        {"code", 7, NAN, "entry 7"},
        {"position", 4, INFINITY, "entry 4"},
        {"position", 2, NAN, "entry 2"},
        {"opacity", 3, 1.0001, "entry 3"},
        {"opacity", 2, -1e-7, "entry 2"},
        {"rgb", 1, -0.0011, "entry 1"},
        {"rgb", 8, 1.0011, "entry 8"},
        {"scale_factor", 3, 1.0001, "entry 3"},
        {"scale_factor", 4, -1.0001, "entry 4"},
        {"rotation", 9, 1.5708, "entry 9"},
        {"rotation", 10, -1.5708, "entry 10"},
        {"rotation", 11, NAN, "entry 11"},
    };
    for (size_t k = 0; k < sizeof one / sizeof one[0]; k++) {
        char key[64];
        snprintf(key, sizeof key, "'%s'", one[k].key);
        t_expect_load_error(t_npz_with_entry(z, one[k].key, one[k].i, one[k].value), load, NULL,
                            key, one[k].also);
    }

    /* the caller's expectations */
    int64_t want_n = N + 1;
    t_expect_load_error(t_npz_variant(z, NULL, NULL), load, &want_n, "'position'",
                        "7 Gaussians, expected 8");
    e3g_hash128 other = template_hash;
    other.lo ^= 1;
    char got[33], want[33], also[80];
    e3g_hash_hex(template_hash, got);
    e3g_hash_hex(other, want);
    snprintf(also, sizeof also, "%s, expected %s", got, want);
    t_expect_load_error(t_npz_variant(z, NULL, NULL), load_hash, &other, "'template_hash'", also);
    e3g_npz_free(z);
    e3g_avatar_free(a);
}

static void test_failed_save_writes_nothing(void **state)
{
    (void)state;
    e3g_avatar *a = sample_avatar();
    e3g_err err = {{0}};
    const char *path = t_path(t_scratch(), "nosave.npz");
    a->opacity[2] = 2;
    t_expect_save_failed(e3g_avatar_save(a, path, &err), &err, path, "'opacity'");
    a->opacity[2] = 0.5f;
    a->rotation[4] = NAN;
    t_expect_save_failed(e3g_avatar_save(a, path, &err), &err, path, "'rotation'");
    a->rotation[4] = 0;
    a->c = 3;
    t_expect_save_failed(e3g_avatar_save(a, path, &err), &err, path, "'code'");
    a->c = C;
    e3g_npz *z = NULL;
    a->code[3] = 3;
    assert_int_equal(e3g_avatar_to_npz(a, &z, &err), -1);
    assert_null(z);
    e3g_avatar_free(a);
}

/* numpy reads the file: keys in order, dtypes, shapes, values and the hash's hex string. */
static void test_numpy_reads(void **state)
{
    (void)state;
    if (access("/usr/bin/python3", X_OK) != 0 ||
        system("/usr/bin/python3 -c 'import numpy' 2>/dev/null") != 0)
        skip();
    e3g_avatar *a = sample_avatar();
    e3g_err err = {{0}};
    const char *path = t_path(t_scratch(), "numpy.npz");
    if (e3g_avatar_save(a, path, &err)) fail_msg("%s", err.msg);
    char hex[33], cmd[4096];
    e3g_hash_hex(template_hash, hex);
    snprintf(cmd, sizeof cmd,
             "/usr/bin/python3 -c \"import numpy as np, sys\n"
             "z = np.load('%s')\n"
             "assert z.files == ['code', 'position', 'opacity', 'rgb', 'scale_factor', "
             "'rotation', 'template_hash'], z.files\n"
             "assert z['code'].dtype == np.dtype('<f4') and z['code'].shape == (%d, %d, %d)\n"
             "for k in ('position', 'rgb', 'scale_factor', 'rotation'):\n"
             "    assert z[k].dtype == np.dtype('<f4') and z[k].shape == (%d, 3), k\n"
             "assert z['opacity'].shape == (%d,)\n"
             "assert z['template_hash'].dtype == np.uint8 and z['template_hash'].shape == (16,)\n"
             "assert z['template_hash'].tobytes().hex() == '%s'\n"
             "assert z['code'][0, 0, 0] == 2 and z['code'][0, 0, 1] == -2\n"
             "assert z['opacity'][1] == 1 and z['position'][0, 0] == np.float32('%.9g')\n\"",
             path, C, H, W, N, N, hex, (double)a->position[0]);
    assert_int_equal(system(cmd), 0);
    e3g_avatar_free(a);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_round_trip),
        cmocka_unit_test(test_load_errors),
        cmocka_unit_test(test_failed_save_writes_nothing),
        cmocka_unit_test(test_numpy_reads),
    };
    return cmocka_run_group_tests(tests, t_scratch_setup, t_scratch_teardown);
}

/* test_anchors.c — bake/anchors.npz through core/body/anchors.h: save then load gives the same
 * arrays, save writes the same bytes as the npz the bake wrote before the struct existed, every
 * validation error (missing key, wrong dtype, wrong shape, out-of-range index, non-finite or
 * out-of-range value, unexpected key) names the file and the key, and a failed save writes
 * nothing. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "anchors.h"
#include "testartifact.h"
#include "testutil.h"

#include <math.h>
#include <stdio.h>

#define M 9

/* Valid anchors: random rotations as frames (Rodrigues), weights normalised. */
static e3g_anchors *sample_anchors(void)
{
    t_rng r;
    t_rng_seed(&r, 7);
    e3g_anchors *a = e3g_anchors_alloc(M);
    for (int m = 0; m < M; m++) {
        for (int q = 0; q < 3; q++) a->position[3 * m + q] = t_urange(&r, -1, 1);
        for (int q = 0; q < 2; q++) a->uv[2 * m + q] = t_urand(&r);
        double k[3] = {t_urange(&r, -1, 1), t_urange(&r, -1, 1), t_urange(&r, -1, 1)};
        double th = sqrt(k[0] * k[0] + k[1] * k[1] + k[2] * k[2]);
        for (int q = 0; q < 3; q++) k[q] /= th;
        double c = cos(th), s = sin(th), *F = a->frame + 9 * m;
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) F[3 * i + j] = (1 - c) * k[i] * k[j] + (i == j) * c;
        F[1] -= s * k[2], F[2] += s * k[1], F[3] += s * k[2];
        F[5] -= s * k[0], F[6] -= s * k[1], F[7] += s * k[0];
        a->part[m] = m % 4;
        a->face[m] = m;
        double sum = 0;
        for (int j = 0; j < 55; j++) sum += a->weights[55 * m + j] = t_urand(&r);
        for (int j = 0; j < 55; j++) a->weights[55 * m + j] /= sum;
        a->scale[m] = t_urange(&r, 1e-3, 1e-2);
    }
    return a;
}

static void test_round_trip(void **state)
{
    (void)state;
    e3g_anchors *a = sample_anchors(), *b = NULL;
    e3g_err err = {{0}};
    const char *path = t_path(t_scratch(), "anchors.npz");
    if (e3g_anchors_save(a, path, &err)) fail_msg("%s", err.msg);
    if (e3g_anchors_load(path, &b, &err)) fail_msg("%s", err.msg);
    assert_int_equal(b->m, M);
    assert_memory_equal(a->position, b->position, M * 3 * sizeof(double));
    assert_memory_equal(a->uv, b->uv, M * 2 * sizeof(double));
    assert_memory_equal(a->frame, b->frame, M * 9 * sizeof(double));
    assert_memory_equal(a->part, b->part, M * sizeof(int32_t));
    assert_memory_equal(a->face, b->face, M * sizeof(int32_t));
    assert_memory_equal(a->weights, b->weights, M * 55 * sizeof(double));
    assert_memory_equal(a->scale, b->scale, M * sizeof(double));
    e3g_anchors_free(b);

    /* The bytes the bake wrote before anchors.h: the same adds in the same order, deflated. */
    e3g_npz *z = e3g_npz_new();
    int64_t m = M, s3[2] = {M, 3}, s2[2] = {M, 2}, s9[3] = {M, 3, 3}, s55[2] = {M, 55};
    e3g_npz_add_f64(z, "position", E3G_F8, a->position, 2, s3);
    e3g_npz_add_f64(z, "uv", E3G_F8, a->uv, 2, s2);
    e3g_npz_add_f64(z, "frame", E3G_F8, a->frame, 3, s9);
    e3g_npz_add_i32(z, "part", a->part, 1, &m);
    e3g_npz_add_i32(z, "face", a->face, 1, &m);
    e3g_npz_add_f64(z, "weights", E3G_F8, a->weights, 2, s55);
    e3g_npz_add_f64(z, "scale", E3G_F8, a->scale, 1, &m);
    t_assert_npz_bytes(z, t_path(t_scratch(), "old.npz"), path);
    e3g_anchors_free(a);
}

/* The loader under test, as testartifact.h's t_load_fn. */
static int load(const char *path, const void *ctx, e3g_err *err)
{
    (void)ctx;
    e3g_anchors *b = NULL;
    int rc = e3g_anchors_load(path, &b, err);
    if (rc) assert_null(b);
    e3g_anchors_free(b);
    return rc;
}

static void test_load_errors(void **state)
{
    (void)state;
    e3g_anchors *a = sample_anchors();
    e3g_err err = {{0}};
    e3g_npz *z = NULL;
    assert_int_equal(e3g_anchors_to_npz(a, &z, &err), 0);
    t_expect_each_key_missing(z, load, NULL);

    int64_t s3[2] = {M, 3}, s1[1] = {M}, s2[2] = {M - 1, 2};
    e3g_array x = t_f64_array("uv", 2, s3, 0.5); /* (M,3): wrong shape */
    t_expect_load_error(t_npz_variant(z, NULL, &x), load, NULL, "'uv'", "shape");
    e3g_array_free(&x);
    x = t_f64_array("uv", 2, s2, 0.5); /* M-1 rows: disagrees with position */
    t_expect_load_error(t_npz_variant(z, NULL, &x), load, NULL, "'uv'", "shape");
    e3g_array_free(&x);
    x = t_f64_array("part", 1, s1, 1); /* <f8 instead of <i4 */
    t_expect_load_error(t_npz_variant(z, NULL, &x), load, NULL,
                        "'part'", "dtype <f8, expected <i4");
    e3g_array_free(&x);
    x = t_f64_array("extra", 1, s1, 1);
    t_expect_load_error(t_npz_variant(z, NULL, &x), load, NULL, "'extra'", "unexpected");
    e3g_array_free(&x);

    /* One entry changed: the key, the entry and the value it takes, and what the message says. */
    const struct {
        const char *key;
        int64_t i;
        double value;
        const char *named, *also;
    } one[] = {
        {"part", 3, 4, "'part'", "entry 3 = 4: expected 0..3"},
        {"face", 5, M, "'face'", "expected 0..8"},
        {"position", 4, NAN, "'position'", "entry 4"},
        {"frame", 9, 1.01 * t_npz_entry(z, "frame", 9), "'frame'", "frame 1"},
        {"weights", 55 * 2, t_npz_entry(z, "weights", 55 * 2) + 0.5, "'weights'", "row 2"},
        {"weights", 0, -0.1, "'weights'", "entry 0"},
        {"scale", 6, 0, "'scale'", "> 0"},
        {"scale", 1, INFINITY, "'scale'", "entry 1"},
    };
    for (size_t k = 0; k < sizeof one / sizeof one[0]; k++)
        t_expect_load_error(t_npz_with_entry(z, one[k].key, one[k].i, one[k].value), load, NULL,
                            one[k].named, one[k].also);
    x = t_array_copy(z, "frame"); /* a reflection: orthonormal, det -1 */
    for (int q = 0; q < 3; q++) ((double *)x.data)[q] *= -1;
    t_expect_load_error(t_npz_variant(z, NULL, &x), load, NULL, "'frame'", "det");
    e3g_array_free(&x);
    e3g_npz_free(z);
    e3g_anchors_free(a);
}

static void test_failed_save_writes_nothing(void **state)
{
    (void)state;
    e3g_anchors *a = sample_anchors();
    e3g_err err = {{0}};
    const char *path = t_path(t_scratch(), "nosave.npz");
    a->part[2] = 9;
    t_expect_save_failed(e3g_anchors_save(a, path, &err), &err, path, "'part'");
    a->part[2] = 0;
    a->scale[0] = NAN;
    t_expect_save_failed(e3g_anchors_save(a, path, &err), &err, path, "'scale'");
    e3g_npz *z = NULL;
    assert_int_equal(e3g_anchors_to_npz(a, &z, &err), -1);
    assert_null(z);
    e3g_anchors_free(a);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_round_trip),
        cmocka_unit_test(test_load_errors),
        cmocka_unit_test(test_failed_save_writes_nothing),
    };
    return cmocka_run_group_tests(tests, t_scratch_setup, t_scratch_teardown);
}

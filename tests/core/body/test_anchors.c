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
#include "artifact_test.h"
#include "testutil.h"

#include <math.h>

#define M 9

static char g_dir[64];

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
    const char *path = t_path(g_dir, "anchors.npz");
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
    const char *old = t_path(g_dir, "old.npz");
    assert_int_equal(e3g_npz_save(z, old, 1, &err), 0);
    assert_true(same_bytes(old, t_path(g_dir, "anchors.npz")));
    e3g_npz_free(z);
    e3g_anchors_free(a);
}

/* Saves variant z as bad.npz and expects the loader to fail naming the file and `key`. */
static void expect_bad(e3g_npz *z, const char *key, const char *also)
{
    char path[256];
    snprintf(path, sizeof path, "%s", t_path(g_dir, "bad.npz"));
    e3g_err err = {{0}};
    assert_int_equal(e3g_npz_save(z, path, 0, &err), 0);
    e3g_anchors *b = NULL;
    assert_int_equal(e3g_anchors_load(path, &b, &err), -1);
    assert_null(b);
    assert_msg2(&err, path, key);
    assert_msg2(&err, key, also);
    e3g_npz_free(z);
}

static void test_load_errors(void **state)
{
    (void)state;
    e3g_anchors *a = sample_anchors();
    e3g_err err = {{0}};
    e3g_npz *z = NULL;
    assert_int_equal(e3g_anchors_to_npz(a, &z, &err), 0);
    expect_bad(npz_variant(z, "scale", NULL), "'scale'", "missing");

    int64_t s3[2] = {M, 3}, s1[1] = {M}, s2[2] = {M - 1, 2};
    e3g_array x = f64_array("uv", 2, s3, 0.5); /* (M,3): wrong shape */
    expect_bad(npz_variant(z, NULL, &x), "'uv'", "shape");
    e3g_array_free(&x);
    x = f64_array("uv", 2, s2, 0.5); /* M-1 rows: disagrees with position */
    expect_bad(npz_variant(z, NULL, &x), "'uv'", "shape");
    e3g_array_free(&x);
    x = f64_array("part", 1, s1, 1); /* <f8 instead of <i4 */
    expect_bad(npz_variant(z, NULL, &x), "'part'", "dtype <f8, expected <i4");
    e3g_array_free(&x);
    x = f64_array("extra", 1, s1, 1);
    expect_bad(npz_variant(z, NULL, &x), "'extra'", "unexpected");
    e3g_array_free(&x);

    x = array_copy(z, "part");
    ((int32_t *)x.data)[3] = 4;
    expect_bad(npz_variant(z, NULL, &x), "'part'", "entry 3 = 4: expected 0..3");
    e3g_array_free(&x);
    x = array_copy(z, "face");
    ((int32_t *)x.data)[5] = M;
    expect_bad(npz_variant(z, NULL, &x), "'face'", "expected 0..8");
    e3g_array_free(&x);
    x = array_copy(z, "position");
    ((double *)x.data)[4] = NAN;
    expect_bad(npz_variant(z, NULL, &x), "'position'", "entry 4");
    e3g_array_free(&x);
    x = array_copy(z, "frame");
    ((double *)x.data)[9] *= 1.01;
    expect_bad(npz_variant(z, NULL, &x), "'frame'", "frame 1");
    e3g_array_free(&x);
    x = array_copy(z, "frame"); /* a reflection: orthonormal, det -1 */
    for (int q = 0; q < 3; q++) ((double *)x.data)[q] *= -1;
    expect_bad(npz_variant(z, NULL, &x), "'frame'", "det");
    e3g_array_free(&x);
    x = array_copy(z, "weights");
    ((double *)x.data)[55 * 2] += 0.5;
    expect_bad(npz_variant(z, NULL, &x), "'weights'", "row 2");
    e3g_array_free(&x);
    x = array_copy(z, "weights");
    ((double *)x.data)[0] = -0.1;
    expect_bad(npz_variant(z, NULL, &x), "'weights'", "entry 0");
    e3g_array_free(&x);
    x = array_copy(z, "scale");
    ((double *)x.data)[6] = 0;
    expect_bad(npz_variant(z, NULL, &x), "'scale'", "> 0");
    e3g_array_free(&x);
    x = array_copy(z, "scale");
    ((double *)x.data)[1] = INFINITY;
    expect_bad(npz_variant(z, NULL, &x), "'scale'", "entry 1");
    e3g_array_free(&x);
    e3g_npz_free(z);
    e3g_anchors_free(a);
}

static void test_failed_save_writes_nothing(void **state)
{
    (void)state;
    e3g_anchors *a = sample_anchors();
    e3g_err err = {{0}};
    const char *path = t_path(g_dir, "nosave.npz");
    a->part[2] = 9;
    assert_int_equal(e3g_anchors_save(a, path, &err), -1);
    assert_msg2(&err, path, "'part'");
    assert_false(file_exists(path));
    a->part[2] = 0;
    a->scale[0] = NAN;
    assert_int_equal(e3g_anchors_save(a, path, &err), -1);
    assert_msg2(&err, path, "'scale'");
    assert_false(file_exists(path));
    e3g_npz *z = NULL;
    assert_int_equal(e3g_anchors_to_npz(a, &z, &err), -1);
    assert_null(z);
    e3g_anchors_free(a);
}

static int setup(void **state)
{
    (void)state;
    return t_tmpdir(g_dir, sizeof g_dir, "test_anchors");
}

static int teardown(void **state)
{
    (void)state;
    return t_rmtree(g_dir);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_round_trip),
        cmocka_unit_test(test_load_errors),
        cmocka_unit_test(test_failed_save_writes_nothing),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}

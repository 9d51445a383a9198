/* test_array_checks.c — unit tests of core/io/array_checks.c against expectations written here:
 * an npz layout (missing key, wrong dtype, unexpected key, optional key absent or present),
 * finite values in a range (NaN, inf, either bound crossed, the bounds themselves accepted),
 * integer ranges, rows summing to 1 at the tolerance's edge, and 3x3 frames (a rotation passes;
 * a reflection, a scaled row and a non-orthogonal pair fail). Every failure names the file, the
 * key and the entry. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "array_checks.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

static const char *const P = "bake/anchors.npz";

/* Asserts rc is -1 and the message names P, the key (quoted) and `what` (the entry, row or
 * frame). */
static void expect_fail(int rc, const e3g_err *err, const char *key, const char *what)
{
    assert_int_equal(rc, -1);
    char quoted[128];
    snprintf(quoted, sizeof quoted, "'%s'", key);
    if (strncmp(err->msg, P, strlen(P)) != 0 || !strstr(err->msg, quoted) ||
        !strstr(err->msg, what))
        fail_msg("message '%s' lacks '%s', %s or '%s'", err->msg, P, quoted, what);
}

/* ---- npz layout ------------------------------------------------------------------------------ */

static const e3g_npz_key g_keys[] = {
    {"position", E3G_F8, 0},
    {"part", E3G_I4, 0},
    {"scale", E3G_F8, 1},
};
enum { NKEYS = sizeof g_keys / sizeof g_keys[0] };

/* An npz with position (<f8), part (<i4) and, when with_scale, scale (<f8). */
static e3g_npz *layout_npz(int with_scale)
{
    static const double pos[6] = {0, 1, 2, 3, 4, 5}, scale[2] = {1, 2};
    static const int32_t part[2] = {0, 1};
    int64_t s2[2] = {2, 3}, n = 2;
    e3g_npz *z = e3g_npz_new();
    e3g_npz_add_f64(z, "position", E3G_F8, pos, 2, s2);
    e3g_npz_add_i32(z, "part", part, 1, &n);
    if (with_scale) e3g_npz_add_f64(z, "scale", E3G_F8, scale, 1, &n);
    return z;
}

static void test_layout(void **state)
{
    (void)state;
    e3g_err err = {{0}};
    int64_t n = 2;
    const double two[2] = {1, 2};

    /* the optional key may be absent or present */
    for (int with_scale = 0; with_scale <= 1; with_scale++) {
        e3g_npz *z = layout_npz(with_scale);
        if (e3g_npz_check_layout(z, P, g_keys, NKEYS, &err)) fail_msg("%s", err.msg);
        e3g_npz_free(z);
    }

    /* a required key missing */
    e3g_npz *z = e3g_npz_new();
    int64_t s2[2] = {2, 3};
    const double pos[6] = {0};
    e3g_npz_add_f64(z, "position", E3G_F8, pos, 2, s2);
    expect_fail(e3g_npz_check_layout(z, P, g_keys, NKEYS, &err), &err, "part", "missing");
    e3g_npz_free(z);

    /* a required key of the wrong dtype: <f8 where <i4 is expected */
    z = layout_npz(0);
    e3g_npz_add_f64(z, "part", E3G_F8, two, 1, &n);
    expect_fail(e3g_npz_check_layout(z, P, g_keys, NKEYS, &err), &err, "part",
                "dtype <f8, expected <i4");
    e3g_npz_free(z);

    /* an optional key present with the wrong dtype */
    z = layout_npz(0);
    e3g_npz_add_f64(z, "scale", E3G_F4, two, 1, &n);
    expect_fail(e3g_npz_check_layout(z, P, g_keys, NKEYS, &err), &err, "scale",
                "dtype <f4, expected <f8");
    e3g_npz_free(z);

    /* a key outside the layout, reported with the keys that are expected */
    z = layout_npz(1);
    e3g_npz_add_f64(z, "extra", E3G_F8, two, 1, &n);
    expect_fail(e3g_npz_check_layout(z, P, g_keys, NKEYS, &err), &err, "extra", "unexpected");
    assert_non_null(strstr(err.msg, "position, part, scale"));
    e3g_npz_free(z);

    /* an empty layout accepts only an empty npz */
    z = e3g_npz_new();
    assert_int_equal(e3g_npz_check_layout(z, P, NULL, 0, &err), 0);
    e3g_npz_free(z);
}

/* ---- finite values in a range ---------------------------------------------------------------- */

static void test_check_f64(void **state)
{
    (void)state;
    e3g_err err = {{0}};
    /* both bounds and -0.0 are inside [0, 1] */
    const double ok[4] = {0, -0.0, 0.5, 1};
    if (e3g_check_f64(P, "uv", ok, 4, 0, 1, &err)) fail_msg("%s", err.msg);
    assert_int_equal(e3g_check_f64(P, "uv", NULL, 0, 0, 1, &err), 0); /* nothing to check */

    const struct {
        double value;
        const char *what;
    } bad[] = {
        {NAN, "entry 2"},
        {INFINITY, "entry 2 = inf"},
        {-INFINITY, "entry 2 = -inf"},
        {-1e-300, "entry 2"},               /* just below lo */
        {0x1.0000000000001p0, "entry 2"}, /* the next double above hi */
    };
    for (size_t k = 0; k < sizeof bad / sizeof bad[0]; k++) {
        double a[4] = {0.25, 0.5, bad[k].value, 0.75};
        expect_fail(e3g_check_f64(P, "uv", a, 4, 0, 1, &err), &err, "uv", bad[k].what);
        assert_non_null(strstr(err.msg, "[0, 1]"));
    }

    /* no bounds: any finite value passes, infinities still fail */
    const double big[2] = {-1e308, 1e308}, inf[2] = {1, INFINITY};
    assert_int_equal(e3g_check_f64(P, "position", big, 2, -INFINITY, INFINITY, &err), 0);
    expect_fail(e3g_check_f64(P, "position", inf, 2, -INFINITY, INFINITY, &err), &err,
                "position", "entry 1");
}

static void test_check_f32(void **state)
{
    (void)state;
    e3g_err err = {{0}};
    const float ok[3] = {-2.0f, 0.0f, 3.0f};
    if (e3g_check_f32(P, "weights", ok, 3, -2, 3, &err)) fail_msg("%s", err.msg);

    const struct {
        float value;
        const char *what;
    } bad[] = {
        {NAN, "entry 1"},
        {INFINITY, "entry 1 = inf"},
        {-2.0001f, "entry 1"},
        {3.0001f, "entry 1"},
    };
    for (size_t k = 0; k < sizeof bad / sizeof bad[0]; k++) {
        float a[3] = {0.0f, bad[k].value, 1.0f};
        expect_fail(e3g_check_f32(P, "weights", a, 3, -2, 3, &err), &err, "weights",
                    bad[k].what);
    }
    /* the first offending entry is the one named */
    const float two_bad[4] = {0, 1, -5, NAN};
    expect_fail(e3g_check_f32(P, "weights", two_bad, 4, 0, 1, &err), &err, "weights",
                "entry 2 = -5");
}

static void test_check_i32(void **state)
{
    (void)state;
    e3g_err err = {{0}};
    const int32_t ok[4] = {0, 3, 1, 2};
    if (e3g_check_i32(P, "part", ok, 4, 0, 3, &err)) fail_msg("%s", err.msg);
    const int32_t below[3] = {0, -1, 2}, above[3] = {3, 1, 4};
    expect_fail(e3g_check_i32(P, "part", below, 3, 0, 3, &err), &err, "part",
                "entry 1 = -1: expected 0..3");
    expect_fail(e3g_check_i32(P, "part", above, 3, 0, 3, &err), &err, "part",
                "entry 2 = 4: expected 0..3");
    /* the whole int32 range as bounds */
    const int32_t ends[2] = {INT32_MIN, INT32_MAX};
    assert_int_equal(e3g_check_i32(P, "face", ends, 2, INT32_MIN, INT32_MAX, &err), 0);
    expect_fail(e3g_check_i32(P, "face", ends, 2, INT32_MIN + 1LL, INT32_MAX, &err), &err,
                "face", "entry 0");
}

/* ---- rows summing to 1 ----------------------------------------------------------------------- */

/* Sums and tolerances are exact in binary, so each edge is the edge and not a rounding. */
static void test_rows_sum1(void **state)
{
    (void)state;
    e3g_err err = {{0}};
    const double tol = 0.25;
    const double ok[6] = {0.5, 0.5, 0.5, 0.75, 0.25, 0.5}; /* sums 1, 1.25, 0.75 */
    if (e3g_check_rows_sum1(P, "bary", ok, 3, 2, tol, &err)) fail_msg("%s", err.msg);
    const double over[6] = {0.5, 0.5, 0.5, 0.78125, 0, 1};  /* row 1: 1.28125 */
    expect_fail(e3g_check_rows_sum1(P, "bary", over, 3, 2, tol, &err), &err, "bary", "row 1");
    const double under[6] = {0.5, 0.5, 0.5, 0.5, 0.25, 0.46875}; /* row 2: 0.71875 */
    expect_fail(e3g_check_rows_sum1(P, "bary", under, 3, 2, tol, &err), &err, "bary", "row 2");
    const double nan_row[4] = {NAN, 1, 0.5, 0.5};
    expect_fail(e3g_check_rows_sum1(P, "bary", nan_row, 2, 2, tol, &err), &err, "bary",
                "row 0");
    /* tol 0: only an exact 1 */
    const double exact[3] = {0.25, 0.5, 0.25};
    assert_int_equal(e3g_check_rows_sum1(P, "bary", exact, 1, 3, 0, &err), 0);
}

static void test_rows_sum1_f32(void **state)
{
    (void)state;
    e3g_err err = {{0}};
    const double tol = 0.25;
    const float ok[4] = {0.5f, 0.75f, 0.25f, 0.5f}; /* sums 1.25, 0.75 */
    if (e3g_check_rows_sum1_f32(P, "weights", ok, 2, 2, tol, &err)) fail_msg("%s", err.msg);
    const float over[4] = {0.5f, 0.5f, 0.5f, 0.78125f};
    expect_fail(e3g_check_rows_sum1_f32(P, "weights", over, 2, 2, tol, &err), &err, "weights",
                "row 1");
    const float under[4] = {0.25f, 0.46875f, 0.5f, 0.5f};
    expect_fail(e3g_check_rows_sum1_f32(P, "weights", under, 2, 2, tol, &err), &err, "weights",
                "row 0");
    const float inf_row[2] = {INFINITY, 0.0f};
    expect_fail(e3g_check_rows_sum1_f32(P, "weights", inf_row, 1, 2, tol, &err), &err,
                "weights", "row 0");
}

/* ---- frames ---------------------------------------------------------------------------------- */

/* Frame 0 the identity, frame 1 a rotation by th about z (row-major). */
static void two_frames(double F[18], double th)
{
    memset(F, 0, 18 * sizeof(double));
    F[0] = F[4] = F[8] = 1;
    double *R = F + 9;
    R[0] = cos(th), R[1] = -sin(th);
    R[3] = sin(th), R[4] = cos(th);
    R[8] = 1;
}

static void test_frames(void **state)
{
    (void)state;
    e3g_err err = {{0}};
    const double tol = 1e-9;
    double F[18];
    two_frames(F, 0.5);
    if (e3g_check_frames(P, "frame", F, 2, tol, &err)) fail_msg("%s", err.msg);

    two_frames(F, 0.5); /* a reflection: rows still orthonormal, det -1 */
    for (int q = 0; q < 3; q++) F[9 + 6 + q] *= -1;
    expect_fail(e3g_check_frames(P, "frame", F, 2, tol, &err), &err, "frame", "frame 1");
    assert_non_null(strstr(err.msg, "det = -1"));

    two_frames(F, 0.5); /* a scaled row */
    for (int q = 0; q < 3; q++) F[9 + 3 + q] *= 1.01;
    expect_fail(e3g_check_frames(P, "frame", F, 2, tol, &err), &err, "frame", "frame 1");

    two_frames(F, 0.5); /* rows 0 and 1 of unit length but 0.1 rad off orthogonal */
    F[3] = sin(0.1), F[4] = cos(0.1);
    expect_fail(e3g_check_frames(P, "frame", F, 2, tol, &err), &err, "frame", "frame 0");

    /* within tolerance: a rotation perturbed by 1e-12 passes, by 1e-6 fails */
    two_frames(F, 0.5);
    F[9] += 1e-12;
    assert_int_equal(e3g_check_frames(P, "frame", F, 2, tol, &err), 0);
    F[9] += 1e-6;
    expect_fail(e3g_check_frames(P, "frame", F, 2, tol, &err), &err, "frame", "frame 1");

    const double nan_frame[9] = {1, 0, 0, 0, 1, 0, 0, 0, NAN};
    expect_fail(e3g_check_frames(P, "frame", nan_frame, 1, tol, &err), &err, "frame", "frame 0");
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_layout),
        cmocka_unit_test(test_check_f64),
        cmocka_unit_test(test_check_f32),
        cmocka_unit_test(test_check_i32),
        cmocka_unit_test(test_rows_sum1),
        cmocka_unit_test(test_rows_sum1_f32),
        cmocka_unit_test(test_frames),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}

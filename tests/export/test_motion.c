/* test_motion.c — unit tests of export/motion.c: an AMASS-style SMPL-X .npz read and one frame
 * unpacked into SMPL-X parameters column by column (the AMASS order: root, body, jaw, eyes,
 * left hand, right hand), betas truncated, flat hands; the shipped clip (written by numpy) agrees
 * with walk.json; frame ranges parsed and selected; and bad files (missing keys, wrong shapes,
 * integer or non-finite data, a bad frame rate) fail naming the file and the key. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "motion.h"
#include "npy.h"
#include "testartifact.h"
#include "testutil.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define N 5

static double pose_value(int f, int c) { return 0.001 * (f * 165 + c) - 0.3; }

/* A motion of N frames: poses (f, c) = pose_value, trans (f, 2f, 3f), 16 betas 0.1 k, 60 fps. */
static e3g_npz *good_motion(e3g_dtype pose_dtype)
{
    e3g_npz *z = e3g_npz_new();
    double poses[N * 165], trans[N * 3], betas[16], fps = 60;
    for (int f = 0; f < N; f++) {
        for (int c = 0; c < 165; c++)
            poses[f * 165 + c] = pose_value(f, c);
        for (int k = 0; k < 3; k++)
            trans[f * 3 + k] = (k + 1.0) * f;
    }
    for (int k = 0; k < 16; k++)
        betas[k] = 0.1 * k;
    e3g_npz_add_f64(z, "poses", pose_dtype, poses, 2, (int64_t[]){N, 165});
    e3g_npz_add_f64(z, "trans", E3G_F8, trans, 2, (int64_t[]){N, 3});
    e3g_npz_add_f64(z, "betas", E3G_F8, betas, 1, (int64_t[]){16});
    e3g_npz_add_f64(z, "mocap_frame_rate", E3G_F8, &fps, 0, NULL);
    return z;
}

static int load_motion(const char *path, const void *ctx, e3g_err *err)
{
    (void)ctx;
    e3g_motion *m = NULL;
    int rc = e3g_motion_load(path, &m, err);
    if (rc != 0)
        assert_null(m);
    e3g_motion_free(m);
    return rc;
}

static e3g_motion *save_and_load(e3g_npz *z)
{
    const char *path = t_path(t_scratch(), "motion.npz");
    e3g_err err = {{0}};
    assert_int_equal(e3g_npz_save(z, path, 1, &err), 0);
    e3g_npz_free(z);
    e3g_motion *m = NULL;
    if (e3g_motion_load(path, &m, &err) != 0)
        fail_msg("%s", err.msg);
    return m;
}

static void test_frame_unpacked(void **state)
{
    (void)state;
    for (int dt = 0; dt < 2; dt++) {
        e3g_motion *m = save_and_load(good_motion(dt ? E3G_F4 : E3G_F8));
        double tol = dt ? 1e-7 : 0;
        assert_int_equal(m->frames, N);
        assert_true(m->fps == 60);
        assert_int_equal(m->n_betas, 16);
        e3g_pose_params p;
        e3g_motion_frame(m, 3, 10, 10, &p);
        struct { const double *v; int col, n; } parts[] = {
            {p.global_orient, 0, 3}, {p.body_pose, 3, 63}, {p.jaw_pose, 66, 3},
            {p.leye_pose, 69, 3}, {p.reye_pose, 72, 3}, {p.left_hand_pose, 75, 45},
            {p.right_hand_pose, 120, 45},
        };
        for (size_t k = 0; k < E3G_ARRAY_LEN(parts); k++)
            for (int i = 0; i < parts[k].n; i++)
                assert_true(fabs(parts[k].v[i] - pose_value(3, parts[k].col + i)) <= tol);
        assert_true(p.transl[0] == 3 && p.transl[1] == 6 && p.transl[2] == 9);
        assert_int_equal(p.n_betas, 10); /* 16 in the file, 10 components in the model */
        for (int k = 0; k < 10; k++)
            assert_true(p.betas[k] == 0.1 * k);
        assert_int_equal(p.hand_pca, 0);
        assert_int_equal(p.flat_hand_mean, 1);
        assert_int_equal(p.n_expression, 0);
        e3g_motion_free(m);
    }
    /* Optional keys: no betas and no frame rate; an expression per frame; fps as shape (1,). */
    e3g_npz *z = good_motion(E3G_F8);
    e3g_npz *y = t_npz_variant(z, "betas", NULL);
    e3g_npz_free(z);
    z = t_npz_variant(y, "mocap_frame_rate", NULL);
    e3g_npz_free(y);
    e3g_motion *m = save_and_load(z);
    assert_true(m->fps == 0 && m->n_betas == 0);
    e3g_motion_free(m);
    z = good_motion(E3G_F8);
    double ex[N * 4], fps = 30;
    for (int i = 0; i < N * 4; i++)
        ex[i] = i;
    e3g_npz_add_f64(z, "expression", E3G_F4, ex, 2, (int64_t[]){N, 4});
    e3g_npz_add_f64(z, "mocap_frame_rate", E3G_F4, &fps, 1, (int64_t[]){1});
    m = save_and_load(z);
    assert_true(m->fps == 30 && m->n_expression == 4);
    e3g_pose_params p;
    e3g_motion_frame(m, 2, 10, 3, &p);
    assert_int_equal(p.n_expression, 3);
    assert_true(p.expression[0] == 8 && p.expression[2] == 10);
    e3g_motion_free(m);
}

static void test_shipped_clip(void **state)
{
    (void)state;
    char path[4096];
    const char *src = getenv("E3G_SOURCE_ROOT");
    snprintf(path, sizeof path, "%s/configs/poses/walk_cycle.npz", src);
    e3g_err err = {{0}};
    e3g_motion *m = NULL;
    if (e3g_motion_load(path, &m, &err) != 0)
        fail_msg("%s", err.msg);
    assert_int_equal(m->frames, 36);
    assert_true(m->fps == 30);
    snprintf(path, sizeof path, "%s/configs/poses/walk.json", src);
    e3g_pose_params w, p;
    if (e3g_pose_params_load_json(path, &w, &err) != 0)
        fail_msg("%s", err.msg);
    e3g_motion_frame(m, 0, 10, 10, &p);
    for (int i = 0; i < 63; i++)
        assert_true(fabs(p.body_pose[i] - w.body_pose[i]) < 1e-6);
    e3g_motion_frame(m, 18, 10, 10, &p); /* half a cycle on: the legs have swapped */
    assert_true(fabs(p.body_pose[0] + w.body_pose[0]) < 1e-6);
    assert_true(fabs(p.transl[2] - 1.1 * 18 / 30) < 1e-9);
    e3g_motion_free(m);
}

static void expect_range(const char *text, int64_t start, int64_t end, int64_t step)
{
    e3g_frame_range r;
    e3g_err err = {{0}};
    if (e3g_frame_range_parse(text, &r, &err) != 0)
        fail_msg("'%s': %s", text, err.msg);
    assert_true(r.start == start && r.end == end && r.step == step);
}

static void test_frame_ranges(void **state)
{
    (void)state;
    expect_range("0::4", 0, -1, 4);
    expect_range("10:40", 10, 40, 1);
    expect_range("7", 7, -1, 1);
    expect_range("2:-1:3", 2, -1, 3);
    expect_range("3:", 3, -1, 1);
    const char *bad[] = {"", ":", "::2", "a", "-1", "1:2:0", "1:2:3:4", "1:2:", "1:x", "1:-2",
                         "99999999999999999999"};
    for (size_t i = 0; i < E3G_ARRAY_LEN(bad); i++) {
        e3g_frame_range r;
        e3g_err err = {{0}};
        assert_int_equal(e3g_frame_range_parse(bad[i], &r, &err), -1);
        char want[64];
        snprintf(want, sizeof want, "frames '%s'", bad[i]);
        t_assert_msg2(&err, want, "START[:END[:STEP]]");
    }
    /* Selection: brute force over the range's definition. */
    const e3g_frame_range ranges[] = {{0, -1, 4}, {1, 7, 2}, {9, -1, 1}, {0, 10, 3}, {5, 6, 9}};
    for (size_t k = 0; k < E3G_ARRAY_LEN(ranges); k++) {
        int64_t *idx, n;
        e3g_err err = {{0}};
        assert_int_equal(e3g_frame_range_select(&ranges[k], 10, "m.npz", &idx, &n, &err), 0);
        int64_t end = ranges[k].end < 0 ? 10 : ranges[k].end, j = 0;
        for (int64_t f = 0; f < 10; f++)
            if (f >= ranges[k].start && f < end && (f - ranges[k].start) % ranges[k].step == 0)
                assert_true(j < n && idx[j++] == f);
        assert_int_equal(j, n);
        free(idx);
    }
    const e3g_frame_range out[] = {{0, 11, 1}, {10, -1, 1}, {4, 4, 1}};
    const char *why[] = {"frames 0:11: the motion has 10 frames",
                         "frames 10:-1: the motion has 10 frames", "frames 4:4 pick no frame"};
    for (size_t k = 0; k < E3G_ARRAY_LEN(out); k++) {
        int64_t *idx, n;
        e3g_err err = {{0}};
        assert_int_equal(e3g_frame_range_select(&out[k], 10, "m.npz", &idx, &n, &err), -1);
        assert_null(idx);
        t_assert_msg2(&err, "m.npz", why[k]);
    }
}

static void test_bad_files(void **state)
{
    (void)state;
    e3g_npz *z = good_motion(E3G_F8);
    t_expect_load_error(t_npz_variant(z, "poses", NULL), load_motion, NULL, "'poses'", "missing");
    t_expect_load_error(t_npz_variant(z, "trans", NULL), load_motion, NULL, "'trans'", "missing");
    e3g_array a = t_f64_array("poses", 2, (int64_t[]){N, 156}, 0.0);
    t_expect_load_error(t_npz_variant(z, NULL, &a), load_motion, NULL, "'poses'", "165");
    e3g_array_free(&a);
    a = t_f64_array("poses", 2, (int64_t[]){0, 165}, 0.0);
    t_expect_load_error(t_npz_variant(z, NULL, &a), load_motion, NULL, "'poses'", "no frames");
    e3g_array_free(&a);
    a = t_f64_array("trans", 2, (int64_t[]){N - 1, 3}, 0.0);
    t_expect_load_error(t_npz_variant(z, NULL, &a), load_motion, NULL, "'trans'", "shape");
    e3g_array_free(&a);
    a = t_f64_array("betas", 2, (int64_t[]){N, 16}, 0.0);
    t_expect_load_error(t_npz_variant(z, NULL, &a), load_motion, NULL, "'betas'", "shape");
    e3g_array_free(&a);
    e3g_array_init(&a, "poses", E3G_I4, 2, (int64_t[]){N, 165});
    t_expect_load_error(t_npz_variant(z, NULL, &a), load_motion, NULL, "'poses'", "<f4 or <f8");
    e3g_array_free(&a);
    a = t_f64_array("expression", 2, (int64_t[]){N + 1, 10}, 0.0);
    t_expect_load_error(t_npz_variant(z, NULL, &a), load_motion, NULL, "'expression'", "shape");
    e3g_array_free(&a);
    t_expect_load_error(t_npz_with_entry(z, "trans", 2 * 3 + 1, NAN), load_motion, NULL,
                        "'trans'", "frame 2, column 1");
    t_expect_load_error(t_npz_with_entry(z, "poses", 4 * 165 + 100, INFINITY), load_motion,
                        NULL, "'poses'", "frame 4, column 100");
    t_expect_load_error(t_npz_with_entry(z, "betas", 3, NAN), load_motion, NULL, "'betas'",
                        "entry 3");
    t_expect_load_error(t_npz_with_entry(z, "mocap_frame_rate", 0, 0.0), load_motion, NULL,
                        "'mocap_frame_rate'", "> 0");
    a = t_f64_array("mocap_frame_rate", 1, (int64_t[]){2}, 30.0);
    t_expect_load_error(t_npz_variant(z, NULL, &a), load_motion, NULL, "'mocap_frame_rate'",
                        "one number");
    e3g_array_free(&a);
    e3g_npz_free(z);
    /* Not an npz at all. */
    const char *path = t_path(t_scratch(), "not.npz");
    FILE *fp = fopen(path, "w");
    assert_non_null(fp);
    fputs("hello", fp);
    fclose(fp);
    e3g_err err = {{0}};
    assert_int_equal(load_motion(path, NULL, &err), -1);
    t_assert_msg2(&err, path, "");
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_frame_unpacked),
        cmocka_unit_test(test_shipped_clip),
        cmocka_unit_test(test_frame_ranges),
        cmocka_unit_test(test_bad_files),
    };
    return cmocka_run_group_tests(tests, t_scratch_setup, t_scratch_teardown);
}

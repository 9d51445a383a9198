/* test_camera_json.c — unit tests of core/camera/camera_json.c: every camera form round-trips,
 * c2w and w2c files, malformed cameras rejected with a message naming the key, and view lists. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "camera.h"
#include "camera_json.h"
#include "fsutil.h"
#include "testassert.h"
#include "testutil.h"

#include <jansson.h>
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

/* ---- helpers ------------------------------------------------------------------------------ */

static char g_dir[64];

static const char *tmp(const char *name) { return t_path(g_dir, name); }

static int group_setup(void **state)
{
    (void)state;
    return t_tmpdir(g_dir, sizeof g_dir, "test_camera_json");
}

static int group_teardown(void **state)
{
    (void)state;
    t_rmtree(g_dir);
    return 0;
}

/* ---- camera JSON -------------------------------------------------------------------------- */

static void write_text(const char *path, const char *text)
{
    e3g_err err;
    assert_int_equal(e3g_write_file_atomic(path, text, strlen(text), &err), 0);
}

static void look_at_camera(e3g_camera *cam)
{
    e3g_err err;
    memset(cam, 0, sizeof *cam);
    e3g_camera_intrinsics_fov(cam, 320, 240, 0.8);
    cam->cx = 161.25;
    double eye[3] = {1.3, -0.4, 2.9}, target[3] = {0.1, 0.2, -0.3}, up[3] = {0, 1, 0};
    assert_int_equal(e3g_camera_look_at(cam, eye, target, up, &err), 0);
}

static void test_camera_json_forms(void **state)
{
    (void)state;
    e3g_camera cam, got;
    e3g_err err;
    look_at_camera(&cam);
    /* Exact round trips through both forms, and byte-identical files. */
    for (int form = 0; form < 2; form++) {
        assert_int_equal(e3g_camera_save_json(tmp("cam.json"), &cam, (e3g_camera_form)form, &err),
                         0);
        assert_int_equal(e3g_camera_load_json(tmp("cam.json"), &got, &err), 0);
        assert_true(got.width == 320 && got.height == 240 && got.cx == 161.25 &&
                    got.fx == cam.fx && got.fy == cam.fy && got.cy == cam.cy);
        for (int i = 0; i < 9; i++)
            assert_true(fabs(got.R[i] - cam.R[i]) < 1e-15);
        for (int i = 0; i < 3; i++)
            assert_true(fabs(got.t[i] - cam.t[i]) < 1e-14);
        char *a, *b;
        size_t na, nb;
        assert_int_equal(e3g_read_file(tmp("cam.json"), &a, &na, &err), 0);
        assert_int_equal(e3g_camera_save_json(tmp("cam2.json"), &cam, (e3g_camera_form)form, &err),
                         0);
        assert_int_equal(e3g_read_file(tmp("cam2.json"), &b, &nb, &err), 0);
        assert_true(na == nb && memcmp(a, b, na) == 0);
        assert_non_null(strstr(a, form ? "\"camera_to_world\"" : "\"world_to_camera\""));
        free(a);
        free(b);
    }
    /* A camera-to-world with 6 printed digits (a dataset file): loads, converted, re-orthonormal. */
    double c2w[16];
    e3g_camera_c2w(&cam, c2w);
    char text[2048];
    int w = snprintf(text, sizeof text, "{\"width\": 320, \"height\": 240.0, \"fx\": %.6f, "
                     "\"fy\": %.6f, \"cx\": 160, \"cy\": 120, \"camera_to_world\": [[",
                     cam.fx, cam.fy);
    for (int i = 0; i < 16; i++)
        w += snprintf(text + w, sizeof text - (size_t)w, "%.6f%s", c2w[i],
                      i == 15 ? "]]}" : i % 4 == 3 ? "], [" : ", ");
    write_text(tmp("c2w.json"), text);
    if (e3g_camera_load_json(tmp("c2w.json"), &got, &err) != 0)
        fail_msg("%s", err.msg);
    assert_int_equal(e3g_camera_validate(&got, "c2w", &err), 0);
    double C[3], Cw[3];
    e3g_camera_center(&got, C);
    e3g_camera_center(&cam, Cw);
    for (int i = 0; i < 3; i++)
        assert_true(fabs(C[i] - Cw[i]) < 5e-6);
    for (int i = 0; i < 9; i++)
        assert_true(fabs(got.R[i] - cam.R[i]) < 5e-6);
    /* World-to-camera as given: a point projects where the matrix says. */
    write_text(tmp("w2c.json"), "{\"width\": 64, \"height\": 48, \"fx\": 50, \"fy\": 60, "
               "\"cx\": 32, \"cy\": 24, \"world_to_camera\": [0, 0, -1, 1,  0, 1, 0, 0,  "
               "1, 0, 0, 5,  0, 0, 0, 1]}");
    assert_int_equal(e3g_camera_load_json(tmp("w2c.json"), &got, &err), 0);
    double pw[3] = {-1, 0.5, 0.2}, u, v, z;
    assert_int_equal(e3g_camera_project(&got, pw, &u, &v, &z), 1);
    /* camera point = (-0.2 + 1, 0.5, -1 + 5) = (0.8, 0.5, 4) */
    assert_true(fabs(z - 4) < 1e-12 && fabs(u - (50 * 0.2 + 32)) < 1e-12 &&
                fabs(v - (60 * 0.125 + 24)) < 1e-12);
}

static void expect_camera_reject(const char *body, const char *a, const char *b)
{
    char text[2048];
    snprintf(text, sizeof text, "{%s}", body);
    write_text(tmp("badcam.json"), text);
    e3g_camera cam;
    e3g_err err;
    assert_int_equal(e3g_camera_load_json(tmp("badcam.json"), &cam, &err), -1);
    t_assert_msg(&err, "badcam.json", a);
    if (b)
        t_assert_msg(&err, b, NULL);
}

#define INTR "\"width\": 64, \"height\": 48, \"fx\": 50, \"fy\": 50, \"cx\": 32, \"cy\": 24, "
#define EYE "\"world_to_camera\": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]"

static void test_camera_json_rejected(void **state)
{
    (void)state;
    expect_camera_reject(INTR EYE ", \"fxx\": 1", "unknown key 'fxx'", "did you mean");
    expect_camera_reject("\"width\": 64, \"height\": 48, \"fx\": 50, \"cx\": 32, \"cy\": 24, " EYE,
                         "missing key 'fy'", NULL);
    expect_camera_reject(INTR "\"world_to_camera\": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0]",
                         "'world_to_camera'", "got 15 entries");
    expect_camera_reject(INTR "\"world_to_camera\": [1,0,0,0, 0,1,0,0, 0,0,1,\"0\", 0,0,0,1]",
                         "'world_to_camera': entry 11", "got a string");
    expect_camera_reject(INTR "\"world_to_camera\": [1.01,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]",
                         "not a rotation", NULL);
    expect_camera_reject(INTR "\"camera_to_world\": [-1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]",
                         "'camera_to_world'", "det = -1");
    expect_camera_reject(INTR "\"world_to_camera\": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,1,1]",
                         "bottom row", NULL);
    expect_camera_reject(INTR "\"near\": 0.2", "unknown key 'near'", NULL);
    expect_camera_reject("\"width\": 64, \"height\": 48, \"fx\": 50, \"fy\": 50, \"cx\": 32, "
                         "\"cy\": 24", "missing key 'world_to_camera'", NULL);
    expect_camera_reject(INTR EYE ", \"camera_to_world\": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]",
                         "both", NULL);
    expect_camera_reject("\"width\": 0, \"height\": 48, \"fx\": 50, \"fy\": 50, \"cx\": 32, "
                         "\"cy\": 24, " EYE, "key 'width'", NULL);
    expect_camera_reject("\"width\": 64.5, \"height\": 48, \"fx\": 50, \"fy\": 50, \"cx\": 32, "
                         "\"cy\": 24, " EYE, "key 'width'", "whole number");
    expect_camera_reject("\"width\": 64, \"height\": 48, \"fx\": -50, \"fy\": 50, \"cx\": 32, "
                         "\"cy\": 24, " EYE, "key 'fx'", "positive");
    expect_camera_reject("\"width\": 64, \"height\": 48, \"fx\": 50, \"fy\": NaN, \"cx\": 32, "
                         "\"cy\": 24, " EYE, "invalid JSON", NULL);
    write_text(tmp("badcam.json"), "[1, 2]");
    e3g_camera cam;
    e3g_err err;
    assert_int_equal(e3g_camera_load_json(tmp("badcam.json"), &cam, &err), -1);
    t_assert_msg(&err, "badcam.json", "expected a JSON object");
    assert_int_equal(e3g_camera_load_json(tmp("nope.json"), &cam, &err), -1);
    t_assert_msg(&err, "nope.json", NULL);
}

/* A file of several views in the views stage's layout (extra keys per entry), picked by index
 * and by file name; a bare array works too. */
static void test_camera_json_views(void **state)
{
    (void)state;
    e3g_camera cams[3], got;
    e3g_err err;
    json_t *root = json_object(), *list = json_array();
    for (int k = 0; k < 3; k++) {
        look_at_camera(&cams[k]);
        cams[k].fx += k; /* tell them apart */
        json_t *v = e3g_camera_to_json(&cams[k], E3G_CAMERA_C2W);
        char name[16];
        snprintf(name, sizeof name, "%02d_1.png", k);
        json_object_set_new(v, "file", json_string(name));
        json_object_set_new(v, "azimuth", json_real(0.3 * k));
        json_array_append_new(list, v);
    }
    json_object_set_new(root, "identity", json_string("0001"));
    json_object_set_new(root, "views", list);
    assert_int_equal(json_dump_file(root, tmp("views.json"), JSON_REAL_PRECISION(17)), 0);
    assert_int_equal(json_dump_file(list, tmp("list.json"), JSON_REAL_PRECISION(17)), 0);
    json_decref(root);
    assert_int_equal(e3g_camera_load_json_view(tmp("views.json"), "2", &got, &err), 0);
    assert_true(got.fx == cams[2].fx && fabs(got.t[1] - cams[2].t[1]) < 1e-14);
    assert_int_equal(e3g_camera_load_json_view(tmp("views.json"), "01_1.png", &got, &err), 0);
    assert_true(got.fx == cams[1].fx);
    assert_int_equal(e3g_camera_load_json_view(tmp("list.json"), "0", &got, &err), 0);
    assert_true(got.fx == cams[0].fx);
    assert_int_equal(e3g_camera_load_json_view(tmp("views.json"), "3", &got, &err), -1);
    t_assert_msg(&err, "views.json: no view '3'", "0..2");
    assert_int_equal(e3g_camera_load_json_view(tmp("views.json"), "05_1.png", &got, &err), -1);
    t_assert_msg(&err, "views.json", "no view '05_1.png'");
    /* A single-camera file is not a views file, and a views file is not one camera. */
    write_text(tmp("one.json"), "{" INTR EYE "}");
    assert_int_equal(e3g_camera_load_json_view(tmp("one.json"), "0", &got, &err), -1);
    t_assert_msg(&err, "one.json", "'views' array");
    assert_int_equal(e3g_camera_load_json(tmp("views.json"), &got, &err), -1);
    t_assert_msg(&err, "views.json", "unknown key");
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_camera_json_forms),
        cmocka_unit_test(test_camera_json_rejected),
        cmocka_unit_test(test_camera_json_views),
    };
    return cmocka_run_group_tests(tests, group_setup, group_teardown);
}

/* test_viewset.c — views/<id>/cameras.json through core/image/viewset.h: save then load gives the
 * same set and a second save the same bytes; the text is the layout's (one-space indent, keys in
 * order, no "-0.0"); load errors (missing or unknown key, wrong type, out-of-range index or
 * angle, duplicate files, a bad camera, bad smplx, missing or wrongly sized images) name the
 * file, the view and the key; a failed save writes nothing. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "image.h"
#include "testartifact.h"
#include "testutil.h"
#include "viewset.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

/* Three views with exactly representable cameras (axis rotations), so load re-orthonormalises to
 * the same numbers. */
static e3g_viewset *sample_set(void)
{
    json_t *smplx = json_object(), *p = json_array();
    for (int i = 0; i < 123; i++) json_array_append_new(p, json_real(0.01 * i));
    json_object_set_new(smplx, "id", json_string("s0"));
    json_object_set_new(smplx, "params_123", p);
    e3g_viewset *vs = e3g_viewset_new("s0", smplx);
    json_decref(smplx);
    for (int a = 0; a < 3; a++) {
        e3g_view v;
        memset(&v, 0, sizeof v);
        snprintf(v.file, sizeof v.file, "%02d_0.png", a);
        v.azimuth_index = a;
        v.azimuth = 0.5 * a;
        v.polar = M_PI / 2;
        e3g_camera *c = &v.camera;
        c->width = 8;
        c->height = 6;
        c->fx = c->fy = 10;
        c->cx = 4;
        c->cy = 3;
        double R[3][9] = {{1, 0, 0, 0, 1, 0, 0, 0, 1}, {0, 0, -1, 0, 1, 0, 1, 0, 0},
                          {-1, 0, 0, 0, 1, 0, 0, 0, -1}};
        memcpy(c->R, R[a], sizeof c->R);
        c->t[2] = 10;
        e3g_viewset_add(vs, &v);
    }
    return vs;
}

static char *read_text(const char *path)
{
    FILE *f = fopen(path, "rb");
    assert_non_null(f);
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    char *s = malloc((size_t)n + 1);
    assert_int_equal(fread(s, 1, (size_t)n, f), (size_t)n);
    s[n] = 0;
    fclose(f);
    return s;
}

static void write_text(const char *path, const char *s)
{
    FILE *f = fopen(path, "wb");
    assert_non_null(f);
    fputs(s, f);
    fclose(f);
}

static const char *sub(const char *name)
{
    static char d[256];
    snprintf(d, sizeof d, "%s/%s", t_scratch(), name);
    mkdir(d, 0777);
    return d;
}

static void test_round_trip(void **state)
{
    (void)state;
    e3g_viewset *vs = sample_set(), *b = NULL;
    e3g_err err = {{0}};
    char d1[256], d2[256];
    snprintf(d1, sizeof d1, "%s", sub("one"));
    snprintf(d2, sizeof d2, "%s", sub("two"));
    if (e3g_viewset_save(vs, d1, &err)) fail_msg("%s", err.msg);
    if (e3g_viewset_load(d1, 0, &b, &err)) fail_msg("%s", err.msg);
    assert_string_equal(b->identity, "s0");
    assert_int_equal(b->count, 3);
    for (int i = 0; i < 3; i++) {
        const e3g_view *u = &vs->views[i], *v = &b->views[i];
        assert_string_equal(u->file, v->file);
        assert_int_equal(u->azimuth_index, v->azimuth_index);
        assert_true(u->azimuth == v->azimuth && u->polar == v->polar);
        for (int q = 0; q < 9; q++) assert_true(u->camera.R[q] == v->camera.R[q]);
        for (int q = 0; q < 3; q++) assert_true(u->camera.t[q] == v->camera.t[q]);
        assert_true(u->camera.fx == v->camera.fx && u->camera.width == v->camera.width);
    }
    assert_true(json_equal(vs->smplx, b->smplx));
    assert_null(b->images);
    if (e3g_viewset_save(b, d2, &err)) fail_msg("%s", err.msg);
    char *t1 = read_text(t_path(d1, "cameras.json")), *t2 = read_text(t_path(d2, "cameras.json"));
    assert_string_equal(t1, t2);
    const char *head = "{\n \"identity\": \"s0\",\n \"views\": [\n  {\n"
                       "   \"file\": \"00_0.png\",\n   \"azimuth_index\": 0,";
    assert_true(strncmp(t1, head, strlen(head)) == 0);
    assert_null(strstr(t1, "-0.0"));
    assert_int_equal(t1[strlen(t1) - 1], '\n');
    free(t1);
    free(t2);
    e3g_viewset_free(b);
    e3g_viewset_free(vs);
}

/* Writes the valid file with `from` replaced by `to` into folder "bad" and expects load to fail
 * naming the file and every one of the two strings. */
static void expect_bad(const char *from, const char *to, const char *a, const char *b)
{
    e3g_viewset *vs = sample_set();
    e3g_err err = {{0}};
    char good[256], bad[256];
    snprintf(good, sizeof good, "%s", sub("good"));
    snprintf(bad, sizeof bad, "%s", sub("bad"));
    assert_int_equal(e3g_viewset_save(vs, good, &err), 0);
    e3g_viewset_free(vs);
    char *t = read_text(t_path(good, "cameras.json"));
    char *at = strstr(t, from);
    if (!at) fail_msg("'%s' not in the file", from);
    size_t n = strlen(t) + strlen(to) + 1;
    char *u = malloc(n);
    snprintf(u, n, "%.*s%s%s", (int)(at - t), t, to, at + strlen(from));
    char path[512];
    snprintf(path, sizeof path, "%s/cameras.json", bad);
    write_text(path, u);
    free(t);
    free(u);
    e3g_viewset *got = NULL;
    assert_int_equal(e3g_viewset_load(bad, 0, &got, &err), -1);
    assert_null(got);
    if (!strstr(err.msg, path) || !strstr(err.msg, a) || !strstr(err.msg, b))
        fail_msg("message '%s' lacks '%s', '%s' or '%s'", err.msg, path, a, b);
}

static void test_load_errors(void **state)
{
    (void)state;
    expect_bad("\"identity\": \"s0\",", "", "missing key 'identity'", "");
    expect_bad("\"identity\"", "\"identty\"", "unknown key 'identty'", "identity");
    expect_bad("\"identity\": \"s0\"", "\"identity\": 3", "'identity'", "a number");
    expect_bad("   \"polar\": 1.5707963267948966,\n", "", "view 0", "missing key 'polar'");
    expect_bad("\"polar\": 1.5707963267948966", "\"polar\": 4", "view 0", "'polar'");
    expect_bad("\"azimuth_index\": 1", "\"azimuth_index\": -1", "view 1", "'azimuth_index'");
    expect_bad("\"azimuth_index\": 1", "\"azimuth_index\": 0", "view 1", "unique pairs");
    expect_bad("\"file\": \"01_0.png\"", "\"file\": \"00_0.png\"", "view 1", "unique files");
    expect_bad("\"file\": \"01_0.png\"", "\"file\": \"../x.png\"", "view 1", "'file'");
    expect_bad("\"file\": \"01_0.png\"", "\"file\": 7", "view 1", "'file'");
    expect_bad("\"fx\": 10.0", "\"fx\": -10.0", "view 0", "key 'fx'");
    expect_bad("\"azimuth\": 0.5", "\"azimth\": 0.5", "view 1", "unknown key 'azimth'");
    expect_bad("\"camera_to_world\": [\n    1.0", "\"camera_to_world\": [\n    2.0", "view 0",
               "'camera_to_world'");
    expect_bad("\"params_123\": [", "\"params_12\": [", "'smplx'", "params_123");
    expect_bad("\"views\": [", "\"views\": [], \"x\": [", "unknown key 'x'", "");
}

static void test_images(void **state)
{
    (void)state;
    e3g_viewset *vs = sample_set(), *b = NULL;
    e3g_err err = {{0}};
    char d[256];
    snprintf(d, sizeof d, "%s", sub("img"));
    assert_int_equal(e3g_viewset_save(vs, d, &err), 0);
    assert_int_equal(e3g_viewset_load(d, E3G_VIEWSET_CHECK_FILES, &b, &err), -1);
    if (!strstr(err.msg, "view 0") || !strstr(err.msg, "00_0.png"))
        fail_msg("%s", err.msg);
    float px[8 * 6 * 4];
    for (int i = 0; i < 8 * 6 * 4; i++) px[i] = (float)(i % 5) / 4;
    for (int a = 0; a < 3; a++)
        assert_int_equal(e3g_image_write(t_path(d, vs->views[a].file), px, a == 2 ? 6 : 8,
                                         a == 2 ? 8 : 6, 4, &err), 0);
    if (e3g_viewset_load(d, E3G_VIEWSET_CHECK_FILES, &b, &err)) fail_msg("%s", err.msg);
    assert_null(b->images);
    e3g_viewset_free(b);
    assert_int_equal(e3g_viewset_load(d, E3G_VIEWSET_READ_IMAGES, &b, &err), -1);
    if (!strstr(err.msg, "view 2") || !strstr(err.msg, "6x8") || !strstr(err.msg, "'width'"))
        fail_msg("%s", err.msg);
    assert_int_equal(e3g_image_write(t_path(d, "02_0.png"), px, 8, 6, 4, &err), 0);
    if (e3g_viewset_load(d, E3G_VIEWSET_READ_IMAGES, &b, &err)) fail_msg("%s", err.msg);
    assert_int_equal(b->channels[1], 4);
    assert_true(fabsf(b->images[1][7] - px[7]) < 1.0f / 255);
    e3g_viewset_free(b);
    e3g_viewset_free(vs);
}

static void test_failed_save_writes_nothing(void **state)
{
    (void)state;
    e3g_viewset *vs = sample_set();
    e3g_err err = {{0}};
    char d[256];
    snprintf(d, sizeof d, "%s", sub("nosave"));
    const char *path = t_path(d, "cameras.json");
    snprintf(vs->views[2].file, sizeof vs->views[2].file, "00_0.png");
    t_expect_save_failed(e3g_viewset_save(vs, d, &err), &err, path, "'file'");
    snprintf(vs->views[2].file, sizeof vs->views[2].file, "02_0.png");
    vs->views[1].camera.fx = 0;
    t_expect_save_failed(e3g_viewset_save(vs, d, &err), &err, path, "view 1");
    vs->views[1].camera.fx = 10;
    json_object_del(vs->smplx, "params_123");
    t_expect_save_failed(e3g_viewset_save(vs, d, &err), &err, path, "'smplx'");
    e3g_viewset_free(vs);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_round_trip),
        cmocka_unit_test(test_load_errors),
        cmocka_unit_test(test_images),
        cmocka_unit_test(test_failed_save_writes_nothing),
    };
    return cmocka_run_group_tests(tests, t_scratch_setup, t_scratch_teardown);
}

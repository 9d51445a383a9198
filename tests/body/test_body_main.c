/* test_body_main.c — the `e3g-body` program end to end on the body-model fixture
 * (body_fixture.h): `pose` against numpy's LBS answers, exit codes and messages, --version, and
 * the stage with --model re-saving in our layout. Runs $E3G_BUILD_ROOT/body/e3g-body. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "body.h"
#include "body_fixture.h"
#include "npy.h"
#include "testutil.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

/* ------------------------------------------------------------------ the program */

static int run_cmd(const char *args)
{
    const char *build = getenv("E3G_BUILD_ROOT");
    assert_non_null(build);
    char cmd[4096];
    snprintf(cmd, sizeof cmd, "'%s/body/e3g-body' %s 2>'%s'", build, args, t_body_file("stderr.txt"));
    int st = system(cmd);
    return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

static void check_pose_output(const char *name)
{
    char args[2048], file[128];
    snprintf(file, sizeof file, "out_%s.npz", name);
    snprintf(args, sizeof args, "pose --model '%s' --params '%s/%s.json' --out '%s'",
             t_body_file("model.npz"), t_body_dir, name, t_body_file(file));
    assert_int_equal(run_cmd(args), 0);
    e3g_npz *z = NULL;
    e3g_err err;
    if (e3g_npz_load(t_body_file(file), &z, &err) != 0)
        fail_msg("%s", err.msg);
    assert_int_equal(e3g_npz_get(z, "vertices")->dtype, E3G_F8);
    int64_t sv[2] = {60, 3}, sj[2] = {55, 3};
    double *v = NULL, *j = NULL;
    assert_int_equal(e3g_npz_get_f64(z, "vertices", 2, sv, &v, &err), 0);
    assert_int_equal(e3g_npz_get_f64(z, "joints", 2, sj, &j, &err), 0);
    char key[128];
    snprintf(key, sizeof key, "%s_vertices", name);
    double *ev = t_body_expected(key, 60);
    t_assert_close(v, ev, 180, T_BODY_TOL, key);
    snprintf(key, sizeof key, "%s_joints", name);
    double *ej = t_body_expected(key, 55);
    t_assert_close(j, ej, 165, T_BODY_TOL, key);
    free(v), free(j), free(ev), free(ej);
    e3g_npz_free(z);
}

static void test_program_pose(void **state)
{
    (void)state;
    check_pose_output("full");
    check_pose_output("pca6");
    char args[2048];
    /* A runtime error: exit 1, "e3g-body: " message, nothing written. */
    t_write_text(t_body_file("bad_pose.json"), "{\"body_pose\": [1, 2]}");
    snprintf(args, sizeof args, "pose --model '%s' --params '%s' --out '%s'", t_body_file("model.npz"),
             t_body_file("bad_pose.json"), t_body_file("never.npz"));
    assert_int_equal(run_cmd(args), 1);
    assert_int_equal(access(t_body_file("never.npz"), F_OK), -1);
    char *msg = NULL;
    size_t n = 0;
    FILE *fp = fopen(t_body_file("stderr.txt"), "r");
    assert_non_null(fp);
    assert_true(getdelim(&msg, &n, '\0', fp) > 0);
    fclose(fp);
    assert_non_null(strstr(msg, "e3g-body: "));
    assert_non_null(strstr(msg, "key 'body_pose': expected 63 numbers, got 2"));
    free(msg);
    /* Usage errors: exit 2. */
    assert_int_equal(run_cmd("--bogus"), 2);
    assert_int_equal(run_cmd("pose --model x.npz"), 2);
    assert_int_equal(run_cmd(""), 2);
    assert_int_equal(run_cmd("--version >/dev/null"), 0);
}

static void test_program_version(void **state)
{
    (void)state;
    char line[256] = {0};
    assert_int_equal(t_program_line("body/e3g-body", "--version", line, sizeof line), 0);
    assert_string_equal(line, "e3g-body " E3G_VERSION " (body-1)\n");
}

/* The stage with --model: validates and re-saves in our layout. */
static void test_program_stage_model(void **state)
{
    (void)state;
    char args[2048];
    snprintf(args, sizeof args, "--model '%s' --out '%s'", t_body_file("model.npz"), t_body_file("stage/m.npz"));
    assert_int_equal(run_cmd(args), 0);
    e3g_body *c = t_body_load_model("stage/m.npz");
    assert_memory_equal(c->posedirs, t_body_model->posedirs,
                        (size_t)t_body_model->nv * 3 * E3G_NPOSE_FEAT * sizeof(double));
    assert_memory_equal(c->parts, t_body_model->parts, (size_t)t_body_model->nv * sizeof(int32_t));
    e3g_body_free(c);
    /* A float32 source is written as <f4 (nothing lost). */
    snprintf(args, sizeof args, "--model '%s' --out '%s'", t_body_file("model_f32.npz"),
             t_body_file("stage/m32.npz"));
    assert_int_equal(run_cmd(args), 0);
    e3g_npz *z = NULL;
    e3g_err err;
    assert_int_equal(e3g_npz_load(t_body_file("stage/m32.npz"), &z, &err), 0);
    assert_int_equal(e3g_npz_get(z, "v_template")->dtype, E3G_F4);
    e3g_npz_free(z);
    snprintf(args, sizeof args, "--model '%s' --out '%s'", t_body_file("bad_nan.npz"), t_body_file("stage/x.npz"));
    assert_int_equal(run_cmd(args), 1);
    assert_int_equal(access(t_body_file("stage/x.npz"), F_OK), -1);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_program_pose),
        cmocka_unit_test(test_program_version),
        cmocka_unit_test(test_program_stage_model),
    };
    return cmocka_run_group_tests(tests, t_body_setup, t_body_teardown);
}

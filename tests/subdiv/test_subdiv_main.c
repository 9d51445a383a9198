/* test_subdiv_main.c — the `e3g-subdiv` program end to end on a hand-built cube body
 * (subdiv_fixture.h): config and flags, the dense.npz keys and shapes, exit codes and messages,
 * --version. Runs $E3G_BUILD_ROOT/subdiv/e3g-subdiv. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "log.h"
#include "npy.h"
#include "subdiv_fixture.h"
#include "testutil.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

static int run_cmd(const char *args)
{
    char cmd[2048];
    snprintf(cmd, sizeof cmd, "'%s/subdiv/e3g-subdiv' %s 2>'%s/stderr.txt' >/dev/null",
             getenv("E3G_BUILD_ROOT"), args, t_subdiv_dir);
    int st = system(cmd);
    return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

static void test_program(void **state)
{
    (void)state;
    assert_non_null(getenv("E3G_BUILD_ROOT"));
    e3g_body *b = t_cube_body(2, -1, 1);
    char model[128], out[128], args[1024], cfg[128];
    snprintf(model, sizeof model, "%s/model.npz", t_subdiv_dir);
    snprintf(out, sizeof out, "%s/out/dense.npz", t_subdiv_dir);
    snprintf(cfg, sizeof cfg, "%s/c.ini", t_subdiv_dir);
    e3g_err err = {{0}};
    assert_int_equal(e3g_body_save(b, model, 1, &err), 0);
    FILE *fp = fopen(cfg, "w");
    assert_non_null(fp);
    fputs("[subdiv]\nlevel = 2\nscheme = loop\nnum_betas = 4\nposedirs = false\n", fp);
    fclose(fp);
    /* the config, with --level overriding its level */
    snprintf(args, sizeof args, "--config '%s' --model '%s' --out '%s' --level 1", cfg, model, out);
    assert_int_equal(run_cmd(args), 0);
    e3g_npz *z = NULL;
    assert_int_equal(e3g_npz_load(out, &z, &err), 0);
    const e3g_array *v = e3g_npz_get(z, "vertices"), *f = e3g_npz_get(z, "faces");
    assert_non_null(v);
    assert_non_null(f);
    assert_int_equal(f->shape[0], 4 * b->nf);
    assert_int_equal(v->dtype, E3G_F8);
    assert_int_equal(f->dtype, E3G_I4);
    int64_t N = v->shape[0], M = f->shape[0];
    struct { const char *name; int ndim; int64_t s0, s1, s2; } keys[] = {
        {"uv", 2, -1, 2, 0}, {"uv_faces", 2, M, 3, 0}, {"weights", 2, N, 55, 0},
        {"parts", 1, N, 0, 0}, {"shapedirs", 3, N, 3, 14}, {"anchor_position", 2, M, 3, 0},
        {"anchor_uv", 2, M, 2, 0}, {"anchor_frame", 3, M, 3, 3}, {"anchor_part", 1, M, 0, 0},
        {"anchor_face", 1, M, 0, 0}, {"anchor_weights", 2, M, 55, 0},
        {"anchor_shapedirs", 3, M, 3, 14}, {"joints_template", 2, 55, 3, 0},
        {"kintree_parents", 1, 55, 0, 0}, {"num_betas", 0, 0, 0, 0}};
    for (size_t i = 0; i < sizeof keys / sizeof keys[0]; i++) {
        const e3g_array *a = e3g_npz_get(z, keys[i].name);
        assert_non_null(a);
        assert_int_equal(a->ndim, keys[i].ndim);
        int64_t s[3] = {keys[i].s0, keys[i].s1, keys[i].s2};
        for (int q = 0; q < a->ndim; q++)
            if (s[q] >= 0) assert_int_equal(a->shape[q], s[q]);
    }
    assert_null(e3g_npz_get(z, "posedirs")); /* posedirs = false in the config */
    assert_int_equal(*(int32_t *)e3g_npz_get(z, "scheme")->data, 1);
    assert_int_equal(*(int32_t *)e3g_npz_get(z, "num_betas")->data, 4);
    e3g_npz_free(z);
    remove(out);

    /* errors: nothing written */
    snprintf(args, sizeof args, "--model '%s/missing.npz' --out '%s'", t_subdiv_dir, out);
    assert_int_equal(run_cmd(args), 1);
    assert_int_equal(access(out, F_OK), -1);
    snprintf(args, sizeof args, "--model '%s' --out '%s' --level 9", model, out);
    assert_int_equal(run_cmd(args), 2);
    snprintf(args, sizeof args, "--model '%s' --out '%s' --level 1x", model, out);
    assert_int_equal(run_cmd(args), 2);
    snprintf(args, sizeof args, "--model '%s' --out '%s' --scheme cubic", model, out);
    assert_int_equal(run_cmd(args), 2);
    assert_int_equal(run_cmd("--bogus"), 2);
    assert_int_equal(access(out, F_OK), -1);
    b->faces[4] = b->faces[3]; /* face 1 now repeats a vertex */
    assert_int_equal(e3g_body_save(b, model, 1, &err), 0);
    snprintf(args, sizeof args, "--model '%s' --out '%s'", model, out);
    assert_int_equal(run_cmd(args), 1);
    assert_int_equal(access(out, F_OK), -1);
    char msg[4096] = {0}, path[128];
    snprintf(path, sizeof path, "%s/stderr.txt", t_subdiv_dir);
    fp = fopen(path, "r");
    assert_non_null(fp);
    size_t n = fread(msg, 1, sizeof msg - 1, fp);
    msg[n] = 0;
    fclose(fp);
    assert_non_null(strstr(msg, "e3g-subdiv: "));
    assert_non_null(strstr(msg, "face 1"));
    e3g_body_free(b);
}

static void test_version(void **state)
{
    (void)state;
    char line[256] = {0};
    assert_int_equal(t_program_line("subdiv/e3g-subdiv", "--version", line, sizeof line), 0);
    assert_string_equal(line, "e3g-subdiv " E3G_VERSION " (subdiv-1)\n");
}

int main(void)
{
    e3g_log_set_level(E3G_LOG_WARN);
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_program),
        cmocka_unit_test(test_version),
    };
    return cmocka_run_group_tests(tests, t_subdiv_setup, t_subdiv_teardown);
}

/* body_fixture.c — the body-model fixture shared by the body unit tests (body, body_params, the
 * e3g-body program): see body_fixture.h. Test code only. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "body_fixture.h"

#include "testutil.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

char t_body_dir[64];
static e3g_npz *g_expected;
e3g_body *t_body_model; /* model.npz */

const char *t_body_file(const char *name) { return t_path(t_body_dir, name); }

int t_body_setup_dir(void **state)
{
    (void)state;
    return t_tmpdir(t_body_dir, sizeof t_body_dir, "body");
}

int t_body_setup(void **state)
{
    if (t_body_setup_dir(state) != 0 ||
        t_run_fixture("tests/fixtures/make_body_fixture.py", t_body_dir) != 0)
        return -1;
    e3g_err err;
    if (e3g_npz_load(t_body_file("expected.npz"), &g_expected, &err) != 0 ||
        e3g_body_load(t_body_file("model.npz"), &t_body_model, &err) != 0) {
        fprintf(stderr, "%s\n", err.msg);
        return -1;
    }
    return 0;
}

int t_body_teardown(void **state)
{
    (void)state;
    e3g_npz_free(g_expected);
    e3g_body_free(t_body_model);
    g_expected = NULL;
    t_body_model = NULL;
    t_rmtree(t_body_dir);
    return 0;
}

double *t_body_expected(const char *key, int64_t rows)
{
    int64_t sh[2] = {rows, 3};
    double *out = NULL;
    e3g_err err;
    if (e3g_npz_get_f64(g_expected, key, 2, sh, &out, &err) != 0)
        fail_msg("%s", err.msg);
    return out;
}

void t_assert_close(const double *a, const double *b, size_t n, double tol, const char *what)
{
    double worst = 0;
    size_t at = 0;
    for (size_t i = 0; i < n; i++) {
        double d = fabs(a[i] - b[i]);
        if (!(d <= worst))
            worst = d, at = i;
    }
    if (!(worst <= tol))
        fail_msg("%s: max |diff| %.3g at %zu (%.17g vs %.17g), tolerance %.1g", what, worst, at,
                 a[at], b[at], tol);
}

void t_body_load_params(const char *name, e3g_pose_params *p)
{
    char file[128];
    snprintf(file, sizeof file, "%s.json", name);
    e3g_err err;
    if (e3g_pose_params_load_json(t_body_file(file), p, &err) != 0)
        fail_msg("%s", err.msg);
}

e3g_body *t_body_load_model(const char *name)
{
    e3g_body *b = NULL;
    e3g_err err;
    if (e3g_body_load(t_body_file(name), &b, &err) != 0)
        fail_msg("%s", err.msg);
    return b;
}

void t_write_text(const char *path, const char *text)
{
    FILE *fp = fopen(path, "w");
    assert_non_null(fp);
    fputs(text, fp);
    fclose(fp);
}

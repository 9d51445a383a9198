/* test_thuman.c — unit tests of dataset/thuman.c: one THuman2.0-layout scan (a cube, a
 * numpy-written fit pickle) normalised exactly as (v - transl) / scale + (0, 0.35, 0), with the
 * texture fallback, a missing texture and a hostile pickle each failing with the file named (a
 * truncated PNG: test_scans_stage.sh, which also tests the whole batch program). */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "fsutil.h"
#include "image.h"
#include "mesh.h"
#include "npy.h"
#include "scans.h"
#include "testmesh.h"
#include "testutil.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

static char g_dir[64];

static const char *fx(const char *name) { return t_path(g_dir, name); }

static int setup(void **state)
{
    (void)state;
    if (t_tmpdir(g_dir, sizeof g_dir, "scans") != 0)
        return -1;
    return t_run_fixture("tests/fixtures/make_pickles.py", fx("pk"));
}

static int teardown(void **state)
{
    (void)state;
    t_rmtree(g_dir);
    return 0;
}

/* ---- one THuman2.0-layout scan ---- */

static e3g_array *fit_array(e3g_npz *z, const char *name)
{
    return (e3g_array *)e3g_npz_get(z, name);
}

static void make_scan(const char *id, int with_png)
{
    char path[600];
    e3g_err err;
    e3g_mesh *cube = t_mesh_cube();
    snprintf(path, sizeof path, "T/%s/%s.obj", id, id);
    assert_int_equal(e3g_mesh_save(fx(path), cube, NULL, &err), 0); /* no .mtl: fallback */
    e3g_mesh_free(cube);
    if (with_png) {
        float px[4 * 2 * 3] = {1, 0, 0, 0, 1, 0, 0, 0, 1, 1, 1, 1, 0, 0, 0, 0.5f, 0.5f, 0.5f};
        snprintf(path, sizeof path, "T/%s/material0.png", id);
        assert_int_equal(e3g_image_write(fx(path), px, 3, 2, 3, &err), 0);
    }
    char cmd[1400];
    snprintf(path, sizeof path, "T/%s", id);
    snprintf(cmd, sizeof cmd, "cp '%s' '%s/smplx_param.pkl'", fx("pk/fit_p4.pkl"), fx(path));
    assert_int_equal(system(cmd), 0);
}

static void test_thuman_normalise(void **state)
{
    (void)state;
    make_scan("a", 1);
    e3g_scan s;
    e3g_err err;
    if (e3g_thuman_load(fx("T"), NULL, "a", &s, &err) != 0)
        fail_msg("%s", err.msg);
    e3g_npz *z = NULL;
    assert_int_equal(e3g_npz_load(fx("pk/expected.npz"), &z, &err), 0);
    const double *transl = (const double *)fit_array(z, "transl")->data;
    const double *betas = (const double *)fit_array(z, "betas")->data;
    double scale = ((const double *)fit_array(z, "scale")->data)[0];
    e3g_mesh *cube = t_mesh_cube();
    assert_int_equal(s.mesh->nv, 8);
    for (int v = 0; v < 8; v++)
        for (int k = 0; k < 3; k++) {
            double want = ((double)(float)cube->verts[3 * v + k] - transl[k]) / scale +
                          (k == 1 ? 0.35 : 0.0);
            assert_true(s.mesh->verts[3 * v + k] == want);
        }
    for (int i = 0; i < 10; i++)
        assert_true(s.params.betas[i] == betas[i]);
    assert_true(s.params.scale == 1.0 && s.params.source_scale == scale);
    assert_true(s.params.transl[0] == 0 && s.params.transl[1] == 0.35 && s.params.transl[2] == 0);
    for (int k = 0; k < 3; k++)
        assert_true(s.params.source_transl[k] == transl[k]);
    assert_int_equal(s.tex_w, 3);
    assert_int_equal(s.tex_h, 2);
    assert_true(s.rgb[0] == 1.0f && s.rgb[4] == 1.0f && s.rgb[8] == 1.0f);
    double packed[E3G_SCANS_NPARAMS];
    e3g_scan_params_pack(&s.params, packed);
    assert_true(packed[0] == 1.0 && packed[2] == 0.35 && packed[13] == s.params.body_pose[6]);
    assert_true(packed[70] == betas[0] && packed[122] == s.params.expression[9]);
    e3g_scan_clear(&s);
    e3g_mesh_free(cube);
    e3g_npz_free(z);
}

static void expect_thuman_error(const char *id, const char *want)
{
    e3g_scan s;
    e3g_err err = {{0}};
    if (e3g_thuman_load(fx("T"), NULL, id, &s, &err) == 0) {
        e3g_scan_clear(&s);
        fail_msg("scan %s loaded; expected an error containing '%s'", id, want);
    }
    if (!strstr(err.msg, want))
        fail_msg("scan %s: message '%s' lacks '%s'", id, err.msg, want);
}

static void test_thuman_errors(void **state)
{
    (void)state;
    make_scan("notex", 0);
    expect_thuman_error("notex", "no texture");
    expect_thuman_error("notex", "material0.{jpeg,jpg,png}");

    /* A truncated PNG is tested by test_scans_stage.sh: OpenImageIO leaks its error string
     * there, which LeakSanitizer's fast unwinder cannot attribute to the library. */
    e3g_err err;
    make_scan("evil", 1);
    char marker[600], payload[800];
    snprintf(marker, sizeof marker, "%s/PWNED", g_dir);
    int k = snprintf(payload, sizeof payload, "\x80\x02" "cos\nsystem\n" "X%c%c%c%c" "touch %s"
                     "\x85" "R.", (int)(6 + strlen(marker)), 0, 0, 0, marker);
    assert_int_equal(e3g_write_file_atomic(fx("T/evil/smplx_param.pkl"), payload, (size_t)k, &err), 0);
    expect_thuman_error("evil", "'os.system' refused");
    assert_int_equal(access(marker, F_OK), -1);

    expect_thuman_error("nothere", fx("T/nothere/nothere.obj"));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_thuman_normalise),
        cmocka_unit_test(test_thuman_errors),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}

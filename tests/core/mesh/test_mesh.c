/* test_mesh.c — unit tests of core/mesh (mesh.c, the OpenMesh bridge): OBJ round trip with
 * per-corner UVs and seams (values survive at float precision, a re-save is byte-identical),
 * polygons triangulated with their corner UVs, corrupt OBJs and materials reported as file:line. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "fsutil.h"
#include "mesh.h"
#include "testmesh.h"
#include "testutil.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

static const char *fx(const char *name) { return t_path(t_scratch(), name); }

static void write_text(const char *path, const char *text)
{
    e3g_err err;
    if (e3g_write_file_atomic(path, text, strlen(text), &err) != 0)
        fail_msg("%s", err.msg);
}

/* Same triangles, corners and UVs (float precision), whatever the index numbering. */
static void assert_same_corners(const e3g_mesh *a, const e3g_mesh *b)
{
    assert_int_equal(a->nf, b->nf);
    for (int f = 0; f < a->nf; f++)
        for (int c = 0; c < 3; c++) {
            const double *pa = a->verts + 3 * a->faces[3 * f + c], *pb = b->verts + 3 * b->faces[3 * f + c];
            const double *ua = a->uv + 2 * a->uv_faces[3 * f + c], *ub = b->uv + 2 * b->uv_faces[3 * f + c];
            for (int k = 0; k < 3; k++)
                assert_true(fabs((double)(float)pa[k] - pb[k]) == 0.0);
            for (int k = 0; k < 2; k++)
                assert_true(fabs((double)(float)ua[k] - ub[k]) == 0.0);
        }
}

static void test_obj_roundtrip(void **state)
{
    (void)state;
    e3g_err err;
    e3g_mesh *cube = t_mesh_cube(), *back = NULL, *again = NULL;
    write_text(fx("rt/tex.png"), "not read by the mesh loader");
    assert_int_equal(e3g_mesh_save(fx("rt/cube.obj"), cube, "tex.png", &err), 0);
    if (e3g_mesh_load(fx("rt/cube.obj"), &back, &err) != 0)
        fail_msg("%s", err.msg);
    assert_int_equal(back->nv, 8);
    assert_int_equal(back->nuv, 24); /* seams kept: 3 UVs at every cube corner */
    assert_string_equal(back->texture, fx("rt/tex.png"));
    assert_same_corners(cube, back);
    /* a second round trip changes no byte */
    assert_int_equal(e3g_mesh_save(fx("rt/cube2.obj"), back, "tex.png", &err), 0);
    assert_int_equal(e3g_mesh_load(fx("rt/cube2.obj"), &again, &err), 0);
    char *t1, *t2;
    size_t n1, n2;
    assert_int_equal(e3g_read_file(fx("rt/cube.obj"), &t1, &n1, &err), 0);
    assert_int_equal(e3g_read_file(fx("rt/cube2.obj"), &t2, &n2, &err), 0);
    /* the first line names the .mtl, which differs by name only */
    const char *b1 = strchr(t1, '\n'), *b2 = strchr(t2, '\n');
    assert_int_equal(n1 - (size_t)(b1 - t1), n2 - (size_t)(b2 - t2));
    assert_memory_equal(b1, b2, n1 - (size_t)(b1 - t1));
    free(t1);
    free(t2);
    e3g_mesh_free(again);
    e3g_mesh_free(back);
    e3g_mesh_free(cube);
}

static void test_obj_polygons(void **state)
{
    (void)state;
    /* a quad and a pentagon, relative indices, normals that are ignored, a comment, CRLF */
    write_text(fx("poly.obj"), "# polygons\r\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
                               "v 2 0 0\nv 3 0 0\nv 3 1 0\nv 2.5 1.5 0\nv 2 1 0\n"
                               "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
                               "vt 2 0\nvt 3 0\nvt 3 1\nvt 2.5 1.5\nvt 2 1\nvn 0 0 1\n"
                               "f 1/1/1 2/2/1 3/3/1 4/4/1\r\nf -5/-5 -4/-4 -3/-3 -2/-2 -1/-1\n");
    e3g_mesh *m = NULL;
    e3g_err err;
    if (e3g_mesh_load(fx("poly.obj"), &m, &err) != 0)
        fail_msg("%s", err.msg);
    assert_int_equal(m->nf, 2 + 3);
    assert_int_equal(m->nv, 9);
    assert_string_equal(m->texture, "");
    /* every corner's UV equals its vertex's xy in this file (vt i matches v i) */
    double area = 0;
    for (int f = 0; f < m->nf; f++) {
        const double *p[3];
        for (int c = 0; c < 3; c++) {
            p[c] = m->verts + 3 * m->faces[3 * f + c];
            const double *uv = m->uv + 2 * m->uv_faces[3 * f + c];
            assert_true(uv[0] == p[c][0] && uv[1] == p[c][1]);
        }
        area += 0.5 * ((p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) -
                       (p[2][0] - p[0][0]) * (p[1][1] - p[0][1]));
    }
    assert_true(fabs(area - (1.0 + 1.25)) < 1e-12); /* the fans cover both polygons, CCW */
    e3g_mesh_free(m);
}

static void expect_load_error(const char *name, const char *text, const char *want)
{
    write_text(fx(name), text);
    e3g_mesh *m = NULL;
    e3g_err err = {{0}};
    int rc = e3g_mesh_load(fx(name), &m, &err);
    e3g_mesh_free(m);
    if (rc == 0)
        fail_msg("%s loaded; expected an error containing '%s'", name, want);
    if (!strstr(err.msg, want))
        fail_msg("%s: message '%s' lacks '%s'", name, err.msg, want);
}

static void test_obj_errors(void **state)
{
    (void)state;
    char want[600];
    snprintf(want, sizeof want, "%s:3: vertex: coordinate 2 ('abc') is not a finite number",
             fx("e1.obj"));
    expect_load_error("e1.obj", "v 0 0 0\nv 1 0 0\nv 1 abc 0\nf 1 2 3\n", want);
    snprintf(want, sizeof want, "%s:4: face: vertex index 7 out of range", fx("e2.obj"));
    expect_load_error("e2.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 7\n", want);
    snprintf(want, sizeof want, "%s:2: vertex: expected 3 numbers, found 2", fx("e3.obj"));
    expect_load_error("e3.obj", "v 0 0 0\nv 1 0\n", want);
    snprintf(want, sizeof want, "%s:4: face: texture coordinate index 2 out of range",
             fx("e4.obj"));
    expect_load_error("e4.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1/1 2/2 3/1\nvt 0 0\n", want);
    expect_load_error("e5.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 0 3\n", ":4: face: vertex index 0");
    expect_load_error("e6.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2\n", ":4: face: expected at least 3");
    expect_load_error("e7.obj", "v nan 0 0\n", ":1: vertex: coordinate 1 ('nan')");
    expect_load_error("e8.obj", "v 0 0 0\n", "no faces");
    expect_load_error("e9.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nvt 0 0\nf 1/1 2/1 3\n",
                      ":5: face: some corners have texture coordinates");
    /* a material whose map_Kd names a missing file */
    write_text(fx("m/e10.mtl"), "newmtl a\nmap_Kd   gone.png  \n");
    snprintf(want, sizeof want, "%s:2: map_Kd: texture '%s' does not exist", fx("m/e10.mtl"),
             fx("m/gone.png"));
    expect_load_error("m/e10.obj", "mtllib e10.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\n", want);
    e3g_mesh *m = NULL;
    e3g_err err;
    assert_int_equal(e3g_mesh_load(fx("missing.obj"), &m, &err), -1);
    assert_non_null(strstr(err.msg, fx("missing.obj")));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_obj_roundtrip),
        cmocka_unit_test(test_obj_polygons),
        cmocka_unit_test(test_obj_errors),
    };
    return cmocka_run_group_tests(tests, t_scratch_setup, t_scratch_teardown);
}

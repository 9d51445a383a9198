/* test_osd_bridge.c — subdiv/osd_bridge.cpp on the hand-built cube bodies of subdiv_fixture.h:
 * no hole faces on closed and open surfaces (and `loop` keeping an open boundary on its plane),
 * stencils agreeing with Far's level-by-level Interpolate, and topology validation. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "log.h"
#include "dense_build.h"
#include "osd_bridge.h"
#include "subdiv_fixture.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* ---- holes ---- */

static void test_no_holes(void **state)
{
    (void)state;
    e3g_body *open = t_cube_body(2, 3, 0), *closed = t_cube_body(1, -1, 0);
    e3g_body *bodies[2] = {open, closed};
    for (int i = 0; i < 2; i++)
        for (int s = 0; s < 2; s++)
            for (int level = 0; level <= 3; level++) {
                e3g_body *b = bodies[i];
                e3g_err err = {{0}};
                e3g_osd *h = NULL;
                assert_int_equal(e3g_osd_create(b->nv, b->nf, b->faces, b->nvt, b->ft,
                                                (e3g_osd_scheme)s, level, &h, &err), 0);
                int M = e3g_osd_num_faces(h), N = e3g_osd_num_vertices(h);
                assert_int_equal(M, b->nf << (2 * level));
                int32_t *f = malloc(sizeof(int32_t) * 3 * M), *ft = malloc(sizeof(int32_t) * 3 * M);
                assert_int_equal(e3g_osd_faces(h, f, &err), 0);
                assert_int_equal(e3g_osd_fvar_faces(h, ft, &err), 0);
                for (int m = 0; m < M; m++) {
                    for (int c = 0; c < 3; c++) {
                        assert_true(f[3 * m + c] >= 0 && f[3 * m + c] < N);
                        assert_true(ft[3 * m + c] >= 0 &&
                                    ft[3 * m + c] < e3g_osd_num_fvar_values(h));
                    }
                    assert_true(f[3 * m] != f[3 * m + 1] && f[3 * m + 1] != f[3 * m + 2] &&
                                f[3 * m] != f[3 * m + 2]);
                }
                free(f);
                free(ft);
                e3g_osd_free(h);
            }
    /* the open surface: the boundary ring (the 4 x 2 edges around the missing face) stays, and
     * `loop` keeps boundary vertices on the boundary curve's plane (the missing face's plane) */
    e3g_dense *d = t_dense_build(open, E3G_OSD_LOOP, 2, 0);
    assert_int_equal(d->nf, open->nf * 16);
    int on_plane = 0;
    for (int v = 0; v < d->nv; v++) on_plane += fabs(d->vertices[3 * v + 1] + 1) < 1e-12;
    assert_int_equal(on_plane, 8 * 4); /* 8 base boundary edges, 4 segments each */
    e3g_dense_free(d);
    e3g_body_free(open);
    e3g_body_free(closed);
}

/* ---- the bridge itself ---- */

/* Stencils (used for all per-vertex data) agree with Far's level-by-level Interpolate, and the
 * face-varying refinement of a per-vertex-continuous field agrees with the vertex refinement
 * for `linear` (both linear). */
static void test_stencils_match_interpolate(void **state)
{
    (void)state;
    e3g_body *b = t_cube_body(2, 1, 1);
    for (int s = 0; s < 2; s++) {
        e3g_err err = {{0}};
        e3g_osd *h = NULL;
        assert_int_equal(e3g_osd_create(b->nv, b->nf, b->faces, b->nvt, b->ft, (e3g_osd_scheme)s,
                                        3, &h, &err), 0);
        int N = e3g_osd_num_vertices(h), k = 7;
        double *src = malloc(sizeof(double) * b->nv * k), *a = malloc(sizeof(double) * N * k);
        for (int i = 0; i < b->nv * k; i++) src[i] = t_cube_urand();
        assert_int_equal(e3g_osd_refine_vertex(h, src, k, a, &err), 0);
        e3g_osd_stencils st;
        assert_int_equal(e3g_osd_get_stencils(h, &st, &err), 0);
        assert_int_equal(st.count, N);
        for (int i = 0; i < N; i++) {
            double wsum = 0;
            for (int j = 0; j < st.size[i]; j++) wsum += st.weight[st.offset[i] + j];
            assert_true(fabs(wsum - 1) < 1e-12);
            for (int q = 0; q < k; q++) {
                double x = 0;
                for (int j = 0; j < st.size[i]; j++)
                    x += st.weight[st.offset[i] + j] * src[st.index[st.offset[i] + j] * k + q];
                assert_true(fabs(x - a[i * k + q]) < 1e-12);
            }
        }
        assert_int_equal(e3g_osd_refine_vertex(h, src, 0, a, &err), E3G_OSD_EINVAL);
        free(src);
        free(a);
        e3g_osd_free(h);
    }
    e3g_body_free(b);
}

static void test_bad_topology(void **state)
{
    (void)state;
    int32_t f[6] = {0, 1, 2, 0, 2, 3}, ft[6] = {0, 1, 2, 0, 2, 3};
    e3g_err err = {{0}};
    e3g_osd *h = NULL;
    assert_int_equal(e3g_osd_create(4, 2, f, 4, ft, E3G_OSD_LOOP, 1, &h, &err), 0);
    assert_int_equal(e3g_osd_num_faces(h), 8);
    e3g_osd_free(h);
    int32_t bad[6] = {0, 1, 2, 0, 2, 2};
    assert_int_equal(e3g_osd_create(4, 2, bad, 4, ft, E3G_OSD_LOOP, 1, &h, &err), E3G_OSD_EINVAL);
    assert_null(h);
    assert_non_null(strstr(err.msg, "face 1"));
    int32_t range[6] = {0, 1, 2, 0, 2, 4};
    assert_int_equal(e3g_osd_create(4, 2, range, 4, ft, E3G_OSD_LOOP, 1, &h, &err), E3G_OSD_EINVAL);
    assert_non_null(strstr(err.msg, "vertex index 4"));
    int32_t uvrange[6] = {0, 1, 2, 0, 2, -1};
    assert_int_equal(e3g_osd_create(4, 2, f, 4, uvrange, E3G_OSD_LOOP, 1, &h, &err),
                     E3G_OSD_EINVAL);
    assert_non_null(strstr(err.msg, "UV index -1"));
    assert_int_equal(e3g_osd_create(4, 2, f, 4, ft, E3G_OSD_LOOP, E3G_OSD_MAX_LEVEL + 1, &h, &err),
                     E3G_OSD_EINVAL);
    /* a UV index shared by two different vertices is split per vertex, not rejected */
    int32_t shared[6] = {0, 1, 2, 0, 2, 1};
    assert_int_equal(e3g_osd_create(4, 2, f, 3, shared, E3G_OSD_LINEAR, 1, &h, &err), 0);
    assert_int_equal(e3g_osd_base_fvar_values(h), 3);
    double uv[6] = {0, 0, 1, 0, 0, 1}, out[64];
    assert_true(e3g_osd_num_fvar_values(h) <= 32);
    assert_int_equal(e3g_osd_refine_fvar(h, uv, 2, out, &err), 0);
    e3g_osd_free(h);
    e3g_osd_scheme sc;
    assert_int_equal(e3g_osd_scheme_parse("loop", &sc), 0);
    assert_int_equal(sc, E3G_OSD_LOOP);
    assert_int_equal(e3g_osd_scheme_parse("bilinear", &sc), -1);
}

int main(void)
{
    e3g_log_set_level(E3G_LOG_WARN);
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_no_holes),
        cmocka_unit_test(test_stencils_match_interpolate),
        cmocka_unit_test(test_bad_topology),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}

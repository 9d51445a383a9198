/* test_uvmap_bake.c — unit tests of bake/uvmap.c: every texel of the UV map against 2D
 * point-in-triangle and nearest-triangle brute force, barycentrics that reproduce the UV and the
 * 3D position, and thread-count independence. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "testgeom.h"
#include "testsynth.h"
#include "threads.h"
#include "uvmap_bake.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Whether uv lies in UV triangle t with every barycentric >= -eps. */
static int inside(const e3g_dense *d, int t, const double uv[2], double eps)
{
    const double *a = d->uv + 2 * d->uv_faces[3 * t], *b = d->uv + 2 * d->uv_faces[3 * t + 1],
                 *c = d->uv + 2 * d->uv_faces[3 * t + 2];
    double det = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
    if (det == 0) return 0;
    double v = ((uv[0] - a[0]) * (c[1] - a[1]) - (uv[1] - a[1]) * (c[0] - a[0])) / det;
    double w = ((b[0] - a[0]) * (uv[1] - a[1]) - (b[1] - a[1]) * (uv[0] - a[0])) / det;
    return v >= -eps && w >= -eps && 1 - v - w >= -eps;
}

static void test_uvmap(void **state)
{
    (void)state;
    const e3g_dense *d = t_synth_template(); /* built once: tests/testsynth.c */
    e3g_err err = {{0}};
    e3g_uvmap *m = NULL;
    int H = 48, W = 40;
    assert_int_equal(e3g_uvmap_bake(NULL, d, H, W, 0, &m, &err), 0);
    double *flat = malloc(sizeof(double) * 3 * d->nuv);
    for (int t = 0; t < d->nuv; t++) {
        flat[3 * t] = d->uv[2 * t];
        flat[3 * t + 1] = d->uv[2 * t + 1];
        flat[3 * t + 2] = 0;
    }
    int ncov = 0;
    for (int j = 0; j < H; j++)
        for (int i = 0; i < W; i++) {
            int px = j * W + i, t = m->face[px];
            double uv[2] = {(i + 0.5) / W, (j + 0.5) / H}, *b = m->bary + 3 * px;
            int strict = -1; /* lowest triangle holding uv with margin */
            for (int s = 0; s < d->nf && strict < 0; s++)
                if (inside(d, s, uv, -1e-6)) strict = s;
            if (m->covered[px]) {
                ncov++;
                assert_true(inside(d, t, uv, 1e-6));
                if (strict >= 0 && !inside(d, t, uv, -1e-6)) fail_msg("texel %d,%d", j, i);
                /* bary reproduces the UV */
                for (int c = 0; c < 2; c++) {
                    double x = 0;
                    for (int k = 0; k < 3; k++) x += b[k] * d->uv[2 * d->uv_faces[3 * t + k] + c];
                    assert_true(fabs(x - uv[c]) < 1e-6);
                }
            } else {
                assert_int_equal(strict, -1); /* nothing clearly contains it */
                int32_t bf;
                double bd, q[3] = {uv[0], uv[1], 0};
                t_brute_closest(flat, d->uv_faces, d->nf, q, &bf, &bd);
                assert_int_equal(t, bf);
            }
            double s = b[0] + b[1] + b[2], pos[3] = {0, 0, 0};
            assert_true(fabs(s - 1) < 1e-12 && b[0] >= 0 && b[1] >= 0 && b[2] >= 0);
            for (int k = 0; k < 3; k++)
                for (int c = 0; c < 3; c++)
                    pos[c] += b[k] * d->vertices[3 * d->faces[3 * t + k] + c];
            for (int c = 0; c < 3; c++) assert_true(fabs(pos[c] - m->position[3 * px + c]) < 1e-12);
        }
    assert_true(ncov > H * W / 4 && ncov < H * W); /* an atlas covers much, not all */
    e3g_uvmap *m1 = NULL;
    e3g_threads_set(1);
    assert_int_equal(e3g_uvmap_bake(NULL, d, H, W, 0, &m1, &err), 0);
    e3g_threads_set(0);
    assert_memory_equal(m->face, m1->face, sizeof(int32_t) * H * W);
    assert_memory_equal(m->bary, m1->bary, sizeof(double) * 3 * H * W);
    e3g_uvmap_free(m1);
    e3g_uvmap_free(m);
    free(flat);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_uvmap),
    };
    return cmocka_run_group_tests(tests, t_synth_group_setup, t_synth_group_teardown);
}

/* test_volume_bake.c — unit tests of bake/volume.c: the skinning volume baked from the synthetic
 * body equals a brute-force inverse-distance weighting at every sampled voxel, sums to 1, and
 * does not depend on the thread count. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "skinning.h"
#include "testgeom.h"
#include "testsynth.h"
#include "threads.h"
#include "volume_bake.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static void test_volume(void **state)
{
    (void)state;
    const e3g_dense *d = t_synth_template(); /* built once: tests/testsynth.c */
    e3g_err err = {{0}};
    e3g_volume_opts o;
    e3g_volume_opts_default(&o);
    o.d = 6;
    o.h = 20;
    o.w = 12;
    e3g_skin_volume *v = NULL, *v1 = NULL;
    assert_int_equal(e3g_volume_bake(NULL, d->vertices, d->weights, d->nv, &o, &v, &err), 0);
    e3g_threads_set(1);
    assert_int_equal(e3g_volume_bake(NULL, d->vertices, d->weights, d->nv, &o, &v1, &err), 0);
    e3g_threads_set(0);
    size_t n = (size_t)o.d * o.h * o.w;
    assert_memory_equal(v->weights, v1->weights, n * 55 * sizeof(float));
    /* Box: centred on the vertices' box, 1.2 x its half-extent. */
    double lo[3], hi[3];
    e3g_volume_bbox(d->vertices, d->nv, 1.0, lo, hi);
    for (int a = 0; a < 3; a++) {
        assert_true(fabs(v->bbox_min[a] + v->bbox_max[a] - lo[a] - hi[a]) < 1e-12);
        assert_true(fabs((v->bbox_max[a] - v->bbox_min[a]) - 1.2 * (hi[a] - lo[a])) < 1e-12);
    }
    for (size_t x = 0; x < n; x++) {
        double s = 0;
        for (int c = 0; c < 55; c++) s += v->weights[55 * x + c];
        assert_true(fabs(s - 1) < 1e-5);
    }
    /* Every 7th voxel against a brute-force IDW; same neighbour order, so bit-exact floats. */
    for (size_t x = 0; x < n; x += 7) {
        int i = (int)(x / (o.h * o.w)), j = (int)(x / o.w % o.h), k = (int)(x % o.w);
        double p[3] = {v->bbox_min[0] + (v->bbox_max[0] - v->bbox_min[0]) * k / (o.w - 1),
                       v->bbox_min[1] + (v->bbox_max[1] - v->bbox_min[1]) * j / (o.h - 1),
                       v->bbox_min[2] + (v->bbox_max[2] - v->bbox_min[2]) * i / (o.d - 1)};
        int32_t bi[10];
        double bd[10], acc[55] = {0}, ws = 0;
        t_brute_knn(d->vertices, d->nv, p, 10, -1, bi, bd);
        for (int m = 0; m < 10; m++) {
            double w = 1.0 / fmin(fmax(sqrt(bd[m]), 3e-5), 0.1);
            for (int c = 0; c < 55; c++) acc[c] += w * d->weights[55 * (int64_t)bi[m] + c];
            ws += w;
        }
        for (int c = 0; c < 55; c++) assert_true(v->weights[55 * x + c] == (float)(acc[c] / ws));
    }
    e3g_skin_volume_free(v);
    e3g_skin_volume_free(v1);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_volume),
    };
    return cmocka_run_group_tests(tests, t_synth_group_setup, t_synth_group_teardown);
}

/* test_scales.c — unit tests of core/body/scales.c: the initial scales equal the RMS distance
 * to the three brute-force nearest neighbours (with knn's self query checked on the way), the
 * two-point case and the too-few-points error. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "knn.h"
#include "scales.h"
#include "testgeom.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static t_rng g_rng = {0x243F6A8885A308D3ull};

static void test_knn_self_and_scales(void **state)
{
    (void)state;
    int n = 2000;
    double *p = t_lattice_points(&g_rng, n);
    e3g_err err = {{0}};
    e3g_knn *t = e3g_knn_new(NULL, p, n, &err);
    assert_non_null(t);
    int32_t *idx = malloc(sizeof(int32_t) * n * 3);
    double *d2 = malloc(sizeof(double) * n * 3), *scale = malloc(sizeof(double) * n);
    assert_int_equal(e3g_knn_query_self(t, 3, idx, d2, &err), 0);
    assert_int_equal(e3g_initial_scales(NULL, p, n, scale, &err), 0);
    for (int i = 0; i < n; i++) {
        int32_t bi[3];
        double bd[3];
        t_brute_knn(p, n, p + 3 * i, 3, i, bi, bd);
        for (int j = 0; j < 3; j++) {
            assert_int_equal(idx[3 * i + j], bi[j]);
            assert_true(d2[3 * i + j] == bd[j]);
        }
        double rms = sqrt((bd[0] + bd[1] + bd[2]) / 3);
        assert_true(fabs(scale[i] - rms) <= 1e-15 * (1 + rms));
    }
    /* Two anchors: each one's scale is their distance. */
    double two[6] = {0, 0, 0, 0.3, 0.4, 0}, s2[2];
    assert_int_equal(e3g_initial_scales(NULL, two, 2, s2, &err), 0);
    assert_true(fabs(s2[0] - 0.5) < 1e-15 && fabs(s2[1] - 0.5) < 1e-15);
    assert_int_equal(e3g_initial_scales(NULL, two, 1, s2, &err), -1);
    assert_non_null(strstr(err.msg, "at least 2"));
    free(idx);
    free(d2);
    free(scale);
    e3g_knn_free(t);
    free(p);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_knn_self_and_scales),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}

/* test_scales.c — unit tests of core/body/scales.c: the initial scales equal the RMS distance
 * to the three brute-force nearest neighbours (with knn's self query checked on the way), the
 * two-point case and the too-few-points error; the posed base scales equal an O(n^2) double
 * computation of the reference formula (sqrt(max(mean of the 3 nearest squared distances,
 * 1e-7))), the floor active on duplicates, repeated calls of changing sizes and densities (the
 * kept workspace), and their input errors. */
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

/* The reference formula by brute force, written apart from the library: the three smallest
 * squared distances to other points (as doubles of the float positions), their mean, the floor. */
static double brute_posed_scale(const float *pos, int n, int i)
{
    double best[3] = {INFINITY, INFINITY, INFINITY};
    for (int j = 0; j < n; j++) {
        if (j == i) continue;
        double d2 = 0;
        for (int c = 0; c < 3; c++) {
            double x = (double)pos[3 * j + c] - (double)pos[3 * i + c];
            d2 += x * x;
        }
        if (d2 < best[2]) {
            best[2] = d2;
            if (best[2] < best[1]) { double t = best[1]; best[1] = best[2]; best[2] = t; }
            if (best[1] < best[0]) { double t = best[0]; best[0] = best[1]; best[1] = t; }
        }
    }
    double m = (best[0] + best[1] + best[2]) / 3;
    return sqrt(m > 1e-7 ? m : 1e-7);
}

static void test_posed_scales(void **state)
{
    (void)state;
    int n = 400;
    float *pos = malloc(sizeof(float) * 3 * n), *scale = malloc(sizeof(float) * n);
    for (int i = 0; i < 3 * n; i++) pos[i] = (float)t_urange(&g_rng, -0.5, 0.5);
    /* duplicates: points 0..5 copies of 300, points 10..12 within 1e-5 of 301 (floor active) */
    for (int i = 0; i < 6; i++) memcpy(pos + 3 * i, pos + 3 * 300, 3 * sizeof(float));
    for (int i = 10; i < 13; i++)
        for (int c = 0; c < 3; c++) pos[3 * i + c] = pos[3 * 301 + c] + 1e-5f * (float)(i - 11);
    e3g_err err = {{0}};
    assert_int_equal(e3g_posed_scales(pos, n, scale, &err), 0);
    int floored = 0;
    for (int i = 0; i < n; i++) {
        double want = brute_posed_scale(pos, n, i);
        floored += want == sqrt(1e-7);
        assert_true(fabs(scale[i] - want) <= 1e-7 * want);
    }
    assert_true(floored >= 7); /* 0..5 and 300 at least */
    assert_true(fabsf(scale[0] - (float)sqrt(1e-7)) == 0);
    /* four points: each one's three others */
    float four[12] = {0, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 3}, s4[4];
    assert_int_equal(e3g_posed_scales(four, 4, s4, &err), 0);
    assert_true(fabs(s4[0] - sqrt(14.0 / 3)) < 1e-6);
    assert_true(fabs(s4[1] - sqrt((1 + 5 + 10) / 3.0)) < 1e-6);
    assert_int_equal(e3g_posed_scales(four, 3, s4, &err), -1);
    assert_non_null(strstr(err.msg, "at least 4"));
    pos[3 * 17 + 1] = NAN;
    assert_int_equal(e3g_posed_scales(pos, n, scale, &err), -1);
    assert_non_null(strstr(err.msg, "posed scales"));
    assert_non_null(strstr(err.msg, "point 17"));
    free(pos);
    free(scale);
}

/* Repeated calls (the kept workspace and rows grown, reused and outgrown): a sheet with a dense
 * patch (refined blocks), then a smaller set, then a larger one, each equal to the brute force. */
static void test_posed_scales_repeated(void **state)
{
    (void)state;
    int sizes[3] = {3000, 500, 4000};
    e3g_err err = {{0}};
    for (int r = 0; r < 3; r++) {
        int n = sizes[r];
        float *pos = malloc(sizeof(float) * 3 * n), *scale = malloc(sizeof(float) * n);
        for (int i = 0; i < n; i++) {
            double w = i % 3 ? 1.0 : 0.05; /* a third of them in a patch 400 x denser */
            double x = t_urange(&g_rng, 0, w), y = t_urange(&g_rng, 0, w);
            pos[3 * i] = (float)x;
            pos[3 * i + 1] = (float)y;
            pos[3 * i + 2] = (float)(0.1 * sin(3 * x + 2 * y));
        }
        assert_int_equal(e3g_posed_scales(pos, n, scale, &err), 0);
        for (int i = 0; i < n; i++) {
            double want = brute_posed_scale(pos, n, i);
            assert_true(scale[i] == (float)want);
        }
        free(pos);
        free(scale);
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_knn_self_and_scales),
        cmocka_unit_test(test_posed_scales),
        cmocka_unit_test(test_posed_scales_repeated),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}

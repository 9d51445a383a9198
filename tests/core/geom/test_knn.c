/* test_knn.c — unit tests of core/geom/knn.c: k nearest and closest point on triangles equal
 * brute force exactly (random sets with ties and duplicates, the synthetic body), the single
 * query equals the batch, analytic closest points, and the input errors. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "knn.h"
#include "testgeom.h"
#include "testsynth.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static t_rng g_rng = {0x243F6A8885A308D3ull};

/* ---- KNN ------------------------------------------------------------------------------------ */

static void check_knn_against_brute(const double *p, int64_t n, const double *q, int nq, int k)
{
    e3g_err err = {{0}};
    e3g_knn *t = e3g_knn_new(NULL, p, n, &err);
    assert_non_null(t);
    int32_t *idx = malloc(sizeof(int32_t) * nq * k);
    double *d2 = malloc(sizeof(double) * nq * k);
    assert_int_equal(e3g_knn_query_many(t, q, nq, k, idx, d2, &err), 0);
    int32_t bi[E3G_KNN_MAX_K];
    double bd[E3G_KNN_MAX_K];
    for (int i = 0; i < nq; i++) {
        int got = t_brute_knn(p, n, q + 3 * i, k, -1, bi, bd);
        for (int j = 0; j < k; j++) {
            assert_int_equal(idx[i * k + j], j < got ? bi[j] : -1);
            if (j < got) assert_true(d2[i * k + j] == bd[j]);
        }
        if (i % 10) continue;
        /* the single query, no seeding: the same answer */
        int32_t si[E3G_KNN_MAX_K];
        double sd[E3G_KNN_MAX_K];
        assert_int_equal(e3g_knn_query(t, q + 3 * i, k, si, sd), got);
        assert_memory_equal(si, bi, sizeof(int32_t) * got);
        assert_memory_equal(sd, bd, sizeof(double) * got);
    }
    free(idx);
    free(d2);
    e3g_knn_free(t);
}

static void test_knn_random(void **state)
{
    (void)state;
    int n = 3000, nq = 300;
    double *p = t_lattice_points(&g_rng, n), *q = t_lattice_points(&g_rng, nq);
    for (int k = 1; k <= 10; k += k < 3 ? 2 : 7)
        check_knn_against_brute(p, n, q, nq, k);
    check_knn_against_brute(p, 5, q, 20, 8); /* fewer points than k: -1 tail */
    free(p);
    free(q);
}

static void test_knn_errors(void **state)
{
    (void)state;
    e3g_err err = {{0}};
    double p[6] = {0, 0, 0, 1, NAN, 0};
    assert_null(e3g_knn_new(NULL, p, 2, &err));
    assert_non_null(strstr(err.msg, "point 1"));
    assert_null(e3g_knn_new(NULL, p, 0, &err));
    e3g_knn *t = e3g_knn_new(NULL, p, 1, &err);
    assert_non_null(t);
    int32_t idx[2];
    assert_int_equal(e3g_knn_query_many(t, p, 1, 0, idx, NULL, &err), -1);
    assert_non_null(strstr(err.msg, "k = 0"));
    e3g_knn_free(t);
}

/* ---- closest point -------------------------------------------------------------------------- */

static void test_closest_analytic(void **state)
{
    (void)state;
    double a[3] = {0, 0, 0}, b[3] = {1, 0, 0}, c[3] = {0, 1, 0}, pt[3], w[3];
    struct { double p[3], want[3], d2; } cases[] = {
        {{0.2, 0.3, 2.0}, {0.2, 0.3, 0}, 4.0},       /* face */
        {{-1, -1, 0}, {0, 0, 0}, 2.0},               /* vertex a */
        {{2, -1, 0}, {1, 0, 0}, 2.0},                /* vertex b */
        {{-0.5, 3, 0}, {0, 1, 0}, 4.25},             /* vertex c */
        {{0.5, -2, 1}, {0.5, 0, 0}, 5.0},            /* edge ab */
        {{-3, 0.25, 0}, {0, 0.25, 0}, 9.0},          /* edge ca */
        {{1, 1, 0}, {0.5, 0.5, 0}, 0.5},             /* edge bc */
    };
    for (size_t i = 0; i < E3G_ARRAY_LEN(cases); i++) {
        double d2 = e3g_closest_on_triangle(cases[i].p, a, b, c, pt, w);
        for (int k = 0; k < 3; k++) assert_true(fabs(pt[k] - cases[i].want[k]) < 1e-15);
        assert_true(fabs(d2 - cases[i].d2) < 1e-14);
        assert_true(fabs(w[0] + w[1] + w[2] - 1) < 1e-15);
    }
    /* A degenerate (collinear) triangle behaves as its longest segment. */
    double d[3] = {2, 0, 0}, q[3] = {1.5, 1, 0};
    double d2 = e3g_closest_on_triangle(q, a, b, d, pt, w);
    assert_true(fabs(d2 - 1.0) < 1e-15 && fabs(pt[0] - 1.5) < 1e-15);
}

static void check_closest(const double *v, int64_t nv, const int32_t *f, int64_t nf,
                          const double *q, int nq)
{
    e3g_err err = {{0}};
    e3g_closest *c = e3g_closest_new(NULL, v, nv, f, nf, &err);
    assert_non_null(c);
    e3g_closest_hit *h = malloc(sizeof *h * nq);
    e3g_closest_query_many(c, q, nq, h);
    for (int i = 0; i < nq; i++) {
        int32_t face;
        double best;
        t_brute_closest(v, f, nf, q + 3 * i, &face, &best);
        assert_int_equal(h[i].face, face);
        assert_true(h[i].d2 == best);
        e3g_closest_hit one;
        e3g_closest_query(c, q + 3 * i, &one); /* unseeded: the same answer */
        assert_int_equal(one.face, face);
        assert_true(one.d2 == best);
        double s = h[i].bary[0] + h[i].bary[1] + h[i].bary[2];
        assert_true(fabs(s - 1) < 1e-12);
    }
    free(h);
    e3g_closest_free(c);
}

static void test_closest_random(void **state)
{
    (void)state;
    int nt = 600, nq = 300;
    double *v = malloc(sizeof(double) * 9 * nt), *q = malloc(sizeof(double) * 3 * nq);
    int32_t *f = malloc(sizeof(int32_t) * 3 * nt);
    for (int t = 0; t < nt; t++) {
        double c[3] = {t_urange(&g_rng, -1, 1), t_urange(&g_rng, -1, 1), t_urange(&g_rng, -1, 1)};
        for (int k = 0; k < 3; k++) {
            for (int a = 0; a < 3; a++) v[9 * t + 3 * k + a] = c[a] + t_urange(&g_rng, -0.1, 0.1);
            f[3 * t + k] = 3 * t + k;
        }
        if (t % 50 == 7) memcpy(v + 9 * t + 6, v + 9 * t + 3, 3 * sizeof(double)); /* sliver */
    }
    for (int i = 0; i < 3 * nq; i++) q[i] = t_urange(&g_rng, -1.5, 1.5);
    check_closest(v, 3 * nt, f, nt, q, nq);
    free(v);
    free(f);
    free(q);
}

/* ---- the synthetic body ---------------------------------------------------------------------- */

static void test_body_knn_closest(void **state)
{
    (void)state;
    const e3g_dense *d = t_synth_template(); /* built once: tests/testsynth.c */
    int nq = 120;
    double *q = malloc(sizeof(double) * 3 * nq);
    for (int i = 0; i < nq; i++) {
        const double *v = d->vertices + 3 * (int64_t)(t_urand(&g_rng) * d->nv);
        for (int c = 0; c < 3; c++) q[3 * i + c] = v[c] + t_urange(&g_rng, -0.05, 0.05);
    }
    check_knn_against_brute(d->vertices, d->nv, q, nq, 10);
    check_closest(d->vertices, d->nv, d->faces, d->nf, q, nq / 3);
    free(q);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_knn_random),
        cmocka_unit_test(test_knn_errors),
        cmocka_unit_test(test_closest_analytic),
        cmocka_unit_test(test_closest_random),
        cmocka_unit_test(test_body_knn_closest),
    };
    return cmocka_run_group_tests(tests, t_synth_group_setup, t_synth_group_teardown);
}

/* test_knn.c — unit tests of core/geom/knn.c and knn_grid.c: k nearest and closest point on
 * triangles equal brute force exactly (random sets with ties and duplicates, the synthetic body),
 * the single query equals the batch, the grid's self rows equal the Embree ones bit for bit
 * (random, lattice, clustered, planar, linear, identical and tiny sets, densities 1 : 400 on a
 * sphere with lone points, the body's anchors, k = 1..8, 1 and 2 threads), the workspace and float
 * variants, analytic closest points, and the input errors. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "knn.h"
#include "testgeom.h"
#include "testsynth.h"
#include "threads.h"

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

/* ---- grid KNN against the Embree self query -------------------------------------------------- */

/* e3g_knn_self_grid's rows equal e3g_knn_query_self's bit for bit for k = 1..8, and the grid's
 * rows do not depend on the thread count. */
static void check_grid(const double *p, int64_t n)
{
    e3g_err err = {{0}};
    e3g_knn *t = e3g_knn_new(NULL, p, n, &err);
    assert_non_null(t);
    int32_t *ei = malloc(sizeof(int32_t) * n * 8), *gi = malloc(sizeof(int32_t) * n * 8);
    double *ed = malloc(sizeof(double) * n * 8), *gd = malloc(sizeof(double) * n * 8);
    for (int k = 1; k <= 8; k++) {
        assert_int_equal(e3g_knn_query_self(t, k, ei, ed, &err), 0);
        assert_int_equal(e3g_knn_self_grid(p, n, k, gi, gd, &err), 0);
        assert_memory_equal(gi, ei, sizeof(int32_t) * n * k);
        assert_memory_equal(gd, ed, sizeof(double) * n * k);
    }
    e3g_knn_free(t);
    /* thread counts: the same rows (k = 8, without d2 too) */
    int threads = e3g_threads_get();
    e3g_threads_set(1);
    assert_int_equal(e3g_knn_self_grid(p, n, 8, gi, gd, &err), 0);
    e3g_threads_set(2);
    assert_int_equal(e3g_knn_self_grid(p, n, 8, ei, NULL, &err), 0);
    e3g_threads_set(threads);
    assert_memory_equal(gi, ei, sizeof(int32_t) * n * 8);
    assert_memory_equal(gd, ed, sizeof(double) * n * 8);
    free(ei);
    free(gi);
    free(ed);
    free(gd);
}

static void test_grid_random(void **state)
{
    (void)state;
    int n = 4000;
    double *p = malloc(sizeof(double) * 3 * n);
    for (int i = 0; i < 3 * n; i++) p[i] = t_urange(&g_rng, -1, 1);
    check_grid(p, n);
    /* a long thin box far from the origin (aspect 1000:1:0.01) */
    for (int i = 0; i < n; i++) {
        p[3 * i] = 1e3 + t_urange(&g_rng, 0, 100);
        p[3 * i + 1] = -5e2 + t_urange(&g_rng, 0, 0.1);
        p[3 * i + 2] = t_urange(&g_rng, 0, 1e-3);
    }
    check_grid(p, n);
    free(p);
    p = t_lattice_points(&g_rng, 3000); /* exact ties and duplicates */
    check_grid(p, 3000);
    free(p);
}

static void test_grid_degenerate(void **state)
{
    (void)state;
    int n = 2000;
    double *p = malloc(sizeof(double) * 3 * n);
    /* a plane z = 0.5 with a lattice (ties) in x */
    for (int i = 0; i < n; i++) {
        p[3 * i] = floor(t_urange(&g_rng, 0, 40)) * 0.125;
        p[3 * i + 1] = t_urange(&g_rng, -2, 2);
        p[3 * i + 2] = 0.5;
    }
    check_grid(p, n);
    /* a line along y, integer positions (many ties, duplicates) */
    for (int i = 0; i < n; i++) {
        p[3 * i] = -1;
        p[3 * i + 1] = floor(t_urange(&g_rng, 0, 300));
        p[3 * i + 2] = 2;
    }
    check_grid(p, n);
    /* all identical */
    for (int i = 0; i < 3 * n; i++) p[i] = 0.75;
    check_grid(p, n);
    /* clustered: 7 sites, each point a site or within 1e-9 of it, and 3 far outliers */
    double site[7][3];
    for (int s = 0; s < 7; s++)
        for (int c = 0; c < 3; c++) site[s][c] = t_urange(&g_rng, -1, 1);
    for (int i = 0; i < n; i++) {
        const double *c = site[(int)(t_urand(&g_rng) * 7)];
        double jitter = t_urand(&g_rng) < 0.5 ? 0 : 1e-9;
        for (int a = 0; a < 3; a++) p[3 * i + a] = c[a] + jitter * t_urange(&g_rng, -1, 1);
    }
    p[3 * 5 + 0] = 1e6;
    p[3 * 700 + 1] = -1e6;
    p[3 * 1999 + 2] = 3e5;
    check_grid(p, n);
    /* tiny sets: rows of fewer than k others end with -1 / INFINITY */
    for (int m = 1; m <= 4; m++) {
        for (int i = 0; i < 3 * m; i++) p[i] = t_urange(&g_rng, 0, 1);
        check_grid(p, m);
        int32_t idx[4 * 8];
        double d2[4 * 8];
        e3g_err err = {{0}};
        assert_int_equal(e3g_knn_self_grid(p, m, 8, idx, d2, &err), 0);
        for (int i = 0; i < m; i++)
            for (int j = m - 1; j < 8; j++) {
                assert_int_equal(idx[8 * i + j], -1);
                assert_true(isinf(d2[8 * i + j]));
            }
    }
    free(p);
}

/* Densities varying on one surface: a sphere with a dense cap (22 x the rest), a band between
 * (3 x) and lone points off it; a plane with a patch 90 x denser (blocks too crowded to gather).
 * Crowded blocks are refined both ways or searched in place, sparse queries widened, lone ones
 * from no neighbour at all; the rows still equal the Embree ones. */
static void test_grid_varying_density(void **state)
{
    (void)state;
    int n = 6000;
    double *p = malloc(sizeof(double) * 3 * n);
    for (int i = 0; i < n; i++) {
        double z = i < 1500 ? t_urange(&g_rng, 0.97, 1) : i < 2500 ? t_urange(&g_rng, 0.8, 0.97)
                                                                   : t_urange(&g_rng, -1, 1);
        double phi = t_urange(&g_rng, 0, 2 * M_PI), r = sqrt(fmax(0, 1 - z * z));
        p[3 * i] = r * cos(phi);
        p[3 * i + 1] = r * sin(phi);
        p[3 * i + 2] = z;
    }
    for (int i = 0; i < 5; i++) /* lone points far off the sphere */
        for (int c = 0; c < 3; c++) p[3 * (n - 1 - i) + c] = (c == i % 3 ? 3.0 + i : 0.1 * i);
    check_grid(p, n);
    free(p);
    n = 19500;
    p = malloc(sizeof(double) * 3 * n);
    for (int i = 0; i < n; i++) {
        int patch = i % 13 == 5; /* 1500 points */
        p[3 * i] = patch ? t_urange(&g_rng, 0.5, 0.512) : t_urange(&g_rng, 0, 1);
        p[3 * i + 1] = patch ? t_urange(&g_rng, 0.2, 0.212) : t_urange(&g_rng, 0, 1);
        p[3 * i + 2] = -0.25;
    }
    check_grid(p, n);
    free(p);
}

/* The workspace variants: one workspace through sets of different sizes gives the rows of the
 * plain call (idx may be NULL), and the float variant those of the plain call over the floats'
 * doubles. */
static void test_grid_workspace(void **state)
{
    (void)state;
    e3g_err err = {{0}};
    int sizes[3] = {3000, 50, 5000};
    e3g_knn_grid_ws *ws = e3g_knn_grid_ws_new();
    for (int r = 0; r < 3; r++) {
        int n = sizes[r], k = 3;
        float *pf = malloc(sizeof(float) * 3 * n);
        double *p = malloc(sizeof(double) * 3 * n);
        for (int i = 0; i < n; i++) { /* a wavy sheet */
            double x = t_urange(&g_rng, -1, 1), y = t_urange(&g_rng, -1, 1);
            pf[3 * i] = (float)x;
            pf[3 * i + 1] = (float)y;
            pf[3 * i + 2] = (float)(0.2 * sin(4 * x) * cos(3 * y));
        }
        for (int i = 0; i < 3 * n; i++) p[i] = pf[i];
        int32_t *ai = malloc(sizeof(int32_t) * n * k), *bi = malloc(sizeof(int32_t) * n * k);
        double *ad = malloc(sizeof(double) * n * k), *bd = malloc(sizeof(double) * n * k);
        double *cd = malloc(sizeof(double) * n * k);
        assert_int_equal(e3g_knn_self_grid(p, n, k, ai, ad, &err), 0);
        assert_int_equal(e3g_knn_self_grid_ws(ws, p, n, k, bi, bd, &err), 0);
        assert_memory_equal(ai, bi, sizeof(int32_t) * n * k);
        assert_memory_equal(ad, bd, sizeof(double) * n * k);
        assert_int_equal(e3g_knn_self_grid_wsf(ws, pf, n, k, NULL, cd, &err), 0);
        assert_memory_equal(ad, cd, sizeof(double) * n * k);
        /* and the brute force, on a subset */
        for (int i = 0; i < n; i += 17) {
            int32_t ti[3];
            double td[3];
            t_brute_knn(p, n, p + 3 * i, k, i, ti, td);
            assert_memory_equal(ai + k * i, ti, sizeof ti);
            assert_memory_equal(ad + k * i, td, sizeof td);
        }
        free(pf);
        free(p);
        free(ai);
        free(bi);
        free(ad);
        free(bd);
        free(cd);
    }
    float bad[6] = {0, 0, 0, 1, INFINITY, 0};
    double d2[6];
    assert_int_equal(e3g_knn_self_grid_wsf(ws, bad, 2, 1, NULL, d2, &err), -1);
    assert_non_null(strstr(err.msg, "point 1"));
    e3g_knn_grid_ws_free(ws);
    e3g_knn_grid_ws_free(NULL);
}

static void test_grid_errors(void **state)
{
    (void)state;
    e3g_err err = {{0}};
    double p[9] = {0, 0, 0, 1, 1, 1, 2, 2, 2};
    int32_t idx[3 * 9];
    double d2[3 * 9];
    assert_int_equal(e3g_knn_self_grid(p, 3, 0, idx, d2, &err), -1);
    assert_non_null(strstr(err.msg, "k = 0"));
    assert_int_equal(e3g_knn_self_grid(p, 3, 9, idx, d2, &err), -1);
    assert_non_null(strstr(err.msg, "k = 9"));
    assert_int_equal(e3g_knn_self_grid(p, 0, 3, idx, d2, &err), -1);
    assert_non_null(strstr(err.msg, "got 0"));
    p[7] = INFINITY;
    assert_int_equal(e3g_knn_self_grid(p, 3, 2, idx, d2, &err), -1);
    assert_non_null(strstr(err.msg, "point 2"));
    p[7] = 2;
    p[3] = NAN;
    assert_int_equal(e3g_knn_self_grid(p, 3, 2, idx, d2, &err), -1);
    assert_non_null(strstr(err.msg, "point 1"));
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
    check_grid(d->anchor_position, d->nf); /* the anchors: one per dense triangle */
    check_grid(d->vertices, d->nv);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_knn_random),
        cmocka_unit_test(test_knn_errors),
        cmocka_unit_test(test_grid_random),
        cmocka_unit_test(test_grid_degenerate),
        cmocka_unit_test(test_grid_varying_density),
        cmocka_unit_test(test_grid_workspace),
        cmocka_unit_test(test_grid_errors),
        cmocka_unit_test(test_closest_analytic),
        cmocka_unit_test(test_closest_random),
        cmocka_unit_test(test_body_knn_closest),
    };
    return cmocka_run_group_tests(tests, t_synth_group_setup, t_synth_group_teardown);
}

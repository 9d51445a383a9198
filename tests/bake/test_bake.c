/* test_bake.c — the bake library against independent expectations: KNN and closest point on
 * triangles equal brute force exactly (random sets with ties and duplicates, the synthetic body),
 * analytic closest points, initial scales against a brute-force RMS, the skinning volume against
 * a brute-force IDW at every sampled voxel (and summing to 1), the UV map against 2D
 * point-in-triangle and nearest-triangle brute force, thread-count independence, the volume's
 * npz round trip and loader errors, and posed Gaussians staying on the posed synthetic body. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "knn.h"
#include "log.h"
#include "scales.h"
#include "skinning.h"
#include "testutil.h"
#include "dense_build.h"
#include "synth_body.h"
#include "threads.h"
#include "uvmap_bake.h"
#include "volume_bake.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ---- helpers ------------------------------------------------------------------------------ */

static t_rng g_rng = {0x243F6A8885A308D3ull};

typedef struct pair { double d2; int32_t i; } pair;

static int pair_cmp(const void *a, const void *b)
{
    const pair *x = a, *y = b;
    if (x->d2 != y->d2) return x->d2 < y->d2 ? -1 : 1;
    return (x->i > y->i) - (x->i < y->i);
}

/* Brute-force k nearest (same distance formula as knn.c), skipping index `skip` (-1: none). */
static int brute_knn(const double *p, int64_t n, const double q[3], int k, int32_t skip,
                     int32_t *idx, double *d2)
{
    pair *all = malloc(sizeof(pair) * n);
    int m = 0;
    for (int64_t i = 0; i < n; i++) {
        if (i == skip) continue;
        double dx = p[3 * i] - q[0], dy = p[3 * i + 1] - q[1], dz = p[3 * i + 2] - q[2];
        all[m].d2 = dx * dx + dy * dy + dz * dz;
        all[m++].i = (int32_t)i;
    }
    qsort(all, m, sizeof *all, pair_cmp);
    int got = m < k ? m : k;
    for (int j = 0; j < got; j++) {
        idx[j] = all[j].i;
        d2[j] = all[j].d2;
    }
    free(all);
    return got;
}

/* Brute-force closest triangle: min (d2, face). */
static void brute_closest(const double *v, const int32_t *f, int64_t nf, const double q[3],
                          int32_t *face, double *best)
{
    *face = -1;
    *best = INFINITY;
    for (int64_t t = 0; t < nf; t++) {
        double pt[3], b[3];
        double d2 = e3g_closest_on_triangle(q, v + 3 * f[3 * t], v + 3 * f[3 * t + 1],
                                            v + 3 * f[3 * t + 2], pt, b);
        if (d2 < *best) {
            *best = d2;
            *face = (int32_t)t;
        }
    }
}

/* Random points on a coarse lattice (many exactly equal distances) plus duplicates. */
static double *lattice_points(int n)
{
    double *p = malloc(sizeof(double) * 3 * n);
    for (int i = 0; i < n; i++) {
        if (i > 10 && t_urand(&g_rng) < 0.05) {
            int j = (int)(t_urand(&g_rng) * i);
            memcpy(p + 3 * i, p + 3 * j, 3 * sizeof(double));
            continue;
        }
        for (int c = 0; c < 3; c++)
            p[3 * i + c] = t_urand(&g_rng) < 0.5 ? floor(t_urange(&g_rng, 0, 12)) * 0.25
                                                 : t_urange(&g_rng, -0.3, 3.3);
    }
    return p;
}

/* ---- the synthetic body, built once ---------------------------------------------------------- */

static e3g_body *g_body;
static e3g_dense *g_dense;

static int setup(void **state)
{
    (void)state;
    e3g_log_set_level(E3G_LOG_WARN);
    e3g_err err = {{0}};
    e3g_synth_opts so;
    e3g_synth_opts_default(&so);
    if (e3g_synth_body_build(&so, &g_body, &err)) {
        fprintf(stderr, "synth: %s\n", err.msg);
        return -1;
    }
    e3g_dense_opts o;
    e3g_dense_opts_default(&o);
    o.level = 0;
    o.posedirs = 0;
    if (e3g_dense_build(g_body, &o, &g_dense, &err)) {
        fprintf(stderr, "dense: %s\n", err.msg);
        return -1;
    }
    return 0;
}

static int teardown(void **state)
{
    (void)state;
    e3g_dense_free(g_dense);
    e3g_body_free(g_body);
    return 0;
}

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
        int got = brute_knn(p, n, q + 3 * i, k, -1, bi, bd);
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
    double *p = lattice_points(n), *q = lattice_points(nq);
    for (int k = 1; k <= 10; k += k < 3 ? 2 : 7)
        check_knn_against_brute(p, n, q, nq, k);
    check_knn_against_brute(p, 5, q, 20, 8); /* fewer points than k: -1 tail */
    free(p);
    free(q);
}

static void test_knn_self_and_scales(void **state)
{
    (void)state;
    int n = 2000;
    double *p = lattice_points(n);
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
        brute_knn(p, n, p + 3 * i, 3, i, bi, bd);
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
        brute_closest(v, f, nf, q + 3 * i, &face, &best);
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
    const e3g_dense *d = g_dense;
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

static void test_volume(void **state)
{
    (void)state;
    const e3g_dense *d = g_dense;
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
        brute_knn(d->vertices, d->nv, p, 10, -1, bi, bd);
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

static void test_volume_sample_npz(void **state)
{
    (void)state;
    e3g_skin_volume *v = e3g_skin_volume_alloc(2, 3, 4);
    for (int a = 0; a < 3; a++) {
        v->bbox_min[a] = -1 - a;
        v->bbox_max[a] = 1 + a;
    }
    /* Channel 0 linear in x, y, z: trilinear interpolation reproduces it exactly; channel 1 = 1 -
     * channel 0 keeps the rows summing to 1. */
    for (int i = 0; i < 2; i++)
        for (int j = 0; j < 3; j++)
            for (int k = 0; k < 4; k++) {
                double p[3];
                e3g_skin_volume_voxel(v, i, j, k, p);
                float *row = v->weights + ((i * 3 + j) * 4 + k) * 55;
                row[0] = (float)(0.5 + 0.05 * p[0] + 0.04 * p[1] + 0.03 * p[2]);
                row[1] = 1 - row[0];
            }
    double p[3] = {0.3, -0.7, 1.1}, w[55];
    e3g_skin_volume_sample(v, p, w);
    assert_true(fabs(w[0] - (0.5 + 0.05 * 0.3 - 0.04 * 0.7 + 0.03 * 1.1)) < 1e-6);
    assert_true(fabs(w[0] + w[1] - 1) < 1e-6);
    double far[3] = {10, 10, 10}, corner[3] = {1, 2, 3}, wc[55];
    e3g_skin_volume_sample(v, far, w); /* border padding = the box corner */
    e3g_skin_volume_sample(v, corner, wc);
    assert_memory_equal(w, wc, sizeof w);

    e3g_err err = {{0}};
    e3g_npz *z = NULL;
    e3g_skin_volume *r = NULL;
    assert_int_equal(e3g_skin_volume_to_npz(v, &z, &err), 0);
    if (e3g_skin_volume_from_npz(z, &r, &err)) fail_msg("%s", err.msg);
    assert_int_equal(r->d * 100 + r->h * 10 + r->w, 234);
    assert_memory_equal(r->weights, v->weights, 24 * 55 * sizeof(float));
    assert_memory_equal(r->bbox_min, v->bbox_min, sizeof r->bbox_min);
    e3g_skin_volume_free(r);
    double bad[3] = {1, 2, 3};
    int64_t three = 3;
    e3g_npz_add_f64(z, "bbox_max", E3G_F8, bad, 1, &three);
    e3g_npz_add_f64(z, "bbox_min", E3G_F8, bad, 1, &three);
    assert_int_equal(e3g_skin_volume_from_npz(z, &r, &err), -1);
    assert_non_null(strstr(err.msg, "max > min"));
    e3g_npz_free(z);
    e3g_skin_volume_free(v);
}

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
    const e3g_dense *d = g_dense;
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
                brute_closest(flat, d->uv_faces, d->nf, q, &bf, &bd);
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

/* ---- posed Gaussians stay on the posed surface ------------------------------------------------- */

static void lbs_point(const double *A, const double *w, const double p[3], double out[3])
{
    double T[12] = {0};
    for (int j = 0; j < 55; j++)
        for (int e = 0; e < 12; e++) T[e] += w[j] * A[12 * j + e];
    for (int r = 0; r < 3; r++)
        out[r] = T[4 * r] * p[0] + T[4 * r + 1] * p[1] + T[4 * r + 2] * p[2] + T[4 * r + 3];
}

static void test_posed_on_surface(void **state)
{
    (void)state;
    const e3g_dense *d = g_dense;
    e3g_err err = {{0}};
    e3g_pose_params pp;
    e3g_pose_params_zero(&pp);
    pp.body_pose[3 * (18 - 1) + 1] = -0.9; /* left elbow */
    pp.body_pose[3 * (19 - 1) + 1] = 0.9;  /* right elbow */
    pp.body_pose[3 * (4 - 1)] = 0.8;       /* left knee */
    pp.body_pose[3 * (16 - 1) + 2] = -0.7; /* left shoulder down */
    pp.body_pose[3 * (12 - 1) + 1] = 0.4;  /* neck */
    pp.jaw_pose[0] = 0.3;
    double *A = malloc(sizeof(double) * 55 * 12);
    assert_int_equal(e3g_body_lbs(g_body, &pp, NULL, NULL, A, &err), 0);
    /* Reference posed surface: the dense vertices with their own weights. */
    double *pv = malloc(sizeof(double) * 3 * d->nv);
    for (int i = 0; i < d->nv; i++)
        lbs_point(A, d->weights + 55 * (int64_t)i, d->vertices + 3 * i, pv + 3 * i);
    e3g_closest *surf = e3g_closest_new(NULL, pv, d->nv, d->faces, d->nf, &err);
    assert_non_null(surf);

    e3g_volume_opts o;
    e3g_volume_opts_default(&o);
    e3g_skin_volume *v = NULL;
    assert_int_equal(e3g_volume_bake(NULL, d->vertices, d->weights, d->nv, &o, &v, &err), 0);
    double *w = malloc(sizeof(double) * 55 * d->nf);
    assert_int_equal(e3g_skin_weights(v, d->anchor_position, d->anchor_part, d->anchor_weights,
                                      d->nf, w, &err), 0);
    double worst[2] = {0, 0}, sum[2] = {0, 0};
    int cnt[2] = {0, 0};
    for (int g = 0; g < d->nf; g++) {
        int face = d->anchor_part[g] != E3G_PART_BODY;
        if (face) {
            assert_memory_equal(w + 55 * g, d->anchor_weights + 55 * g, 55 * sizeof(double));
        } else {
            double s = 0;
            for (int j = 0; j < 55; j++) {
                assert_true(w[55 * g + j] >= 0);
                s += w[55 * g + j];
            }
            assert_true(fabs(s - 1) < 1e-5);
        }
        double p[3];
        lbs_point(A, w + 55 * g, d->anchor_position + 3 * g, p);
        if (face) {
            /* Against the centroid of the posed triangle: the difference is
             * sum_j R_j (1/3) sum_k (w_kj - mean_j)(p_k - c), bounded with |R_j| = 1. */
            const int32_t *f = d->faces + 3 * g;
            const double *c = d->anchor_position + 3 * g;
            double cen[3] = {0, 0, 0}, bound = 0;
            for (int k = 0; k < 3; k++) {
                const double *pk = d->vertices + 3 * f[k];
                double r = sqrt((pk[0] - c[0]) * (pk[0] - c[0]) + (pk[1] - c[1]) * (pk[1] - c[1]) +
                                (pk[2] - c[2]) * (pk[2] - c[2]));
                for (int j = 0; j < 55; j++)
                    bound += fabs(d->weights[55 * (int64_t)f[k] + j] - w[55 * g + j]) * r / 3;
                for (int a = 0; a < 3; a++) cen[a] += pv[3 * f[k] + a] / 3;
            }
            double e = sqrt((p[0] - cen[0]) * (p[0] - cen[0]) + (p[1] - cen[1]) * (p[1] - cen[1]) +
                            (p[2] - cen[2]) * (p[2] - cen[2]));
            assert_true(e <= bound + 1e-12);
        }
        e3g_closest_hit h;
        e3g_closest_query(surf, p, &h);
        double dist = sqrt(h.d2);
        worst[face] = fmax(worst[face], dist);
        sum[face] += dist;
        cnt[face]++;
    }
    printf("# posed Gaussian to posed surface: body max %.3g mean %.3g m (%d), "
           "face/hands max %.3g mean %.3g m (%d)\n", worst[0], sum[0] / cnt[0], cnt[0],
           worst[1], sum[1] / cnt[1], cnt[1]);
    assert_true(cnt[0] > 0 && cnt[1] > 0);
    /* Tolerances: body Gaussians within 1 cm (the volume blurs weights over ~10 vertices and a
     * voxel of a few cm); face and hand Gaussians within 1 mm (centroid posed with the mean of its
     * vertices' weights differs from the posed triangle only by the weight variation across the
     * triangle times its size: second order). */
    assert_true(worst[0] < 0.01);
    assert_true(worst[1] < 1e-3);
    free(w);
    e3g_skin_volume_free(v);
    e3g_closest_free(surf);
    free(pv);
    free(A);
}

static void test_skin_weights_errors(void **state)
{
    (void)state;
    e3g_skin_volume *v = e3g_skin_volume_alloc(2, 2, 2);
    double pos[3] = {0, 0, 0}, tri[55] = {0}, out[55];
    int32_t part = 7;
    e3g_err err = {{0}};
    assert_int_equal(e3g_skin_weights(v, pos, &part, tri, 1, out, &err), -1);
    assert_non_null(strstr(err.msg, "part label 7"));
    e3g_skin_volume_free(v);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_knn_random),
        cmocka_unit_test(test_knn_self_and_scales),
        cmocka_unit_test(test_knn_errors),
        cmocka_unit_test(test_closest_analytic),
        cmocka_unit_test(test_closest_random),
        cmocka_unit_test(test_body_knn_closest),
        cmocka_unit_test(test_volume),
        cmocka_unit_test(test_volume_sample_npz),
        cmocka_unit_test(test_uvmap),
        cmocka_unit_test(test_posed_on_surface),
        cmocka_unit_test(test_skin_weights_errors),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}

/* test_dense_build.c — subdiv/dense_build.c against independent expectations on the hand-built
 * cube bodies of subdiv_fixture.h: exact midpoints for `linear`, blendshapes and rotations
 * commuting with subdivision, affine weights, anchors inside their UV triangles with orthonormal
 * right-handed frames, Loop smoother than linear, thread-count independence, dense.npz round
 * trip of a refined body, and the synthetic body. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "log.h"
#include "dense_build.h"
#include "npy.h"
#include "subdiv_fixture.h"
#include "synth_body.h"
#include "threads.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Unique undirected base edges (a < b), from the face list. */
static int base_edges(const e3g_body *b, int32_t (*e)[2])
{
    int ne = 0;
    for (int f = 0; f < b->nf; f++)
        for (int k = 0; k < 3; k++) {
            int32_t a = b->faces[3 * f + k], c = b->faces[3 * f + (k + 1) % 3];
            int32_t lo = a < c ? a : c, hi = a < c ? c : a;
            int dup = 0;
            for (int i = 0; i < ne && !dup; i++) dup = e[i][0] == lo && e[i][1] == hi;
            if (!dup) e[ne][0] = lo, e[ne][1] = hi, ne++;
        }
    return ne;
}

/* ---- linear: exact midpoints, seams stay seams ---- */

static void test_linear_exact_midpoints(void **state)
{
    (void)state;
    e3g_body *b = t_cube_body(2, -1, 1);
    e3g_dense *d = t_dense_build(b, E3G_OSD_LINEAR, 1, 0);
    int32_t(*e)[2] = malloc(sizeof *e * 3 * b->nf);
    int ne = base_edges(b, e);
    assert_int_equal(d->nv, b->nv + ne);
    assert_int_equal(d->nf, 4 * b->nf);
    /* old vertices first, unchanged; every other vertex is exactly one edge's midpoint, and each
     * edge gives exactly one */
    for (int v = 0; v < b->nv; v++)
        for (int q = 0; q < 3; q++) assert_true(d->vertices[3 * v + q] == b->v_template[3 * v + q]);
    int *used = calloc((size_t)ne, sizeof(int));
    for (int v = b->nv; v < d->nv; v++) {
        int found = -1;
        for (int i = 0; i < ne && found < 0; i++) {
            const double *pa = b->v_template + 3 * e[i][0], *pb = b->v_template + 3 * e[i][1];
            int eq = 1;
            for (int q = 0; q < 3; q++) eq &= d->vertices[3 * v + q] == 0.5 * pa[q] + 0.5 * pb[q];
            if (eq) found = i;
        }
        assert_true(found >= 0);
        used[found]++;
    }
    for (int i = 0; i < ne; i++) assert_int_equal(used[i], 1);
    /* UVs: each dense UV is a base UV or exactly the midpoint of a base UV edge */
    for (int t = 0; t < d->nuv; t++) {
        const double *u = d->uv + 2 * t;
        int ok = 0;
        for (int i = 0; i < b->nvt && !ok; i++)
            ok = u[0] == b->vt[2 * i] && u[1] == b->vt[2 * i + 1];
        for (int f = 0; f < b->nf && !ok; f++)
            for (int k = 0; k < 3 && !ok; k++) {
                const double *a = b->vt + 2 * b->ft[3 * f + k],
                             *c = b->vt + 2 * b->ft[3 * f + (k + 1) % 3];
                ok = u[0] == 0.5 * a[0] + 0.5 * c[0] && u[1] == 0.5 * a[1] + 0.5 * c[1];
            }
        assert_true(ok);
    }
    /* seams: the midpoint vertex of a cube edge (a UV seam) carries two different UVs, one per
     * side, each the midpoint of that side's UV edge; an interior midpoint carries one */
    int seams = 0;
    for (int v = b->nv; v < d->nv; v++) {
        double uvs[8][2];
        int nu = 0;
        for (int c = 0; c < 3 * d->nf; c++) {
            if (d->faces[c] != v) continue;
            const double *u = d->uv + 2 * d->uv_faces[c];
            int dup = 0;
            for (int i = 0; i < nu; i++) dup |= uvs[i][0] == u[0] && uvs[i][1] == u[1];
            if (!dup) {
                assert_true(nu < 8);
                uvs[nu][0] = u[0], uvs[nu][1] = u[1], nu++;
            }
        }
        seams += nu == 2;
        assert_true(nu == 1 || nu == 2);
    }
    /* a 2x2 cube has 12 cube edges of 2 segments each: 24 seam segments */
    assert_int_equal(seams, 24);
    free(used);
    free(e);
    e3g_dense_free(d);
    e3g_body_free(b);
}

static int has_uv(const e3g_dense *d, double u, double v)
{
    for (int t = 0; t < d->nuv; t++)
        if (d->uv[2 * t] == u && d->uv[2 * t + 1] == v) return 1;
    return 0;
}

/* `loop` smooths UVs inside charts but keeps chart boundaries (seams) piecewise linear on the
 * original UV edges (FVAR_LINEAR_BOUNDARIES): every boundary UV value survives and every
 * boundary UV edge gets its exact midpoint; the chart-interior value moves. */
static void test_loop_uv_boundaries(void **state)
{
    (void)state;
    e3g_body *b = t_cube_body(2, -1, 1);
    e3g_dense *d = t_dense_build(b, E3G_OSD_LOOP, 1, 0);
    int boundary_edges = 0;
    for (int f = 0; f < b->nf; f++)
        for (int k = 0; k < 3; k++) {
            int32_t ta = b->ft[3 * f + k], tb = b->ft[3 * f + (k + 1) % 3];
            int shared = 0; /* the same UV edge, reversed, in another face: not a boundary */
            for (int g = 0; g < b->nf && !shared; g++)
                for (int c = 0; c < 3; c++)
                    shared |= b->ft[3 * g + c] == tb && b->ft[3 * g + (c + 1) % 3] == ta;
            if (shared) continue;
            boundary_edges++;
            const double *a = b->vt + 2 * ta, *c = b->vt + 2 * tb;
            assert_true(has_uv(d, a[0], a[1]));
            assert_true(has_uv(d, 0.5 * a[0] + 0.5 * c[0], 0.5 * a[1] + 0.5 * c[1]));
        }
    assert_int_equal(boundary_edges, 6 * 8); /* 6 charts of 2 x 2 cells: 8 border edges each */
    e3g_dense_free(d);
    /* inside a chart Loop's vertex rule applies: move chart 0's centre value (valence 6) by
     * delta; Loop's beta for valence 6 is 1/16, so it lands at centre + (1 - 6/16) delta */
    double c0 = b->vt[2 * 4], delta = 0.01;
    b->vt[2 * 4] += delta;
    d = t_dense_build(b, E3G_OSD_LOOP, 1, 0);
    int found = 0;
    for (int t = 0; t < d->nuv; t++)
        found += fabs(d->uv[2 * t] - (c0 + 0.625 * delta)) < 1e-12 &&
                 d->uv[2 * t + 1] == b->vt[2 * 4 + 1];
    assert_int_equal(found, 1);
    e3g_dense_free(d);
    e3g_body_free(b);
}

/* Part labels of linear midpoints: the refined one-hot is 0.5/0.5, and the tie goes to the lower
 * label; weights of midpoints are the mean of the two ends. */
static void test_linear_parts_and_weights(void **state)
{
    (void)state;
    e3g_body *b = t_cube_body(2, -1, 1);
    e3g_dense *d = t_dense_build(b, E3G_OSD_LINEAR, 1, 0);
    int32_t(*e)[2] = malloc(sizeof *e * 3 * b->nf);
    int ne = base_edges(b, e);
    for (int v = 0; v < d->nv; v++) {
        double s = 0;
        for (int j = 0; j < E3G_NJOINTS; j++) {
            assert_true(d->weights[v * E3G_NJOINTS + j] >= 0);
            s += d->weights[v * E3G_NJOINTS + j];
        }
        assert_true(fabs(s - 1) < 1e-12);
        if (v < b->nv) {
            assert_int_equal(d->parts[v], b->parts[v]);
            continue;
        }
        for (int i = 0; i < ne; i++) {
            const double *pa = b->v_template + 3 * e[i][0], *pb = b->v_template + 3 * e[i][1];
            if (d->vertices[3 * v] != 0.5 * pa[0] + 0.5 * pb[0] ||
                d->vertices[3 * v + 1] != 0.5 * pa[1] + 0.5 * pb[1] ||
                d->vertices[3 * v + 2] != 0.5 * pa[2] + 0.5 * pb[2])
                continue;
            int la = b->parts[e[i][0]], lb = b->parts[e[i][1]];
            assert_int_equal(d->parts[v], la < lb ? la : lb);
            for (int j = 0; j < E3G_NJOINTS; j++)
                assert_true(fabs(d->weights[v * E3G_NJOINTS + j] -
                                 0.5 * (b->weights[e[i][0] * E3G_NJOINTS + j] +
                                        b->weights[e[i][1] * E3G_NJOINTS + j])) < 1e-15);
        }
    }
    free(e);
    e3g_dense_free(d);
    e3g_body_free(b);
}

/* ---- commuting with subdivision ---- */

/* Shaping the base then subdividing == subdividing then shaping with the refined shapedirs. */
static void check_blendshapes(e3g_osd_scheme s, int level, int nb, int ne)
{
    e3g_body *b = t_cube_body(2, -1, 1);
    e3g_dense_opts o;
    e3g_dense_opts_default(&o);
    o.scheme = s, o.level = level, o.posedirs = 0, o.num_betas = nb, o.num_expression = ne;
    e3g_err err = {{0}};
    e3g_dense *d = NULL;
    assert_int_equal(e3g_dense_build(b, &o, &d, &err), 0);
    int kb = nb < 10 ? nb : 10, ke = ne < 10 ? ne : 10, K = kb + ke;
    assert_int_equal(d->num_betas, kb);
    assert_int_equal(d->num_expression, ke);
    e3g_pose_params p;
    e3g_pose_params_zero(&p);
    p.n_betas = kb, p.n_expression = ke;
    for (int i = 0; i < kb; i++) p.betas[i] = 2 * t_cube_urand() - 1;
    for (int i = 0; i < ke; i++) p.expression[i] = 2 * t_cube_urand() - 1;
    double *shaped = malloc(sizeof(double) * 3 * b->nv);
    e3g_body_shape(b, &p, shaped); /* the body module's own blendshape code */
    e3g_body *bs = t_cube_body(2, -1, 1);
    memcpy(bs->v_template, shaped, sizeof(double) * 3 * b->nv);
    e3g_dense *ds = t_dense_build(bs, s, level, 0);
    double worst = 0;
    for (int v = 0; v < d->nv; v++)
        for (int q = 0; q < 3; q++) {
            double x = d->vertices[3 * v + q];
            const float *dir = d->shapedirs + ((size_t)v * 3 + q) * K;
            for (int k = 0; k < kb; k++) x += dir[k] * p.betas[k];
            for (int k = 0; k < ke; k++) x += dir[kb + k] * p.expression[k];
            double diff = fabs(x - ds->vertices[3 * v + q]);
            worst = diff > worst ? diff : worst;
        }
    assert_true(worst < 1e-5);
    /* anchors too: the averaged blendshapes move anchors to the shaped centroids */
    for (int m = 0; m < d->nf; m++)
        for (int q = 0; q < 3; q++) {
            double x = d->anchor_position[3 * m + q];
            const float *dir = d->anchor_shapedirs + ((size_t)m * 3 + q) * K;
            for (int k = 0; k < kb; k++) x += dir[k] * p.betas[k];
            for (int k = 0; k < ke; k++) x += dir[kb + k] * p.expression[k];
            assert_true(fabs(x - ds->anchor_position[3 * m + q]) < 1e-5);
        }
    free(shaped);
    e3g_dense_free(d);
    e3g_dense_free(ds);
    e3g_body_free(b);
    e3g_body_free(bs);
}

static void test_blendshapes_commute(void **state)
{
    (void)state;
    check_blendshapes(E3G_OSD_LINEAR, 1, 10, 10);
    check_blendshapes(E3G_OSD_LINEAR, 2, 10, 10);
    check_blendshapes(E3G_OSD_LINEAR, 1, 3, 2);   /* a subset: the right columns are kept */
    check_blendshapes(E3G_OSD_LINEAR, 1, 50, 40); /* clamped to the model's 10 + 10 */
    check_blendshapes(E3G_OSD_LOOP, 2, 10, 10);   /* any linear scheme commutes */
}

static void rotation(double R[9])
{
    double ax[3] = {0.3, -0.5, 0.8}, l = sqrt(0.09 + 0.25 + 0.64), a = 0.7;
    for (int i = 0; i < 3; i++) ax[i] /= l;
    double c = cos(a), s = sin(a), C = 1 - c, x = ax[0], y = ax[1], z = ax[2];
    double r[9] = {c + x * x * C,     x * y * C - z * s, x * z * C + y * s,
                   y * x * C + z * s, c + y * y * C,     y * z * C - x * s,
                   z * x * C - y * s, z * y * C + x * s, c + z * z * C};
    memcpy(R, r, sizeof r);
}

static void rotate(const double R[9], const double *p, double *out)
{
    for (int i = 0; i < 3; i++)
        out[i] = R[3 * i] * p[0] + R[3 * i + 1] * p[1] + R[3 * i + 2] * p[2];
}

static void test_rotation_commutes(void **state)
{
    (void)state;
    double R[9];
    rotation(R);
    for (int s = 0; s < 2; s++)
        for (int level = 1; level <= 2; level++) {
            e3g_body *b = t_cube_body(2, -1, 1), *br = t_cube_body(2, -1, 1);
            for (int v = 0; v < b->nv; v++)
                rotate(R, b->v_template + 3 * v, br->v_template + 3 * v);
            e3g_dense *d = t_dense_build(b, (e3g_osd_scheme)s, level, 0);
            e3g_dense *dr = t_dense_build(br, (e3g_osd_scheme)s, level, 0);
            for (int v = 0; v < d->nv; v++) {
                double x[3];
                rotate(R, d->vertices + 3 * v, x);
                for (int q = 0; q < 3; q++)
                    assert_true(fabs(x[q] - dr->vertices[3 * v + q]) < 1e-12);
            }
            /* frames rotate with the body: each row is a direction */
            for (int m = 0; m < d->nf; m++)
                for (int r = 0; r < 3; r++) {
                    double x[3];
                    rotate(R, d->anchor_frame + 9 * m + 3 * r, x);
                    for (int q = 0; q < 3; q++)
                        assert_true(fabs(x[q] - dr->anchor_frame[9 * m + 3 * r + q]) < 1e-9);
                }
            e3g_dense_free(d);
            e3g_dense_free(dr);
            e3g_body_free(b);
            e3g_body_free(br);
        }
}

/* ---- weights, anchors ---- */

static void test_weights_affine(void **state)
{
    (void)state;
    e3g_body *b = t_cube_body(2, 0, 1);
    for (int s = 0; s < 2; s++)
        for (int level = 1; level <= 3; level += 2) {
            e3g_dense *d = t_dense_build(b, (e3g_osd_scheme)s, level, 0);
            for (int v = 0; v < d->nv; v++) {
                double sum = 0;
                for (int j = 0; j < E3G_NJOINTS; j++) {
                    /* Loop stencils are non-negative too: no clamping ever needed */
                    assert_true(d->weights[v * E3G_NJOINTS + j] >= 0);
                    sum += d->weights[v * E3G_NJOINTS + j];
                }
                assert_true(fabs(sum - 1) < 1e-12);
                assert_true(d->parts[v] >= 0 && d->parts[v] < 4);
            }
            for (int m = 0; m < d->nf; m++) {
                double sum = 0;
                for (int j = 0; j < E3G_NJOINTS; j++) sum += d->anchor_weights[m * E3G_NJOINTS + j];
                assert_true(fabs(sum - 1) < 1e-12);
            }
            e3g_dense_free(d);
        }
    e3g_body_free(b);
}

static void check_anchors(const e3g_dense *d)
{
    for (int m = 0; m < d->nf; m++) {
        const int32_t *f = d->faces + 3 * m, *ft = d->uv_faces + 3 * m;
        const double *p0 = d->vertices + 3 * f[0], *p1 = d->vertices + 3 * f[1],
                     *p2 = d->vertices + 3 * f[2];
        const double *t0 = d->uv + 2 * ft[0], *t1 = d->uv + 2 * ft[1], *t2 = d->uv + 2 * ft[2];
        const double *a = d->anchor_uv + 2 * m, *fr = d->anchor_frame + 9 * m;
        /* UV inside the UV triangle: barycentrics by Cramer's rule */
        double x1 = t1[0] - t0[0], y1 = t1[1] - t0[1], x2 = t2[0] - t0[0], y2 = t2[1] - t0[1];
        double px = a[0] - t0[0], py = a[1] - t0[1], det = x1 * y2 - x2 * y1;
        double l1 = (px * y2 - x2 * py) / det, l2 = (x1 * py - px * y1) / det, l0 = 1 - l1 - l2;
        assert_true(l0 >= -1e-9 && l1 >= -1e-9 && l2 >= -1e-9);
        for (int q = 0; q < 3; q++)
            assert_true(fabs(d->anchor_position[3 * m + q] - (p0[q] + p1[q] + p2[q]) / 3) < 1e-15);
        /* orthonormal rows */
        for (int r = 0; r < 3; r++)
            for (int c = 0; c < 3; c++) {
                double dot = 0;
                for (int q = 0; q < 3; q++) dot += fr[3 * r + q] * fr[3 * c + q];
                assert_true(fabs(dot - (r == c)) < 1e-12);
            }
        /* right-handed: tangent x bitangent = normal */
        const double *T = fr, *B = fr + 3, *N = fr + 6;
        double tb[3] = {T[1] * B[2] - T[2] * B[1], T[2] * B[0] - T[0] * B[2],
                        T[0] * B[1] - T[1] * B[0]};
        for (int q = 0; q < 3; q++) assert_true(fabs(tb[q] - N[q]) < 1e-12);
        /* normal = the face normal; tangent along dP/du (the direction in which u grows) */
        double e1[3], e2[3], n[3];
        for (int q = 0; q < 3; q++) e1[q] = p1[q] - p0[q], e2[q] = p2[q] - p0[q];
        n[0] = e1[1] * e2[2] - e1[2] * e2[1];
        n[1] = e1[2] * e2[0] - e1[0] * e2[2];
        n[2] = e1[0] * e2[1] - e1[1] * e2[0];
        double nl = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
        assert_true((n[0] * N[0] + n[1] * N[1] + n[2] * N[2]) / nl > 1 - 1e-12);
        double dpdu[3];
        for (int q = 0; q < 3; q++) dpdu[q] = (e1[q] * y2 - e2[q] * y1) / det;
        assert_true(dpdu[0] * T[0] + dpdu[1] * T[1] + dpdu[2] * T[2] > 0);
        /* part: majority of the three vertices (all different: lowest vertex index) */
        int la = d->parts[f[0]], lb = d->parts[f[1]], lc = d->parts[f[2]];
        int want = la == lb || la == lc ? la : lb == lc ? lb : -1;
        if (want < 0) {
            int lo = f[0] < f[1] ? (f[0] < f[2] ? 0 : 2) : (f[1] < f[2] ? 1 : 2);
            want = d->parts[f[lo]];
        }
        assert_int_equal(d->anchor_part[m], want);
        assert_int_equal(d->anchor_face[m], m);
    }
}

static void test_anchors(void **state)
{
    (void)state;
    e3g_body *b = t_cube_body(2, -1, 1);
    for (int s = 0; s < 2; s++)
        for (int level = 0; level <= 2; level++) {
            e3g_dense *d = t_dense_build(b, (e3g_osd_scheme)s, level, 1);
            check_anchors(d);
            /* triangle-averaged posedirs: the mean of the three (f4) vertex rows */
            for (int m = 0; m < d->nf; m += 7)
                for (int q = 0; q < 3 * E3G_NPOSE_FEAT; q += 13) {
                    const int32_t *f = d->faces + 3 * m;
                    double want = 0;
                    for (int c = 0; c < 3; c++) want += d->posedirs[(size_t)f[c] * 1458 + q] / 3.0;
                    assert_true(fabs(d->anchor_posedirs[(size_t)m * 1458 + q] - want) < 1e-7);
                }
            e3g_dense_free(d);
        }
    e3g_body_free(b);
}

/* Loop rounds a sphere-like mesh: the spread of radii (relative to their mean) is smaller than
 * the linear split's, which keeps every original facet flat. */
static double radius_spread(const e3g_dense *d)
{
    double mean = 0, var = 0;
    for (int v = 0; v < d->nv; v++) {
        const double *p = d->vertices + 3 * v;
        mean += sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
    }
    mean /= d->nv;
    for (int v = 0; v < d->nv; v++) {
        const double *p = d->vertices + 3 * v;
        double r = sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]) / mean - 1;
        var += r * r;
    }
    return sqrt(var / d->nv);
}

static void test_loop_smoother(void **state)
{
    (void)state;
    e3g_body *b = t_cube_body(2, -1, 1);
    for (int level = 1; level <= 2; level++) {
        e3g_dense *dl = t_dense_build(b, E3G_OSD_LINEAR, level, 0), *dp = t_dense_build(b, E3G_OSD_LOOP, level, 0);
        double sl = radius_spread(dl), sp = radius_spread(dp);
        assert_true(sp < 0.5 * sl);
        e3g_dense_free(dl);
        e3g_dense_free(dp);
    }
    e3g_body_free(b);
}

/* ---- determinism, files ---- */

static void test_thread_count_independent(void **state)
{
    (void)state;
    e3g_body *b = t_cube_body(3, -1, 1);
    e3g_threads_set(1);
    e3g_dense *d1 = t_dense_build(b, E3G_OSD_LOOP, 2, 1);
    e3g_threads_set(3);
    e3g_dense *d3 = t_dense_build(b, E3G_OSD_LOOP, 2, 1);
    e3g_threads_set(0);
    size_t N = (size_t)d1->nv, M = (size_t)d1->nf;
    assert_memory_equal(d1->vertices, d3->vertices, N * 3 * sizeof(double));
    assert_memory_equal(d1->posedirs, d3->posedirs, N * 1458 * sizeof(float));
    assert_memory_equal(d1->anchor_posedirs, d3->anchor_posedirs, M * 1458 * sizeof(float));
    assert_memory_equal(d1->anchor_frame, d3->anchor_frame, M * 9 * sizeof(double));
    assert_memory_equal(d1->anchor_weights, d3->anchor_weights, M * 55 * sizeof(double));
    e3g_dense_free(d1);
    e3g_dense_free(d3);
    e3g_body_free(b);
}

static void test_npz_roundtrip(void **state)
{
    (void)state;
    e3g_body *b = t_cube_body(2, -1, 1);
    e3g_dense *d = t_dense_build(b, E3G_OSD_LOOP, 1, 1), *l = NULL;
    char path[128];
    snprintf(path, sizeof path, "%s/dense.npz", t_subdiv_dir);
    e3g_err err = {{0}};
    assert_int_equal(e3g_dense_save(d, path, &err), 0);
    assert_int_equal(e3g_dense_load(path, &l, &err), 0);
    assert_int_equal(l->nv, d->nv);
    assert_int_equal(l->nf, d->nf);
    assert_int_equal(l->nuv, d->nuv);
    assert_int_equal(l->level, 1);
    assert_int_equal(l->scheme, E3G_OSD_LOOP);
    assert_int_equal(l->num_betas + l->num_expression, 20);
    size_t N = (size_t)d->nv, M = (size_t)d->nf;
    assert_memory_equal(l->vertices, d->vertices, N * 3 * sizeof(double));
    assert_memory_equal(l->uv_faces, d->uv_faces, M * 3 * sizeof(int32_t));
    assert_memory_equal(l->shapedirs, d->shapedirs, N * 3 * 20 * sizeof(float));
    assert_memory_equal(l->posedirs, d->posedirs, N * 1458 * sizeof(float));
    assert_memory_equal(l->anchor_frame, d->anchor_frame, M * 9 * sizeof(double));
    assert_memory_equal(l->anchor_posedirs, d->anchor_posedirs, M * 1458 * sizeof(float));
    assert_memory_equal(l->joints_template, d->joints_template, sizeof d->joints_template);
    /* joints_template = J_regressor . v_template (here one vertex per joint) */
    for (int j = 0; j < E3G_NJOINTS; j++)
        for (int q = 0; q < 3; q++)
            assert_true(l->joints_template[3 * j + q] == b->v_template[3 * ((j * 7) % b->nv) + q]);
    e3g_dense_free(l);
    /* a broken file: faces pointing past the vertices */
    e3g_npz *z = NULL;
    assert_int_equal(e3g_dense_to_npz(d, &z, &err), 0);
    int32_t *f = e3g_malloc(sizeof(int32_t) * 3 * M);
    memcpy(f, d->faces, sizeof(int32_t) * 3 * M);
    f[5] = d->nv;
    e3g_npz_add_i32(z, "faces", f, 2, (int64_t[]){(int64_t)M, 3});
    assert_int_equal(e3g_dense_from_npz(z, &l, &err), -1);
    assert_non_null(strstr(err.msg, "'faces'"));
    assert_null(l);
    free(f);
    e3g_npz_free(z);
    e3g_dense_free(d);
    e3g_body_free(b);
}

/* The project's synthetic body: level 1 linear (no posedirs: they are zero and large). */
static void test_synthetic_body(void **state)
{
    (void)state;
    e3g_synth_opts so;
    e3g_synth_opts_default(&so);
    e3g_body *b = NULL;
    e3g_err err = {{0}};
    assert_int_equal(e3g_synth_body_build(&so, &b, &err), 0);
    e3g_dense *d = t_dense_build(b, E3G_OSD_LINEAR, 1, 0);
    assert_int_equal(d->nf, 4 * b->nf);
    for (int v = 0; v < b->nv; v++)
        for (int q = 0; q < 3; q++) assert_true(d->vertices[3 * v + q] == b->v_template[3 * v + q]);
    /* Far orders child faces by parent: base face f splits into dense faces 4f..4f+3, whose
     * three new vertices are exactly the midpoints of f's three edges */
    for (int f = 0; f < b->nf; f++) {
        int mids[3], nm = 0;
        for (int c = 0; c < 12; c++) {
            int v = d->faces[12 * f + c], dup = 0;
            if (v < b->nv) continue;
            for (int i = 0; i < nm; i++) dup |= mids[i] == v;
            if (!dup) {
                assert_true(nm < 3);
                mids[nm++] = v;
            }
        }
        assert_int_equal(nm, 3);
        int covered = 0;
        for (int k = 0; k < 3; k++) {
            const double *pa = b->v_template + 3 * b->faces[3 * f + k],
                         *pb = b->v_template + 3 * b->faces[3 * f + (k + 1) % 3];
            for (int i = 0; i < 3; i++) {
                const double *p = d->vertices + 3 * mids[i];
                covered += p[0] == 0.5 * pa[0] + 0.5 * pb[0] && p[1] == 0.5 * pa[1] + 0.5 * pb[1] &&
                           p[2] == 0.5 * pa[2] + 0.5 * pb[2];
            }
        }
        assert_int_equal(covered, 3);
    }
    for (int t = 0; t < 2 * d->nuv; t++) assert_true(d->uv[t] >= 0 && d->uv[t] <= 1);
    check_anchors(d);
    int counts[4] = {0};
    for (int m = 0; m < d->nf; m++) counts[d->anchor_part[m]]++;
    for (int p = 0; p < 4; p++) assert_true(counts[p] > 0); /* body, face and both hands */
    e3g_dense_free(d);
    e3g_body_free(b);
}

int main(void)
{
    e3g_log_set_level(E3G_LOG_WARN);
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_linear_exact_midpoints),
        cmocka_unit_test(test_loop_uv_boundaries),
        cmocka_unit_test(test_linear_parts_and_weights),
        cmocka_unit_test(test_blendshapes_commute),
        cmocka_unit_test(test_rotation_commutes),
        cmocka_unit_test(test_weights_affine),
        cmocka_unit_test(test_anchors),
        cmocka_unit_test(test_loop_smoother),
        cmocka_unit_test(test_thread_count_independent),
        cmocka_unit_test(test_npz_roundtrip),
        cmocka_unit_test(test_synthetic_body),
    };
    return cmocka_run_group_tests(tests, t_subdiv_setup, t_subdiv_teardown);
}

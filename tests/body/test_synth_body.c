/* test_synth_body.c — the synthetic body against properties checked independently of how it was
 * built: mesh validity (closed, consistently oriented, manifold, no degenerate or duplicate faces,
 * outward normals by signed volume per connected part), a UV atlas whose triangles stay in
 * [0,1]^2 and never overlap (brute force on a grid), skinning weights and regressor rows,
 * regressed joints at the laid-out skeleton, parents, part labels, what each shape and expression
 * component claims to change, the hand basis, LBS sanity and bit-identical rebuilds. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "body.h"
#include "synth_body.h"
#include "synth_skeleton.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static e3g_body *g_b;
static e3g_synth_skel g_sk;

static int setup(void **state)
{
    (void)state;
    e3g_synth_opts o;
    e3g_err err;
    e3g_synth_opts_default(&o);
    if (e3g_synth_body_build(&o, &g_b, &err) < 0) {
        fprintf(stderr, "build failed: %s\n", err.msg);
        return -1;
    }
    e3g_synth_skeleton(o.height, &g_sk);
    return 0;
}

static int teardown(void **state)
{
    (void)state;
    e3g_body_free(g_b);
    return 0;
}

static const double *V(int v)
{
    return &g_b->v_template[3 * v];
}

static void sub3(const double *a, const double *b, double *d)
{
    d[0] = a[0] - b[0], d[1] = a[1] - b[1], d[2] = a[2] - b[2];
}

static double dist3(const double *a, const double *b)
{
    double d[3];
    sub3(a, b, d);
    return sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
}

static double tri_area(const double *a, const double *b, const double *c)
{
    double e1[3], e2[3];
    sub3(b, a, e1);
    sub3(c, a, e2);
    double n0 = e1[1] * e2[2] - e1[2] * e2[1], n1 = e1[2] * e2[0] - e1[0] * e2[2];
    double n2 = e1[0] * e2[1] - e1[1] * e2[0];
    return 0.5 * sqrt(n0 * n0 + n1 * n1 + n2 * n2);
}

/* ---------------------------------------------------------------- mesh */

static void test_counts_and_indices(void **state)
{
    (void)state;
    assert_in_range(g_b->nv, 8000, 12000);
    assert_true(g_b->nf > g_b->nv);
    assert_true(g_b->nvt >= g_b->nv);
    for (int t = 0; t < g_b->nf; t++) {
        const int32_t *f = &g_b->faces[3 * t], *ft = &g_b->ft[3 * t];
        for (int k = 0; k < 3; k++) {
            assert_in_range(f[k], 0, g_b->nv - 1);
            assert_in_range(ft[k], 0, g_b->nvt - 1);
        }
        assert_true(f[0] != f[1] && f[1] != f[2] && f[0] != f[2]);
        assert_true(tri_area(V(f[0]), V(f[1]), V(f[2])) > 1e-9);
    }
    for (int i = 0; i < g_b->nv * 3; i++)
        assert_true(isfinite(g_b->v_template[i]));
}

static int cmp3(const void *pa, const void *pb)
{
    const int64_t *a = pa, *b = pb;
    for (int k = 0; k < 3; k++)
        if (a[k] != b[k])
            return a[k] < b[k] ? -1 : 1;
    return 0;
}

/* Every directed edge at most once (consistent orientation, at most 2 faces per edge) and its
 * reverse exactly once (closed); no face repeated as a vertex set. */
static void test_manifold_closed(void **state)
{
    (void)state;
    int nf = g_b->nf;
    int64_t *e = malloc((size_t)nf * 3 * 3 * sizeof(int64_t));
    for (int t = 0; t < nf; t++)
        for (int k = 0; k < 3; k++) {
            int64_t *r = &e[(3 * t + k) * 3];
            r[0] = g_b->faces[3 * t + k];
            r[1] = g_b->faces[3 * t + (k + 1) % 3];
            r[2] = 0;
        }
    qsort(e, (size_t)nf * 3, 3 * sizeof(int64_t), cmp3);
    for (int i = 1; i < nf * 3; i++)
        assert_false(e[3 * i] == e[3 * i - 3] && e[3 * i + 1] == e[3 * i - 2]);
    for (int i = 0; i < nf * 3; i++) {
        int64_t key[3] = {e[3 * i + 1], e[3 * i], 0};
        assert_non_null(bsearch(key, e, (size_t)nf * 3, 3 * sizeof(int64_t), cmp3));
    }
    int64_t *fs = malloc((size_t)nf * 3 * sizeof(int64_t));
    for (int t = 0; t < nf; t++) {
        int64_t a = g_b->faces[3 * t], b = g_b->faces[3 * t + 1], c = g_b->faces[3 * t + 2], x;
        if (a > b) x = a, a = b, b = x;
        if (b > c) x = b, b = c, c = x;
        if (a > b) x = a, a = b, b = x;
        fs[3 * t] = a, fs[3 * t + 1] = b, fs[3 * t + 2] = c;
    }
    qsort(fs, (size_t)nf, 3 * sizeof(int64_t), cmp3);
    for (int t = 1; t < nf; t++)
        assert_int_not_equal(cmp3(&fs[3 * t], &fs[3 * t - 3]), 0);
    free(fs);
    free(e);
}

static int find(int *p, int a)
{
    while (p[a] != a)
        a = p[a] = p[p[a]];
    return a;
}

/* Each connected part encloses positive signed volume (outward, counter-clockwise faces), and
 * more than half of each part's faces point away from the part's centroid. */
static void test_orientation_outward(void **state)
{
    (void)state;
    int nv = g_b->nv, nf = g_b->nf;
    int *p = malloc((size_t)nv * sizeof(int));
    for (int v = 0; v < nv; v++)
        p[v] = v;
    for (int t = 0; t < nf; t++)
        for (int k = 1; k < 3; k++)
            p[find(p, g_b->faces[3 * t])] = find(p, g_b->faces[3 * t + k]);
    double *vol = calloc((size_t)nv, sizeof(double)), *cen = calloc((size_t)nv * 4, sizeof(double));
    int *out = calloc((size_t)nv * 2, sizeof(int)), ncomp = 0;
    for (int v = 0; v < nv; v++) {
        double *c = &cen[4 * find(p, v)];
        c[0] += V(v)[0], c[1] += V(v)[1], c[2] += V(v)[2], c[3] += 1.0;
    }
    for (int t = 0; t < nf; t++) {
        const double *a = V(g_b->faces[3 * t]), *b = V(g_b->faces[3 * t + 1]);
        const double *c = V(g_b->faces[3 * t + 2]);
        int r = find(p, g_b->faces[3 * t]);
        vol[r] += (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) +
                   a[2] * (b[0] * c[1] - b[1] * c[0])) / 6.0;
        double e1[3], e2[3], n[3], d = 0.0;
        sub3(b, a, e1);
        sub3(c, a, e2);
        n[0] = e1[1] * e2[2] - e1[2] * e2[1];
        n[1] = e1[2] * e2[0] - e1[0] * e2[2];
        n[2] = e1[0] * e2[1] - e1[1] * e2[0];
        for (int k = 0; k < 3; k++)
            d += n[k] * ((a[k] + b[k] + c[k]) / 3.0 - cen[4 * r + k] / cen[4 * r + 3]);
        out[2 * r] += d > 0.0;
        out[2 * r + 1]++;
    }
    for (int v = 0; v < nv; v++)
        if (find(p, v) == v) {
            ncomp++;
            assert_true(vol[v] > 1e-7);
            assert_true(out[2 * v] > 0.9 * out[2 * v + 1]);
        }
    assert_in_range(ncomp, 15, 40); /* torso, neck, head, arms, legs, feet, palms, fingers */
    free(vol);
    free(cen);
    free(out);
    free(p);
}

/* ---------------------------------------------------------------- UV atlas */

/* Interiors of two triangles intersect: no edge normal of either separates them (SAT). */
static int tris_overlap(const double *A[3], const double *B[3], double eps)
{
    const double **T[2] = {A, B};
    for (int w = 0; w < 2; w++)
        for (int k = 0; k < 3; k++) {
            const double *p = T[w][k], *q = T[w][(k + 1) % 3];
            double n[2] = {q[1] - p[1], p[0] - q[0]};
            double lo[2] = {INFINITY, INFINITY}, hi[2] = {-INFINITY, -INFINITY};
            for (int s = 0; s < 2; s++)
                for (int i = 0; i < 3; i++) {
                    double d = n[0] * T[s][i][0] + n[1] * T[s][i][1];
                    lo[s] = fmin(lo[s], d), hi[s] = fmax(hi[s], d);
                }
            double scale = sqrt(n[0] * n[0] + n[1] * n[1]);
            if (hi[0] <= lo[1] + eps * scale || hi[1] <= lo[0] + eps * scale)
                return 0;
        }
    return 1;
}

static const double *uv(int t, int k)
{
    return &g_b->vt[2 * g_b->ft[3 * t + k]];
}

/* Grid cells [x0, x1] x [y0, y1] covered by UV triangle t's bounding box. */
static void uv_cells(int t, int G, int c[4])
{
    const double *a = uv(t, 0), *b = uv(t, 1), *d = uv(t, 2);
    c[0] = (int)(fmin(a[0], fmin(b[0], d[0])) * G);
    c[1] = (int)(fmin(a[1], fmin(b[1], d[1])) * G);
    c[2] = (int)(fmax(a[0], fmax(b[0], d[0])) * G);
    c[3] = (int)(fmax(a[1], fmax(b[1], d[1])) * G);
    for (int k = 0; k < 4; k++)
        c[k] = c[k] >= G ? G - 1 : c[k];
}

static void test_uv_atlas(void **state)
{
    (void)state;
    for (int i = 0; i < g_b->nvt * 2; i++)
        assert_true(g_b->vt[i] >= 0.0 && g_b->vt[i] <= 1.0);
    enum { G = 96 };
    int nf = g_b->nf, c[4];
    int *start = calloc(G * G + 1, sizeof(int)), *cursor = malloc(G * G * sizeof(int));
    for (int t = 0; t < nf; t++) {
        const double *a = uv(t, 0), *b = uv(t, 1), *d = uv(t, 2);
        /* counter-clockwise and non-degenerate */
        assert_true((b[0] - a[0]) * (d[1] - a[1]) - (b[1] - a[1]) * (d[0] - a[0]) > 1e-14);
        uv_cells(t, G, c);
        for (int y = c[1]; y <= c[3]; y++)
            for (int x = c[0]; x <= c[2]; x++)
                start[y * G + x + 1]++;
    }
    for (int i = 0; i < G * G; i++)
        start[i + 1] += start[i];
    memcpy(cursor, start, G * G * sizeof(int));
    int *cells = malloc((size_t)start[G * G] * sizeof(int));
    for (int t = 0; t < nf; t++) {
        uv_cells(t, G, c);
        for (int y = c[1]; y <= c[3]; y++)
            for (int x = c[0]; x <= c[2]; x++)
                cells[cursor[y * G + x]++] = t;
    }
    long pairs = 0;
    for (int i = 0; i < G * G; i++)
        for (int x = start[i]; x < start[i + 1]; x++)
            for (int y = x + 1; y < start[i + 1]; y++) {
                const double *A[3], *B[3];
                for (int k = 0; k < 3; k++) {
                    A[k] = uv(cells[x], k);
                    B[k] = uv(cells[y], k);
                }
                pairs++;
                if (tris_overlap(A, B, 1e-12)) {
                    fprintf(stderr, "UV triangles %d and %d overlap\n", cells[x], cells[y]);
                    fail();
                }
            }
    assert_true(pairs > 1000);
    free(start);
    free(cursor);
    free(cells);
}

/* A seam: some vertex has more than one UV entry; and the face chart is a real share. */
static void test_uv_seams_and_face_share(void **state)
{
    (void)state;
    int *first = malloc((size_t)g_b->nv * sizeof(int));
    for (int v = 0; v < g_b->nv; v++)
        first[v] = -1;
    int seams = 0;
    double face_area = 0.0, total = 0.0;
    for (int t = 0; t < g_b->nf; t++) {
        for (int k = 0; k < 3; k++) {
            int v = g_b->faces[3 * t + k], u = g_b->ft[3 * t + k];
            if (first[v] < 0)
                first[v] = u;
            else if (first[v] != u)
                seams++;
        }
        const double *a = &g_b->vt[2 * g_b->ft[3 * t]], *b = &g_b->vt[2 * g_b->ft[3 * t + 1]];
        const double *c = &g_b->vt[2 * g_b->ft[3 * t + 2]];
        double area = 0.5 * ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]));
        total += area;
        int face = 1;
        for (int k = 0; k < 3; k++)
            face &= g_b->parts[g_b->faces[3 * t + k]] == E3G_PART_FACE;
        face_area += face ? area : 0.0;
    }
    assert_true(seams > 100);
    assert_true(total > 0.4 && total < 1.0);
    assert_true(face_area / total > 0.05);
    free(first);
}

/* ---------------------------------------------------------------- rig */

static void test_weights(void **state)
{
    (void)state;
    int chin = -1;
    for (int v = 0; v < g_b->nv; v++) {
        const double *w = &g_b->weights[(size_t)v * E3G_NJOINTS];
        double sum = 0.0, hand = 0.0, head = 0.0;
        for (int j = 0; j < E3G_NJOINTS; j++) {
            assert_true(w[j] >= 0.0);
            sum += w[j];
        }
        assert_true(fabs(sum - 1.0) < 1e-9);
        int p = g_b->parts[v];
        if (p == E3G_PART_LHAND || p == E3G_PART_RHAND) {
            int wrist = p == E3G_PART_LHAND ? 20 : 21, j0 = p == E3G_PART_LHAND ? 25 : 40;
            hand = w[wrist];
            for (int j = j0; j < j0 + 15; j++)
                hand += w[j];
            assert_true(hand > 0.99);
        }
        if (p == E3G_PART_FACE) {
            head = w[12] + w[15] + w[22];
            assert_true(head > 0.99);
            if (fabs(V(v)[0]) < 0.005 && (chin < 0 || V(v)[1] < V(chin)[1]) &&
                V(v)[2] > g_sk.head_c[2] + 0.06)
                chin = v;
        }
    }
    assert_true(chin >= 0);
    assert_true(g_b->weights[(size_t)chin * E3G_NJOINTS + 22] > 0.5);
    /* Fingertips follow the last finger joint. */
    for (int side = 0; side < 2; side++)
        for (int f = 0; f < 5; f++) {
            int j3 = e3g_synth_finger_joint(side, f, 2), best = -1;
            for (int v = 0; v < g_b->nv; v++)
                if (best < 0 || dist3(V(v), g_sk.tip[j3]) < dist3(V(best), g_sk.tip[j3]))
                    best = v;
            assert_true(g_b->weights[(size_t)best * E3G_NJOINTS + j3] > 0.8);
        }
}

static void test_regressor(void **state)
{
    (void)state;
    double J[E3G_NJOINTS * 3];
    e3g_body_regress_joints(g_b, g_b->v_template, J);
    for (int j = 0; j < E3G_NJOINTS; j++) {
        const double *r = &g_b->J_regressor[(size_t)j * g_b->nv];
        double sum = 0.0;
        for (int v = 0; v < g_b->nv; v++) {
            assert_true(r[v] >= 0.0);
            sum += r[v];
        }
        assert_true(fabs(sum - 1.0) < 1e-9);
        double d = dist3(&J[3 * j], g_sk.J[j]);
        if (d > 0.015)
            fprintf(stderr, "joint %d (%s) regressed %.4f m from the layout\n", j,
                    e3g_joint_names[j], d);
        assert_true(d < 0.015);
    }
}

static void test_skeleton_layout(void **state)
{
    (void)state;
    static const int32_t parents[E3G_NJOINTS] = {
        -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19,
        15, 15, 15, 20, 25, 26, 20, 28, 29, 20, 31, 32, 20, 34, 35, 20, 37, 38, 21, 40, 41,
        21, 43, 44, 21, 46, 47, 21, 49, 50, 21, 52, 53};
    for (int j = 0; j < E3G_NJOINTS; j++) {
        assert_int_equal(g_b->parents[j], parents[j]);
        assert_int_equal(g_b->parents[j], e3g_smplx_parents[j]);
    }
    /* Pelvis at the origin, feet on the floor about 0.53 H below it, T-pose arms along x. */
    assert_true(dist3(g_sk.J[0], (double[3]){0, 0, 0}) < 1e-9);
    double miny = INFINITY, maxy = -INFINITY;
    for (int v = 0; v < g_b->nv; v++) {
        miny = fmin(miny, V(v)[1]);
        maxy = fmax(maxy, V(v)[1]);
    }
    assert_true(fabs(maxy - miny - 1.70) < 0.03);
    assert_true(fabs(g_sk.J[20][1] - g_sk.J[16][1]) < 1e-9 && g_sk.J[20][0] > g_sk.J[18][0]);
    assert_true(g_sk.J[21][0] < g_sk.J[19][0] && g_sk.J[19][0] < g_sk.J[17][0]);
    /* Thumb tip forward of its base (+z); each finger three joints outward. */
    assert_true(g_sk.tip[39][2] > g_sk.J[37][2] + 0.03);
    for (int f = 0; f < 4; f++)
        assert_true(g_sk.J[25 + 3 * f + 2][0] > g_sk.J[25 + 3 * f + 1][0] &&
                    g_sk.J[25 + 3 * f + 1][0] > g_sk.J[25 + 3 * f][0]);
    /* Segment lengths from Drillis & Contini. */
    assert_true(fabs(dist3(g_sk.J[16], g_sk.J[18]) - 0.186 * 1.70) < 1e-9);
    assert_true(fabs(dist3(g_sk.J[18], g_sk.J[20]) - 0.146 * 1.70) < 1e-9);
    assert_true(fabs(g_sk.J[1][1] - g_sk.J[4][1] - 0.245 * 1.70) < 1e-9);
}

static void test_part_labels(void **state)
{
    (void)state;
    int n[4] = {0};
    for (int v = 0; v < g_b->nv; v++) {
        const double *p = V(v);
        int part = g_b->parts[v];
        assert_in_range(part, 0, 3);
        n[part]++;
        if (part == E3G_PART_LHAND)
            assert_true(p[0] > g_sk.J[E3G_J_LSHOULDER][0]);
        if (part == E3G_PART_RHAND)
            assert_true(p[0] < g_sk.J[E3G_J_RSHOULDER][0]);
        if (part == E3G_PART_FACE) {
            assert_true(p[1] > g_sk.J[E3G_J_NECK][1] && p[1] < g_sk.tip[E3G_J_HEAD][1] + 0.01);
            assert_true(p[2] >= g_sk.head_c[2]);
        }
        if (part == E3G_PART_BODY) /* beyond the wrists there are only hands */
            assert_true(fabs(p[0]) < g_sk.J[E3G_J_LWRIST][0] + 0.05);
    }
    for (int k = 0; k < 4; k++)
        assert_true(n[k] > 200);
    assert_int_equal(n[E3G_PART_LHAND], n[E3G_PART_RHAND]);
}

/* ---------------------------------------------------------------- blendshapes */

static void shaped(const double *coef, int col0, int ncoef, double *out)
{
    e3g_pose_params p;
    e3g_pose_params_zero(&p);
    p.n_betas = 10;
    p.n_expression = 10;
    for (int k = 0; k < ncoef; k++) {
        if (col0 + k < 10)
            p.betas[col0 + k] = coef[k];
        else
            p.expression[col0 + k - 10] = coef[k];
    }
    e3g_body_shape(g_b, &p, out);
}

/* Mean distance from the vertical axis of torso vertices within 1 cm of waist height. */
static double waist_radius(const double *v)
{
    double y = e3g_synth_skel_y(&g_sk, 0.62), sum = 0.0;
    int n = 0;
    for (int i = 0; i < g_b->nv; i++)
        if (fabs(v[3 * i + 1] - y) < 0.01 && fabs(v[3 * i]) < 0.2 && fabs(v[3 * i + 2]) < 0.2 &&
            g_b->parts[i] == E3G_PART_BODY) {
            sum += hypot(v[3 * i], v[3 * i + 2]);
            n++;
        }
    return n ? sum / n : 0.0;
}

static double extent(const double *v, int axis, double ylo, double yhi, int maxmode)
{
    double m = maxmode ? -INFINITY : INFINITY;
    for (int i = 0; i < g_b->nv; i++) {
        double y = v[3 * i + 1];
        if (y < ylo || y > yhi || fabs(v[3 * i]) > 0.2)
            continue;
        m = maxmode ? fmax(m, v[3 * i + axis]) : fmin(m, v[3 * i + axis]);
    }
    return m;
}

/* Measure of what component k claims to change, on vertices v and their regressed joints J. */
static double measure(int k, const double *v, const double *J)
{
    double miny = INFINITY, maxy = -INFINITY;
    switch (k) {
    case 0:
        for (int i = 0; i < g_b->nv; i++)
            miny = fmin(miny, v[3 * i + 1]), maxy = fmax(maxy, v[3 * i + 1]);
        return maxy - miny;
    case 1: return waist_radius(v);
    case 2: return dist3(&J[3 * 16], &J[3 * 17]);
    case 3: return dist3(&J[3 * 1], &J[3 * 2]);
    case 4: return dist3(&J[3 * 16], &J[3 * 20]);
    case 5: return dist3(&J[3 * 1], &J[3 * 7]);
    case 6: return dist3(&J[3 * 0], &J[3 * 12]);
    case 7: return extent(v, 1, J[3 * 15 + 1], 9.0, 1) - J[3 * 15 + 1];
    case 8: return extent(v, 2, e3g_synth_skel_y(&g_sk, 0.70), e3g_synth_skel_y(&g_sk, 0.75), 1);
    case 9: return extent(v, 2, e3g_synth_skel_y(&g_sk, 0.58), e3g_synth_skel_y(&g_sk, 0.62), 1);
    }
    return 0.0;
}

static void test_shape_components(void **state)
{
    (void)state;
    static const double min_change[10] = {0.05, 0.005, 0.01, 0.01, 0.015, 0.02, 0.015, 0.003,
                                          0.008, 0.01};
    size_t n = (size_t)g_b->nv * 3;
    double *v0 = malloc(n * sizeof(double)), *v1 = malloc(n * sizeof(double));
    double J0[165], J1[165], zero = 0.0;
    shaped(&zero, 0, 1, v0);
    e3g_body_regress_joints(g_b, v0, J0);
    for (int k = 0; k < 10; k++) {
        double one = 1.0;
        shaped(&one, k, 1, v1);
        e3g_body_regress_joints(g_b, v1, J1);
        double before = measure(k, v0, J0), after = measure(k, v1, J1);
        if (!(after - before > min_change[k]))
            fprintf(stderr, "shape %d: %.4f -> %.4f\n", k, before, after);
        assert_true(after - before > min_change[k]);
        /* a few centimetres, not metres */
        double maxd = 0.0;
        for (size_t i = 0; i < n; i++)
            maxd = fmax(maxd, fabs(v1[i] - v0[i]));
        assert_true(maxd > 0.002 && maxd < 0.08);
    }
    free(v0);
    free(v1);
}

static void test_expression_components(void **state)
{
    (void)state;
    int nv = g_b->nv, cols = g_b->n_shapedirs;
    assert_int_equal(cols, 20);
    assert_int_equal(g_b->shape_space, 10);
    double neck_y = g_sk.J[E3G_J_NECK][1];
    for (int k = 10; k < 20; k++) {
        double maxd = 0.0;
        for (int v = 0; v < nv; v++) {
            double d = 0.0;
            for (int c = 0; c < 3; c++)
                d = fmax(d, fabs(g_b->shapedirs[((size_t)v * 3 + c) * cols + k]));
            if (V(v)[1] < neck_y || fabs(V(v)[0]) > 0.12)
                assert_true(d == 0.0);
            if (d > 0.0) /* only the front of the head moves */
                assert_true(V(v)[2] > g_sk.head_c[2] - 0.05);
            maxd = fmax(maxd, d);
        }
        assert_true(maxd > 0.002 && maxd < 0.03);
    }
    /* Jaw open: the lowest front vertex of the chin goes down; the nose does not move. */
    int chin = -1, nose = -1;
    for (int v = 0; v < nv; v++) {
        if (g_b->parts[v] != E3G_PART_FACE || fabs(V(v)[0]) > 0.005)
            continue;
        if (V(v)[2] > g_sk.head_c[2] + 0.06 && (chin < 0 || V(v)[1] < V(chin)[1]))
            chin = v;
        if (nose < 0 || V(v)[2] > V(nose)[2])
            nose = v;
    }
    assert_true(g_b->shapedirs[((size_t)chin * 3 + 1) * cols + 10] < -0.005);
    for (int c = 0; c < 3; c++)
        assert_true(fabs(g_b->shapedirs[((size_t)nose * 3 + c) * cols + 10]) < 1e-6);
    /* Smile lifts the mouth corners: some vertex near a corner moves up by > 2 mm. */
    double up = 0.0;
    for (int v = 0; v < nv; v++)
        up = fmax(up, g_b->shapedirs[((size_t)v * 3 + 1) * cols + 11]);
    assert_true(up > 0.002);
}

static void test_hands(void **state)
{
    (void)state;
    const double *C[2] = {g_b->hands_components_l, g_b->hands_components_r};
    for (int h = 0; h < 2; h++)
        for (int a = 0; a < 45; a++)
            for (int b = 0; b < 45; b++) {
                double d = 0.0;
                for (int k = 0; k < 45; k++)
                    d += C[h][45 * a + k] * C[h][45 * b + k];
                assert_true(fabs(d - (a == b)) < 1e-12);
            }
    double curl = 0.0;
    for (int k = 0; k < 45; k++) {
        assert_true(fabs(g_b->hands_mean_l[k]) < 0.5);
        double mirror = (k % 3 == 0) ? g_b->hands_mean_l[k] : -g_b->hands_mean_l[k];
        assert_true(fabs(g_b->hands_mean_r[k] - mirror) < 1e-15);
        curl += fabs(g_b->hands_mean_l[k]);
    }
    assert_true(curl > 0.5);
}

/* ---------------------------------------------------------------- LBS and determinism */

static void test_lbs_elbow(void **state)
{
    (void)state;
    size_t n = (size_t)g_b->nv * 3;
    double *v0 = malloc(n * sizeof(double)), *v1 = malloc(n * sizeof(double));
    e3g_pose_params p;
    e3g_err err;
    e3g_pose_params_zero(&p);
    p.flat_hand_mean = 1;
    assert_int_equal(e3g_body_lbs(g_b, &p, v0, NULL, NULL, &err), 0);
    for (size_t i = 0; i < n; i++)
        assert_true(fabs(v0[i] - g_b->v_template[i]) < 1e-12);
    p.body_pose[3 * (E3G_J_LELBOW - 1) + 1] = -M_PI / 2; /* bend the left elbow forward */
    assert_int_equal(e3g_body_lbs(g_b, &p, v1, NULL, NULL, &err), 0);
    for (int v = 0; v < g_b->nv; v++) {
        double d = dist3(&v0[3 * v], &v1[3 * v]);
        if (g_b->parts[v] == E3G_PART_LHAND) /* the hand swings forward by about the forearm */
            assert_true(v1[3 * v + 2] - v0[3 * v + 2] > 0.15);
        else if (g_b->parts[v] != E3G_PART_BODY || V(v)[0] < g_sk.J[E3G_J_LSHOULDER][0])
            assert_true(d < 1e-9); /* head, right hand, torso, legs stay */
    }
    free(v0);
    free(v1);
}

static void test_deterministic(void **state)
{
    (void)state;
    e3g_synth_opts o;
    e3g_err err;
    e3g_body *b;
    e3g_synth_opts_default(&o);
    assert_int_equal(e3g_synth_body_build(&o, &b, &err), 0);
    size_t nv = (size_t)b->nv;
    assert_int_equal(b->nv, g_b->nv);
    assert_int_equal(b->nf, g_b->nf);
    assert_int_equal(b->nvt, g_b->nvt);
    assert_memory_equal(b->v_template, g_b->v_template, nv * 3 * sizeof(double));
    assert_memory_equal(b->faces, g_b->faces, (size_t)b->nf * 3 * sizeof(int32_t));
    assert_memory_equal(b->ft, g_b->ft, (size_t)b->nf * 3 * sizeof(int32_t));
    assert_memory_equal(b->vt, g_b->vt, (size_t)b->nvt * 2 * sizeof(double));
    assert_memory_equal(b->shapedirs, g_b->shapedirs, nv * 3 * 20 * sizeof(double));
    assert_memory_equal(b->weights, g_b->weights, nv * 55 * sizeof(double));
    assert_memory_equal(b->J_regressor, g_b->J_regressor, nv * 55 * sizeof(double));
    assert_memory_equal(b->parts, g_b->parts, nv * sizeof(int32_t));
    assert_memory_equal(b->hands_components_l, g_b->hands_components_l,
                        sizeof b->hands_components_l);
    assert_memory_equal(b->hands_mean_r, g_b->hands_mean_r, sizeof b->hands_mean_r);
    for (size_t i = 0; i < nv * 3 * E3G_NPOSE_FEAT; i++)
        assert_true(b->posedirs[i] == 0.0);
    e3g_body_free(b);
    /* A taller body is the same mesh scaled (proportions are fractions of stature). */
    o.height = 1.87;
    assert_int_equal(e3g_synth_body_build(&o, &b, &err), 0);
    assert_int_equal(b->nv, g_b->nv);
    for (size_t i = 0; i < nv * 3; i++)
        assert_true(fabs(b->v_template[i] - 1.1 * g_b->v_template[i]) < 1e-9);
    e3g_body_free(b);
}

static void test_bad_height(void **state)
{
    (void)state;
    e3g_synth_opts o = {.height = 0.0};
    e3g_err err;
    e3g_body *b = (e3g_body *)&o;
    assert_int_equal(e3g_synth_body_build(&o, &b, &err), -1);
    assert_null(b);
    assert_non_null(strstr(err.msg, "height"));
    o.height = NAN;
    assert_int_equal(e3g_synth_body_build(&o, &b, &err), -1);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_counts_and_indices),
        cmocka_unit_test(test_manifold_closed),
        cmocka_unit_test(test_orientation_outward),
        cmocka_unit_test(test_uv_atlas),
        cmocka_unit_test(test_uv_seams_and_face_share),
        cmocka_unit_test(test_weights),
        cmocka_unit_test(test_regressor),
        cmocka_unit_test(test_skeleton_layout),
        cmocka_unit_test(test_part_labels),
        cmocka_unit_test(test_shape_components),
        cmocka_unit_test(test_expression_components),
        cmocka_unit_test(test_hands),
        cmocka_unit_test(test_lbs_elbow),
        cmocka_unit_test(test_deterministic),
        cmocka_unit_test(test_bad_height),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}

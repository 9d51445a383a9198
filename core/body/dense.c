/* dense.c — the dense template's data (core/body/dense.h): the anchors computed from the refined
 * arrays (centroids, UV centroids, tangent frames, majority parts, triangle means), and the
 * subdiv/dense.npz writer and loader. The refinement itself is subdiv/dense_build.c
 * (OpenSubdiv); nothing here needs it. Deterministic: each output row is written by one task. */
#include "dense.h"

#include "array_checks.h"
#include "log.h"
#include "threads.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define ROW_CHUNK 256 /* rows per parallel task: a fixed size, so results ignore thread count */

static void free_anchors(e3g_dense *d);

void e3g_dense_free(e3g_dense *d)
{
    if (!d) return;
    free(d->vertices);
    free(d->faces);
    free(d->uv);
    free(d->uv_faces);
    free(d->weights);
    free(d->parts);
    free(d->shapedirs);
    free(d->posedirs);
    free_anchors(d);
    free(d);
}

static int dense_k(const e3g_dense *d) { return d->num_betas + d->num_expression; }

/* ---- anchors ------------------------------------------------------------------------------ */

static void sub3(const double *a, const double *b, double *r)
{
    for (int i = 0; i < 3; i++) r[i] = a[i] - b[i];
}
static void cross3(const double *a, const double *b, double *r)
{
    r[0] = a[1] * b[2] - a[2] * b[1];
    r[1] = a[2] * b[0] - a[0] * b[2];
    r[2] = a[0] * b[1] - a[1] * b[0];
}
static double dot3(const double *a, const double *b)
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
static double norm3(const double *a) { return sqrt(dot3(a, a)); }

int e3g_dense_triangle_frame(const double p0[3], const double p1[3], const double p2[3],
                             const double t0[2], const double t1[2], const double t2[2],
                             double frame[9])
{
    double e1[3], e2[3], n[3], t[3];
    sub3(p1, p0, e1);
    sub3(p2, p0, e2);
    cross3(e1, e2, n);
    double nl = norm3(n), scale = norm3(e1) * norm3(e2);
    if (!(nl > 1e-14 * scale) || !(scale > 0)) {
        static const double id[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
        memcpy(frame, id, sizeof id);
        return 2;
    }
    for (int i = 0; i < 3; i++) n[i] /= nl;
    int status = 0;
    double du1 = t1[0] - t0[0], dv1 = t1[1] - t0[1], du2 = t2[0] - t0[0], dv2 = t2[1] - t0[1];
    double det = du1 * dv2 - du2 * dv1;
    double uvscale = (fabs(du1) + fabs(du2) + fabs(dv1) + fabs(dv2));
    if (fabs(det) > 1e-12 * uvscale * uvscale && isfinite(det)) {
        /* dP/du: the surface direction along which u grows, from the two UV edges. */
        for (int i = 0; i < 3; i++) t[i] = (e1[i] * dv2 - e2[i] * dv1) / det;
    } else {
        memcpy(t, e1, sizeof t);
        status = 1;
    }
    double tn = dot3(t, n); /* Gram-Schmidt against the normal */
    for (int i = 0; i < 3; i++) t[i] -= tn * n[i];
    double tl = norm3(t);
    if (!(tl > 0)) { /* cannot happen for a non-degenerate triangle, but stay total */
        memcpy(t, e1, sizeof t);
        tl = norm3(t);
        status = 1;
    }
    for (int i = 0; i < 3; i++) t[i] /= tl;
    double bt[3];
    cross3(n, t, bt);
    memcpy(frame, t, sizeof t);
    memcpy(frame + 3, bt, sizeof bt);
    memcpy(frame + 6, n, sizeof n);
    return status;
}

/* Majority label of a triangle; all three different: the label of its lowest-index vertex. */
static int32_t triangle_part(const int32_t *parts, const int32_t *f)
{
    int32_t a = parts[f[0]], b = parts[f[1]], c = parts[f[2]];
    if (a == b || a == c) return a;
    if (b == c) return b;
    int lo = 0;
    for (int i = 1; i < 3; i++)
        if (f[i] < f[lo]) lo = i;
    return parts[f[lo]];
}

typedef struct anchor_ctx {
    e3g_dense *d;
    int *status;      /* per triangle: frame fallback code */
    e3g_progress *prog;
} anchor_ctx;

/* Mean of three float rows of width w, in double, rounded once. */
static void mean3_f(const float *src, const int32_t *f, int64_t w, float *dst)
{
    const float *a = src + f[0] * w, *b = src + f[1] * w, *c = src + f[2] * w;
    for (int64_t q = 0; q < w; q++) dst[q] = (float)(((double)a[q] + b[q] + c[q]) / 3.0);
}

static void mean3_d(const double *src, const int32_t *f, int w, double *dst)
{
    const double *a = src + (int64_t)f[0] * w, *b = src + (int64_t)f[1] * w,
                 *c = src + (int64_t)f[2] * w;
    for (int q = 0; q < w; q++) dst[q] = (a[q] + b[q] + c[q]) / 3.0;
}

static void anchor_range(void *vctx, int64_t begin, int64_t end, int64_t chunk_index)
{
    const anchor_ctx *c = vctx;
    e3g_dense *d = c->d;
    int64_t K3 = 3 * (int64_t)dense_k(d), P = 3 * E3G_NPOSE_FEAT;
    (void)chunk_index;
    for (int64_t m = begin; m < end; m++) {
        const int32_t *f = d->faces + 3 * m, *ft = d->uv_faces + 3 * m;
        mean3_d(d->vertices, f, 3, d->anchor_position + 3 * m);
        mean3_d(d->uv, ft, 2, d->anchor_uv + 2 * m);
        c->status[m] = e3g_dense_triangle_frame(
            d->vertices + 3 * f[0], d->vertices + 3 * f[1], d->vertices + 3 * f[2],
            d->uv + 2 * ft[0], d->uv + 2 * ft[1], d->uv + 2 * ft[2], d->anchor_frame + 9 * m);
        d->anchor_part[m] = triangle_part(d->parts, f);
        d->anchor_face[m] = (int32_t)m;
        mean3_d(d->weights, f, E3G_NJOINTS, d->anchor_weights + E3G_NJOINTS * m);
        if (K3 > 0) mean3_f(d->shapedirs, f, K3, d->anchor_shapedirs + K3 * m);
        if (d->anchor_posedirs) mean3_f(d->posedirs, f, P, d->anchor_posedirs + P * m);
    }
    if (c->prog) e3g_progress_add(c->prog, end - begin);
}

static void free_anchors(e3g_dense *d)
{
    free(d->anchor_position);
    free(d->anchor_uv);
    free(d->anchor_frame);
    free(d->anchor_part);
    free(d->anchor_face);
    free(d->anchor_weights);
    free(d->anchor_shapedirs);
    free(d->anchor_posedirs);
    d->anchor_position = d->anchor_uv = d->anchor_frame = d->anchor_weights = NULL;
    d->anchor_part = d->anchor_face = NULL;
    d->anchor_shapedirs = d->anchor_posedirs = NULL;
}

int e3g_dense_compute_anchors(e3g_dense *d, int progress, e3g_err *err)
{
    size_t M = (size_t)d->nf, K = (size_t)dense_k(d);
    if (M == 0) return e3g_fail(err, "dense: no triangles to anchor");
    free_anchors(d);
    d->anchor_position = e3g_malloc(sizeof(double) * 3 * M);
    d->anchor_uv = e3g_malloc(sizeof(double) * 2 * M);
    d->anchor_frame = e3g_malloc(sizeof(double) * 9 * M);
    d->anchor_part = e3g_malloc(sizeof(int32_t) * M);
    d->anchor_face = e3g_malloc(sizeof(int32_t) * M);
    d->anchor_weights = e3g_malloc(sizeof(double) * E3G_NJOINTS * M);
    d->anchor_shapedirs = e3g_malloc(sizeof(float) * 3 * (K > 0 ? K : 1) * M);
    if (d->has_posedirs) d->anchor_posedirs = e3g_malloc(sizeof(float) * 3 * E3G_NPOSE_FEAT * M);
    anchor_ctx c = {d, e3g_malloc(sizeof(int) * M), NULL};
    if (progress) c.prog = e3g_progress_begin("anchors", (int64_t)M);
    e3g_parallel_for((int64_t)M, ROW_CHUNK, anchor_range, &c);
    if (c.prog) e3g_progress_end(c.prog);
    int64_t uv_fallback = 0, degenerate = 0;
    for (size_t m = 0; m < M; m++) {
        uv_fallback += c.status[m] == 1;
        degenerate += c.status[m] == 2;
    }
    free(c.status);
    if (uv_fallback)
        e3g_warn("%lld anchors have a degenerate UV triangle: tangent taken along an edge",
                 (long long)uv_fallback);
    if (degenerate)
        e3g_warn("%lld anchors lie on zero-area triangles: identity frame", (long long)degenerate);
    return 0;
}

/* ---- dense.npz ---------------------------------------------------------------------------- */

/* Adds one array to z: a copy, or (borrow) an entry that points at the caller's buffer, which
 * e3g_dense_save detaches again before freeing z. */
static void put(e3g_npz *z, int borrow, const char *name, e3g_dtype t, const void *data, int ndim,
                int64_t s0, int64_t s1, int64_t s2)
{
    e3g_array a;
    memset(&a, 0, sizeof a);
    snprintf(a.name, sizeof a.name, "%s", name);
    a.dtype = t;
    a.ndim = ndim;
    int64_t s[3] = {s0, s1, s2};
    a.count = 1;
    for (int i = 0; i < ndim; i++) {
        a.shape[i] = s[i];
        a.count *= s[i];
    }
    a.data = (void *)data; /* never written through: add copies, save only reads */
    if (borrow)
        e3g_npz_take(z, &a);
    else
        e3g_npz_add(z, &a);
}

static void fill_npz(const e3g_dense *d, e3g_npz *z, int borrow, const int32_t *scalars)
{
    int64_t N = d->nv, M = d->nf, T = d->nuv, K = dense_k(d), J = E3G_NJOINTS;
    put(z, borrow, "vertices", E3G_F8, d->vertices, 2, N, 3, 0);
    put(z, borrow, "faces", E3G_I4, d->faces, 2, M, 3, 0);
    put(z, borrow, "uv", E3G_F8, d->uv, 2, T, 2, 0);
    put(z, borrow, "uv_faces", E3G_I4, d->uv_faces, 2, M, 3, 0);
    put(z, borrow, "weights", E3G_F8, d->weights, 2, N, J, 0);
    put(z, borrow, "parts", E3G_I4, d->parts, 1, N, 0, 0);
    put(z, borrow, "shapedirs", E3G_F4, d->shapedirs, 3, N, 3, K);
    if (d->has_posedirs) put(z, borrow, "posedirs", E3G_F4, d->posedirs, 3, N, 3, E3G_NPOSE_FEAT);
    put(z, borrow, "joints_template", E3G_F8, d->joints_template, 2, J, 3, 0);
    put(z, borrow, "kintree_parents", E3G_I4, d->parents, 1, J, 0, 0);
    put(z, borrow, "num_betas", E3G_I4, scalars + 0, 0, 0, 0, 0);
    put(z, borrow, "num_expression", E3G_I4, scalars + 1, 0, 0, 0, 0);
    put(z, borrow, "level", E3G_I4, scalars + 2, 0, 0, 0, 0);
    put(z, borrow, "scheme", E3G_I4, scalars + 3, 0, 0, 0, 0);
    put(z, borrow, "anchor_position", E3G_F8, d->anchor_position, 2, M, 3, 0);
    put(z, borrow, "anchor_uv", E3G_F8, d->anchor_uv, 2, M, 2, 0);
    put(z, borrow, "anchor_frame", E3G_F8, d->anchor_frame, 3, M, 3, 3);
    put(z, borrow, "anchor_part", E3G_I4, d->anchor_part, 1, M, 0, 0);
    put(z, borrow, "anchor_face", E3G_I4, d->anchor_face, 1, M, 0, 0);
    put(z, borrow, "anchor_weights", E3G_F8, d->anchor_weights, 2, M, J, 0);
    put(z, borrow, "anchor_shapedirs", E3G_F4, d->anchor_shapedirs, 3, M, 3, K);
    if (d->has_posedirs)
        put(z, borrow, "anchor_posedirs", E3G_F4, d->anchor_posedirs, 3, M, 3, E3G_NPOSE_FEAT);
}

static void dense_scalars(const e3g_dense *d, int32_t s[4])
{
    s[0] = d->num_betas;
    s[1] = d->num_expression;
    s[2] = d->level;
    s[3] = (int32_t)d->scheme;
}

int e3g_dense_to_npz(const e3g_dense *d, e3g_npz **out, e3g_err *err)
{
    (void)err;
    int32_t s[4];
    dense_scalars(d, s);
    *out = e3g_npz_new();
    fill_npz(d, *out, 0, s);
    return 0;
}

/* Writes without copying the (large) arrays: the npz borrows d's buffers for the duration. */
int e3g_dense_save(const e3g_dense *d, const char *path, e3g_err *err)
{
    int32_t s[4];
    dense_scalars(d, s);
    e3g_npz *z = e3g_npz_new();
    fill_npz(d, z, 1, s);
    int rc = e3g_npz_save(z, path, 1, err);
    for (int i = 0; i < z->count; i++) z->arrays[i].data = NULL; /* detach the borrowed buffers */
    e3g_npz_free(z);
    return rc;
}

/* -- loading -- */

static int get_scalar(const e3g_npz *z, const char *name, int32_t lo, int32_t hi, int *out,
                      e3g_err *err)
{
    int64_t shape[1] = {0};
    int32_t *v = NULL;
    if (e3g_npz_get_i32(z, name, 0, shape, &v, err)) return -1;
    int32_t x = v[0];
    free(v);
    if (x < lo || x > hi)
        return e3g_fail(err, "%s: array '%s': value %d: expected %d..%d", z->path, name, x, lo,
                        hi);
    *out = x;
    return 0;
}

static int check_index(const e3g_npz *z, const char *name, const int32_t *a, int64_t n,
                       int32_t limit, e3g_err *err)
{
    for (int64_t i = 0; i < n; i++)
        if (a[i] < 0 || a[i] >= limit)
            return e3g_fail(err, "%s: array '%s': entry %lld = %d: expected 0..%d", z->path,
                            name, (long long)i, a[i], limit - 1);
    return 0;
}

/* Fetches a float array; when z is owned (steal) and already <f4 of the right shape, the buffer
 * is moved out of z instead of copied (posedirs are hundreds of MB). */
static int get_f32(e3g_npz *zmut, const e3g_npz *z, const char *name, int ndim, int64_t *shape,
                   float **out, e3g_err *err)
{
    if (zmut)
        for (int i = 0; i < zmut->count; i++) {
            e3g_array *a = &zmut->arrays[i];
            if (strcmp(a->name, name) != 0 || a->dtype != E3G_F4 || a->ndim != ndim) continue;
            int ok = 1;
            for (int q = 0; q < ndim; q++) ok &= shape[q] < 0 || shape[q] == a->shape[q];
            if (!ok) break; /* let the checked fetch word the error */
            for (int q = 0; q < ndim; q++) shape[q] = a->shape[q];
            *out = a->data;
            a->data = NULL;
            return 0;
        }
    return e3g_npz_get_f32(z, name, ndim, shape, out, err);
}

static int load_vertex_arrays(e3g_npz *zm, const e3g_npz *z, e3g_dense *d, e3g_err *err)
{
    int64_t s[3] = {-1, 3, 0};
    if (e3g_npz_get_f64(z, "vertices", 2, s, &d->vertices, err)) return -1;
    if (s[0] < 3 || s[0] > INT32_MAX)
        return e3g_fail(err, "%s: array 'vertices': %lld rows: expected at least 3", z->path,
                        (long long)s[0]);
    int64_t N = d->nv = (int)s[0];
    int64_t sw[2] = {N, E3G_NJOINTS}, sp[1] = {N};
    if (e3g_npz_get_f64(z, "weights", 2, sw, &d->weights, err) ||
        e3g_npz_get_i32(z, "parts", 1, sp, &d->parts, err) ||
        check_index(z, "parts", d->parts, N, E3G_NPARTS, err))
        return -1;
    if (get_scalar(z, "num_betas", 0, 300, &d->num_betas, err) ||
        get_scalar(z, "num_expression", 0, 100, &d->num_expression, err))
        return -1;
    int64_t ss[3] = {N, 3, dense_k(d)};
    if (get_f32(zm, z, "shapedirs", 3, ss, &d->shapedirs, err)) return -1;
    d->has_posedirs = e3g_npz_has(z, "posedirs");
    int64_t spd[3] = {N, 3, E3G_NPOSE_FEAT};
    if (d->has_posedirs && get_f32(zm, z, "posedirs", 3, spd, &d->posedirs, err)) return -1;
    return 0;
}

static int load_topology(const e3g_npz *z, e3g_dense *d, e3g_err *err)
{
    int64_t sf[2] = {-1, 3}, su[2] = {-1, 2};
    if (e3g_npz_get_i32(z, "faces", 2, sf, &d->faces, err)) return -1;
    if (sf[0] < 1 || sf[0] > INT32_MAX / 3)
        return e3g_fail(err, "%s: array 'faces': %lld rows: expected at least 1", z->path,
                        (long long)sf[0]);
    d->nf = (int)sf[0];
    if (check_index(z, "faces", d->faces, 3 * (int64_t)d->nf, d->nv, err)) return -1;
    if (e3g_npz_get_f64(z, "uv", 2, su, &d->uv, err)) return -1;
    if (su[0] < 1 || su[0] > INT32_MAX)
        return e3g_fail(err, "%s: array 'uv': expected at least 1 row", z->path);
    d->nuv = (int)su[0];
    int64_t suf[2] = {d->nf, 3};
    if (e3g_npz_get_i32(z, "uv_faces", 2, suf, &d->uv_faces, err) ||
        check_index(z, "uv_faces", d->uv_faces, 3 * (int64_t)d->nf, d->nuv, err))
        return -1;
    return 0;
}

static int load_base(const e3g_npz *z, e3g_dense *d, e3g_err *err)
{
    int64_t sj[2] = {E3G_NJOINTS, 3}, sk[1] = {E3G_NJOINTS};
    double *J = NULL;
    int32_t *par = NULL;
    int scheme = 0;
    if (e3g_npz_get_f64(z, "joints_template", 2, sj, &J, err)) return -1;
    memcpy(d->joints_template, J, sizeof d->joints_template);
    free(J);
    if (e3g_npz_get_i32(z, "kintree_parents", 1, sk, &par, err)) return -1;
    memcpy(d->parents, par, sizeof d->parents);
    free(par);
    for (int j = 0; j < E3G_NJOINTS; j++)
        if (d->parents[j] < -1 || d->parents[j] >= j || (j > 0 && d->parents[j] < 0) ||
            (j == 0 && d->parents[0] != -1))
            return e3g_fail(err, "%s: array 'kintree_parents': entry %d = %d: expected a parent "
                                 "before the joint (-1 for the root only)", z->path, j,
                            d->parents[j]);
    if (get_scalar(z, "level", 0, E3G_DENSE_MAX_LEVEL, &d->level, err) ||
        get_scalar(z, "scheme", 0, 1, &scheme, err))
        return -1;
    d->scheme = scheme;
    return 0;
}

static int load_anchors(e3g_npz *zm, const e3g_npz *z, e3g_dense *d, e3g_err *err)
{
    int64_t M = d->nf;
    int64_t s3[2] = {M, 3}, s2[2] = {M, 2}, s9[3] = {M, 3, 3}, s1[1] = {M}, s1b[1] = {M},
            sw[2] = {M, E3G_NJOINTS}, ss[3] = {M, 3, dense_k(d)}, sp[3] = {M, 3, E3G_NPOSE_FEAT};
    if (e3g_npz_get_f64(z, "anchor_position", 2, s3, &d->anchor_position, err) ||
        e3g_npz_get_f64(z, "anchor_uv", 2, s2, &d->anchor_uv, err) ||
        e3g_npz_get_f64(z, "anchor_frame", 3, s9, &d->anchor_frame, err) ||
        e3g_npz_get_i32(z, "anchor_part", 1, s1, &d->anchor_part, err) ||
        check_index(z, "anchor_part", d->anchor_part, M, E3G_NPARTS, err) ||
        e3g_npz_get_i32(z, "anchor_face", 1, s1b, &d->anchor_face, err) ||
        check_index(z, "anchor_face", d->anchor_face, M, d->nf, err) ||
        e3g_npz_get_f64(z, "anchor_weights", 2, sw, &d->anchor_weights, err) ||
        get_f32(zm, z, "anchor_shapedirs", 3, ss, &d->anchor_shapedirs, err))
        return -1;
    if (d->has_posedirs && get_f32(zm, z, "anchor_posedirs", 3, sp, &d->anchor_posedirs, err))
        return -1;
    return 0;
}

static const e3g_npz_key layout[] = {
    {"vertices", E3G_F8, 0}, {"faces", E3G_I4, 0}, {"uv", E3G_F8, 0}, {"uv_faces", E3G_I4, 0},
    {"weights", E3G_F8, 0}, {"parts", E3G_I4, 0}, {"shapedirs", E3G_F4, 0},
    {"posedirs", E3G_F4, 1}, {"joints_template", E3G_F8, 0}, {"kintree_parents", E3G_I4, 0},
    {"num_betas", E3G_I4, 0}, {"num_expression", E3G_I4, 0}, {"level", E3G_I4, 0},
    {"scheme", E3G_I4, 0}, {"anchor_position", E3G_F8, 0}, {"anchor_uv", E3G_F8, 0},
    {"anchor_frame", E3G_F8, 0}, {"anchor_part", E3G_I4, 0}, {"anchor_face", E3G_I4, 0},
    {"anchor_weights", E3G_F8, 0}, {"anchor_shapedirs", E3G_F4, 0},
    {"anchor_posedirs", E3G_F4, 1},
};

#define FRAME_TOL 1e-6
#define WEIGHT_SUM_TOL 1e-6

/* Values and cross-array consistency, once every array is in (shapes and indices are checked
 * while loading). */
static int check_values(const char *path, const e3g_dense *d, e3g_err *err)
{
    int64_t N = d->nv, M = d->nf, K = dense_k(d), J = E3G_NJOINTS, P = 3 * E3G_NPOSE_FEAT;
    if (e3g_check_f64(path, "vertices", d->vertices, 3 * N, -INFINITY, INFINITY, err) ||
        e3g_check_f64(path, "uv", d->uv, 2 * (int64_t)d->nuv, -INFINITY, INFINITY, err) ||
        e3g_check_f64(path, "weights", d->weights, J * N, 0, INFINITY, err) ||
        e3g_check_rows_sum1(path, "weights", d->weights, N, E3G_NJOINTS, WEIGHT_SUM_TOL, err) ||
        e3g_check_f32(path, "shapedirs", d->shapedirs, 3 * K * N, -INFINITY, INFINITY, err) ||
        (d->posedirs &&
         e3g_check_f32(path, "posedirs", d->posedirs, P * N, -INFINITY, INFINITY, err)) ||
        e3g_check_f64(path, "joints_template", d->joints_template, 3 * J, -INFINITY, INFINITY,
                      err) ||
        e3g_check_f64(path, "anchor_position", d->anchor_position, 3 * M, -INFINITY, INFINITY,
                      err) ||
        e3g_check_f64(path, "anchor_uv", d->anchor_uv, 2 * M, -INFINITY, INFINITY, err) ||
        e3g_check_f64(path, "anchor_frame", d->anchor_frame, 9 * M, -INFINITY, INFINITY, err) ||
        e3g_check_frames(path, "anchor_frame", d->anchor_frame, M, FRAME_TOL, err) ||
        e3g_check_f64(path, "anchor_weights", d->anchor_weights, J * M, 0, INFINITY, err) ||
        e3g_check_rows_sum1(path, "anchor_weights", d->anchor_weights, M, E3G_NJOINTS,
                            WEIGHT_SUM_TOL, err) ||
        e3g_check_f32(path, "anchor_shapedirs", d->anchor_shapedirs, 3 * K * M, -INFINITY,
                      INFINITY, err) ||
        (d->anchor_posedirs && e3g_check_f32(path, "anchor_posedirs", d->anchor_posedirs, P * M,
                                             -INFINITY, INFINITY, err)))
        return -1;
    for (int64_t m = 0; m < M; m++) {
        int32_t want = triangle_part(d->parts, d->faces + 3 * m);
        if (d->anchor_part[m] != want)
            return e3g_fail(err, "%s: array 'anchor_part': entry %lld = %d: expected %d, the "
                                 "majority label of its triangle's vertices (arrays 'faces', "
                                 "'parts')", path, (long long)m, d->anchor_part[m], want);
    }
    return 0;
}

static int dense_from_npz(e3g_npz *zm, const e3g_npz *z, e3g_dense **out, e3g_err *err)
{
    *out = NULL;
    const char *path = z->path[0] ? z->path : "dense template";
    if (e3g_npz_check_layout(z, path, layout, (int)E3G_ARRAY_LEN(layout), err)) return -1;
    if (e3g_npz_has(z, "posedirs") != e3g_npz_has(z, "anchor_posedirs"))
        return e3g_fail(err, "%s: array '%s' without '%s': expected both or neither", path,
                        e3g_npz_has(z, "posedirs") ? "posedirs" : "anchor_posedirs",
                        e3g_npz_has(z, "posedirs") ? "anchor_posedirs" : "posedirs");
    e3g_dense *d = e3g_calloc(1, sizeof *d);
    if (load_vertex_arrays(zm, z, d, err) || load_topology(z, d, err) ||
        load_base(z, d, err) || load_anchors(zm, z, d, err) || check_values(path, d, err)) {
        e3g_dense_free(d);
        return -1;
    }
    *out = d;
    return 0;
}

int e3g_dense_from_npz(const e3g_npz *z, e3g_dense **out, e3g_err *err)
{
    return dense_from_npz(NULL, z, out, err);
}

int e3g_dense_load(const char *path, e3g_dense **out, e3g_err *err)
{
    e3g_npz *z = NULL;
    *out = NULL;
    if (e3g_npz_load(path, &z, err)) return -1;
    int rc = dense_from_npz(z, z, out, err);
    e3g_npz_free(z);
    return rc;
}

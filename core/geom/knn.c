/* knn.c — exact k-nearest points and closest point on triangles through Embree's rtcPointQuery
 * over user geometries (knn.h). Embree only prunes: boxes are float, rounded outward, and the
 * radius it prunes with carries a margin for the float rounding of the query point; every
 * candidate is measured in double and ranked by (squared distance, index).
 * Not here: the device (embree_device.c), what the neighbours are used for (skinning.c, scales.c). */
#include "knn.h"
#include "threads.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define QUERY_CHUNK 256

/* ---- shared helpers ------------------------------------------------------------------------ */

/* Float bounds that contain the double interval [lo, hi]. */
static void outward(double lo, double hi, float *flo, float *fhi)
{
    float a = (float)lo, b = (float)hi;
    if ((double)a > lo) a = nextafterf(a, -INFINITY);
    if ((double)b < hi) b = nextafterf(b, INFINITY);
    *flo = a;
    *fhi = b;
}

/* The radius Embree prunes with for an exact squared distance best_d2 from the double point q:
 * a relative margin for float distance arithmetic plus an absolute one covering the rounding of
 * q to float (half an ulp per coordinate, bounded generously). */
static float prune_radius(double best_d2, const double q[3])
{
    double m = fmax(fabs(q[0]), fmax(fabs(q[1]), fabs(q[2])));
    double r = sqrt(best_d2) * (1.0 + 1e-5) + 1e-6 * m + 1e-30;
    float f = (float)r;
    return (double)f < r ? nextafterf(f, INFINITY) : f;
}

/* The Embree side of a query structure: its device (borrowed, or owned when the caller gave
 * none) and a scene of one user geometry whose primitives are the structure's points or
 * triangles. */
typedef struct query_scene {
    e3g_embree *dev;
    int own_dev;
    RTCScene scene;
} query_scene;

static int qs_open(query_scene *qs, e3g_embree *dev, e3g_err *err)
{
    qs->own_dev = dev == NULL;
    qs->dev = dev ? dev : e3g_embree_new(err);
    return qs->dev ? 0 : -1;
}

static void qs_close(query_scene *qs)
{
    if (qs->scene) rtcReleaseScene(qs->scene);
    if (qs->own_dev) e3g_embree_free(qs->dev);
}

static int qs_build(query_scene *qs, int64_t nprim, RTCBoundsFunction bounds, void *ptr,
                    e3g_err *err)
{
    e3g_embree *dev = qs->dev;
    RTCDevice d = e3g_embree_device(dev);
    e3g_embree_clear(dev);
    RTCScene scene = rtcNewScene(d);
    RTCGeometry g = rtcNewGeometry(d, RTC_GEOMETRY_TYPE_USER);
    if (e3g_embree_check(dev, "creating the point-query scene", err)) {
        if (g) rtcReleaseGeometry(g);
        if (scene) rtcReleaseScene(scene);
        return -1;
    }
    rtcSetGeometryUserPrimitiveCount(g, (unsigned)nprim);
    rtcSetGeometryUserData(g, ptr);
    rtcSetGeometryBoundsFunction(g, bounds, ptr);
    rtcCommitGeometry(g);
    rtcAttachGeometryByID(scene, g, 0);
    rtcReleaseGeometry(g);
    rtcSetSceneBuildQuality(scene, RTC_BUILD_QUALITY_LOW);
    rtcCommitScene(scene);
    if (e3g_embree_check(dev, "building the point-query BVH", err)) {
        rtcReleaseScene(scene);
        return -1;
    }
    qs->scene = scene;
    return 0;
}

static int check_finite(const double *v, int64_t n, const char *what, e3g_err *err)
{
    for (int64_t i = 0; i < 3 * n; i++)
        if (!isfinite(v[i]))
            return e3g_fail(err, "%s %lld: expected finite coordinates", what,
                            (long long)(i / 3));
    return 0;
}

/* ---- k nearest points ---------------------------------------------------------------------- */

struct e3g_knn {
    query_scene qs;
    int64_t n;
    double *p; /* n x 3 */
};

static void point_bounds(const struct RTCBoundsFunctionArguments *args)
{
    const e3g_knn *t = args->geometryUserPtr;
    const double *p = t->p + 3 * (int64_t)args->primID;
    struct RTCBounds *b = args->bounds_o;
    outward(p[0], p[0], &b->lower_x, &b->upper_x);
    outward(p[1], p[1], &b->lower_y, &b->upper_y);
    outward(p[2], p[2], &b->lower_z, &b->upper_z);
}

/* One query's k-heap: kept sorted ascending by (d2, idx); k is small (3..64), so insertion is a
 * shift. */
typedef struct knn_state {
    const e3g_knn *t;
    const double *q;
    int k, count;
    int32_t idx[E3G_KNN_MAX_K];
    double d2[E3G_KNN_MAX_K];
} knn_state;

static int before(double da, int32_t ia, double db, int32_t ib)
{
    return da < db || (da == db && ia < ib);
}

static int in_heap(const knn_state *s, int32_t i)
{
    for (int j = 0; j < s->count; j++)
        if (s->idx[j] == i) return 1;
    return 0;
}

static int heap_insert(knn_state *s, int32_t i, double d2);
static double point_d2(const e3g_knn *t, int32_t i, const double q[3]);

static bool point_query_cb(struct RTCPointQueryFunctionArguments *args)
{
    knn_state *s = args->userPtr;
    int32_t i = (int32_t)args->primID;
    double d2 = point_d2(s->t, i, s->q);
    if (s->count == s->k && !before(d2, i, s->d2[s->k - 1], s->idx[s->k - 1]))
        return false;
    if (in_heap(s, i) || !heap_insert(s, i, d2) || s->count < s->k)
        return false;
    args->query->radius = prune_radius(s->d2[s->k - 1], s->q);
    return true;
}

e3g_knn *e3g_knn_new(e3g_embree *dev, const double *points, int64_t n, e3g_err *err)
{
    if (n < 1 || n > INT32_MAX)
        return e3g_fail(err, "knn: expected 1..2^31-1 points, got %lld", (long long)n), NULL;
    if (check_finite(points, n, "knn: point", err))
        return NULL;
    e3g_knn *t = e3g_calloc(1, sizeof *t);
    if (qs_open(&t->qs, dev, err) != 0) {
        free(t);
        return NULL;
    }
    t->n = n;
    t->p = e3g_malloc((size_t)n * 3 * sizeof *t->p);
    memcpy(t->p, points, (size_t)n * 3 * sizeof *t->p);
    if (qs_build(&t->qs, n, point_bounds, t, err) != 0) {
        e3g_knn_free(t);
        return NULL;
    }
    return t;
}

void e3g_knn_free(e3g_knn *t)
{
    if (!t)
        return;
    qs_close(&t->qs);
    free(t->p);
    free(t);
}

int64_t e3g_knn_count(const e3g_knn *t)
{
    return t->n;
}

/* Puts point i (not yet in the heap) at its place; returns 0 if it does not make the k best. */
static int heap_insert(knn_state *s, int32_t i, double d2)
{
    if (s->count == s->k && !before(d2, i, s->d2[s->k - 1], s->idx[s->k - 1]))
        return 0;
    int j = s->count < s->k ? s->count++ : s->k - 1;
    for (; j > 0 && before(d2, i, s->d2[j - 1], s->idx[j - 1]); j--) {
        s->d2[j] = s->d2[j - 1];
        s->idx[j] = s->idx[j - 1];
    }
    s->d2[j] = d2;
    s->idx[j] = i;
    return 1;
}

static double point_d2(const e3g_knn *t, int32_t i, const double q[3])
{
    const double *p = t->p + 3 * (int64_t)i;
    double dx = p[0] - q[0], dy = p[1] - q[1], dz = p[2] - q[2];
    return dx * dx + dy * dy + dz * dz;
}

/* Seeding: the previous query's k points, measured from q, fill the heap before traversal, so
 * the search starts with a radius near the answer's instead of infinity. The answer is still the
 * exact one: the traversal sees every point inside that radius, and the callback skips points
 * already in the heap. */
int e3g_knn_query_from(const e3g_knn *t, e3g_knn_cursor *cur, const double q[3], int k,
                       int32_t *idx, double *d2)
{
    knn_state s;
    s.t = t;
    s.q = q;
    s.k = k < 1 ? 1 : k > E3G_KNN_MAX_K ? E3G_KNN_MAX_K : k;
    s.count = 0;
    float r = INFINITY;
    if (cur && cur->n == s.k) {
        for (int j = 0; j < s.k; j++)
            heap_insert(&s, cur->idx[j], point_d2(t, cur->idx[j], q));
        r = prune_radius(s.d2[s.k - 1], q);
    }
    struct RTCPointQuery pq;
    pq.x = (float)q[0];
    pq.y = (float)q[1];
    pq.z = (float)q[2];
    pq.time = 0.0f;
    pq.radius = r;
    struct RTCPointQueryContext ctx;
    rtcInitPointQueryContext(&ctx);
    rtcPointQuery(t->qs.scene, &pq, &ctx, point_query_cb, &s);
    for (int j = 0; j < s.count; j++) {
        idx[j] = s.idx[j];
        if (d2) d2[j] = s.d2[j];
    }
    if (cur) {
        cur->n = s.count;
        memcpy(cur->idx, s.idx, (size_t)s.count * sizeof *cur->idx);
    }
    return s.count;
}

int e3g_knn_query(const e3g_knn *t, const double q[3], int k, int32_t *idx, double *d2)
{
    return e3g_knn_query_from(t, NULL, q, k, idx, d2);
}

typedef struct many_job {
    const e3g_knn *t;
    const double *q; /* NULL: the indexed points themselves, self excluded */
    int k;
    int32_t *idx;
    double *d2;
} many_job;

/* Query k + 1 and drop i itself; if i is not among them (more than k + 1 copies of the point at
 * lower indices), the first k are the answer already. */
static int query_self(const e3g_knn *t, e3g_knn_cursor *cur, int64_t i, int k, int32_t *idx,
                      double *d2)
{
    int32_t ti[E3G_KNN_MAX_K + 1];
    double td[E3G_KNN_MAX_K + 1];
    int got = e3g_knn_query_from(t, cur, t->p + 3 * i, k + 1, ti, td), w = 0;
    for (int j = 0; j < got && w < k; j++) {
        if (ti[j] == (int32_t)i) continue;
        idx[w] = ti[j];
        if (d2) d2[w] = td[j];
        w++;
    }
    return w;
}

static void many_chunk(void *ctx, int64_t begin, int64_t end, int64_t chunk)
{
    (void)chunk;
    many_job *J = ctx;
    e3g_knn_cursor cur = {0, {0}}; /* consecutive queries are usually close */
    for (int64_t i = begin; i < end; i++) {
        int32_t *ri = J->idx + i * J->k;
        double *rd = J->d2 ? J->d2 + i * J->k : NULL;
        int got = J->q ? e3g_knn_query_from(J->t, &cur, J->q + 3 * i, J->k, ri, rd)
                       : query_self(J->t, &cur, i, J->k, ri, rd);
        for (int j = got; j < J->k; j++) {
            ri[j] = -1;
            if (rd) rd[j] = INFINITY;
        }
    }
}

static int run_many(const e3g_knn *t, const double *q, int64_t nq, int k, int32_t *idx,
                    double *d2, e3g_err *err)
{
    if (k < 1 || k > E3G_KNN_MAX_K - (q == NULL))
        return e3g_fail(err, "knn: k = %d: expected 1..%d", k, E3G_KNN_MAX_K - (q == NULL));
    many_job J = {t, q, k, idx, d2};
    e3g_parallel_for(nq, QUERY_CHUNK, many_chunk, &J);
    return 0;
}

int e3g_knn_query_many(const e3g_knn *t, const double *q, int64_t nq, int k, int32_t *idx,
                       double *d2, e3g_err *err)
{
    return run_many(t, q, nq, k, idx, d2, err);
}

int e3g_knn_query_self(const e3g_knn *t, int k, int32_t *idx, double *d2, e3g_err *err)
{
    return run_many(t, NULL, t->n, k, idx, d2, err);
}

/* ---- closest point on triangles ------------------------------------------------------------ */

static double dot3(const double a[3], const double b[3])
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

static int set_bary(double bary[3], double wa, double wb, double wc)
{
    bary[0] = wa;
    bary[1] = wb;
    bary[2] = wc;
    return 0;
}

/* Closest point on segment a + t (b - a), t in [0, 1]; returns t. */
static double segment_t(const double p[3], const double a[3], const double b[3])
{
    double ab[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
    double ap[3] = {p[0] - a[0], p[1] - a[1], p[2] - a[2]};
    double l2 = dot3(ab, ab);
    if (!(l2 > 0)) return 0.0;
    double t = dot3(ap, ab) / l2;
    return t < 0 ? 0 : t > 1 ? 1 : t;
}

/* A zero-area triangle: the best of its three edges. */
static int degenerate_bary(const double p[3], const double *v[3], double bary[3])
{
    double best = INFINITY;
    for (int e = 0; e < 3; e++) {
        const double *a = v[e], *b = v[(e + 1) % 3];
        double t = segment_t(p, a, b), d2 = 0;
        for (int c = 0; c < 3; c++) {
            double x = a[c] + t * (b[c] - a[c]) - p[c];
            d2 += x * x;
        }
        if (d2 < best) {
            best = d2;
            double w[3] = {0, 0, 0};
            w[e] = 1 - t;
            w[(e + 1) % 3] = t;
            set_bary(bary, w[0], w[1], w[2]);
        }
    }
    return 0;
}

/* Barycentric weights of the closest point, by the Voronoi region of p among the triangle's
 * vertices, edges and face (the classic region test on dot products of edge vectors). */
static int closest_bary(const double p[3], const double a[3], const double b[3],
                         const double c[3], double bary[3])
{
    double ab[3], ac[3], ap[3], bp[3], cp[3];
    for (int i = 0; i < 3; i++) {
        ab[i] = b[i] - a[i];
        ac[i] = c[i] - a[i];
        ap[i] = p[i] - a[i];
        bp[i] = p[i] - b[i];
        cp[i] = p[i] - c[i];
    }
    double d1 = dot3(ab, ap), d2 = dot3(ac, ap);
    if (d1 <= 0 && d2 <= 0) return set_bary(bary, 1, 0, 0);
    double d3 = dot3(ab, bp), d4 = dot3(ac, bp);
    if (d3 >= 0 && d4 <= d3) return set_bary(bary, 0, 1, 0);
    double vc = d1 * d4 - d3 * d2;
    if (vc <= 0 && d1 >= 0 && d3 <= 0) {
        double v = d1 / (d1 - d3);
        return set_bary(bary, 1 - v, v, 0);
    }
    double d5 = dot3(ab, cp), d6 = dot3(ac, cp);
    if (d6 >= 0 && d5 <= d6) return set_bary(bary, 0, 0, 1);
    double vb = d5 * d2 - d1 * d6;
    if (vb <= 0 && d2 >= 0 && d6 <= 0) {
        double w = d2 / (d2 - d6);
        return set_bary(bary, 1 - w, 0, w);
    }
    double va = d3 * d6 - d5 * d4;
    if (va <= 0 && d4 - d3 >= 0 && d5 - d6 >= 0) {
        double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return set_bary(bary, 0, 1 - w, w);
    }
    double sum = va + vb + vc;
    if (!(fabs(sum) > 0) || !isfinite(1.0 / sum)) {
        const double *v[3] = {a, b, c};
        return degenerate_bary(p, v, bary);
    }
    double v = vb / sum, w = vc / sum;
    return set_bary(bary, 1 - v - w, v, w);
}

double e3g_closest_on_triangle(const double p[3], const double a[3], const double b[3],
                               const double c[3], double point[3], double bary[3])
{
    closest_bary(p, a, b, c, bary);
    double d2 = 0;
    for (int i = 0; i < 3; i++) {
        point[i] = bary[0] * a[i] + bary[1] * b[i] + bary[2] * c[i];
        double x = point[i] - p[i];
        d2 += x * x;
    }
    return d2;
}

struct e3g_closest {
    query_scene qs;
    int64_t nv, nf;
    double *v;     /* nv x 3 */
    int32_t *f;    /* nf x 3 */
};

static void tri_bounds(const struct RTCBoundsFunctionArguments *args)
{
    const e3g_closest *c = args->geometryUserPtr;
    const int32_t *f = c->f + 3 * (int64_t)args->primID;
    double lo[3], hi[3];
    for (int a = 0; a < 3; a++) {
        lo[a] = hi[a] = c->v[3 * f[0] + a];
        for (int k = 1; k < 3; k++) {
            lo[a] = fmin(lo[a], c->v[3 * f[k] + a]);
            hi[a] = fmax(hi[a], c->v[3 * f[k] + a]);
        }
    }
    struct RTCBounds *b = args->bounds_o;
    outward(lo[0], hi[0], &b->lower_x, &b->upper_x);
    outward(lo[1], hi[1], &b->lower_y, &b->upper_y);
    outward(lo[2], hi[2], &b->lower_z, &b->upper_z);
}

typedef struct closest_state {
    const e3g_closest *c;
    const double *q;
    e3g_closest_hit *hit;
} closest_state;

static bool tri_query_cb(struct RTCPointQueryFunctionArguments *args)
{
    closest_state *s = args->userPtr;
    int32_t t = (int32_t)args->primID;
    const int32_t *f = s->c->f + 3 * (int64_t)t;
    const double *v = s->c->v;
    double pt[3], bary[3];
    double d2 = e3g_closest_on_triangle(s->q, v + 3 * f[0], v + 3 * f[1], v + 3 * f[2], pt,
                                        bary);
    e3g_closest_hit *h = s->hit;
    if (h->face >= 0 && !before(d2, t, h->d2, h->face))
        return false;
    h->face = t;
    h->d2 = d2;
    memcpy(h->bary, bary, sizeof bary);
    memcpy(h->point, pt, sizeof pt);
    args->query->radius = prune_radius(d2, s->q);
    return true;
}

e3g_closest *e3g_closest_new(e3g_embree *dev, const double *verts, int64_t nv,
                             const int32_t *faces, int64_t nf, e3g_err *err)
{
    if (nv < 1 || nf < 1 || nf > INT32_MAX)
        return e3g_fail(err, "closest point: expected a mesh with vertices and triangles, got "
                        "%lld vertices, %lld triangles", (long long)nv, (long long)nf), NULL;
    if (check_finite(verts, nv, "closest point: vertex", err))
        return NULL;
    for (int64_t i = 0; i < 3 * nf; i++)
        if (faces[i] < 0 || faces[i] >= nv)
            return e3g_fail(err, "closest point: triangle %lld: vertex index %d outside 0..%lld",
                            (long long)(i / 3), faces[i], (long long)nv - 1), NULL;
    e3g_closest *c = e3g_calloc(1, sizeof *c);
    if (qs_open(&c->qs, dev, err) != 0) {
        free(c);
        return NULL;
    }
    c->nv = nv;
    c->nf = nf;
    c->v = e3g_malloc((size_t)nv * 3 * sizeof *c->v);
    c->f = e3g_malloc((size_t)nf * 3 * sizeof *c->f);
    memcpy(c->v, verts, (size_t)nv * 3 * sizeof *c->v);
    memcpy(c->f, faces, (size_t)nf * 3 * sizeof *c->f);
    if (qs_build(&c->qs, nf, tri_bounds, c, err) != 0) {
        e3g_closest_free(c);
        return NULL;
    }
    return c;
}

void e3g_closest_free(e3g_closest *c)
{
    if (!c)
        return;
    qs_close(&c->qs);
    free(c->v);
    free(c->f);
    free(c);
}

/* seed >= 0: that triangle's distance gives the starting radius (exactness as for the KNN
 * seeding: the traversal sees it again and everything nearer). */
static void closest_from(const e3g_closest *c, int32_t seed, const double p[3],
                         e3g_closest_hit *hit)
{
    memset(hit, 0, sizeof *hit);
    hit->face = -1;
    hit->d2 = INFINITY;
    float r = INFINITY;
    if (seed >= 0 && seed < c->nf) {
        const int32_t *f = c->f + 3 * (int64_t)seed;
        hit->face = seed;
        hit->d2 = e3g_closest_on_triangle(p, c->v + 3 * f[0], c->v + 3 * f[1], c->v + 3 * f[2],
                                          hit->point, hit->bary);
        r = prune_radius(hit->d2, p);
    }
    closest_state s = {c, p, hit};
    struct RTCPointQuery pq;
    pq.x = (float)p[0];
    pq.y = (float)p[1];
    pq.z = (float)p[2];
    pq.time = 0.0f;
    pq.radius = r;
    struct RTCPointQueryContext ctx;
    rtcInitPointQueryContext(&ctx);
    rtcPointQuery(c->qs.scene, &pq, &ctx, tri_query_cb, &s);
}

void e3g_closest_query(const e3g_closest *c, const double p[3], e3g_closest_hit *hit)
{
    closest_from(c, -1, p, hit);
}

void e3g_closest_query_near(const e3g_closest *c, int32_t *prev_face, const double p[3],
                            e3g_closest_hit *hit)
{
    closest_from(c, *prev_face, p, hit);
    *prev_face = hit->face;
}

typedef struct closest_job {
    const e3g_closest *c;
    const double *p;
    e3g_closest_hit *hits;
} closest_job;

static void closest_chunk(void *ctx, int64_t begin, int64_t end, int64_t chunk)
{
    (void)chunk;
    closest_job *J = ctx;
    int32_t prev = -1; /* consecutive queries are usually close */
    for (int64_t i = begin; i < end; i++)
        e3g_closest_query_near(J->c, &prev, J->p + 3 * i, &J->hits[i]);
}

void e3g_closest_query_many(const e3g_closest *c, const double *p, int64_t np,
                            e3g_closest_hit *hits)
{
    closest_job J = {c, p, hits};
    e3g_parallel_for(np, QUERY_CHUNK, closest_chunk, &J);
}

/* bench_bake.c — speed of the bake library on the synthetic body (dense level 1): KNN queries/s
 * for 100k and 300k points sampled on the body surface, k = 3 (all points against the others,
 * as the initial scales) and k = 10, and k = 3 by the per-call grid (knn_grid.c, build included)
 * against the Embree query with its build; the posed base scales on the dense anchors (and the
 * Embree build and query on them, for the ratio); the full skinning volume bake (16x64x64
 * voxels, K = 10, over the dense vertices); closest point on the dense mesh; the UV map. Each against a brute force
 * timed on a subset of the same queries in the same run (ratio = brute time per query / indexed
 * time per query). Best of E3G_BENCH_REPS (default 3) repetitions; E3G_BENCH_ONLY=knn runs only
 * the 100k KNN and posed-scale figures.
 * Prints one `name: value unit` line per figure. */
#include "knn.h"
#include "log.h"
#include "scales.h"
#include "dense_build.h"
#include "synth_body.h"
#include "threads.h"
#include "uvmap_bake.h"
#include "volume_bake.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int g_reps = 3;
static uint64_t rng = 0x2545F4914F6CDD1Dull;

static double urand(void)
{
    rng ^= rng << 13;
    rng ^= rng >> 7;
    rng ^= rng << 17;
    return (double)(rng >> 11) / 9007199254740992.0;
}

/* n points spread over the dense triangles in triangle order (point i on triangle i nf / n,
 * random barycentrics): the order anchors come in, so consecutive queries are near each other. */
static double *surface_points(const e3g_dense *d, int64_t n)
{
    double *p = malloc(sizeof(double) * 3 * n);
    for (int64_t i = 0; i < n; i++) {
        int t = (int)(i * d->nf / n);
        double a = urand(), b = urand();
        if (a + b > 1) { a = 1 - a; b = 1 - b; }
        double w[3] = {1 - a - b, a, b};
        for (int c = 0; c < 3; c++) {
            p[3 * i + c] = 0;
            for (int k = 0; k < 3; k++) p[3 * i + c] += w[k] * d->vertices[3 * d->faces[3 * t + k] + c];
        }
    }
    return p;
}

/* Brute-force k nearest of one query by a partial insertion sort; returns a checksum so the
 * compiler keeps the work. */
static double brute_knn(const double *p, int64_t n, const double q[3], int k)
{
    double best[64];
    int cnt = 0;
    for (int64_t i = 0; i < n; i++) {
        double dx = p[3 * i] - q[0], dy = p[3 * i + 1] - q[1], dz = p[3 * i + 2] - q[2];
        double d2 = dx * dx + dy * dy + dz * dz;
        if (cnt == k && d2 >= best[k - 1]) continue;
        int j = cnt < k ? cnt++ : k - 1;
        for (; j > 0 && best[j - 1] > d2; j--) best[j] = best[j - 1];
        best[j] = d2;
    }
    return best[cnt - 1];
}

static double brute_time_per_query(const double *p, int64_t n, int k, int nq)
{
    volatile double sink = 0;
    double t = e3g_now();
    for (int i = 0; i < nq; i++) sink += brute_knn(p, n, p + 3 * (int64_t)(i * 7919 % n), k);
    (void)sink;
    return (e3g_now() - t) / nq;
}

/* The grid KNN on the same points, k = 3, against the Embree rows (checked equal) whose query
 * plus build took embree_s. */
static void bench_knn_grid(const e3g_knn *t, const double *p, int64_t n, double embree_s)
{
    e3g_err err = {{0}};
    int32_t *ei = malloc(sizeof(int32_t) * n * 3), *gi = malloc(sizeof(int32_t) * n * 3);
    double *ed = malloc(sizeof(double) * n * 3), *gd = malloc(sizeof(double) * n * 3);
    e3g_knn_query_self(t, 3, ei, ed, &err);
    double best = INFINITY;
    for (int r = 0; r < g_reps; r++) {
        double t0 = e3g_now();
        e3g_knn_self_grid(p, n, 3, gi, gd, &err);
        best = fmin(best, e3g_now() - t0);
    }
    if (memcmp(ei, gi, sizeof(int32_t) * n * 3) || memcmp(ed, gd, sizeof(double) * n * 3))
        fprintf(stderr, "bench_bake: the grid's rows differ from the Embree ones\n");
    printf("knn3_grid_all_%lldk: %.1f ms\n", (long long)(n / 1000), 1e3 * best);
    printf("knn3_grid_speedup: %.1f x\n", embree_s / best);
    free(ei);
    free(gi);
    free(ed);
    free(gd);
}

static void bench_knn(const e3g_dense *d, int64_t n)
{
    double *p = surface_points(d, n);
    e3g_err err = {{0}};
    double build = INFINITY;
    e3g_knn *t = NULL;
    for (int r = 0; r < g_reps; r++) {
        double t0 = e3g_now();
        e3g_knn *x = e3g_knn_new(NULL, p, n, &err);
        build = fmin(build, e3g_now() - t0);
        if (t) e3g_knn_free(t);
        t = x;
    }
    printf("knn_build_%lldk: %.1f ms\n", (long long)(n / 1000), 1e3 * build);
    int32_t *idx = malloc(sizeof(int32_t) * n * 10);
    for (int k = 3; k <= 10; k += 7) {
        double best = INFINITY;
        for (int r = 0; r < g_reps; r++) {
            double t0 = e3g_now();
            e3g_knn_query_self(t, k, idx, NULL, &err);
            best = fmin(best, e3g_now() - t0);
        }
        double brute = brute_time_per_query(p, n, k + 1, 100);
        printf("knn%d_all_%lldk: %.1f ms\n", k, (long long)(n / 1000), 1e3 * best);
        printf("knn%d_all_%lldk_with_build: %.1f ms\n", k, (long long)(n / 1000),
               1e3 * (best + build));
        printf("knn%d_%lldk_rate: %.0f queries/s\n", k, (long long)(n / 1000), n / best);
        printf("knn%d_%lldk_vs_brute: %.0f ratio\n", k, (long long)(n / 1000),
               brute / (best / n));
        if (k == 3) bench_knn_grid(t, p, n, best + build);
    }
    free(idx);
    e3g_knn_free(t);
    free(p);
}

static void bench_volume(const e3g_dense *d)
{
    e3g_err err = {{0}};
    e3g_volume_opts o;
    e3g_volume_opts_default(&o);
    double best = INFINITY;
    for (int r = 0; r < g_reps; r++) {
        e3g_skin_volume *v = NULL;
        double t0 = e3g_now();
        if (e3g_volume_bake(NULL, d->vertices, d->weights, d->nv, &o, &v, &err)) {
            fprintf(stderr, "bench_bake: %s\n", err.msg);
            return;
        }
        best = fmin(best, e3g_now() - t0);
        e3g_skin_volume_free(v);
    }
    int64_t nvox = (int64_t)o.d * o.h * o.w;
    double brute = brute_time_per_query(d->vertices, d->nv, o.k, 100);
    printf("volume_voxels: %lld voxels\nvolume_vertices: %d vertices\n", (long long)nvox, d->nv);
    printf("volume_bake_16x64x64_k10: %.1f ms\n", 1e3 * best);
    printf("volume_bake_vs_brute: %.0f ratio\n", brute / (best / nvox));
}

static void bench_closest(const e3g_dense *d)
{
    e3g_err err = {{0}};
    int64_t nq = 100000;
    double *q = surface_points(d, nq);
    for (int64_t i = 0; i < 3 * nq; i++) q[i] += 0.02 * (urand() - 0.5);
    e3g_closest *c = e3g_closest_new(NULL, d->vertices, d->nv, d->faces, d->nf, &err);
    e3g_closest_hit *h = malloc(sizeof *h * nq);
    double best = INFINITY;
    for (int r = 0; r < g_reps; r++) {
        double t0 = e3g_now();
        e3g_closest_query_many(c, q, nq, h);
        best = fmin(best, e3g_now() - t0);
    }
    int nb = 20;
    volatile double sink = 0;
    double t0 = e3g_now();
    for (int i = 0; i < nb; i++) {
        double m = INFINITY, pt[3], b[3];
        for (int t = 0; t < d->nf; t++)
            m = fmin(m, e3g_closest_on_triangle(q + 3 * i, d->vertices + 3 * d->faces[3 * t],
                                                d->vertices + 3 * d->faces[3 * t + 1],
                                                d->vertices + 3 * d->faces[3 * t + 2], pt, b));
        sink += m;
    }
    double brute = (e3g_now() - t0) / nb;
    printf("closest_%dk_triangles_rate: %.0f queries/s\n", d->nf / 1000, nq / best);
    printf("closest_vs_brute: %.0f ratio\n", brute / (best / nq));
    free(h);
    free(q);
    e3g_closest_free(c);
}

static void bench_uvmap_scales(const e3g_dense *d)
{
    e3g_err err = {{0}};
    double best = INFINITY, sbest = INFINITY;
    double *scale = malloc(sizeof(double) * d->nf);
    for (int r = 0; r < g_reps; r++) {
        e3g_uvmap *m = NULL;
        double t0 = e3g_now();
        e3g_uvmap_bake(NULL, d, 256, 256, 0, &m, &err);
        best = fmin(best, e3g_now() - t0);
        e3g_uvmap_free(m);
        t0 = e3g_now();
        e3g_initial_scales(NULL, d->anchor_position, d->nf, scale, &err);
        sbest = fmin(sbest, e3g_now() - t0);
    }
    printf("uvmap_256: %.1f ms\n", 1e3 * best);
    printf("initial_scales_%dk_anchors: %.1f ms\n", d->nf / 1000, 1e3 * sbest);
    free(scale);
}

/* The posed base scales on the dense anchors (float, as train holds posed centres). */
static void bench_posed_scales(const e3g_dense *d)
{
    e3g_err err = {{0}};
    float *pos = malloc(sizeof(float) * 3 * d->nf), *scale = malloc(sizeof(float) * d->nf);
    for (int64_t i = 0; i < 3 * (int64_t)d->nf; i++) pos[i] = (float)d->anchor_position[i];
    double best = INFINITY;
    for (int r = 0; r < g_reps; r++) {
        double t0 = e3g_now();
        if (e3g_posed_scales(pos, d->nf, scale, &err)) {
            fprintf(stderr, "bench_bake: %s\n", err.msg);
            break;
        }
        best = fmin(best, e3g_now() - t0);
    }
    printf("posed_scales_%dk: %.1f ms\n", d->nf / 1000, 1e3 * best);
    /* the same search by Embree (build and query, k = 3) for the ratio */
    double *p = malloc(sizeof(double) * 3 * d->nf), ebest = INFINITY;
    double *d2 = malloc(sizeof(double) * 3 * d->nf);
    int32_t *idx = malloc(sizeof(int32_t) * 3 * d->nf);
    for (int64_t i = 0; i < 3 * (int64_t)d->nf; i++) p[i] = pos[i];
    for (int r = 0; r < g_reps; r++) {
        double t0 = e3g_now();
        e3g_knn *t = e3g_knn_new(NULL, p, d->nf, &err);
        e3g_knn_query_self(t, 3, idx, d2, &err);
        ebest = fmin(ebest, e3g_now() - t0);
        e3g_knn_free(t);
    }
    printf("posed_scales_%dk_embree: %.1f ms\n", d->nf / 1000, 1e3 * ebest);
    printf("posed_scales_speedup: %.1f x\n", ebest / best);
    free(p);
    free(d2);
    free(idx);
    free(pos);
    free(scale);
}

int main(void)
{
    e3g_log_set_level(E3G_LOG_WARN);
    const char *reps = getenv("E3G_BENCH_REPS");
    if (reps && atoi(reps) > 0) g_reps = atoi(reps);
    e3g_err err = {{0}};
    e3g_synth_opts so;
    e3g_synth_opts_default(&so);
    e3g_body *b = NULL;
    e3g_dense *d = NULL;
    e3g_dense_opts o;
    e3g_dense_opts_default(&o);
    o.level = 1;
    o.posedirs = 0;
    if (e3g_synth_body_build(&so, &b, &err) || e3g_dense_build(b, &o, &d, &err)) {
        fprintf(stderr, "bench_bake: synthetic body: %s\n", err.msg);
        return 1;
    }
    printf("threads: %d threads\n", e3g_threads_get());
    /* E3G_BENCH_ONLY=knn: only the 100k KNN figures and the posed scales */
    const char *only = getenv("E3G_BENCH_ONLY");
    int all = !only || strcmp(only, "knn") != 0;
    bench_knn(d, 100000);
    if (all) {
        bench_knn(d, 300000);
        bench_volume(d);
        bench_closest(d);
        bench_uvmap_scales(d);
    }
    bench_posed_scales(d);
    e3g_dense_free(d);
    e3g_body_free(b);
    return 0;
}

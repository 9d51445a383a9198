/* bench_subdiv.c — refinement time of the subdiv stage on the synthetic body, levels 1 and 2:
 * Far refiner build, stencil table, each refined quantity (template, UVs, weights, shapedirs,
 * posedirs), anchors, and the whole e3g_dense_build (linear; also Loop at level 1); best of a few
 * repetitions. Also Far's linear template split against a plain C midpoint split (edge map by
 * sorting) in the same process.
 * Prints one `name: value unit` line per figure. E3G_BENCH_REPS overrides the repetitions. */
#include "log.h"
#include "dense_build.h"
#include "osd_bridge.h"
#include "synth_body.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

enum { T_REFINER, T_STENCILS, T_TEMPLATE, T_UV, T_WEIGHTS, T_SHAPEDIRS, T_POSEDIRS, T_ANCHORS,
       T_TOTAL, T_COUNT };
static const char *const t_names[T_COUNT] = {"refiner", "stencils", "template", "uv", "weights",
                                             "shapedirs", "posedirs", "anchors", "total"};

static void keep_min(double *best, double t)
{
    if (*best < 0 || t < *best) *best = t;
}

/* One repetition of the separate steps, each timed on its own; returns 0 or -1. */
static int time_steps(const e3g_body *b, int level, double best[T_COUNT], int *nv, int *nf)
{
    e3g_err err = {{0}};
    e3g_osd *h = NULL;
    e3g_osd_stencils st;
    double t = e3g_now();
    if (e3g_osd_create(b->nv, b->nf, b->faces, b->nvt, b->ft, E3G_OSD_LINEAR, level, &h, &err))
        goto fail;
    keep_min(&best[T_REFINER], e3g_now() - t);
    t = e3g_now();
    if (e3g_osd_get_stencils(h, &st, &err)) goto fail;
    keep_min(&best[T_STENCILS], e3g_now() - t);
    size_t N = (size_t)st.count, P = 3 * E3G_NPOSE_FEAT, S = 3 * (size_t)b->n_shapedirs;
    *nv = (int)N;
    *nf = e3g_osd_num_faces(h);
    double *dd = malloc(sizeof(double) * N * E3G_NJOINTS);
    double *uv = malloc(sizeof(double) * 2 * (size_t)e3g_osd_num_fvar_values(h));
    float *df = malloc(sizeof(float) * N * P);
    t = e3g_now();
    e3g_dense_apply_stencils(&st, b->v_template, 3, NULL, 3, dd, NULL, "template", 0);
    keep_min(&best[T_TEMPLATE], e3g_now() - t);
    t = e3g_now();
    int rc = e3g_osd_refine_fvar(h, b->vt, 2, uv, &err);
    keep_min(&best[T_UV], e3g_now() - t);
    t = e3g_now();
    e3g_dense_apply_stencils(&st, b->weights, E3G_NJOINTS, NULL, E3G_NJOINTS, dd, NULL, "w", 0);
    keep_min(&best[T_WEIGHTS], e3g_now() - t);
    t = e3g_now();
    e3g_dense_apply_stencils(&st, b->shapedirs, (int64_t)S, NULL, (int)S, NULL, df, "s", 0);
    keep_min(&best[T_SHAPEDIRS], e3g_now() - t);
    t = e3g_now();
    e3g_dense_apply_stencils(&st, b->posedirs, (int64_t)P, NULL, (int)P, NULL, df, "p", 0);
    keep_min(&best[T_POSEDIRS], e3g_now() - t);
    free(dd);
    free(uv);
    free(df);
    e3g_osd_free(h);
    h = NULL;
    if (rc) goto fail;
    return 0;
fail:
    fprintf(stderr, "bench_subdiv: %s\n", err.msg);
    e3g_osd_free(h);
    return -1;
}

/* The whole build (posedirs on), then the anchors once more on its result. */
static int time_build(const e3g_body *b, int level, e3g_osd_scheme s, double best[T_COUNT])
{
    e3g_dense_opts o;
    e3g_dense_opts_default(&o);
    o.level = level;
    o.scheme = s;
    e3g_err err = {{0}};
    e3g_dense *d = NULL;
    double t = e3g_now();
    if (e3g_dense_build(b, &o, &d, &err)) {
        fprintf(stderr, "bench_subdiv: %s\n", err.msg);
        return -1;
    }
    keep_min(&best[T_TOTAL], e3g_now() - t);
    t = e3g_now();
    int rc = e3g_dense_compute_anchors(d, 0, &err);
    keep_min(&best[T_ANCHORS], e3g_now() - t);
    e3g_dense_free(d);
    return rc;
}

/* ---- the baseline: a plain midpoint split ---- */

static int cmp_i64(const void *a, const void *b)
{
    int64_t x = *(const int64_t *)a, y = *(const int64_t *)b;
    return (x > y) - (x < y);
}

static int64_t edge_key(int32_t a, int32_t b)
{
    return a < b ? ((int64_t)a << 32) | (uint32_t)b : ((int64_t)b << 32) | (uint32_t)a;
}

static int32_t edge_index(const int64_t *keys, int64_t n, int64_t key)
{
    int64_t lo = 0, hi = n - 1;
    while (lo < hi) {
        int64_t mid = (lo + hi) / 2;
        if (keys[mid] < key) lo = mid + 1;
        else hi = mid;
    }
    return (int32_t)lo;
}

/* One 1 -> 4 split of (v, f): edges sorted and deduplicated, one midpoint per edge. */
static void naive_split(int nv, int nf, const double *v, const int32_t *f, double **vo,
                        int32_t **fo, int *nvo)
{
    int64_t *keys = malloc(sizeof(int64_t) * 3 * (size_t)nf), ne = 0;
    for (int i = 0; i < nf; i++)
        for (int c = 0; c < 3; c++)
            keys[3 * i + c] = edge_key(f[3 * i + c], f[3 * i + (c + 1) % 3]);
    qsort(keys, 3 * (size_t)nf, sizeof *keys, cmp_i64);
    for (int64_t i = 0; i < 3 * (int64_t)nf; i++)
        if (i == 0 || keys[i] != keys[i - 1]) keys[ne++] = keys[i];
    *nvo = nv + (int)ne;
    double *out = malloc(sizeof(double) * 3 * (size_t)*nvo);
    memcpy(out, v, sizeof(double) * 3 * (size_t)nv);
    for (int64_t e = 0; e < ne; e++) {
        int32_t a = (int32_t)(keys[e] >> 32), b = (int32_t)(keys[e] & 0xffffffff);
        for (int q = 0; q < 3; q++) out[3 * (nv + e) + q] = 0.5 * v[3 * a + q] + 0.5 * v[3 * b + q];
    }
    int32_t *fn = malloc(sizeof(int32_t) * 12 * (size_t)nf);
    for (int i = 0; i < nf; i++) {
        const int32_t *t = f + 3 * i;
        int32_t m[3];
        for (int c = 0; c < 3; c++)
            m[c] = nv + edge_index(keys, ne, edge_key(t[c], t[(c + 1) % 3]));
        int32_t q[12] = {t[0], m[0], m[2], t[1], m[1], m[0], t[2], m[2], m[1], m[0], m[1], m[2]};
        memcpy(fn + 12 * i, q, sizeof q);
    }
    free(keys);
    *vo = out;
    *fo = fn;
}

static double time_naive(const e3g_body *b, int *nvo)
{
    double *v = NULL;
    int32_t *f = NULL;
    double t = e3g_now();
    naive_split(b->nv, b->nf, b->v_template, b->faces, &v, &f, nvo);
    t = e3g_now() - t;
    free(v);
    free(f);
    return t;
}

int main(void)
{
    e3g_log_set_program("bench_subdiv");
    e3g_log_set_level(E3G_LOG_WARN);
    const char *env = getenv("E3G_BENCH_REPS");
    int reps = env && atoi(env) > 0 ? atoi(env) : 3;
    e3g_synth_opts so;
    e3g_synth_opts_default(&so);
    e3g_body *b = NULL;
    e3g_err err = {{0}};
    if (e3g_synth_body_build(&so, &b, &err)) {
        fprintf(stderr, "bench_subdiv: synthetic body: %s\n", err.msg);
        return 1;
    }
    printf("subdiv_base_vertices: %d vertices\nsubdiv_base_faces: %d faces\n", b->nv, b->nf);
    for (int level = 1; level <= 2; level++) {
        double best[T_COUNT];
        int nv = 0, nf = 0;
        for (int i = 0; i < T_COUNT; i++) best[i] = -1;
        /* level 2 holds ~3 GB of posedirs at once: fewer repetitions */
        for (int r = 0; r < (level == 1 ? reps : (reps + 1) / 2); r++)
            if (time_steps(b, level, best, &nv, &nf) ||
                time_build(b, level, E3G_OSD_LINEAR, best)) {
                e3g_body_free(b);
                return 1;
            }
        for (int i = 0; i < T_COUNT; i++)
            printf("subdiv_level%d_%s: %.1f ms\n", level, t_names[i], 1e3 * best[i]);
        printf("subdiv_level%d_vertices: %d vertices\nsubdiv_level%d_faces: %d faces\n", level, nv,
               level, nf);
        if (level == 1) {
            /* Far's linear split of the template (refiner + stencils + applying them) against the
             * plain split; > 1 means Far is slower for this one job. */
            double naive = -1;
            int nvo = 0;
            for (int r = 0; r < reps; r++) keep_min(&naive, time_naive(b, &nvo));
            if (nvo != nv) fprintf(stderr, "bench_subdiv: naive split has %d vertices\n", nvo);
            printf("subdiv_level1_naive_template: %.1f ms\n", 1e3 * naive);
            printf("subdiv_level1_linear_vs_naive: %.2f ratio\n",
                   (best[T_REFINER] + best[T_STENCILS] + best[T_TEMPLATE]) / naive);
            double loop[T_COUNT];
            for (int i = 0; i < T_COUNT; i++) loop[i] = -1;
            for (int r = 0; r < reps; r++)
                if (time_build(b, 1, E3G_OSD_LOOP, loop)) {
                    e3g_body_free(b);
                    return 1;
                }
            printf("subdiv_level1_loop_total: %.1f ms\n", 1e3 * loop[T_TOTAL]);
        }
    }
    e3g_body_free(b);
    return 0;
}

/* bench_raster.c — speed of the splat rasterizer (core/splat.h) on the synthetic scene:
 * N Gaussians uniform in [-1.5,1.5]^2 x [2,4], camera at the origin looking down +z, 60 degree
 * field of view, scales exp(log U(0.004,0.016) + 0.3 N(0,1)), random rotations, opacity
 * sigmoid(N(0,1)), random rgb; N = 100k, 300k at 512^2 and 1024^2. Forward, forward+backward,
 * frames/s, the stage profile, and a plain single-threaded per-Gaussian bounding-box renderer
 * (same projection, depth sort, blend into each splat's box) as the baseline, same scene, same run;
 * at 100k 512^2 also forward and forward+backward with precomputed covariances (g->cov3 made
 * from the same scales and rotations).
 * Prints `name: value unit` lines. E3G_BENCH_REPS sets the repetitions (best is kept);
 * E3G_BENCH_PNG=path writes the 100k 1024^2 frame; E3G_BENCH_CASE=100k_1024 (say) runs one case. */
#include "image.h"
#include "log.h"
#include "splat.h"
#include "threads.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static uint64_t rng = 0x9E3779B97F4A7C15ull;

static double urand(void)
{
    uint64_t z = (rng += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    z ^= z >> 31;
    return ((double)(z >> 11) + 0.5) / 9007199254740992.0;
}

static double nrand(void) { return sqrt(-2 * log(urand())) * cos(2 * M_PI * urand()); }

static e3g_gaussians *make_scene(int64_t n)
{
    e3g_gaussians *g = e3g_calloc(1, sizeof *g);
    g->n = n;
    g->pos = e3g_malloc(sizeof(float) * 3 * (size_t)n);
    g->scale = e3g_malloc(sizeof(float) * 3 * (size_t)n);
    g->rot = e3g_malloc(sizeof(float) * 4 * (size_t)n);
    g->opacity = e3g_malloc(sizeof(float) * (size_t)n);
    g->rgb = e3g_malloc(sizeof(float) * 3 * (size_t)n);
    for (int64_t i = 0; i < n; i++) {
        g->pos[3 * i] = (float)(-1.5 + 3 * urand());
        g->pos[3 * i + 1] = (float)(-1.5 + 3 * urand());
        g->pos[3 * i + 2] = (float)(2 + 2 * urand());
        for (int k = 0; k < 3; k++)
            g->scale[3 * i + k] = (float)exp(log(0.004 + 0.012 * urand()) + 0.3 * nrand());
        double q[4], qn = 0;
        for (int k = 0; k < 4; k++)
            q[k] = nrand(), qn += q[k] * q[k];
        for (int k = 0; k < 4; k++)
            g->rot[4 * i + k] = (float)(q[k] / sqrt(qn));
        g->opacity[i] = (float)(1 / (1 + exp(-nrand())));
        for (int k = 0; k < 3; k++)
            g->rgb[3 * i + k] = (float)urand();
    }
    return g;
}

static void free_scene(e3g_gaussians *g)
{
    free(g->pos), free(g->scale), free(g->rot), free(g->opacity), free(g->rgb), free(g->cov3);
    free(g);
}

/* ---- the baseline: one Gaussian at a time over its bounding box, single-threaded ---------- */

typedef struct bsplat {
    float u, v, A, B, C, o, z, rgb[3];
    int r;
} bsplat;

static int cmp_depth(const void *a, const void *b)
{
    float x = ((const bsplat *)a)->z, y = ((const bsplat *)b)->z;
    return x < y ? -1 : x > y;
}

static int baseline_project(const e3g_camera *cam, const e3g_gaussians *g, int64_t i, bsplat *s)
{
    const float *p = g->pos + 3 * i, *q = g->rot + 4 * i, *sc = g->scale + 3 * i;
    float t[3];
    for (int r = 0; r < 3; r++)
        t[r] = (float)(cam->R[3 * r] * p[0] + cam->R[3 * r + 1] * p[1] + cam->R[3 * r + 2] * p[2] +
                       cam->t[r]);
    if (t[2] <= 0.2f)
        return 0;
    float n = sqrtf(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    float w = q[0] / n, x = q[1] / n, y = q[2] / n, z = q[3] / n;
    float R[3][3] = {{1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)},
                     {2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)},
                     {2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)}};
    float fx = (float)cam->fx, fy = (float)cam->fy;
    float lx = 1.3f * cam->width / (2 * fx), ly = 1.3f * cam->height / (2 * fy);
    float tx = fminf(lx, fmaxf(-lx, t[0] / t[2])) * t[2];
    float ty = fminf(ly, fmaxf(-ly, t[1] / t[2])) * t[2];
    float J[2][3] = {{fx / t[2], 0, -fx * tx / (t[2] * t[2])}, {0, fy / t[2], -fy * ty / (t[2] * t[2])}};
    float M[2][3]; /* J W (RS) */
    for (int a = 0; a < 2; a++)
        for (int b = 0; b < 3; b++) {
            float acc = 0;
            for (int k = 0; k < 3; k++) {
                float wr = 0;
                for (int l = 0; l < 3; l++)
                    wr += (float)cam->R[3 * k + l] * R[l][b];
                acc += J[a][k] * wr;
            }
            M[a][b] = acc * sc[b];
        }
    float a = 0.3f, b = 0, c = 0.3f;
    for (int k = 0; k < 3; k++)
        a += M[0][k] * M[0][k], b += M[0][k] * M[1][k], c += M[1][k] * M[1][k];
    float det = a * c - b * b;
    if (det == 0)
        return 0;
    float mid = 0.5f * (a + c);
    s->r = (int)ceilf(3 * sqrtf(mid + sqrtf(fmaxf(0.1f, mid * mid - det))));
    s->A = c / det, s->B = -b / det, s->C = a / det;
    s->u = fx * t[0] / t[2] + (float)cam->cx, s->v = fy * t[1] / t[2] + (float)cam->cy;
    s->o = g->opacity[i], s->z = t[2];
    memcpy(s->rgb, g->rgb + 3 * i, sizeof s->rgb);
    return 1;
}

static void baseline_render(const e3g_camera *cam, const e3g_gaussians *g, const float bg[3],
                            float *rgb, float *T, bsplat *sp)
{
    int W = cam->width, H = cam->height;
    int64_t m = 0;
    for (int64_t i = 0; i < g->n; i++)
        m += baseline_project(cam, g, i, &sp[m]);
    qsort(sp, (size_t)m, sizeof *sp, cmp_depth);
    for (int64_t k = 0; k < (int64_t)W * H; k++)
        T[k] = 1, rgb[3 * k] = rgb[3 * k + 1] = rgb[3 * k + 2] = 0;
    for (int64_t k = 0; k < m; k++) {
        const bsplat *s = &sp[k];
        int x0 = (int)fmaxf(0, s->u - s->r), x1 = (int)fminf((float)W, s->u + s->r + 1);
        int y0 = (int)fmaxf(0, s->v - s->r), y1 = (int)fminf((float)H, s->v + s->r + 1);
        for (int y = y0; y < y1; y++)
            for (int x = x0; x < x1; x++) {
                int64_t p = (int64_t)y * W + x;
                float dx = s->u - (x + 0.5f), dy = s->v - (y + 0.5f);
                float power = -0.5f * (s->A * dx * dx + s->C * dy * dy) - s->B * dx * dy;
                if (power > 0 || T[p] < 0.0001f)
                    continue;
                float a = fminf(0.99f, s->o * expf(power));
                if (a < 1.0f / 255)
                    continue;
                float tT = T[p] * (1 - a);
                if (tT < 0.0001f) {
                    T[p] = 0; /* done: nothing further is blended here */
                    continue;
                }
                for (int ch = 0; ch < 3; ch++)
                    rgb[3 * p + ch] += s->rgb[ch] * a * T[p];
                T[p] = tT;
            }
    }
    for (int64_t k = 0; k < (int64_t)W * H; k++)
        for (int ch = 0; ch < 3; ch++)
            rgb[3 * k + ch] += T[k] * bg[ch];
}

/* ---- runs ---------------------------------------------------------------------------------- */

static void keep_min(double *best, double t)
{
    if (*best < 0 || t < *best)
        *best = t;
}

/* g->cov3 = R diag(s^2) R^T of each Gaussian, in double, rounded: the same scene for the
 * precomputed-covariance path (the avatar model's). */
static void set_cov3(e3g_gaussians *g)
{
    e3g_gaussians_alloc_cov3(g);
    static const int idx[6][2] = {{0, 0}, {0, 1}, {0, 2}, {1, 1}, {1, 2}, {2, 2}};
    for (int64_t i = 0; i < g->n; i++) {
        float R[9];
        e3g_quat_to_matrix(g->rot + 4 * i, R);
        for (int e = 0; e < 6; e++) {
            double acc = 0;
            for (int k = 0; k < 3; k++) {
                double s = g->scale[3 * i + k];
                acc += (double)R[3 * idx[e][0] + k] * R[3 * idx[e][1] + k] * s * s;
            }
            g->cov3[6 * i + e] = (float)acc;
        }
    }
}

/* Forward and forward+backward of the cov3 path on g (best of reps: t[0], t[1]), and its
 * largest pixel difference from the scale / rotation frame ref (t[2]). */
static int bench_cov3(e3g_splat_ws *ws, const e3g_camera *cam, e3g_gaussians *g, const float bg[3],
                      const float *ref, const float *drgb, const float *dalpha, float *gr,
                      int reps, double t[3])
{
    size_t np = (size_t)cam->width * cam->height;
    int64_t n = g->n;
    float *rgb = e3g_malloc(np * 3 * sizeof(float)), *alpha = e3g_malloc(np * sizeof(float));
    e3g_splat_grads out = {gr, NULL, NULL, gr + 3 * n, gr + 4 * n, NULL, gr + 7 * n};
    e3g_err err;
    set_cov3(g);
    double fwd = -1, fb = -1;
    int rc = 0;
    for (int r = 0; r < reps && rc == 0; r++) {
        double t0 = e3g_now();
        rc |= e3g_splat_forward(ws, cam, g, bg, rgb, alpha, NULL, &err);
        double t1 = e3g_now();
        rc |= e3g_splat_forward(ws, cam, g, bg, rgb, alpha, NULL, &err);
        rc |= e3g_splat_backward(ws, cam, g, bg, drgb, dalpha, &out, &err);
        double t2 = e3g_now();
        keep_min(&fwd, t1 - t0);
        keep_min(&fb, t2 - t1);
    }
    free(g->cov3);
    g->cov3 = NULL;
    if (rc) {
        fprintf(stderr, "bench_raster: cov3: %s\n", err.msg);
        free(rgb), free(alpha);
        return -1;
    }
    double maxdiff = 0;
    for (size_t k = 0; k < np * 3; k++)
        maxdiff = fmax(maxdiff, fabs(rgb[k] - ref[k]));
    t[0] = fwd, t[1] = fb, t[2] = maxdiff;
    free(rgb), free(alpha);
    return 0;
}

static int bench_one(int64_t n, int res, int reps)
{
    e3g_gaussians *g = make_scene(n);
    e3g_camera cam;
    memset(&cam, 0, sizeof cam);
    e3g_camera_intrinsics_fov(&cam, res, res, M_PI / 3);
    cam.R[0] = cam.R[4] = cam.R[8] = 1;
    size_t np = (size_t)res * res;
    float *rgb = e3g_malloc(np * 3 * sizeof(float)), *alpha = e3g_malloc(np * sizeof(float));
    float *drgb = e3g_malloc(np * 3 * sizeof(float)), *dalpha = e3g_malloc(np * sizeof(float));
    for (size_t k = 0; k < np * 3; k++)
        drgb[k] = (float)(urand() - 0.5);
    for (size_t k = 0; k < np; k++)
        dalpha[k] = (float)(urand() - 0.5);
    float *gr = e3g_malloc(sizeof(float) * 16 * (size_t)n);
    e3g_splat_grads out = {gr, gr + 3 * n, gr + 6 * n, gr + 10 * n, gr + 11 * n, gr + 14 * n,
                           NULL};
    float bg[3] = {1, 1, 1};
    e3g_splat_ws *ws = e3g_splat_ws_new();
    e3g_err err;
    double fwd = -1, fb = -1, base = -1, st_best[8];
    e3g_splat_stats st, best_st = {0};
    for (int k = 0; k < 8; k++)
        st_best[k] = -1;
    int rc = 0;
    for (int r = 0; r < reps && rc == 0; r++) {
        double t0 = e3g_now();
        rc |= e3g_splat_forward(ws, &cam, g, bg, rgb, alpha, NULL, &err);
        double t1 = e3g_now();
        rc |= e3g_splat_forward(ws, &cam, g, bg, rgb, alpha, NULL, &err);
        e3g_splat_get_stats(ws, &st);
        rc |= e3g_splat_backward(ws, &cam, g, bg, drgb, dalpha, &out, &err);
        double t2 = e3g_now();
        keep_min(&fwd, t1 - t0);
        keep_min(&fb, t2 - t1);
        e3g_splat_stats sb;
        e3g_splat_get_stats(ws, &sb);
        double v[7] = {st.t_preprocess, st.t_keys, st.t_sort, st.t_ranges, st.t_raster,
                       sb.t_bwd_raster, sb.t_bwd_chain};
        for (int k = 0; k < 7; k++)
            keep_min(&st_best[k], v[k]);
        best_st = st;
    }
    if (rc) {
        fprintf(stderr, "bench_raster: %s\n", err.msg);
        return -1;
    }
    char tag[32];
    snprintf(tag, sizeof tag, "%lldk_%d", (long long)(n / 1000), res);
    /* the precomputed-covariance path, on the smallest case (gr holds 16 n floats); before the
     * baseline, which draws into drgb */
    double cov3_t[3] = {-1, -1, -1};
    if (n == 100000 && res == 512 &&
        bench_cov3(ws, &cam, g, bg, rgb, drgb, dalpha, gr, reps, cov3_t))
        return -1;
    if (n == 100000 && res == 1024 && getenv("E3G_BENCH_PNG")) {
        if (e3g_image_write(getenv("E3G_BENCH_PNG"), rgb, res, res, 3, &err))
            fprintf(stderr, "bench_raster: %s\n", err.msg);
    }
    float *T = e3g_malloc(np * sizeof(float));
    bsplat *sp = e3g_malloc(sizeof(bsplat) * (size_t)n);
    int breps = reps < 2 ? reps : 2; /* the baseline is slow and steady */
    for (int r = 0; r < breps; r++) {
        double t0 = e3g_now();
        baseline_render(&cam, g, bg, drgb, T, sp);
        keep_min(&base, e3g_now() - t0);
    }
    double maxdiff = 0; /* the baseline draws the same picture, up to the tile-margin rule */
    for (size_t k = 0; k < np * 3; k++)
        maxdiff += fabs(drgb[k] - rgb[k]);
    printf("raster_fwd_%s: %.2f ms\n", tag, fwd * 1e3);
    printf("raster_fwdbwd_%s: %.2f ms\n", tag, fb * 1e3);
    if (cov3_t[0] >= 0) { /* largest pixel difference: a few 1/255 decisions move */
        printf("raster_fwd_cov3_%s: %.2f ms\n", tag, cov3_t[0] * 1e3);
        printf("raster_fwdbwd_cov3_%s: %.2f ms\n", tag, cov3_t[1] * 1e3);
        printf("raster_cov3_maxdiff_%s: %.2g value\n", tag, cov3_t[2]);
    }
    printf("raster_fps_%s: %.1f fps\n", tag, 1.0 / fwd);
    printf("raster_baseline_%s: %.2f ms\n", tag, base * 1e3);
    printf("raster_speedup_%s: %.2f ratio\n", tag, base / fwd);
    printf("raster_baseline_meandiff_%s: %.2g value\n", tag, maxdiff / (double)(np * 3));
    static const char *const names[7] = {"preprocess", "offsets", "sort", "bin", "blend",
                                         "bwd_replay", "bwd_chain"};
    for (int k = 0; k < 7; k++)
        printf("raster_%s_%s: %.2f ms\n", names[k], tag, st_best[k] * 1e3);
    printf("raster_visible_%s: %lld count\n", tag, (long long)best_st.n_visible);
    printf("raster_keys_%s: %lld count\n", tag, (long long)best_st.n_keys);
    fflush(stdout);
    free(T), free(sp), free(rgb), free(alpha), free(drgb), free(dalpha), free(gr);
    e3g_splat_ws_free(ws);
    free_scene(g);
    return 0;
}

int main(void)
{
    int reps = 5;
    const char *env = getenv("E3G_BENCH_REPS");
    if (env && atoi(env) > 0)
        reps = atoi(env);
    printf("raster_threads: %d count\n", e3g_threads_get());
    const int64_t ns[2] = {100000, 300000};
    const int res[2] = {512, 1024};
    const char *only = getenv("E3G_BENCH_CASE");
    for (int a = 0; a < 2; a++)
        for (int b = 0; b < 2; b++) {
            char tag[32];
            snprintf(tag, sizeof tag, "%lldk_%d", (long long)(ns[a] / 1000), res[b]);
            if (only && *only && strcmp(only, tag) != 0)
                continue;
            if (bench_one(ns[a], res[b], reps))
                return 1;
        }
    return 0;
}

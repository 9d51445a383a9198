/* test_nn_fast.c — train/nn's fast paths against the plain ones they replace: the Winograd 3x3
 * convolution against im2col (forward, input, weight and bias gradients, several band sizes,
 * borders of every remainder mod 4), each bit-identical for 1 and 2 threads and for an image
 * alone or in a batch; the fused GroupNorm +
 * scale-shift + SiLU against group_norm, mul, add and silu in turn (values and all gradients);
 * the blocked (flash) attention against the plain one (values, gradients, thread count, and
 * arena memory linear in the tokens); the Winograd products' own GEMM kernels (nn_gemm.h, both
 * the AVX2+FMA and the portable path) against a triple loop in double at odd shapes. The
 * finite-difference
 * checks of every op, fast paths included, are in test_nn.c. Shapes are small for ASan runs. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "nn.h"
#include "nn_gemm.h"
#include "nn_impl.h"
#include "threads.h"

static uint64_t rng_state = 777;

static float frand(void) /* U(-1, 1) */
{
    rng_state = rng_state * 6364136223846793005ull + 1442695040888963407ull;
    return (float)((double)(rng_state >> 40) / (double)(1ull << 24) * 2.0 - 1.0);
}

static e3g_nn_tensor *leaf(e3g_nn_params *P, const char *name, int n, int c, int h, int w)
{
    e3g_err err;
    e3g_nn_tensor *t = e3g_nn_param(P, name, n, c, h, w, 0, E3G_NN_INIT_ZERO, 0, &err);
    assert_non_null(t);
    for (int64_t i = 0; i < e3g_nn_numel(t); i++)
        t->v[i] = frand();
    return t;
}

static float *copy_of(const float *v, int64_t n)
{
    float *c = malloc((size_t)n * sizeof *c);
    memcpy(c, v, (size_t)n * sizeof *c);
    return c;
}

/* max |a - b| / max(1, max |b|) */
static double rel_err(const float *a, const float *b, int64_t n)
{
    double d = 0.0, m = 1.0;
    for (int64_t i = 0; i < n; i++) {
        d = fmax(d, fabs((double)a[i] - b[i]));
        m = fmax(m, fabs((double)b[i]));
    }
    return d / m;
}

/* ------------------------------------------------------------------ Winograd vs im2col */

typedef struct {
    float *y, *dx, *dw, *db;
} conv_result;

/* via: the convolution reads x through an identity affine, so its input gradient is a fresh
 * arena buffer (written, not accumulated) rather than a parameter's. */
static conv_result conv_run(e3g_nn_tensor *x, e3g_nn_tensor *w, e3g_nn_tensor *b,
                            const float *seed, int winograd, int band_cols, int threads, int via)
{
    e3g_threads_set(threads);
    e3g_nn_set_conv_winograd_for_tests(winograd);
    e3g_nn_set_conv_band_cols_for_tests(band_cols);
    e3g_nn_graph *g = e3g_nn_graph_create(0);
    memset(x->g, 0, (size_t)e3g_nn_numel(x) * sizeof(float));
    memset(w->g, 0, (size_t)e3g_nn_numel(w) * sizeof(float));
    memset(b->g, 0, (size_t)e3g_nn_numel(b) * sizeof(float));
    e3g_nn_tensor *y = e3g_nn_conv2d(g, via ? e3g_nn_affine(g, x, 1.0f, 0.0f) : x, w, b, 1, 1);
    assert_non_null(y);
    e3g_err err;
    assert_int_equal(e3g_nn_backward_seed(g, y, seed, &err), 0);
    conv_result r = {copy_of(y->v, e3g_nn_numel(y)), copy_of(x->g, e3g_nn_numel(x)),
                     copy_of(w->g, e3g_nn_numel(w)), copy_of(b->g, e3g_nn_numel(b))};
    e3g_nn_graph_free(g);
    e3g_nn_set_conv_band_cols_for_tests(0);
    e3g_nn_set_conv_winograd_for_tests(1);
    e3g_threads_set(0);
    return r;
}

static void conv_result_free(conv_result *r)
{
    free(r->y), free(r->dx), free(r->dw), free(r->db);
}

static void winograd_case(int n, int cin, int h, int wd, int cout, int band_cols, int via)
{
    e3g_nn_params *P = e3g_nn_params_create(1);
    e3g_nn_tensor *x = leaf(P, "x", n, cin, h, wd), *w = leaf(P, "w", cout, cin, 3, 3);
    e3g_nn_tensor *b = leaf(P, "b", cout, 1, 1, 1);
    int64_t ny = (int64_t)n * cout * h * wd;
    float *seed = malloc((size_t)ny * sizeof *seed);
    for (int64_t i = 0; i < ny; i++)
        seed[i] = frand();
    /* x, w, b are parameters: their g arrays belong to the store and receive the gradients */
    conv_result ref = conv_run(x, w, b, seed, 0, 0, 1, via);
    conv_result fast = conv_run(x, w, b, seed, 1, band_cols, 1, via);
    conv_result fast2 = conv_run(x, w, b, seed, 1, band_cols, 2, via);
    /* F(4x4, 3x3) in float32: transform constants up to 8 and 1/24 cost a few ulps per sum of
     * 9 * cin products; 2e-5 of the largest magnitude is ~150 ulps of it. */
    const double tol = 2e-5;
    double ey = rel_err(fast.y, ref.y, ny);
    double ex = rel_err(fast.dx, ref.dx, e3g_nn_numel(x));
    double ew = rel_err(fast.dw, ref.dw, e3g_nn_numel(w));
    double eb = rel_err(fast.db, ref.db, e3g_nn_numel(b));
    if (ey > tol || ex > tol || ew > tol || eb > tol)
        fail_msg("winograd n%d cin%d %dx%d cout%d bands %d: relative errors y %.3g dx %.3g "
                 "dw %.3g db %.3g > %.3g", n, cin, h, wd, cout, band_cols, ey, ex, ew, eb, tol);
    assert_memory_equal(fast.y, fast2.y, (size_t)ny * sizeof(float));
    assert_memory_equal(fast.dx, fast2.dx, (size_t)e3g_nn_numel(x) * sizeof(float));
    assert_memory_equal(fast.dw, fast2.dw, (size_t)e3g_nn_numel(w) * sizeof(float));
    assert_memory_equal(fast.db, fast2.db, (size_t)e3g_nn_numel(b) * sizeof(float));
    conv_result_free(&ref), conv_result_free(&fast), conv_result_free(&fast2);
    free(seed);
    e3g_nn_params_free(P);
}

/* An image's output and input gradient have the same bits whether it is convolved alone or in
 * a batch (the diffusion sampler relies on it). */
static void test_winograd_batch_invariance(void **state)
{
    (void)state;
    const int N = 3, C = 24, S = 20, O = 20;
    e3g_nn_params *P = e3g_nn_params_create(1);
    e3g_nn_tensor *w = leaf(P, "w", O, C, 3, 3), *b = leaf(P, "b", O, 1, 1, 1);
    e3g_nn_tensor *xb = leaf(P, "xb", N, C, S, S);
    int64_t per_in = (int64_t)C * S * S, per_out = (int64_t)O * S * S;
    float *seed = malloc((size_t)(N * per_out) * sizeof *seed);
    for (int64_t i = 0; i < N * per_out; i++)
        seed[i] = frand();
    conv_result all = conv_run(xb, w, b, seed, 1, 0, 2, 1);
    for (int n = 0; n < N; n++) {
        char name[16];
        snprintf(name, sizeof name, "x%d", n);
        e3g_nn_tensor *x1 = leaf(P, name, 1, C, S, S);
        memcpy(x1->v, xb->v + n * per_in, (size_t)per_in * sizeof(float));
        conv_result one = conv_run(x1, w, b, seed + n * per_out, 1, 0, 2, 1);
        assert_memory_equal(one.y, all.y + n * per_out, (size_t)per_out * sizeof(float));
        assert_memory_equal(one.dx, all.dx + n * per_in, (size_t)per_in * sizeof(float));
        conv_result_free(&one);
    }
    conv_result_free(&all);
    free(seed);
    e3g_nn_params_free(P);
}

static void test_winograd_vs_im2col(void **state)
{
    (void)state;
    winograd_case(2, 5, 13, 10, 7, 0, 0);    /* remainders 1 and 2 of the 4x4 tiles */
    winograd_case(2, 5, 13, 10, 7, 16, 0);   /* one tile row per band */
    winograd_case(2, 5, 13, 10, 7, 16, 1);   /* input gradient written, not accumulated */
    winograd_case(1, 3, 2, 3, 4, 0, 0);      /* smaller than one tile */
    winograd_case(3, 16, 8, 8, 16, 0, 1);
    winograd_case(2, 4, 11, 7, 3, 40, 0);    /* remainder 3, bands of several rows */
    winograd_case(1, 33, 16, 16, 20, 64, 0); /* channel runs not a multiple of 16 */
}

/* ------------------------------------------------------------------ fused GroupNorm + scale-shift
 * + SiLU against group_norm, mul, add and silu in turn */

static e3g_nn_tensor *gn_act_composed(e3g_nn_graph *g, e3g_nn_tensor *x, int groups,
                                      e3g_nn_tensor *ga, e3g_nn_tensor *be, e3g_nn_tensor *ss,
                                      int silu)
{
    e3g_nn_tensor *h = e3g_nn_group_norm(g, x, groups, ga, be, 1e-5f);
    if (ss) {
        e3g_nn_tensor *scale = e3g_nn_split(g, ss, 0, x->c);
        e3g_nn_tensor *shift = e3g_nn_split(g, ss, x->c, 2 * x->c);
        h = e3g_nn_add(g, e3g_nn_mul(g, h, e3g_nn_affine(g, scale, 1.0f, 1.0f)), shift);
    }
    return silu ? e3g_nn_silu(g, h) : h;
}

static void gn_act_case(int n, int c, int h, int w, int groups, int with_ss, int silu)
{
    e3g_nn_params *P = e3g_nn_params_create(1);
    e3g_nn_tensor *in[4] = {leaf(P, "x", n, c, h, w), leaf(P, "g", c, 1, 1, 1),
                            leaf(P, "b", c, 1, 1, 1), leaf(P, "ss", n, 2 * c, 1, 1)};
    for (int64_t i = 0; i < e3g_nn_numel(in[0]); i++)
        in[0]->v[i] = 3.0f * in[0]->v[i] + 0.5f;   /* a mean and a spread of their own */
    int64_t ny = (int64_t)n * c * h * w;
    float *seed = malloc((size_t)ny * sizeof *seed);
    for (int64_t i = 0; i < ny; i++)
        seed[i] = frand();
    float *res[2][5];
    int64_t len[5] = {ny, e3g_nn_numel(in[0]), c, c, 2LL * n * c};
    for (int fused = 0; fused < 2; fused++) {
        for (int k = 0; k < 4; k++)
            memset(in[k]->g, 0, (size_t)e3g_nn_numel(in[k]) * sizeof(float));
        e3g_nn_graph *g = e3g_nn_graph_create(0);
        e3g_nn_tensor *ss = with_ss ? in[3] : NULL;
        e3g_nn_tensor *y =
            fused ? e3g_nn_group_norm_act(g, in[0], groups, in[1], in[2], 1e-5f, ss, silu)
                  : gn_act_composed(g, in[0], groups, in[1], in[2], ss, silu);
        assert_non_null(y);
        e3g_err err;
        assert_int_equal(e3g_nn_backward_seed(g, y, seed, &err), 0);
        res[fused][0] = copy_of(y->v, ny);
        for (int k = 0; k < 4; k++)
            res[fused][k + 1] = copy_of(in[k]->g, len[k + 1]);
        e3g_nn_graph_free(g);
    }
    const char *what[5] = {"y", "dx", "dgamma", "dbeta", "dss"};
    for (int k = 0; k < 5; k++) {
        double e = rel_err(res[1][k], res[0][k], len[k]);
        if (e > 1e-5)
            fail_msg("group_norm_act %dx%dx%dx%d ss %d silu %d: %s relative error %.3g > 1e-5", n,
                     c, h, w, with_ss, silu, what[k], e);
        free(res[0][k]), free(res[1][k]);
    }
    free(seed);
    e3g_nn_params_free(P);
}

static void test_group_norm_act_vs_composed(void **state)
{
    (void)state;
    gn_act_case(2, 64, 8, 8, 32, 1, 1);   /* the UNet's scale-shift norm */
    gn_act_case(3, 64, 5, 7, 32, 0, 1);   /* norm1, out.norm */
    gn_act_case(2, 12, 4, 4, 3, 1, 0);
    gn_act_case(1, 8, 6, 6, 4, 0, 0);     /* plain GroupNorm */
}

/* ------------------------------------------------------------------ blocked attention against
 * the plain one that keeps the T x T softmax */

typedef struct {
    float *y, *dqkv;
    size_t used;   /* arena bytes after the forward */
} attn_result;

static attn_result attn_run(e3g_nn_tensor *qkv, int heads, const float *seed, int naive,
                            int threads)
{
    e3g_threads_set(threads);
    e3g_nn_set_attention_naive_for_tests(naive);
    memset(qkv->g, 0, (size_t)e3g_nn_numel(qkv) * sizeof(float));
    e3g_nn_graph *g = e3g_nn_graph_create(0);
    size_t before = e3g_nn_graph_used(g);
    e3g_nn_tensor *y = e3g_nn_attention(g, qkv, heads);
    assert_non_null(y);
    attn_result r = {.used = e3g_nn_graph_used(g) - before};
    e3g_err err;
    assert_int_equal(e3g_nn_backward_seed(g, y, seed, &err), 0);
    r.y = copy_of(y->v, e3g_nn_numel(y));
    r.dqkv = copy_of(qkv->g, e3g_nn_numel(qkv));
    e3g_nn_graph_free(g);
    e3g_nn_set_attention_naive_for_tests(0);
    e3g_threads_set(0);
    return r;
}

static void attn_case(int n, int c, int h, int w, int heads, float amp)
{
    e3g_nn_params *P = e3g_nn_params_create(1);
    e3g_nn_tensor *qkv = leaf(P, "qkv", n, 3 * c, h, w);
    for (int64_t i = 0; i < e3g_nn_numel(qkv); i++)
        qkv->v[i] *= amp;   /* larger logits: the online softmax's rescaling matters */
    int64_t ny = (int64_t)n * c * h * w, T = (int64_t)h * w;
    float *seed = malloc((size_t)ny * sizeof *seed);
    for (int64_t i = 0; i < ny; i++)
        seed[i] = frand();
    attn_result ref = attn_run(qkv, heads, seed, 1, 1);
    attn_result fast = attn_run(qkv, heads, seed, 0, 1);
    attn_result fast2 = attn_run(qkv, heads, seed, 0, 2);
    double ey = rel_err(fast.y, ref.y, ny), eg = rel_err(fast.dqkv, ref.dqkv, 3 * ny);
    if (ey > 1e-5 || eg > 1e-5)
        fail_msg("attention %dx%dx%dx%d heads %d: relative errors y %.3g dqkv %.3g > 1e-5", n, c,
                 h, w, heads, ey, eg);
    assert_memory_equal(fast.y, fast2.y, (size_t)ny * sizeof(float));
    assert_memory_equal(fast.dqkv, fast2.dqkv, (size_t)(3 * ny) * sizeof(float));
    /* The plain forward keeps n * heads * T^2 floats; the blocked one the output and T
     * log-sum-exps per head. */
    size_t linear = (size_t)(ny + (int64_t)n * heads * T) * sizeof(float) + 4096;
    if (fast.used > linear)
        fail_msg("attention T %lld: blocked forward used %zu arena bytes, expected <= %zu",
                 (long long)T, fast.used, linear);
    assert_true(ref.used > (size_t)n * heads * T * T * sizeof(float));
    free(ref.y), free(ref.dqkv), free(fast.y), free(fast.dqkv), free(fast2.y), free(fast2.dqkv);
    free(seed);
    e3g_nn_params_free(P);
}

static void test_attention_blocked_vs_plain(void **state)
{
    (void)state;
    attn_case(2, 8, 3, 3, 2, 1.0f);      /* one block */
    attn_case(1, 8, 13, 23, 2, 3.0f);    /* 299 tokens: 3 x 3 blocks, remainders */
    attn_case(2, 16, 16, 16, 4, 2.0f);   /* the small UNet's 16 x 16 level */
}

/* nn_expf (the vectorisable e^x of the fused SiLU) against exp in double. */
static void test_expf(void **state)
{
    (void)state;
    double worst = 0.0;
    for (int i = 0; i <= 200000; i++) {
        float x = -87.0f + 175.0f * (float)i / 200000.0f;
        double want = exp((double)x), got = nn_expf(x);
        worst = fmax(worst, fabs(got - want) / want);
    }
    if (worst > 3.0 * 5.96e-8)   /* 3 ulp of float (2^-24 relative each) */
        fail_msg("nn_expf: worst relative error %.3g over [-87, 88]", worst);
    assert_float_equal(nn_expf(-1000.0f), nn_expf(-87.0f), 0.0);   /* clamped, no denormals */
    assert_true(nn_expf(1000.0f) < INFINITY);
}


/* ------------------------------------------------------------------ GEMM kernels vs double */

/* A plain row-major M x K matrix as the packed A of nn_gemm.h (padding rows 0). */
static float *pack_a(const float *a, int M, int K)
{
    float *p = calloc(nn_gemm_packed_floats(M, K), sizeof *p);
    for (int m = 0; m < M; m++)
        for (int k = 0; k < K; k++)
            p[(size_t)(m / NN_GEMM_MR) * K * NN_GEMM_MR + (size_t)k * NN_GEMM_MR +
              m % NN_GEMM_MR] = a[(size_t)m * K + k];
    return p;
}

/* Element (r, j) of a rows x (nblk * NR) panel-layout matrix. */
static size_t panel_index(int rows, int r, int j)
{
    return (size_t)(j / NN_GEMM_NR) * nn_gemm_panel_floats(rows) + (size_t)r * NN_GEMM_NR +
           (size_t)(j % NN_GEMM_NR);
}

/* rows x (nblk * NR) random values in panel layout, the gap after each panel set to NaN (a
 * kernel that reads it poisons its result). */
static float *random_panels(int rows, int nblk)
{
    size_t n = nblk * nn_gemm_panel_floats(rows);
    float *p = malloc(n * sizeof *p);
    for (size_t i = 0; i < n; i++)
        p[i] = NAN;
    for (int r = 0; r < rows; r++)
        for (int j = 0; j < nblk * NN_GEMM_NR; j++)
            p[panel_index(rows, r, j)] = frand();
    return p;
}

/* |got - want| within 16 float ulps (2^-24 each) of sum |terms|: far above the rounding of a
 * float sum of these random terms, far below one missing or repeated term (~ sum / K). */
static void expect_close(double got, double want, double absum, const char *what, int i, int j)
{
    if (!(fabs(got - want) <= 16.0 * 5.96e-8 * absum))
        fail_msg("%s (%d, %d): %.9g, expected %.9g (sum of |terms| %.3g)", what, i, j, got, want,
                 absum);
}

static void gemm_panels_case(int M, int K, int nblk)
{
    int N = nblk * NN_GEMM_NR;
    float *a = malloc((size_t)M * K * sizeof *a);
    for (int i = 0; i < M * K; i++)
        a[i] = frand();
    float *A = pack_a(a, M, K), *B = random_panels(K, nblk);
    size_t nc = nblk * nn_gemm_panel_floats(M);
    float *C = malloc(nc * sizeof *C), *C1 = malloc(nn_gemm_panel_floats(M) * sizeof *C1);
    nn_gemm_panels(M, K, nblk, A, B, C);
    for (int m = 0; m < M; m++)
        for (int j = 0; j < N; j++) {
            double want = 0.0, absum = 0.0;
            for (int k = 0; k < K; k++) {
                double t = (double)a[(size_t)m * K + k] * B[panel_index(K, k, j)];
                want += t, absum += fabs(t);
            }
            expect_close(C[panel_index(M, m, j)], want, absum, "nn_gemm_panels", m, j);
        }
    /* each panel alone gives the same bits as in the batch (an image alone or in a batch) */
    for (int jb = 0; jb < nblk; jb++) {
        nn_gemm_panels(M, K, 1, A, B + jb * nn_gemm_panel_floats(K), C1);
        for (int m = 0; m < M; m++)
            assert_memory_equal(C1 + (size_t)m * NN_GEMM_NR,
                                C + jb * nn_gemm_panel_floats(M) + (size_t)m * NN_GEMM_NR,
                                NN_GEMM_NR * sizeof(float));
    }
    free(a), free(A), free(B), free(C), free(C1);
}

static void gemm_dot_case(int M, int N, int nblk)
{
    float *A = random_panels(M, nblk), *B = random_panels(N, nblk);
    int ldc = N + 3;
    float *C = malloc((size_t)M * ldc * sizeof *C);
    float *S = malloc(nn_gemm_dot_scratch_floats(N) * sizeof *S);
    for (int i = 0; i < M * ldc; i++)
        C[i] = -7.0f;   /* the gap between rows stays as it was */
    nn_gemm_dot(M, N, nblk, A, B, C, ldc, NN_GEMM_NR, S);
    for (int m = 0; m < M; m++) {
        for (int n = 0; n < N; n++) {
            double want = 0.0, absum = 0.0;
            for (int j = 0; j < nblk * NN_GEMM_NR; j++) {
                double t = (double)A[panel_index(M, m, j)] * B[panel_index(N, n, j)];
                want += t, absum += fabs(t);
            }
            expect_close(C[(size_t)m * ldc + n], want, absum, "nn_gemm_dot", m, n);
        }
        for (int n = N; n < ldc; n++)
            assert_float_equal(C[(size_t)m * ldc + n], -7.0f, 0.0f);
    }
    free(A), free(B), free(C), free(S);
}

static void gemm_cases(void)
{
    /* rows around MR (6) and the row-group chunk (96), K past its chunk (256), 1..3 panels */
    static const int pm[][3] = {{1, 1, 1}, {5, 3, 2}, {6, 17, 1}, {7, 16, 3}, {13, 64, 2},
                                {64, 257, 1}, {101, 300, 2}};
    for (size_t i = 0; i < sizeof pm / sizeof pm[0]; i++)
        gemm_panels_case(pm[i][0], pm[i][1], pm[i][2]);
    /* M, N around 6 and 16, more panels than a transpose chunk (512 / (N rounded up to 16)) */
    static const int dm[][3] = {{1, 1, 1}, {5, 7, 2}, {6, 16, 3}, {7, 17, 1}, {13, 33, 4},
                                {64, 64, 70}, {19, 300, 3}};
    for (size_t i = 0; i < sizeof dm / sizeof dm[0]; i++)
        gemm_dot_case(dm[i][0], dm[i][1], dm[i][2]);
}

static void test_gemm_vs_double(void **state)
{
    (void)state;
    gemm_cases();                                /* the path this machine takes */
    nn_gemm_force_portable_for_tests(1);
    gemm_cases();                                /* the portable one */
    nn_gemm_force_portable_for_tests(0);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_winograd_vs_im2col),
        cmocka_unit_test(test_winograd_batch_invariance),
        cmocka_unit_test(test_group_norm_act_vs_composed),
        cmocka_unit_test(test_attention_blocked_vs_plain),
        cmocka_unit_test(test_expf),
        cmocka_unit_test(test_gemm_vs_double),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}

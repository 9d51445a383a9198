/* test_nn.c — train/nn: every op's gradients against central finite differences of the forward
 * (the loss is sum(R * out) for a fixed random R, evaluated in double), grid-sample against a
 * hand-computed case, SSIM of identical images, the arena's reuse, a small UNet overfitting one
 * batch, checkpoint save -> load -> identical outputs and optimiser continuation, and identical
 * parameters after training with 1 and 2 threads. Shapes are tiny so ASan runs stay fast. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "nn.h"
#include "nn_impl.h"
#include "nn_optim.h"
#include "nn_unet.h"
#include "npy.h"
#include "threads.h"

/* ------------------------------------------------------------------ helpers */

static uint64_t rng_state = 12345;

static float frand(void) /* U(-1, 1), a generator of the test's own */
{
    rng_state = rng_state * 6364136223846793005ull + 1442695040888963407ull;
    return (float)((double)(rng_state >> 40) / (double)(1ull << 24) * 2.0 - 1.0);
}

static e3g_nn_tensor *leaf(e3g_nn_params *P, const char *name, int n, int c, int h, int w,
                           float lo, float hi)
{
    e3g_err err;
    e3g_nn_tensor *t = e3g_nn_param(P, name, n, c, h, w, 0, E3G_NN_INIT_ZERO, 0, &err);
    assert_non_null(t);
    for (int64_t i = 0; i < e3g_nn_numel(t); i++)
        t->v[i] = lo + (hi - lo) * 0.5f * (frand() + 1.0f);
    return t;
}

typedef e3g_nn_tensor *(*build_fn)(e3g_nn_graph *g, e3g_nn_tensor **in, void *ctx);

static double weighted_sum(const e3g_nn_tensor *out, const float *R)
{
    double s = 0.0;
    for (int64_t i = 0; i < e3g_nn_numel(out); i++)
        s += (double)R[i] * out->v[i];
    return s;
}

static double eval_loss(e3g_nn_graph *g, build_fn f, e3g_nn_tensor **in, void *ctx,
                        const float *R)
{
    e3g_nn_graph_reset(g);
    e3g_nn_graph_set_record(g, 0);
    e3g_nn_tensor *out = f(g, in, ctx);
    assert_non_null(out);
    double s = weighted_sum(out, R);
    e3g_nn_graph_set_record(g, 1);
    return s;
}

/* Checks d sum(R * f(in)) / d in[k][j] against central differences for up to `probe` elements
 * of each input: |num - ana| <= atol + rtol * max(|num|, |ana|). */
static void gradcheck(const char *what, build_fn f, void *ctx, e3g_nn_tensor **in, int nin,
                      float eps, double atol, double rtol)
{
    e3g_nn_graph *g = e3g_nn_graph_create(0);
    e3g_nn_tensor *out = f(g, in, ctx);
    assert_non_null(out);
    int64_t no = e3g_nn_numel(out);
    float *R = malloc((size_t)no * sizeof *R);
    for (int64_t i = 0; i < no; i++)
        R[i] = frand();
    for (int k = 0; k < nin; k++)
        memset(in[k]->g, 0, (size_t)e3g_nn_numel(in[k]) * sizeof(float));
    e3g_err err;
    assert_int_equal(e3g_nn_backward_seed(g, out, R, &err), 0);
    int checked = 0;
    for (int k = 0; k < nin; k++) {
        int64_t n = e3g_nn_numel(in[k]);
        float *ana = malloc((size_t)n * sizeof *ana);
        memcpy(ana, in[k]->g, (size_t)n * sizeof *ana);
        int64_t step = n > 48 ? n / 48 : 1;
        for (int64_t j = 0; j < n; j += step) {
            float keep = in[k]->v[j];
            in[k]->v[j] = keep + eps;
            double lp = eval_loss(g, f, in, ctx, R);
            in[k]->v[j] = keep - eps;
            double lm = eval_loss(g, f, in, ctx, R);
            in[k]->v[j] = keep;
            double num = (lp - lm) / (2.0 * eps), a = ana[j];
            double tol = atol + rtol * fmax(fabs(num), fabs(a));
            if (fabs(num - a) > tol)
                fail_msg("%s: input %d element %lld: analytic %.6g, numeric %.6g", what, k,
                         (long long)j, a, num);
            checked++;
        }
        free(ana);
    }
    assert_true(checked > 0);
    free(R);
    e3g_nn_graph_free(g);
}

/* ------------------------------------------------------------------ op gradients */

typedef struct {
    int stride, pad, bias;
} conv_args;

static e3g_nn_tensor *f_conv(e3g_nn_graph *g, e3g_nn_tensor **in, void *ctx)
{
    conv_args *a = ctx;
    return e3g_nn_conv2d(g, in[0], in[1], a->bias ? in[2] : NULL, a->stride, a->pad);
}

static void conv_case(int cin, int h, int w, int cout, int k, int stride, int pad, int bands)
{
    e3g_nn_params *P = e3g_nn_params_create(1);
    e3g_nn_tensor *in[3] = {leaf(P, "x", 2, cin, h, w, -1, 1), leaf(P, "w", cout, cin, k, k, -1, 1),
                            leaf(P, "b", cout, 1, 1, 1, -1, 1)};
    conv_args a = {stride, pad, 1};
    e3g_nn_set_conv_band_cols_for_tests(bands);
    char what[128];
    snprintf(what, sizeof what, "conv %dx%d s%d p%d bands %d", k, k, stride, pad, bands);
    gradcheck(what, f_conv, &a, in, 3, 1e-2f, 2e-3, 1e-2);
    e3g_nn_set_conv_band_cols_for_tests(0);
    e3g_nn_params_free(P);
}

static void test_conv_grad(void **state)
{
    (void)state;
    conv_case(3, 5, 6, 4, 3, 1, 1, 0);
    conv_case(3, 7, 7, 2, 3, 2, 1, 0);
    conv_case(2, 9, 5, 3, 3, 1, 1, 6);   /* bands of 3 rows: the two-pass scatter */
    conv_case(2, 11, 6, 3, 3, 2, 0, 4);
    conv_case(4, 4, 5, 3, 1, 1, 0, 0);   /* 1x1: straight sgemm */
    conv_case(4, 6, 5, 3, 1, 1, 0, 5);
}

/* Forward against a direct loop (an independent expectation, not the gradient). */
static void test_conv_forward_direct(void **state)
{
    (void)state;
    e3g_nn_params *P = e3g_nn_params_create(1);
    int N = 2, C = 3, H = 6, W = 5, O = 4, K = 3, S = 2, Pd = 1;
    e3g_nn_tensor *x = leaf(P, "x", N, C, H, W, -1, 1), *w = leaf(P, "w", O, C, K, K, -1, 1);
    e3g_nn_tensor *b = leaf(P, "b", O, 1, 1, 1, -1, 1);
    e3g_nn_graph *g = e3g_nn_graph_create(0);
    e3g_nn_tensor *y = e3g_nn_conv2d(g, x, w, b, S, Pd);
    assert_non_null(y);
    assert_int_equal(y->h, 3);
    assert_int_equal(y->w, 3);
    for (int n = 0; n < N; n++)
        for (int o = 0; o < O; o++)
            for (int i = 0; i < y->h; i++)
                for (int j = 0; j < y->w; j++) {
                    double s = b->v[o];
                    for (int c = 0; c < C; c++)
                        for (int ky = 0; ky < K; ky++)
                            for (int kx = 0; kx < K; kx++) {
                                int iy = i * S - Pd + ky, ix = j * S - Pd + kx;
                                if (iy >= 0 && iy < H && ix >= 0 && ix < W)
                                    s += (double)w->v[((o * C + c) * K + ky) * K + kx] *
                                         x->v[((n * C + c) * H + iy) * W + ix];
                            }
                    assert_float_equal(y->v[((n * O + o) * y->h + i) * y->w + j], s, 1e-5);
                }
    e3g_nn_graph_free(g);
    e3g_nn_params_free(P);
}

static e3g_nn_tensor *f_linear(e3g_nn_graph *g, e3g_nn_tensor **in, void *ctx)
{
    (void)ctx;
    return e3g_nn_linear(g, in[0], in[1], in[2]);
}

static e3g_nn_tensor *f_gn(e3g_nn_graph *g, e3g_nn_tensor **in, void *ctx)
{
    (void)ctx;
    return e3g_nn_group_norm(g, in[0], 2, in[1], in[2], 1e-5f);
}

/* in: x, gamma, beta, ss (N, 2C, 1, 1); ctx: int silu */
static e3g_nn_tensor *f_gn_act(e3g_nn_graph *g, e3g_nn_tensor **in, void *ctx)
{
    return e3g_nn_group_norm_act(g, in[0], 2, in[1], in[2], 1e-5f, in[3], *(int *)ctx);
}

typedef struct {
    e3g_nn_tensor *rm, *rv;
    int training;
} bn_args;

static e3g_nn_tensor *f_bn(e3g_nn_graph *g, e3g_nn_tensor **in, void *ctx)
{
    bn_args *a = ctx;
    return e3g_nn_batch_norm(g, in[0], in[1], in[2], a->rm, a->rv, a->training, 0.1f, 1e-5f);
}

static void test_linear_norm_grad(void **state)
{
    (void)state;
    e3g_nn_params *P = e3g_nn_params_create(1);
    e3g_err err;
    e3g_nn_tensor *lin[3] = {leaf(P, "lx", 3, 5, 1, 1, -1, 1), leaf(P, "lw", 4, 5, 1, 1, -1, 1),
                             leaf(P, "lb", 4, 1, 1, 1, -1, 1)};
    gradcheck("linear", f_linear, NULL, lin, 3, 1e-2f, 1e-3, 1e-2);
    e3g_nn_tensor *gn[3] = {leaf(P, "gx", 2, 4, 3, 3, -1, 1), leaf(P, "gg", 4, 1, 1, 1, 0.5f, 1.5f),
                            leaf(P, "gb", 4, 1, 1, 1, -1, 1)};
    gradcheck("group_norm", f_gn, NULL, gn, 3, 1e-2f, 2e-3, 2e-2);
    e3g_nn_tensor *gna[4] = {leaf(P, "ax", 2, 4, 3, 3, -1, 1), leaf(P, "ag", 4, 1, 1, 1, 0.5f, 1.5f),
                             leaf(P, "ab", 4, 1, 1, 1, -1, 1), leaf(P, "as", 2, 8, 1, 1, -1, 1)};
    int silu = 1;
    gradcheck("group_norm_act silu", f_gn_act, &silu, gna, 4, 1e-2f, 2e-3, 2e-2);
    silu = 0;
    gradcheck("group_norm_act", f_gn_act, &silu, gna, 4, 1e-2f, 2e-3, 2e-2);
    {   /* forward: group 1 of item 1 (channels 2, 3) normalised by its own mean and variance */
        e3g_nn_graph *g = e3g_nn_graph_create(0);
        e3g_nn_tensor *y = f_gn(g, gn, NULL);
        const float *x = gn[0]->v + (1 * 4 + 2) * 9;
        double mu = 0.0, var = 0.0;
        for (int i = 0; i < 18; i++)
            mu += x[i] / 18.0;
        for (int i = 0; i < 18; i++)
            var += (x[i] - mu) * (x[i] - mu) / 18.0;
        double want = (x[10] - mu) / sqrt(var + 1e-5) * gn[1]->v[3] + gn[2]->v[3];
        assert_float_equal(y->v[(1 * 4 + 2) * 9 + 10], want, 1e-5);
        e3g_nn_graph_free(g);
    }
    bn_args a = {e3g_nn_buffer(P, "rm", 3, 1, 1, 1, 0.1f, &err),
                 e3g_nn_buffer(P, "rv", 3, 1, 1, 1, 2.0f, &err), 1};
    e3g_nn_tensor *bn[3] = {leaf(P, "bx", 3, 3, 2, 2, -1, 1), leaf(P, "bg", 3, 1, 1, 1, 0.5f, 1.5f),
                            leaf(P, "bb", 3, 1, 1, 1, -1, 1)};
    gradcheck("batch_norm train", f_bn, &a, bn, 3, 1e-2f, 2e-3, 2e-2);
    a.training = 0;
    gradcheck("batch_norm eval", f_bn, &a, bn, 3, 1e-2f, 1e-3, 1e-2);
    e3g_nn_params_free(P);
}

/* Batch-norm statistics: eval uses the running values, training updates them as PyTorch. */
static void test_batch_norm_stats(void **state)
{
    (void)state;
    e3g_nn_params *P = e3g_nn_params_create(1);
    e3g_err err;
    e3g_nn_tensor *x = leaf(P, "x", 2, 1, 1, 2, -1, 1);
    x->v[0] = 1, x->v[1] = 2, x->v[2] = 3, x->v[3] = 6;   /* mean 3, biased var 3.5, unbiased 14/3 */
    e3g_nn_tensor *rm = e3g_nn_buffer(P, "rm", 1, 1, 1, 1, 0.0f, &err);
    e3g_nn_tensor *rv = e3g_nn_buffer(P, "rv", 1, 1, 1, 1, 1.0f, &err);
    e3g_nn_graph *g = e3g_nn_graph_create(0);
    e3g_nn_tensor *y = e3g_nn_batch_norm(g, x, NULL, NULL, rm, rv, 1, 0.1f, 0.0f);
    assert_float_equal(y->v[3], 3.0 / sqrt(3.5), 1e-5);
    assert_float_equal(rm->v[0], 0.3, 1e-6);
    assert_float_equal(rv->v[0], 0.9 + 0.1 * 14.0 / 3.0, 1e-6);
    y = e3g_nn_batch_norm(g, x, NULL, NULL, rm, rv, 0, 0.1f, 0.0f);
    assert_float_equal(y->v[0], (1.0 - 0.3) / sqrt(0.9 + 0.1 * 14.0 / 3.0), 1e-5);
    assert_float_equal(rm->v[0], 0.3, 1e-6); /* eval leaves them */
    e3g_nn_graph_free(g);
    e3g_nn_params_free(P);
}

typedef struct {
    int kind;
    e3g_nn_ntanh nt;
} unary_args;

static e3g_nn_tensor *f_unary(e3g_nn_graph *g, e3g_nn_tensor **in, void *ctx)
{
    unary_args *a = ctx;
    switch (a->kind) {
    case 0: return e3g_nn_silu(g, in[0]);
    case 1: return e3g_nn_sigmoid(g, in[0]);
    case 2: return e3g_nn_tanh(g, in[0]);
    case 3: return e3g_nn_affine(g, in[0], -0.7f, 0.2f);
    case 4: return e3g_nn_norm_tanh(g, in[0], &a->nt, 0);
    case 5: return e3g_nn_upsample2(g, in[0]);
    case 6: return e3g_nn_avgpool(g, in[0], 2);
    case 7: return e3g_nn_sum(g, in[0]);
    default: return e3g_nn_split(g, in[0], 1, 3);
    }
}

static void test_unary_grad(void **state)
{
    (void)state;
    e3g_nn_params *P = e3g_nn_params_create(1);
    e3g_err err;
    e3g_nn_tensor *x = leaf(P, "x", 2, 4, 4, 4, -2, 2);
    unary_args a = {.nt = {.mean = 0, .std = 0.5f, .clip = 2, .eps = 1e-5f, .momentum = 0.001f}};
    a.nt.running = e3g_nn_buffer(P, "nt", 2, 1, 1, 1, 0.0f, &err);
    a.nt.running->v[0] = 0.3f, a.nt.running->v[1] = 1.7f;
    const char *names[] = {"silu", "sigmoid", "tanh", "affine", "norm_tanh", "upsample2",
                           "avgpool", "sum", "split"};
    for (int k = 0; k < 9; k++) {
        a.kind = k;
        gradcheck(names[k], f_unary, &a, &x, 1, 1e-2f, 1e-3, 1e-2);
    }
    /* norm_tanh value: clip * tanh((s (x - rm) + mean) / clip), s = std / (sqrt(rv) + eps). */
    e3g_nn_graph *g = e3g_nn_graph_create(0);
    e3g_nn_tensor *y = e3g_nn_norm_tanh(g, x, &a.nt, 0);
    double s = 0.5 / (sqrt(1.7) + 1e-5);
    assert_float_equal(y->v[5], 2.0 * tanh(s * (x->v[5] - 0.3) / 2.0), 1e-5);
    /* update_stats moves the running mean toward the batch mean with momentum 0.001. */
    double mean = 0.0;
    for (int64_t i = 0; i < e3g_nn_numel(x); i++)
        mean += x->v[i];
    mean /= (double)e3g_nn_numel(x);
    e3g_nn_norm_tanh(g, x, &a.nt, 1);
    assert_float_equal(a.nt.running->v[0], 0.999 * 0.3 + 0.001 * mean, 1e-6);
    e3g_nn_graph_free(g);
    e3g_nn_params_free(P);
}

static e3g_nn_tensor *f_binary(e3g_nn_graph *g, e3g_nn_tensor **in, void *ctx)
{
    int k = *(int *)ctx;
    switch (k) {
    case 0: return e3g_nn_add(g, in[0], in[1]);
    case 1: return e3g_nn_mul(g, in[0], in[1]);
    default: return e3g_nn_concat(g, in[0], in[1]);
    }
}

static void test_binary_grad(void **state)
{
    (void)state;
    e3g_nn_params *P = e3g_nn_params_create(1);
    e3g_nn_tensor *same[2] = {leaf(P, "a", 2, 3, 3, 4, -1, 1), leaf(P, "b", 2, 3, 3, 4, -1, 1)};
    e3g_nn_tensor *bc[2] = {same[0], leaf(P, "c", 2, 3, 1, 1, -1, 1)};
    e3g_nn_tensor *cat[2] = {same[0], leaf(P, "d", 2, 2, 3, 4, -1, 1)};
    for (int k = 0; k < 2; k++) {
        gradcheck(k ? "mul" : "add", f_binary, &k, same, 2, 1e-2f, 1e-3, 1e-2);
        gradcheck(k ? "mul broadcast" : "add broadcast", f_binary, &k, bc, 2, 1e-2f, 1e-3, 1e-2);
    }
    int k = 2;
    gradcheck("concat", f_binary, &k, cat, 2, 1e-2f, 1e-3, 1e-2);
    e3g_nn_params_free(P);
}

static e3g_nn_tensor *f_attn(e3g_nn_graph *g, e3g_nn_tensor **in, void *ctx)
{
    (void)ctx;
    return e3g_nn_attention(g, in[0], 2);
}

static e3g_nn_tensor *f_temb(e3g_nn_graph *g, e3g_nn_tensor **in, void *ctx)
{
    (void)ctx;
    return e3g_nn_timestep_embedding(g, in[0], 8);
}

/* Gradients of intermediate tensors, which backward allocates and then writes instead of
 * zeroing and adding to: add, mul (also broadcast), concat, x + x, concat(x, x), a tensor with
 * two consumers. */
static e3g_nn_tensor *f_fresh(e3g_nn_graph *g, e3g_nn_tensor **in, void *ctx)
{
    (void)ctx;
    e3g_nn_tensor *u = e3g_nn_affine(g, in[0], 1.5f, 0.1f), *v = e3g_nn_affine(g, in[1], -0.5f, 0.2f);
    e3g_nn_tensor *s = e3g_nn_affine(g, in[2], 0.7f, 0.0f);
    e3g_nn_tensor *a = e3g_nn_add(g, u, e3g_nn_mul(g, u, v));
    e3g_nn_tensor *b = e3g_nn_add(g, e3g_nn_mul(g, v, s), e3g_nn_add(g, v, v));
    e3g_nn_tensor *c = e3g_nn_concat(g, a, b);
    return e3g_nn_concat(g, c, e3g_nn_concat(g, u, u));
}

static void test_attention_temb_grad(void **state)
{
    (void)state;
    e3g_nn_params *P = e3g_nn_params_create(1);
    e3g_nn_tensor *qkv = leaf(P, "qkv", 2, 12, 3, 3, -1.5f, 1.5f);
    gradcheck("attention", f_attn, NULL, &qkv, 1, 1e-2f, 1e-3, 1e-2);
    e3g_nn_tensor *fr[3] = {leaf(P, "fa", 2, 3, 2, 2, -1, 1), leaf(P, "fb", 2, 3, 2, 2, -1, 1),
                            leaf(P, "fs", 2, 3, 1, 1, -1, 1)};
    gradcheck("fresh gradients", f_fresh, NULL, fr, 3, 1e-2f, 1e-3, 1e-2);
    /* 143 tokens: two blocks of queries and of keys with the online softmax between them */
    e3g_nn_tensor *qkv2 = leaf(P, "qkv2", 1, 12, 13, 11, -1.5f, 1.5f);
    gradcheck("attention blocks", f_attn, NULL, &qkv2, 1, 1e-2f, 1e-3, 1e-2);
    /* Against a direct evaluation of softmax(q.k / sqrt(d)) v for one query. */
    e3g_nn_graph *g = e3g_nn_graph_create(0);
    e3g_nn_tensor *y = e3g_nn_attention(g, qkv, 2);
    int n = 1, h = 1, d = 2, C = 4, T = 9, t = 4;
    const float *base = qkv->v + n * 3 * C * T;
    double wsum = 0.0, acc[2] = {0, 0}, logits[9], mx = -1e30;
    for (int s = 0; s < T; s++) {
        double dot = 0.0;
        for (int i = 0; i < d; i++)
            dot += (double)base[(h * d + i) * T + t] * base[(C + h * d + i) * T + s];
        logits[s] = dot / sqrt((double)d);
        mx = fmax(mx, logits[s]);
    }
    for (int s = 0; s < T; s++) {
        double e = exp(logits[s] - mx);
        wsum += e;
        for (int i = 0; i < d; i++)
            acc[i] += e * base[(2 * C + h * d + i) * T + s];
    }
    for (int i = 0; i < d; i++)
        assert_float_equal(y->v[(n * C + h * d + i) * T + t], acc[i] / wsum, 1e-5);
    e3g_nn_graph_free(g);
    e3g_nn_tensor *tt = leaf(P, "t", 3, 1, 1, 1, 0, 3);
    gradcheck("timestep_embedding", f_temb, NULL, &tt, 1, 1e-3f, 1e-3, 1e-2);
    e3g_nn_params_free(P);
}

static e3g_nn_tensor *f_gs(e3g_nn_graph *g, e3g_nn_tensor **in, void *ctx)
{
    (void)ctx;
    return e3g_nn_grid_sample(g, in[0], in[1]);
}

static void test_grid_sample(void **state)
{
    (void)state;
    e3g_nn_params *P = e3g_nn_params_create(1);
    /* Hand case: map [[1,2,3],[4,5,6]] (H 2, W 3). */
    e3g_nn_tensor *map = leaf(P, "m", 1, 1, 2, 3, 0, 0);
    for (int i = 0; i < 6; i++)
        map->v[i] = (float)(i + 1);
    e3g_nn_tensor *grid = leaf(P, "g", 1, 1, 3, 2, 0, 0);
    float pts[6] = {0.0f, 0.0f, -1.0f, -1.0f, 0.5f, 1.0f};
    memcpy(grid->v, pts, sizeof pts);
    e3g_nn_graph *g = e3g_nn_graph_create(0);
    e3g_nn_tensor *y = e3g_nn_grid_sample(g, map, grid);
    assert_non_null(y);
    /* (0,0): x_pix = ((0+1)3-1)/2 = 1, y_pix = 0.5 -> (2 + 5) / 2. */
    assert_float_equal(y->v[0], 3.5, 1e-6);
    /* (-1,-1): both clamp to 0 (border) -> 1. */
    assert_float_equal(y->v[1], 1.0, 1e-6);
    /* (0.5, 1): x_pix 1.75, y_pix 1.5 clamps to 1 -> 0.25 * 5 + 0.75 * 6. */
    assert_float_equal(y->v[2], 5.75, 1e-6);
    float seed[3] = {1, 1, 1};
    e3g_err err;
    memset(grid->g, 0, 6 * sizeof(float));
    memset(map->g, 0, 6 * sizeof(float));
    assert_int_equal(e3g_nn_backward_seed(g, y, seed, &err), 0);
    /* d/dx at (0,0): (W/2) * ((3-2)/2 + (6-5)/2) = 1.5; d/dy: (H/2) * (5-2) = 3. */
    assert_float_equal(grid->g[0], 1.5, 1e-6);
    assert_float_equal(grid->g[1], 3.0, 1e-6);
    assert_float_equal(grid->g[2], 0.0, 1e-7); /* clamped: no coordinate gradient */
    assert_float_equal(grid->g[5], 0.0, 1e-7);
    /* map gradient = sum of the tap weights: pixel (0,1) gets 0.5 from the first point. */
    assert_float_equal(map->g[1], 0.5, 1e-6);
    assert_float_equal(map->g[0], 1.0, 1e-6);
    e3g_nn_graph_free(g);

    /* Finite differences on a random case, coordinates inside and away from pixel centres. */
    e3g_nn_tensor *in[2] = {leaf(P, "rm", 2, 3, 4, 5, -1, 1), leaf(P, "rg", 2, 3, 2, 2, -0.9f, 0.9f)};
    for (int i = 0; i < 24; i++) { /* nudge off the kinks at pixel centres */
        float W = i % 2 ? 4.0f : 5.0f, p = ((in[1]->v[i] + 1) * W - 1) / 2;
        if (fabsf(p - roundf(p)) < 0.05f)
            in[1]->v[i] += 0.1f / W;
    }
    gradcheck("grid_sample", f_gs, NULL, in, 2, 2e-3f, 2e-3, 1e-2);
    e3g_nn_params_free(P);
}

static e3g_nn_tensor *f_loss(e3g_nn_graph *g, e3g_nn_tensor **in, void *ctx)
{
    return *(int *)ctx ? e3g_nn_ssim(g, in[0], in[1]) : e3g_nn_mse(g, in[0], in[1]);
}

static void test_losses(void **state)
{
    (void)state;
    e3g_nn_params *P = e3g_nn_params_create(1);
    e3g_nn_tensor *in[2] = {leaf(P, "a", 2, 2, 12, 13, 0, 1), leaf(P, "b", 2, 2, 12, 13, 0, 1)};
    int k = 0;
    gradcheck("mse", f_loss, &k, in, 2, 1e-2f, 1e-4, 1e-2);
    k = 1;
    gradcheck("ssim", f_loss, &k, in, 2, 1e-2f, 1e-4, 2e-2);
    e3g_nn_graph *g = e3g_nn_graph_create(0);
    double mse = 0.0;
    for (int i = 0; i < 624; i++)
        mse += (double)(in[0]->v[i] - in[1]->v[i]) * (in[0]->v[i] - in[1]->v[i]);
    assert_float_equal(e3g_nn_mse(g, in[0], in[1])->v[0], mse / 624, 1e-6);
    assert_float_equal(e3g_nn_ssim(g, in[0], in[0])->v[0], 1.0, 1e-5);
    /* SSIM against a brute-force 11x11 window (2-D, double, zero outside the image). */
    double total = 0.0;
    int H = 12, W = 13;
    for (int p = 0; p < 4; p++)
        for (int i = 0; i < H; i++)
            for (int j = 0; j < W; j++) {
                double m[5] = {0, 0, 0, 0, 0}, z = 0.0; /* E a, E b, E aa, E bb, E ab */
                for (int u = -5; u <= 5; u++)
                    z += exp(-u * u / 4.5);
                for (int u = -5; u <= 5; u++)
                    for (int v = -5; v <= 5; v++) {
                        if (i + u < 0 || i + u >= H || j + v < 0 || j + v >= W)
                            continue;
                        double wgt = exp(-(u * u + v * v) / 4.5) / (z * z);
                        double a = in[0]->v[(p * H + i + u) * W + j + v];
                        double b = in[1]->v[(p * H + i + u) * W + j + v];
                        m[0] += wgt * a, m[1] += wgt * b;
                        m[2] += wgt * a * a, m[3] += wgt * b * b, m[4] += wgt * a * b;
                    }
                double c1 = 1e-4, c2 = 9e-4;
                total += (2 * m[0] * m[1] + c1) * (2 * (m[4] - m[0] * m[1]) + c2) /
                         ((m[0] * m[0] + m[1] * m[1] + c1) *
                          (m[2] - m[0] * m[0] + m[3] - m[1] * m[1] + c2));
            }
    assert_float_equal(e3g_nn_ssim(g, in[0], in[1])->v[0], total / 624, 1e-5);
    assert_true(e3g_nn_ssim(g, in[0], in[1])->v[0] < 0.5f); /* independent noise */
    e3g_nn_graph_free(g);
    e3g_nn_params_free(P);
}

/* Errors are recorded, not fatal: a bad shape makes the op and everything after it NULL. */
static void test_errors(void **state)
{
    (void)state;
    e3g_nn_params *P = e3g_nn_params_create(1);
    e3g_err err;
    e3g_nn_tensor *a = leaf(P, "a", 1, 3, 4, 4, -1, 1), *w = leaf(P, "w", 2, 5, 3, 3, -1, 1);
    assert_null(e3g_nn_param(P, "a", 1, 1, 1, 1, 0, E3G_NN_INIT_ZERO, 0, &err));
    assert_non_null(strstr(err.msg, "twice"));
    e3g_nn_graph *g = e3g_nn_graph_create(0);
    e3g_nn_tensor *y = e3g_nn_silu(g, e3g_nn_conv2d(g, a, w, NULL, 1, 1));
    assert_null(y);
    assert_non_null(strstr(e3g_nn_graph_error(g), "conv2d"));
    assert_int_equal(e3g_nn_backward(g, y, &err), -1);
    e3g_nn_graph_reset(g);
    assert_string_equal(e3g_nn_graph_error(g), "");
    e3g_unet_config c;
    e3g_unet_config_small(&c);
    c.image_size = 66;
    assert_null(e3g_unet_create(P, "u", &c, &err));
    assert_non_null(strstr(err.msg, "image size"));
    e3g_nn_graph_free(g);
    e3g_nn_params_free(P);
}

/* ------------------------------------------------------------------ UNet, optimiser, threads */

static void tiny_config(e3g_unet_config *c)
{
    *c = (e3g_unet_config){.in_channels = 4, .out_channels = 4, .base_channels = 16,
                           .nlevels = 2, .mult = {1, 1.5f}, .num_res_blocks = 1, .nattn = 1,
                           .attn_res = {4}, .image_size = 8, .heads = 2, .groups = 4,
                           .scale_shift = 1, .mid_attention = 1, .group = 0};
}

typedef struct {
    e3g_nn_params *P;
    e3g_unet *u;
    e3g_nn_adam *opt;
    e3g_nn_graph *g;
    float x[2 * 4 * 64], y[2 * 4 * 64], t[2];
} trainer;

static void trainer_init(trainer *T, uint64_t seed, float lr)
{
    e3g_err err;
    e3g_unet_config c;
    tiny_config(&c);
    T->P = e3g_nn_params_create(seed);
    T->u = e3g_unet_create(T->P, "unet", &c, &err);
    assert_non_null(T->u);
    e3g_nn_adam_config ac;
    e3g_nn_adam_config_default(&ac);
    ac.lr[0] = lr;
    ac.warmup = 5;
    T->opt = e3g_nn_adam_create(T->P, &ac);
    T->g = e3g_nn_graph_create(0);
    rng_state = 777;
    for (int i = 0; i < 2 * 4 * 64; i++)
        T->x[i] = frand(), T->y[i] = frand();
    T->t[0] = 3.0f, T->t[1] = 250.0f;
}

static void trainer_free(trainer *T)
{
    e3g_nn_graph_free(T->g);
    e3g_nn_adam_free(T->opt);
    e3g_unet_free(T->u);
    e3g_nn_params_free(T->P);
}

static e3g_nn_tensor *trainer_forward(trainer *T)
{
    e3g_nn_graph_reset(T->g);
    e3g_nn_tensor *x = e3g_nn_tensor_new(T->g, 2, 4, 8, 8), *t = e3g_nn_tensor_new(T->g, 2, 1, 1, 1);
    memcpy(x->v, T->x, sizeof T->x);
    memcpy(t->v, T->t, sizeof T->t);
    return e3g_unet_forward(T->g, T->u, x, t);
}

static float trainer_step(trainer *T)
{
    e3g_nn_tensor *out = trainer_forward(T);
    assert_non_null(out);
    e3g_nn_tensor *tgt = e3g_nn_tensor_new(T->g, 2, 4, 8, 8);
    memcpy(tgt->v, T->y, sizeof T->y);
    e3g_nn_tensor *loss = e3g_nn_mse(T->g, out, tgt);
    e3g_err err;
    e3g_nn_params_zero_grad(T->P);
    assert_int_equal(e3g_nn_backward(T->g, loss, &err), 0);
    e3g_nn_adam_step(T->opt);
    return loss->v[0];
}

static void test_unet_overfit(void **state)
{
    (void)state;
    trainer T;
    trainer_init(&T, 5, 3e-3f);
    float first = trainer_step(&T), last = first;
    size_t peak1 = 0;
    for (int s = 1; s < 400 && last > first / 150; s++) {
        last = trainer_step(&T);
        if (s == 2)
            peak1 = e3g_nn_graph_peak(T.g);
    }
    print_message("unet overfit: loss %.4g -> %.4g\n", first, last);
    assert_true(last < first / 100);
    /* The arena planned by the first step holds every later one. */
    e3g_nn_graph_reset(T.g);
    assert_int_equal(e3g_nn_graph_grew(T.g), 0);
    assert_int_equal(e3g_nn_graph_peak(T.g), peak1);
    trainer_free(&T);
}

static void test_unet_grad(void **state)
{
    (void)state;
    /* A few UNet parameters against finite differences of the whole network. */
    trainer T;
    trainer_init(&T, 9, 1e-3f);
    /* Move off the zero-initialised output so every path carries gradient. */
    for (int s = 0; s < 3; s++)
        trainer_step(&T);
    const char *names[] = {"unet.in.weight", "unet.down.1.attn.0.qkv.weight",
                           "unet.time.0.weight", "unet.up.0.res.1.norm2.weight"};
    for (int k = 0; k < 4; k++) {
        e3g_nn_tensor *p = e3g_nn_params_find(T.P, names[k]);
        assert_non_null(p);
        e3g_nn_params_zero_grad(T.P);
        e3g_nn_tensor *out = trainer_forward(&T);
        e3g_nn_tensor *tgt = e3g_nn_tensor_new(T.g, 2, 4, 8, 8);
        memcpy(tgt->v, T.y, sizeof T.y);
        e3g_err err;
        assert_int_equal(e3g_nn_backward(T.g, e3g_nn_mse(T.g, out, tgt), &err), 0);
        for (int j = 0; j < 3; j++) {
            int64_t idx = (j * 37) % e3g_nn_numel(p);
            float keep = p->v[idx], eps = 1e-2f, ana = p->g[idx];
            double l[2];
            for (int sgn = 0; sgn < 2; sgn++) {
                p->v[idx] = keep + (sgn ? -eps : eps);
                e3g_nn_tensor *o = trainer_forward(&T);
                e3g_nn_tensor *tt = e3g_nn_tensor_new(T.g, 2, 4, 8, 8);
                memcpy(tt->v, T.y, sizeof T.y);
                l[sgn] = e3g_nn_mse(T.g, o, tt)->v[0];
            }
            p->v[idx] = keep;
            double num = (l[0] - l[1]) / (2 * eps);
            if (fabs(num - ana) > 2e-4 + 5e-2 * fmax(fabs(num), fabs(ana)))
                fail_msg("%s[%lld]: analytic %.6g numeric %.6g", names[k], (long long)idx, ana, num);
        }
    }
    trainer_free(&T);
}

static void test_checkpoint(void **state)
{
    (void)state;
    char dir[] = "/tmp/e3g_test_nn_XXXXXX", path[64];
    assert_non_null(mkdtemp(dir));
    snprintf(path, sizeof path, "%s/ckpt.npz", dir);
    trainer A, B;
    trainer_init(&A, 5, 1e-3f);
    trainer_init(&B, 6, 1e-3f);   /* another seed: different initial values */
    for (int s = 0; s < 3; s++)
        trainer_step(&A);
    e3g_nn_ema *ema = e3g_nn_ema_create(A.P, 1u, 0.9f);
    e3g_nn_ema_update(ema);
    e3g_err err;
    assert_int_equal(e3g_nn_checkpoint_save(path, A.P, A.opt, ema, &err), 0);
    e3g_nn_ema *emb = e3g_nn_ema_create(B.P, 1u, 0.9f);
    assert_int_equal(e3g_nn_checkpoint_load(path, B.P, B.opt, emb, &err), 0);
    assert_int_equal(e3g_nn_adam_steps(B.opt), 3);
    e3g_nn_tensor *oa = trainer_forward(&A), *ob = trainer_forward(&B);
    assert_memory_equal(oa->v, ob->v, sizeof A.x);
    /* The optimiser state came along: one more step stays identical. */
    trainer_step(&A);
    trainer_step(&B);
    for (int i = 0; i < e3g_nn_params_count(A.P); i++) {
        e3g_nn_tensor *ta = e3g_nn_params_tensor(A.P, i), *tb = e3g_nn_params_tensor(B.P, i);
        assert_memory_equal(ta->v, tb->v, (size_t)e3g_nn_numel(ta) * sizeof(float));
    }
    /* numpy-style names and shapes in the file. */
    e3g_npz *z = NULL;
    assert_int_equal(e3g_npz_load(path, &z, &err), 0);
    const e3g_array *w = e3g_npz_get(z, "unet.down.0.res.0.conv1.weight");
    assert_non_null(w);
    assert_int_equal(w->ndim, 4);
    assert_int_equal(w->shape[0], 16);
    assert_int_equal(w->shape[2], 3);
    const e3g_array *b = e3g_npz_get(z, "unet.time.0.bias");
    assert_non_null(b);
    assert_int_equal(b->ndim, 1);
    assert_true(e3g_npz_has(z, "adam.m.unet.out.conv.weight"));
    assert_true(e3g_npz_has(z, "ema.unet.out.conv.weight"));
    assert_true(e3g_npz_has(z, "adam.step"));
    e3g_npz_free(z);
    /* A checkpoint of another architecture is refused by name and shape, nothing changed. */
    e3g_nn_params *Q = e3g_nn_params_create(1);
    e3g_nn_tensor *q = e3g_nn_param(Q, "unet.in.weight", 16, 5, 3, 3, 0, E3G_NN_INIT_ONE, 0, &err);
    assert_int_equal(e3g_nn_checkpoint_load(path, Q, NULL, NULL, &err), -1);
    assert_non_null(strstr(err.msg, "unet.in.weight"));
    assert_float_equal(q->v[0], 1.0, 0);
    e3g_nn_params_free(Q);
    e3g_nn_ema_free(ema);
    e3g_nn_ema_free(emb);
    trainer_free(&A);
    trainer_free(&B);
    unlink(path);
    rmdir(dir);
}

static void train_with_threads(int threads, float **out, int64_t *n)
{
    e3g_threads_set(threads);
    e3g_nn_set_conv_band_cols_for_tests(16); /* several bands per image: the two-pass path */
    trainer T;
    trainer_init(&T, 11, 1e-3f);
    for (int s = 0; s < 3; s++)
        trainer_step(&T);
    *n = e3g_nn_params_numel(T.P, -1);
    *out = malloc((size_t)*n * sizeof(float));
    int64_t k = 0;
    for (int i = 0; i < e3g_nn_params_count(T.P); i++) {
        e3g_nn_tensor *t = e3g_nn_params_tensor(T.P, i);
        memcpy(*out + k, t->v, (size_t)e3g_nn_numel(t) * sizeof(float));
        k += e3g_nn_numel(t);
    }
    trainer_free(&T);
    e3g_nn_set_conv_band_cols_for_tests(0);
    e3g_threads_set(0);
}

static void test_threads_and_seed(void **state)
{
    (void)state;
    float *a, *b;
    int64_t na, nb;
    train_with_threads(1, &a, &na);
    train_with_threads(2, &b, &nb);
    assert_int_equal(na, nb);
    assert_memory_equal(a, b, (size_t)na * sizeof(float));
    free(a);
    free(b);
    /* Same seed, same values whatever the creation order; another seed differs. */
    e3g_err err;
    e3g_nn_params *P1 = e3g_nn_params_create(3), *P2 = e3g_nn_params_create(3),
                  *P3 = e3g_nn_params_create(4);
    e3g_nn_tensor *x1 = e3g_nn_param(P1, "x", 8, 1, 1, 1, 0, E3G_NN_INIT_NORMAL, 1, &err);
    e3g_nn_param(P2, "y", 8, 1, 1, 1, 0, E3G_NN_INIT_NORMAL, 1, &err);
    e3g_nn_tensor *x2 = e3g_nn_param(P2, "x", 8, 1, 1, 1, 0, E3G_NN_INIT_NORMAL, 1, &err);
    e3g_nn_tensor *x3 = e3g_nn_param(P3, "x", 8, 1, 1, 1, 0, E3G_NN_INIT_NORMAL, 1, &err);
    assert_memory_equal(x1->v, x2->v, 8 * sizeof(float));
    assert_memory_not_equal(x1->v, x3->v, 8 * sizeof(float));
    e3g_nn_params_free(P1);
    e3g_nn_params_free(P2);
    e3g_nn_params_free(P3);
}

static void test_adam_schedule(void **state)
{
    (void)state;
    e3g_nn_params *P = e3g_nn_params_create(1);
    e3g_err err;
    e3g_nn_tensor *p = e3g_nn_param(P, "p", 1, 1, 1, 1, 1, E3G_NN_INIT_ONE, 0, &err);
    e3g_nn_adam_config c;
    e3g_nn_adam_config_default(&c);
    c.lr[1] = 0.1f, c.warmup = 4, c.decay_every = 10, c.decay_gamma = 0.5f;
    e3g_nn_adam *o = e3g_nn_adam_create(P, &c);
    assert_float_equal(e3g_nn_adam_lr(o, 1), 0.025, 1e-7);
    /* First Adam step moves by lr * sign(g) (bias-corrected m / sqrt(v) = 1). */
    p->g[0] = 3.0f;
    e3g_nn_adam_step(o);
    assert_float_equal(p->v[0], 1.0 - 0.025, 1e-6);
    for (int s = 1; s < 12; s++)
        e3g_nn_adam_step(o);
    assert_float_equal(e3g_nn_adam_lr(o, 1), 0.05, 1e-7); /* step 12: one decay */
    e3g_nn_ema *e = e3g_nn_ema_create(P, 2u, 0.5f);
    float before = p->v[0];
    p->v[0] = before + 1.0f;
    e3g_nn_ema_update(e);
    e3g_nn_ema_swap(e);
    assert_float_equal(p->v[0], before + 0.5f, 1e-6);
    e3g_nn_ema_swap(e);
    assert_float_equal(p->v[0], before + 1.0f, 1e-6);
    e3g_nn_ema_free(e);
    e3g_nn_adam_free(o);
    e3g_nn_params_free(P);
}

/* Two seeds in one backward give the sum of the two single-seed backwards. */
static void test_backward_multi(void **state)
{
    (void)state;
    e3g_nn_params *P = e3g_nn_params_create(1);
    e3g_nn_tensor *x = leaf(P, "x", 1, 2, 3, 3, -1, 1), *w = leaf(P, "w", 2, 2, 3, 3, -1, 1);
    float s1[18], s2[1] = {0.7f}, ref[18] = {0};
    for (int i = 0; i < 18; i++)
        s1[i] = frand();
    e3g_err err;
    e3g_nn_graph *g = e3g_nn_graph_create(0);
    for (int pass = 0; pass < 3; pass++) {
        e3g_nn_graph_reset(g);
        memset(x->g, 0, sizeof ref);
        e3g_nn_tensor *y = e3g_nn_silu(g, e3g_nn_conv2d(g, x, w, NULL, 1, 1));
        e3g_nn_tensor *l = e3g_nn_sum(g, e3g_nn_tanh(g, y));
        if (pass < 2) {
            assert_int_equal(pass ? e3g_nn_backward_seed(g, l, s2, &err)
                                  : e3g_nn_backward_seed(g, y, s1, &err), 0);
            for (int i = 0; i < 18; i++)
                ref[i] += x->g[i];
        } else {
            e3g_nn_tensor *ts[2] = {y, l};
            const float *ss[2] = {s1, s2};
            assert_int_equal(e3g_nn_backward_multi(g, 2, ts, ss, &err), 0);
            for (int i = 0; i < 18; i++)
                assert_float_equal(x->g[i], ref[i], 1e-5);
        }
    }
    e3g_nn_graph_free(g);
    e3g_nn_params_free(P);
}

static void test_decoders(void **state)
{
    (void)state;
    e3g_err err;
    e3g_nn_params *P = e3g_nn_params_create(2);
    e3g_decoder *dg = e3g_decoder_create(P, "dec_g", E3G_DECODER_GEOMETRY, 16,
                                         E3G_DECODER_BATCHNORM, 0, 1, &err);
    e3g_decoder *da = e3g_decoder_create(P, "dec_a", E3G_DECODER_APPEARANCE, 16,
                                         E3G_DECODER_GROUPNORM, 8, 1, &err);
    assert_non_null(dg);
    assert_non_null(da);
    e3g_nn_graph *g = e3g_nn_graph_create(0);
    e3g_nn_tensor *x = e3g_nn_tensor_new(g, 2, 16, 6, 6), *og[2], *oa[2];
    for (int64_t i = 0; i < e3g_nn_numel(x); i++)
        x->v[i] = frand();
    assert_int_equal(e3g_decoder_forward(g, dg, x, 1, og), 0);
    assert_int_equal(e3g_decoder_forward(g, da, x, 1, oa), 0);
    assert_int_equal(og[0]->c, 1);
    assert_int_equal(og[1]->c, 3);
    assert_int_equal(oa[0]->c, 9);
    assert_null(oa[1]);
    for (int64_t i = 0; i < e3g_nn_numel(og[1]); i++)
        assert_true(fabsf(og[1]->v[i]) < 1e-2f);       /* offsets start near zero */
    for (int64_t i = 0; i < e3g_nn_numel(oa[0]); i++)
        assert_true(oa[0]->v[i] > 0.0f && oa[0]->v[i] < 1.0f);
    assert_non_null(e3g_nn_params_find(P, "dec_g.norm.running_var"));
    e3g_decoder_free(dg);
    e3g_decoder_free(da);
    e3g_nn_graph_free(g);
    e3g_nn_params_free(P);
}

/* ------------------------------------------------------------------ VGG ops (ops_vgg.c) */

static const float vgg_scale[3] = {0.5f, -1.5f, 2.0f}, vgg_shift[3] = {0.25f, 0.0f, -1.0f};

static e3g_nn_tensor *f_vgg_op(e3g_nn_graph *g, e3g_nn_tensor **in, void *ctx)
{
    switch (*(int *)ctx) {
    case 0: return e3g_nn_relu(g, in[0]);
    case 1: return e3g_nn_maxpool2(g, in[0]);
    case 2: return e3g_nn_channel_normalize(g, in[0], 1e-3f);
    case 3: return e3g_nn_channel_affine(g, in[0], vgg_scale, vgg_shift);
    default: return e3g_nn_channel_affine(g, in[0], vgg_scale, NULL);
    }
}

/* Gradients against finite differences. The ReLU's inputs keep |x| >= 0.1 and the pooled
 * input holds distinct values 0.05 apart, so no step of 1e-2 crosses a kink or a tie. */
static void test_vgg_ops_grad(void **state)
{
    (void)state;
    e3g_nn_params *P = e3g_nn_params_create(1);
    e3g_nn_tensor *x = leaf(P, "x", 2, 3, 4, 6, -1, 1);
    for (int64_t i = 0; i < e3g_nn_numel(x); i++)
        if (fabsf(x->v[i]) < 0.1f)
            x->v[i] = x->v[i] < 0 ? -0.1f - x->v[i] : 0.1f + x->v[i];
    e3g_nn_tensor *xp = leaf(P, "xp", 2, 3, 4, 6, 0, 0);
    int64_t n = e3g_nn_numel(xp);
    for (int64_t i = 0; i < n; i++) /* 0.05 * a permutation of 0..n-1 (37 is prime to 144) */
        xp->v[i] = 0.05f * (float)((i * 37) % n) - 3.0f;
    const char *names[] = {"relu", "maxpool2", "channel_normalize", "channel_affine",
                           "channel_affine (no shift)"};
    for (int k = 0; k < 5; k++) {
        e3g_nn_tensor *in = k == 1 ? xp : x;
        gradcheck(names[k], f_vgg_op, &k, &in, 1, 1e-2f, 1e-3, 1e-2);
    }
    e3g_nn_params_free(P);
}

/* Values against direct formulas; max-pool ties go to the first maximum in row-major order; a
 * zero pixel normalises to zero with a finite gradient; odd sizes and a bad eps fail. */
static void test_vgg_ops_values(void **state)
{
    (void)state;
    e3g_nn_params *P = e3g_nn_params_create(1);
    e3g_nn_tensor *x = leaf(P, "x", 2, 3, 4, 4, -1, 1);
    for (int i = 0; i < 3; i++)
        x->v[16 * i + 5] = 0.0f; /* item 0, pixel (1,1): all channels 0 */
    e3g_nn_graph *g = e3g_nn_graph_create(0);
    e3g_nn_tensor *r = e3g_nn_relu(g, x), *nz = e3g_nn_channel_normalize(g, x, 1e-10f);
    e3g_nn_tensor *af = e3g_nn_channel_affine(g, x, vgg_scale, vgg_shift);
    assert_non_null(r);
    assert_non_null(nz);
    assert_non_null(af);
    for (int64_t i = 0; i < e3g_nn_numel(x); i++) {
        assert_true(r->v[i] == (x->v[i] > 0 ? x->v[i] : 0.0f));
        int c = (int)(i / 16 % 3);
        assert_float_equal(af->v[i], vgg_scale[c] * x->v[i] + vgg_shift[c], 1e-6);
    }
    for (int nn = 0; nn < 2; nn++)
        for (int p = 0; p < 16; p++) {
            double s = 0.0;
            for (int c = 0; c < 3; c++)
                s += (double)x->v[(nn * 3 + c) * 16 + p] * x->v[(nn * 3 + c) * 16 + p];
            for (int c = 0; c < 3; c++) {
                int64_t i = (nn * 3 + c) * 16 + p;
                assert_float_equal(nz->v[i], x->v[i] / (sqrt(s) + 1e-10), 1e-6);
            }
        }
    e3g_err err;
    float one = 1.0f;
    e3g_nn_tensor *loss = e3g_nn_sum(g, e3g_nn_mul(g, nz, nz));
    memset(x->g, 0, (size_t)e3g_nn_numel(x) * sizeof(float));
    assert_int_equal(e3g_nn_backward_seed(g, loss, &one, &err), 0);
    for (int64_t i = 0; i < e3g_nn_numel(x); i++)
        assert_true(isfinite(x->g[i]));

    /* Ties: a window of equal values sends its gradient to the top-left entry; in a window
     * (1, 3 | 3, 2) to the first 3 (row 0). */
    e3g_nn_graph_reset(g);
    e3g_nn_tensor *t = leaf(P, "t", 1, 1, 2, 4, 0, 0);
    const float tv[8] = {7, 7, 1, 3, 7, 7, 3, 2};
    memcpy(t->v, tv, sizeof tv);
    e3g_nn_tensor *m = e3g_nn_maxpool2(g, t);
    assert_non_null(m);
    assert_int_equal(m->h, 1);
    assert_int_equal(m->w, 2);
    assert_true(m->v[0] == 7.0f && m->v[1] == 3.0f);
    const float seed[2] = {1.0f, 10.0f};
    memset(t->g, 0, 8 * sizeof(float));
    assert_int_equal(e3g_nn_backward_seed(g, m, seed, &err), 0);
    const float want[8] = {1, 0, 0, 10, 0, 0, 0, 0};
    for (int i = 0; i < 8; i++)
        assert_true(t->g[i] == want[i]);

    e3g_nn_graph_reset(g);
    e3g_nn_tensor *odd = leaf(P, "odd", 1, 1, 3, 4, -1, 1);
    assert_null(e3g_nn_maxpool2(g, odd));
    assert_non_null(strstr(e3g_nn_graph_error(g), "maxpool2"));
    e3g_nn_graph_reset(g);
    assert_null(e3g_nn_channel_normalize(g, x, 0.0f));
    assert_non_null(strstr(e3g_nn_graph_error(g), "eps"));
    e3g_nn_graph_free(g);
    e3g_nn_params_free(P);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_conv_forward_direct),
        cmocka_unit_test(test_conv_grad),
        cmocka_unit_test(test_linear_norm_grad),
        cmocka_unit_test(test_batch_norm_stats),
        cmocka_unit_test(test_unary_grad),
        cmocka_unit_test(test_binary_grad),
        cmocka_unit_test(test_attention_temb_grad),
        cmocka_unit_test(test_grid_sample),
        cmocka_unit_test(test_losses),
        cmocka_unit_test(test_errors),
        cmocka_unit_test(test_adam_schedule),
        cmocka_unit_test(test_backward_multi),
        cmocka_unit_test(test_decoders),
        cmocka_unit_test(test_unet_grad),
        cmocka_unit_test(test_unet_overfit),
        cmocka_unit_test(test_checkpoint),
        cmocka_unit_test(test_threads_and_seed),
        cmocka_unit_test(test_vgg_ops_grad),
        cmocka_unit_test(test_vgg_ops_values),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}

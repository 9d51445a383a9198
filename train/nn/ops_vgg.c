/* ops_vgg.c — the ops a VGG-style feature extractor needs beyond the UNet's: ReLU, 2x2 max
 * pooling (stride 2), the per-pixel channel normalisation of LPIPS (x / (|x|_C + eps)) and a
 * per-channel affine map by constant vectors (input normalisation, LPIPS channel weights). Each
 * is one forward and one backward; loops run over planes or pixels in chunks fixed by the
 * sizes. What this does not do: pooling other than 2x2 / stride 2, learnable channel weights
 * (the constants get no gradient). */
#include "nn_impl.h"

#include <math.h>
#include <string.h>

/* The input and output of a ReLU or a pooling, the only state either needs. */
typedef struct {
    e3g_nn_tensor *x, *y;
} xy_ctx;

/* ------------------------------------------------------------------ ReLU */

static void relu_fwd(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    (void)ci;
    const xy_ctx *c = vc;
    const float *x = c->x->v;
    float *y = c->y->v;
    for (int64_t i = i0; i < i1; i++)
        y[i] = x[i] > 0.0f ? x[i] : 0.0f;
}

/* PyTorch's threshold backward: the gradient passes where the output is positive and is 0
 * elsewhere (x = 0 included), so a non-finite upstream gradient at a clamped entry is dropped. */
static void relu_bwd(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    (void)ci;
    const xy_ctx *c = vc;
    const float *y = c->y->v, *dy = c->y->g;
    float *dx = c->x->g;
    for (int64_t i = i0; i < i1; i++)
        if (y[i] > 0.0f)
            dx[i] += dy[i];
}

static void relu_backward(e3g_nn_graph *g, nn_node *nd)
{
    xy_ctx c = {nd->in[0], nd->out};
    if (nn_grad(g, c.x))
        e3g_parallel_for(e3g_nn_numel(c.x), NN_ELEM_CHUNK, relu_bwd, &c);
}

e3g_nn_tensor *e3g_nn_relu(e3g_nn_graph *g, e3g_nn_tensor *x)
{
    if (!x)
        return nn_fail(g, "nn relu: missing input");
    xy_ctx c = {x, nn_out(g, x->n, x->c, x->h, x->w, x, NULL, NULL)};
    if (!c.y)
        return NULL;
    e3g_parallel_for(e3g_nn_numel(x), NN_ELEM_CHUNK, relu_fwd, &c);
    nn_record(g, relu_backward, c.y, x, NULL, NULL);
    return c.y;
}

/* ------------------------------------------------------------------ 2x2 max pooling */

/* Offset (0..3 -> (0,0) (0,1) (1,0) (1,1)) of the window's maximum: the first in row-major order
 * among equal values, a NaN winning as in PyTorch (it then propagates). Forward and backward
 * both call it, so they agree without storing indices. */
static inline int argmax4(const float *r0, const float *r1)
{
    float v[4] = {r0[0], r0[1], r1[0], r1[1]};
    int best = 0;
    for (int k = 1; k < 4; k++)
        if (v[k] > v[best] || (isnan(v[k]) && !isnan(v[best])))
            best = k;
    return best;
}

static void pool_fwd(void *vc, int64_t p0, int64_t p1, int64_t ci)
{
    (void)ci;
    const xy_ctx *c = vc;
    int W = c->x->w, Ho = c->y->h, Wo = c->y->w;
    for (int64_t p = p0; p < p1; p++) {
        const float *x = c->x->v + p * c->x->h * W;
        float *y = c->y->v + p * Ho * Wo;
        for (int i = 0; i < Ho; i++)
            for (int j = 0; j < Wo; j++) {
                const float *r0 = x + (2 * i) * W + 2 * j, *r1 = r0 + W;
                int k = argmax4(r0, r1);
                y[i * Wo + j] = (k < 2 ? r0 : r1)[k & 1];
            }
    }
}

static void pool_bwd(void *vc, int64_t p0, int64_t p1, int64_t ci)
{
    (void)ci;
    const xy_ctx *c = vc;
    int W = c->x->w, Ho = c->y->h, Wo = c->y->w;
    for (int64_t p = p0; p < p1; p++) {
        const float *x = c->x->v + p * c->x->h * W;
        float *dx = c->x->g + p * c->x->h * W;
        const float *dy = c->y->g + p * Ho * Wo;
        for (int i = 0; i < Ho; i++)
            for (int j = 0; j < Wo; j++) {
                int64_t o = (int64_t)(2 * i) * W + 2 * j;
                int k = argmax4(x + o, x + o + W);
                dx[o + (k >> 1) * W + (k & 1)] += dy[i * Wo + j];
            }
    }
}

static void pool_backward(e3g_nn_graph *g, nn_node *nd)
{
    xy_ctx c = {nd->in[0], nd->out};
    if (nn_grad(g, c.x))
        e3g_parallel_for((int64_t)c.x->n * c.x->c, 1, pool_bwd, &c);
}

e3g_nn_tensor *e3g_nn_maxpool2(e3g_nn_graph *g, e3g_nn_tensor *x)
{
    if (!x)
        return nn_fail(g, "nn maxpool2: missing input");
    if (x->h % 2 || x->w % 2)
        return nn_fail(g, "nn maxpool2: %dx%d: expected even H and W", x->h, x->w);
    xy_ctx c = {x, nn_out(g, x->n, x->c, x->h / 2, x->w / 2, x, NULL, NULL)};
    if (!c.y)
        return NULL;
    e3g_parallel_for((int64_t)x->n * x->c, 1, pool_fwd, &c);
    nn_record(g, pool_backward, c.y, x, NULL, NULL);
    return c.y;
}

/* ------------------------------------------------------------------ channel normalisation */

typedef struct {
    e3g_nn_tensor *x, *y;
    float eps;
    float *norm;          /* n*h*w: sqrt(sum_c x^2) per pixel */
} cnorm_ctx;

/* Work items are rows (n, h) of W pixels, about NN_ELEM_CHUNK values per chunk; a pixel's
 * channels are hw apart. */
static int64_t cnorm_chunk(const e3g_nn_tensor *x)
{
    return NN_ELEM_CHUNK / ((int64_t)x->c * x->w) + 1;
}

static void cnorm_fwd(void *vc, int64_t r0, int64_t r1, int64_t ci)
{
    (void)ci;
    cnorm_ctx *c = vc;
    int C = c->x->c, H = c->x->h, W = c->x->w;
    int64_t hw = (int64_t)H * W;
    for (int64_t r = r0; r < r1; r++) {
        int64_t n = r / H, off = n * C * hw + (r % H) * W;
        for (int j = 0; j < W; j++) {
            const float *x = c->x->v + off + j;
            double s = 0.0;
            for (int k = 0; k < C; k++)
                s += (double)x[k * hw] * x[k * hw];
            float nrm = (float)sqrt(s), inv = 1.0f / (nrm + c->eps);
            c->norm[r * W + j] = nrm;
            float *y = c->y->v + off + j;
            for (int k = 0; k < C; k++)
                y[k * hw] = x[k * hw] * inv;
        }
    }
}

/* y = x / d, d = s + eps, s = |x|: dx_k = dy_k / d - x_k (sum_c dy_c x_c) / (s d^2). At s = 0
 * the second term is taken as 0 (its limit along any ray times x_k = 0). */
static void cnorm_bwd(void *vc, int64_t r0, int64_t r1, int64_t ci)
{
    (void)ci;
    const cnorm_ctx *c = vc;
    int C = c->x->c, H = c->x->h, W = c->x->w;
    int64_t hw = (int64_t)H * W;
    for (int64_t r = r0; r < r1; r++) {
        int64_t n = r / H, off = n * C * hw + (r % H) * W;
        for (int j = 0; j < W; j++) {
            const float *x = c->x->v + off + j, *dy = c->y->g + off + j;
            float *dx = c->x->g + off + j;
            float s = c->norm[r * W + j], d = s + c->eps;
            double dot = 0.0;
            for (int k = 0; k < C; k++)
                dot += (double)dy[k * hw] * x[k * hw];
            float a = 1.0f / d, b = s > 0.0f ? (float)(dot / ((double)s * d * d)) : 0.0f;
            for (int k = 0; k < C; k++)
                dx[k * hw] += a * dy[k * hw] - b * x[k * hw];
        }
    }
}

static void cnorm_backward(e3g_nn_graph *g, nn_node *nd)
{
    cnorm_ctx *c = (cnorm_ctx *)nd->ptr;
    if (nn_grad(g, c->x))
        e3g_parallel_for((int64_t)c->x->n * c->x->h, cnorm_chunk(c->x), cnorm_bwd, c);
}

e3g_nn_tensor *e3g_nn_channel_normalize(e3g_nn_graph *g, e3g_nn_tensor *x, float eps)
{
    if (!x)
        return nn_fail(g, "nn channel_normalize: missing input");
    if (!(eps > 0.0f))
        return nn_fail(g, "nn channel_normalize: eps %g: expected > 0", (double)eps);
    cnorm_ctx *c = nn_alloc(g, sizeof *c);
    *c = (cnorm_ctx){.x = x, .eps = eps};
    c->y = nn_out(g, x->n, x->c, x->h, x->w, x, NULL, NULL);
    if (!c->y)
        return NULL;
    c->norm = nn_alloc(g, (size_t)x->n * x->h * x->w * sizeof(float));
    e3g_parallel_for((int64_t)x->n * x->h, cnorm_chunk(x), cnorm_fwd, c);
    nn_node *nd = nn_record(g, cnorm_backward, c->y, x, NULL, NULL);
    if (nd)
        nd->ptr = c;
    return c->y;
}

/* ------------------------------------------------------------------ per-channel affine */

typedef struct {
    e3g_nn_tensor *x, *y;
    float *scale, *shift;  /* C each, arena copies; shift NULL for none */
} caff_ctx;

static void caff_fwd(void *vc, int64_t p0, int64_t p1, int64_t ci)
{
    (void)ci;
    const caff_ctx *c = vc;
    int64_t hw = (int64_t)c->x->h * c->x->w;
    for (int64_t p = p0; p < p1; p++) {
        int k = (int)(p % c->x->c);
        float a = c->scale[k], b = c->shift ? c->shift[k] : 0.0f;
        const float *x = c->x->v + p * hw;
        float *y = c->y->v + p * hw;
        for (int64_t j = 0; j < hw; j++)
            y[j] = a * x[j] + b;
    }
}

static void caff_bwd(void *vc, int64_t p0, int64_t p1, int64_t ci)
{
    (void)ci;
    const caff_ctx *c = vc;
    int64_t hw = (int64_t)c->x->h * c->x->w;
    for (int64_t p = p0; p < p1; p++) {
        float a = c->scale[p % c->x->c];
        const float *dy = c->y->g + p * hw;
        float *dx = c->x->g + p * hw;
        for (int64_t j = 0; j < hw; j++)
            dx[j] += a * dy[j];
    }
}

static void caff_backward(e3g_nn_graph *g, nn_node *nd)
{
    caff_ctx *c = (caff_ctx *)nd->ptr;
    int64_t hw = (int64_t)c->x->h * c->x->w;
    if (nn_grad(g, c->x))
        e3g_parallel_for((int64_t)c->x->n * c->x->c, NN_ELEM_CHUNK / hw + 1, caff_bwd, c);
}

e3g_nn_tensor *e3g_nn_channel_affine(e3g_nn_graph *g, e3g_nn_tensor *x, const float *scale,
                                     const float *shift)
{
    if (!x || !scale)
        return nn_fail(g, "nn channel_affine: missing input or scale");
    caff_ctx *c = nn_alloc(g, sizeof *c);
    *c = (caff_ctx){.x = x};
    c->y = nn_out(g, x->n, x->c, x->h, x->w, x, NULL, NULL);
    if (!c->y)
        return NULL;
    c->scale = nn_alloc(g, (size_t)x->c * sizeof(float));
    memcpy(c->scale, scale, (size_t)x->c * sizeof(float));
    if (shift) {
        c->shift = nn_alloc(g, (size_t)x->c * sizeof(float));
        memcpy(c->shift, shift, (size_t)x->c * sizeof(float));
    }
    int64_t hw = (int64_t)x->h * x->w;
    e3g_parallel_for((int64_t)x->n * x->c, NN_ELEM_CHUNK / hw + 1, caff_fwd, c);
    nn_node *nd = nn_record(g, caff_backward, c->y, x, NULL, NULL);
    if (nd)
        nd->ptr = c;
    return c->y;
}

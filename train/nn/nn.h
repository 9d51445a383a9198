/* nn.h — a small CPU neural-network library: NCHW float32 tensors, an explicit tape, and ops that
 * each have one forward and one backward function (checked against finite differences in
 * tests/test_nn.c).
 *
 * How it is used, one training step:
 *     e3g_nn_graph_reset(g);                       // arena and tape emptied, memory kept
 *     x = e3g_nn_tensor_new(g, N, C, H, W);        // fill x->v
 *     y = e3g_nn_conv2d(g, x, w, b, 1, 1);          // each op appends one node to the tape
 *     loss = e3g_nn_mse(g, y, target);
 *     if (!loss) -> e3g_nn_graph_error(g)          // ops chain; the first error is kept
 *     e3g_nn_params_zero_grad(P); e3g_nn_backward(g, loss, &err); e3g_nn_adam_step(opt);
 *
 * Memory is planned: every activation, gradient and scratch buffer of a step comes from the
 * graph's arena, a bump allocator that is emptied by reset. The first step sizes it; from then on
 * a step of the same shapes allocates nothing (e3g_nn_graph_grew tells). Tensors made from a graph
 * die at the next reset. Parameters live in an e3g_nn_params store, outside the arena.
 *
 * Threads: loops run on core/base/threads.h with chunk boundaries fixed by the shapes, and OpenBLAS is
 * pinned to one thread (its sgemm may split K differently for other thread counts), so results
 * are bit-identical for any E3G_THREADS. What this does not do: GPUs, dtypes other than float32,
 * broadcasting beyond the (N,C,1,1) case of add/mul, higher-order gradients. */
#ifndef E3G_NN_H
#define E3G_NN_H

#include <stddef.h>
#include <stdint.h>

#include "e3g.h"

/* A 4-D NCHW tensor. A vector of N items with C features is (N, C, 1, 1); a scalar is (1,1,1,1). */
typedef struct e3g_nn_tensor {
    int n, c, h, w;
    float *v;          /* values, n*c*h*w floats */
    float *g;          /* gradient of the same size; NULL until backward reaches the tensor */
    int needs_grad;    /* 1 when backward should compute g (parameters; results of such inputs) */
} e3g_nn_tensor;

int64_t e3g_nn_numel(const e3g_nn_tensor *t);

/* ------------------------------------------------------------------ graph, arena, tape */

typedef struct e3g_nn_graph e3g_nn_graph;

/* reserve_bytes: initial arena size (0 is fine: the first step sizes it). Also pins OpenBLAS to
 * one thread. */
e3g_nn_graph *e3g_nn_graph_create(size_t reserve_bytes);
void e3g_nn_graph_free(e3g_nn_graph *g);
/* Empties the tape and the arena (keeping their memory; if the last step overflowed the arena,
 * it is reallocated once to the high-water mark). Clears the sticky error. */
void e3g_nn_graph_reset(e3g_nn_graph *g);
/* Whether ops record themselves for backward (default 1). With 0, ops only compute forward and
 * batch-norm / normalised-tanh statistics are not updated by training-mode calls unless asked. */
void e3g_nn_graph_set_record(e3g_nn_graph *g, int on);
/* Batches split over processes (data-parallel training): the ops that combine items (BatchNorm's
 * statistics and their backward sums, the normalised tanh's running statistics, convolution
 * weight and bias gradients) compute one partial per item and combine the partials in item order.
 * With a gather set, this graph's tensors of `items` items hold this process's `local` items of
 * a global batch of `total` (items beyond local are padding that joins no sum: a process with no
 * item of a batch still runs the collective ops on one padding item), and fn(ctx, in, local, len,
 * out) must fill out (total x len doubles) with every process's rows (in: local x len) in global
 * item order. Then every process gets the same statistics and the same parameter gradients as one
 * process running the whole batch, bit for bit. fn NULL: no gather (the default). An op with a
 * different item count while a gather is set is an error of the step. */
typedef void (*e3g_nn_gather_fn)(void *ctx, const double *in, int local, int64_t len,
                                 double *out);
void e3g_nn_graph_set_gather(e3g_nn_graph *g, e3g_nn_gather_fn fn, void *ctx, int items,
                             int local, int total);
/* Records an error for the step from outside the op files (modules checking their inputs);
 * returns NULL. Only the first error of a step is kept. */
e3g_nn_tensor *e3g_nn_graph_fail(e3g_nn_graph *g, const char *fmt, ...)
    __attribute__((format(printf, 2, 3)));
/* The first error of the step (empty string if none). Ops given a NULL input return NULL. */
const char *e3g_nn_graph_error(const e3g_nn_graph *g);
/* Arena figures: bytes handed out now, the most ever handed out in one step, and whether the
 * last reset had to enlarge the arena (1) or the step fit (0). */
size_t e3g_nn_graph_used(const e3g_nn_graph *g);
size_t e3g_nn_graph_peak(const e3g_nn_graph *g);
int e3g_nn_graph_grew(const e3g_nn_graph *g);

/* A tensor in the arena; values uninitialised (_zeros: zeroed). needs_grad 0. */
e3g_nn_tensor *e3g_nn_tensor_new(e3g_nn_graph *g, int n, int c, int h, int w);
e3g_nn_tensor *e3g_nn_tensor_zeros(e3g_nn_graph *g, int n, int c, int h, int w);
/* count floats of zeroed arena scratch, 64-byte aligned. */
float *e3g_nn_scratch(e3g_nn_graph *g, int64_t count);

/* Backward from a scalar (numel 1) loss with seed 1. _seed: from any tensor with a given
 * gradient (numel floats), e.g. the gradient a renderer computed for the sampled attributes.
 * Gradients accumulate into parameters' g (zero them first) and into every needs_grad tensor.
 * Call one of them once per step: each call replays the whole tape. To backpropagate several
 * losses, combine them into one scalar first (e3g_nn_add, e3g_nn_affine). */
int e3g_nn_backward(e3g_nn_graph *g, e3g_nn_tensor *loss, e3g_err *err);
int e3g_nn_backward_seed(e3g_nn_graph *g, e3g_nn_tensor *t, const float *seed, e3g_err *err);
/* One backward from several seeded tensors at once (e.g. a scalar loss with seed {1} and the
 * renderer's gradient for the sampled attributes): seeds[i] has numel(ts[i]) floats. */
int e3g_nn_backward_multi(e3g_nn_graph *g, int count, e3g_nn_tensor *const *ts,
                          const float *const *seeds, e3g_err *err);

/* ------------------------------------------------------------------ ops
 * Every op returns a new arena tensor, or NULL (error recorded in the graph). */

/* x (N,Cin,H,W), w (Cout,Cin,k,k), b (Cout,1,1,1) or NULL. Zero padding. im2col + sgemm, 1x1
 * stride-1 unpadded convolutions go straight to sgemm, 3x3 stride-1 pad-1 ones through Winograd
 * F(4x4, 3x3) (fewer multiplications; low bits differ from im2col). */
e3g_nn_tensor *e3g_nn_conv2d(e3g_nn_graph *g, e3g_nn_tensor *x, e3g_nn_tensor *w,
                             e3g_nn_tensor *b, int stride, int pad);
/* x (N,In,1,1), w (Out,In,1,1), b (Out,1,1,1) or NULL -> (N,Out,1,1). */
e3g_nn_tensor *e3g_nn_linear(e3g_nn_graph *g, e3g_nn_tensor *x, e3g_nn_tensor *w,
                             e3g_nn_tensor *b);

/* GroupNorm over (C/groups, H, W) per item; gamma, beta (C,1,1,1) or NULL. */
e3g_nn_tensor *e3g_nn_group_norm(e3g_nn_graph *g, e3g_nn_tensor *x, int groups,
                                 e3g_nn_tensor *gamma, e3g_nn_tensor *beta, float eps);
/* GroupNorm, scale-shift and SiLU in one op (the UNet's norm layers):
 * y = act((GN(x) * gamma + beta) * (1 + scale) + shift), [scale | shift] = ss (N, 2C, 1, 1) per
 * item and channel (NULL: scale 0, shift 0), act SiLU when silu != 0, else the identity. The
 * same values as group_norm, mul, add and silu in turn up to rounding, with one output tensor
 * instead of four: backward recomputes the normalised values from x. */
e3g_nn_tensor *e3g_nn_group_norm_act(e3g_nn_graph *g, e3g_nn_tensor *x, int groups,
                                     e3g_nn_tensor *gamma, e3g_nn_tensor *beta, float eps,
                                     e3g_nn_tensor *ss, int silu);
/* BatchNorm over (N, H, W) per channel. training: batch statistics (biased variance normalises,
 * the running variance takes the unbiased one, as PyTorch), running stats updated with momentum
 * when the graph records; eval: running statistics. running_* are (C,1,1,1) buffers. */
e3g_nn_tensor *e3g_nn_batch_norm(e3g_nn_graph *g, e3g_nn_tensor *x, e3g_nn_tensor *gamma,
                                 e3g_nn_tensor *beta, e3g_nn_tensor *running_mean,
                                 e3g_nn_tensor *running_var, int training, float momentum,
                                 float eps);

e3g_nn_tensor *e3g_nn_silu(e3g_nn_graph *g, e3g_nn_tensor *x);
e3g_nn_tensor *e3g_nn_sigmoid(e3g_nn_graph *g, e3g_nn_tensor *x);
e3g_nn_tensor *e3g_nn_tanh(e3g_nn_graph *g, e3g_nn_tensor *x);

/* Normalised tanh of the UV features (SSDNeRF's NormalizedTanhCode): with s = std / (sqrt(rv) +
 * eps), y = clip * tanh((s * (x - rm) + mean) / clip). rm, rv: running mean and variance over all
 * elements, updated (no gradient) with momentum when update_stats. Paper: std 0.5, clip 2. */
typedef struct e3g_nn_ntanh {
    float mean, std, clip, eps, momentum;
    e3g_nn_tensor *running;   /* (2,1,1,1) buffer: running mean, running variance */
} e3g_nn_ntanh;
e3g_nn_tensor *e3g_nn_norm_tanh(e3g_nn_graph *g, e3g_nn_tensor *x, const e3g_nn_ntanh *nt,
                                int update_stats);

/* a + b, a * b: b has a's shape or is (N,C,1,1) broadcast over H, W. */
e3g_nn_tensor *e3g_nn_add(e3g_nn_graph *g, e3g_nn_tensor *a, e3g_nn_tensor *b);
e3g_nn_tensor *e3g_nn_mul(e3g_nn_graph *g, e3g_nn_tensor *a, e3g_nn_tensor *b);
/* alpha * x + beta. */
e3g_nn_tensor *e3g_nn_affine(e3g_nn_graph *g, e3g_nn_tensor *x, float alpha, float beta);
/* Channel concat [a, b]; channels [c0, c1) of x. */
e3g_nn_tensor *e3g_nn_concat(e3g_nn_graph *g, e3g_nn_tensor *a, e3g_nn_tensor *b);
e3g_nn_tensor *e3g_nn_split(e3g_nn_graph *g, e3g_nn_tensor *x, int c0, int c1);
/* Nearest-neighbour upsample by 2; average pool k x k with stride k (H, W divisible by k). */
e3g_nn_tensor *e3g_nn_upsample2(e3g_nn_graph *g, e3g_nn_tensor *x);
e3g_nn_tensor *e3g_nn_avgpool(e3g_nn_graph *g, e3g_nn_tensor *x, int k);

/* Multi-head self-attention over the H*W tokens. qkv (N, 3C, H, W): channels [0,C) queries,
 * [C,2C) keys, [2C,3C) values; head h uses channels [h*C/heads, (h+1)*C/heads) of each.
 * softmax(q.k / sqrt(C/heads)) weights the values -> (N, C, H, W). */
e3g_nn_tensor *e3g_nn_attention(e3g_nn_graph *g, e3g_nn_tensor *qkv, int heads);

/* Sinusoidal timestep embedding (guided-diffusion): t (N,1,1,1) -> (N,dim,1,1) with
 * [cos(t f_i), sin(t f_i)], f_i = exp(-ln(10000) i / (dim/2)). dim even. */
e3g_nn_tensor *e3g_nn_timestep_embedding(e3g_nn_graph *g, e3g_nn_tensor *t, int dim);

/* Bilinear grid sample, border padding, align_corners=False (x_pix = ((x+1) W - 1) / 2, clamped
 * to [0, W-1], the same for y with H). map (N,C,H,W); grid laid out as PyTorch's (N,Ho,Wo,2),
 * i.e. the tensor (n=N, c=Ho, h=Wo, w=2) holding (x, y) pairs -> (N, C, Ho, Wo). Gradients flow
 * to both the map and the coordinates (zero where a coordinate is clamped). */
e3g_nn_tensor *e3g_nn_grid_sample(e3g_nn_graph *g, e3g_nn_tensor *map, e3g_nn_tensor *grid);

/* Mean squared error over all elements -> scalar. */
e3g_nn_tensor *e3g_nn_mse(e3g_nn_graph *g, e3g_nn_tensor *a, e3g_nn_tensor *b);
/* Mean SSIM (Gaussian 11x11 window, sigma 1.5, zero-padded "same" filtering, C1 = 0.01^2,
 * C2 = 0.03^2, per channel) -> scalar. D-SSIM = e3g_nn_affine(ssim, -0.5, 0.5). */
e3g_nn_tensor *e3g_nn_ssim(e3g_nn_graph *g, e3g_nn_tensor *a, e3g_nn_tensor *b);
/* Sum of all elements -> scalar (for composing losses). */
e3g_nn_tensor *e3g_nn_sum(e3g_nn_graph *g, e3g_nn_tensor *x);

/* ------------------------------------------------------------------ ops of VGG features
 * (ops_vgg.c; used by train/perceptual.c, the perceptual loss) */

/* max(x, 0); the gradient passes where the output is positive (0 at x = 0, as PyTorch). */
e3g_nn_tensor *e3g_nn_relu(e3g_nn_graph *g, e3g_nn_tensor *x);
/* 2x2 max pooling, stride 2 (H, W even). Ties: the first maximum of the window in row-major
 * order takes the value and the whole gradient (a NaN wins, as PyTorch). */
e3g_nn_tensor *e3g_nn_maxpool2(e3g_nn_graph *g, e3g_nn_tensor *x);
/* LPIPS's normalize_tensor: x / (sqrt(sum_c x^2) + eps) per (n, h, w); eps > 0. */
e3g_nn_tensor *e3g_nn_channel_normalize(e3g_nn_graph *g, e3g_nn_tensor *x, float eps);
/* scale[c] * x + shift[c] per channel; scale and shift (NULL: 0) hold C constants, copied
 * (no gradient to them). */
e3g_nn_tensor *e3g_nn_channel_affine(e3g_nn_graph *g, e3g_nn_tensor *x, const float *scale,
                                     const float *shift);

/* ------------------------------------------------------------------ parameters */

typedef enum {
    E3G_NN_INIT_ZERO,      /* all 0 */
    E3G_NN_INIT_ONE,       /* all 1 */
    E3G_NN_INIT_UNIFORM,   /* U(-scale, scale) */
    E3G_NN_INIT_FAN_IN,    /* U(-scale/sqrt(fan_in), scale/sqrt(fan_in)), fan_in = c*h*w
                            * (PyTorch's default for conv and linear at scale 1) */
    E3G_NN_INIT_NORMAL,    /* N(0, scale^2) */
} e3g_nn_init;

/* A named set of parameters (optimised, with gradients) and buffers (saved, never optimised,
 * e.g. running statistics). Initial values come from (seed, name) alone, so the same seed gives
 * the same parameters whatever the creation order. */
typedef struct e3g_nn_params e3g_nn_params;

e3g_nn_params *e3g_nn_params_create(uint64_t seed);
void e3g_nn_params_free(e3g_nn_params *P);
/* Adds a parameter of optimiser group `group` (0..7). Names must be unique; a duplicate or bad
 * shape returns NULL with err filled. The returned tensor lives as long as P. */
e3g_nn_tensor *e3g_nn_param(e3g_nn_params *P, const char *name, int n, int c, int h, int w,
                            int group, e3g_nn_init init, float scale, e3g_err *err);
/* Adds a buffer filled with `fill`. */
e3g_nn_tensor *e3g_nn_buffer(e3g_nn_params *P, const char *name, int n, int c, int h, int w,
                             float fill, e3g_err *err);
int e3g_nn_params_count(const e3g_nn_params *P);
/* i-th entry in creation order: name, tensor, group (-1 for buffers). */
const char *e3g_nn_params_name(const e3g_nn_params *P, int i);
e3g_nn_tensor *e3g_nn_params_tensor(const e3g_nn_params *P, int i);
int e3g_nn_params_group(const e3g_nn_params *P, int i);
e3g_nn_tensor *e3g_nn_params_find(const e3g_nn_params *P, const char *name);
/* Total floats in parameters (not buffers) of group (or all groups with -1). */
int64_t e3g_nn_params_numel(const e3g_nn_params *P, int group);
void e3g_nn_params_zero_grad(e3g_nn_params *P);

#endif

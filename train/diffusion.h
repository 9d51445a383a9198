/* diffusion.h — the diffusion building blocks of E3Gen (reference §7): the linear beta schedule,
 * the v-prediction training loss with SNR^0.5 timestep weights built from nn.h ops (so the
 * gradient reaches the codes x0 through both x_t and the target v), the seeded draws of t and
 * eps, and the DDIM sampler (eta 0) with a callback denoiser and an adapter for e3g_unet.
 *
 * What this does not do: the training loop (fit.c calls it), EMA of the UNet, other samplers,
 * other prediction targets or timestep samplers than the reference's. */
#ifndef E3G_TRAIN_DIFFUSION_H
#define E3G_TRAIN_DIFFUSION_H

#include <stdint.h>

#include "e3g.h"
#include "nn.h"
#include "nn_unet.h"

#define E3G_DIFFUSION_TMAX 4096

/* The schedule, in double: betas[i] = beta0 + i (beta1 - beta0) / (T - 1) (numpy linspace),
 * alphas_cumprod[i] = prod_{j <= i} (1 - betas[j]). Reference: T 1000, 1e-4 -> 2e-2. */
typedef struct e3g_diffusion {
    int T;
    double betas[E3G_DIFFUSION_TMAX];
    double alphas_cumprod[E3G_DIFFUSION_TMAX];
} e3g_diffusion;

/* Returns 0, or -1 when T is outside [2, E3G_DIFFUSION_TMAX] or a beta leaves (0, 1). */
int e3g_diffusion_schedule_init(e3g_diffusion *d, int T, double beta0, double beta1);

/* The training loss of a batch. x0 (B,C,H,W): the activated codes (may need grad); t: B
 * timesteps in [0, T); eps: B*C*H*W standard normal floats. With a = alphas_cumprod[t_b]:
 *   x_t = sqrt(a) x0 + sqrt(1-a) eps,  v = sqrt(a) eps - sqrt(1-a) x0,  v^ = UNet(x_t, t),
 *   loss = mean_b [ 20 * w_b * 0.5 * mean_{c,h,w} (v^ - v)^2 ],  w_b = sqrt(a (1-a)).
 * Returns the scalar loss tensor (backward reaches x0 and the UNet's parameters), or NULL with
 * the error in the graph (bad shapes or timesteps). */
e3g_nn_tensor *e3g_diffusion_loss(e3g_nn_graph *g, const e3g_diffusion *d, const e3g_unet *u,
                                  e3g_nn_tensor *x0, const int *t, const float *eps);

/* A seeded random stream: splitmix64 values, standard normals by Box–Muller (pairs; the second
 * of a pair is kept for the next call). The same seed gives the same draws on every platform. */
typedef struct e3g_diffusion_rng {
    uint64_t state;
    int has_spare;
    double spare;
} e3g_diffusion_rng;

void e3g_diffusion_rng_seed(e3g_diffusion_rng *r, uint64_t seed);
/* n standard normal floats. */
void e3g_diffusion_rng_normal(e3g_diffusion_rng *r, int64_t n, float *out);
/* The draws of one training step: n_items timesteps uniform in [0, T) (prob_power 0), then
 * n_items * item_numel normals for eps, in that order. */
void e3g_diffusion_draw(e3g_diffusion_rng *r, const e3g_diffusion *d, int n_items,
                        int64_t item_numel, int *t, float *eps);

/* The denoiser: v-predictions for n_items items x_t (item_numel floats each, as the sampler was
 * told) at timesteps t, written to v_out. Returns 0, or -1 with err filled. */
typedef int (*e3g_diffusion_vpred_fn)(void *ctx, const float *x_t, int n_items, const int *t,
                                      float *v_out, e3g_err *err);

/* DDIM, eta 0, at the timesteps arange(T-1, -1, -(T / steps)) (reference: 999, 979, ..., 19 for
 * T 1000, steps 50). x_T ~ N(0, I) from e3g_diffusion_rng seeded with seed; at each step with
 * a = alphas_cumprod[t] and a' = that of the next timestep (1 after the last):
 *   x0^ = clamp(sqrt(a) x_t - sqrt(1-a) v^, -2, 2),  eps^ = (x_t - sqrt(a) x0^) / sqrt(1-a),
 *   x_prev = sqrt(a') x0^ + sqrt(1-a') eps^.
 * x_out (n_items * item_numel floats) receives the samples. The update runs in double per
 * element, so the result depends on the denoiser alone (not on the thread count). Returns 0, or
 * -1 with err filled (bad steps, denoiser failure). */
int e3g_diffusion_ddim(const e3g_diffusion *d, int steps, int n_items, int64_t item_numel,
                       uint64_t seed, e3g_diffusion_vpred_fn vpred, void *ctx, float *x_out,
                       e3g_err *err);

/* The adapter running an e3g_unet as the denoiser: ctx is an e3g_diffusion_unet_ctx; items must
 * be (in_channels, image_size, image_size) of the UNet's configuration. Each call resets the
 * graph, runs forward without recording (recording is switched back on after) on at most
 * max_items items at a time (0: all). */
typedef struct e3g_diffusion_unet_ctx {
    e3g_nn_graph *g;
    const e3g_unet *u;
    int max_items;
} e3g_diffusion_unet_ctx;

int e3g_diffusion_unet_vpred(void *ctx, const float *x_t, int n_items, const int *t,
                             float *v_out, e3g_err *err);

#endif

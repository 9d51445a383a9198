/* nn_optim.h — Adam with per-group learning rates, linear warm-up and step decay; an exponential
 * moving average of parameters; checkpoints of parameters, buffers, optimiser state and EMA as one
 * npz a user can open with numpy (keys: the parameter names, "adam.m.<name>", "adam.v.<name>",
 * "adam.step", "ema.<name>"). Shapes are stored with trailing unit axes dropped: a conv weight is
 * (Cout, Cin, k, k), a linear weight (Out, In), a bias (C,). */
#ifndef E3G_NN_OPTIM_H
#define E3G_NN_OPTIM_H

#include "nn.h"
#include "npy.h"

typedef struct e3g_nn_adam_config {
    float lr[8];          /* base learning rate of each parameter group */
    float beta1, beta2, eps;
    int warmup;           /* steps of linear warm-up: step s uses lr (s+1)/warmup (0: none) */
    int decay_every;      /* lr *= decay_gamma every decay_every steps (0: never) */
    float decay_gamma;
} e3g_nn_adam_config;

/* beta1 0.9, beta2 0.999, eps 1e-8, lr 1e-3 for every group, no warm-up, no decay. */
void e3g_nn_adam_config_default(e3g_nn_adam_config *c);

typedef struct e3g_nn_adam e3g_nn_adam;

/* The Adam update on plain arrays (PyTorch's formulation, bias-corrected, no weight decay) for
 * n values whose state has taken `step` steps before this one: what e3g_nn_adam_step does per
 * parameter, for parameters kept elsewhere (the per-subject codes). Parallel, deterministic. */
void e3g_nn_adam_update(float *p, const float *g, float *m, float *v, int64_t n, int64_t step,
                        float lr, float beta1, float beta2, float eps);

/* Optimises the parameters (not buffers) of P; P must outlive it. Parameters added to P later
 * are picked up at the next step. */
e3g_nn_adam *e3g_nn_adam_create(e3g_nn_params *P, const e3g_nn_adam_config *c);
void e3g_nn_adam_free(e3g_nn_adam *o);
/* One Adam update (PyTorch's formulation, bias-corrected) from the current gradients. */
void e3g_nn_adam_step(e3g_nn_adam *o);
/* The learning rate the next step uses for a group, and the number of steps taken. */
float e3g_nn_adam_lr(const e3g_nn_adam *o, int group);
int64_t e3g_nn_adam_steps(const e3g_nn_adam *o);
/* Replaces a group's base learning rate (for schedules the caller computes, e.g. mmcv's linear
 * warm-up: keep warmup 0 and decay_every 0 then). */
void e3g_nn_adam_set_lr(e3g_nn_adam *o, int group, float lr);

typedef struct e3g_nn_ema e3g_nn_ema;

/* Shadow copies of the parameters whose group bit is set in group_mask (e.g. 1 << UNET_GROUP). */
e3g_nn_ema *e3g_nn_ema_create(e3g_nn_params *P, unsigned group_mask, float decay);
void e3g_nn_ema_free(e3g_nn_ema *e);
/* The decay of the next updates (schedules such as the EMA ramp-up of mmgen). */
void e3g_nn_ema_set_decay(e3g_nn_ema *e, float decay);
/* shadow = decay * shadow + (1 - decay) * param. */
void e3g_nn_ema_update(e3g_nn_ema *e);
/* Exchanges the shadow and live values (call again to swap back): to evaluate the EMA model.
 * Swap between steps only, and swap back before the next optimiser step or checkpoint. */
void e3g_nn_ema_swap(e3g_nn_ema *e);

/* The checkpoint keys of P, adam and ema added to z (for callers that add their own keys), and
 * read back from z (path names the file in messages; nothing changed when a check fails). */
void e3g_nn_checkpoint_to_npz(e3g_npz *z, const e3g_nn_params *P, const e3g_nn_adam *adam,
                              const e3g_nn_ema *ema);
int e3g_nn_checkpoint_from_npz(const e3g_npz *z, e3g_nn_params *P, e3g_nn_adam *adam,
                               e3g_nn_ema *ema, e3g_err *err);

/* The same with every key prefixed by ns (two parameter sets with their own optimisers in one
 * file: "prior." + "adam.step", ...). */
void e3g_nn_checkpoint_to_npz_ns(e3g_npz *z, const char *ns, const e3g_nn_params *P,
                                 const e3g_nn_adam *adam, const e3g_nn_ema *ema);
int e3g_nn_checkpoint_from_npz_ns(const e3g_npz *z, const char *ns, e3g_nn_params *P,
                                  e3g_nn_adam *adam, e3g_nn_ema *ema, e3g_err *err);

/* Writes atomically. adam and ema may be NULL. */
int e3g_nn_checkpoint_save(const char *path, const e3g_nn_params *P, const e3g_nn_adam *adam,
                           const e3g_nn_ema *ema, e3g_err *err);
/* Loads into existing parameters (every one of P must be present with its shape); adam and ema
 * (when non-NULL) need their keys too. Nothing is changed when any check fails. */
int e3g_nn_checkpoint_load(const char *path, e3g_nn_params *P, e3g_nn_adam *adam,
                           e3g_nn_ema *ema, e3g_err *err);

#endif

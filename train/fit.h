/* fit.h — fitting E3Gen avatars to their views (reference §5-§6): the per-iteration loop of
 * inner code steps with the decoder frozen and a final step that updates decoder and codes, the
 * rendering losses, held-out evaluation, checkpoints that resume exactly, and the avatar files.
 *
 * Determinism: every random choice of iteration i (the batch, each subject's views, the
 * perceptual crop) comes from a stream seeded by (seed, i), so a run interrupted after any
 * iteration and resumed from its checkpoint and code cache ends with the same bits as one that
 * was not; every parallel loop below has fixed chunks, so the thread count changes nothing.
 *
 * Processes: under `mpirun -n N` (comm.h) every rank runs the same schedule and takes a block of
 * each batch; the graph's gather (nn.h) makes the decoder's statistics and gradients those of the
 * whole batch, and every sum over items or subjects is a per-item partial combined in item order,
 * so N ranks give the bits of one. Only rank 0 writes files; e3g_fit_run, e3g_fit_iteration and
 * e3g_fit_evaluate are collective (every rank calls them).
 *
 * The diffusion prior (next stage of the work) plugs in through prior_grad: a gradient on the
 * raw codes of the batch that is added to the rendering gradient at every code step. */
#ifndef E3G_TRAIN_FIT_H
#define E3G_TRAIN_FIT_H

#include "avatar_model.h"
#include "nn_unet.h"
#include "codecache.h"
#include "config.h"
#include "e3g.h"
#include "subjects.h"

typedef struct e3g_fit_config {
    int code_channels, code_size;
    int iterations, batch;
    int views_per_iter;        /* views drawn per subject and iteration (reference 16) */
    int view_groups;           /* renders per step use views k, k + groups, ... (reference 4) */
    int inner_steps, inner_steps_late, inner_switch;   /* 3, then 1 from iteration 2000 */
    float code_lr, code_lr_late; int code_lr_switch;   /* 0.04, 0.02 from 100k */
    float decoder_lr; int warmup; float warmup_ratio;  /* 1e-3, 500, 0.001 */
    int decoder_decay_at; float decoder_decay;         /* x0.5 at 100k */
    float pixel_weight, offset_weight, perceptual_weight, dssim_weight;
    int loss_halve_at;         /* pixel, offset and perceptual weights halve here (50k) */
    char vgg_path[4096];       /* empty: no perceptual term (D-SSIM instead) */
    int holdout_views;
    int eval_every, checkpoint_every;
    int fit_image_views;       /* held-out views shown in train/fit/<id>.png */
    uint64_t seed;
    /* the diffusion prior (reference §6-§7) */
    int prior;                 /* 0: fitting only (no UNet) */
    int prior_center;          /* model code - per-texel mean (buffer unet.code_mean); paper 0 */
    e3g_unet_config unet;      /* in/out = code_channels, image_size = code_size */
    float unet_lr;             /* 1e-4 */
    int unet_warmup;           /* 500 */
    int diffusion_T; float beta_start, beta_end;    /* 1000, 1e-4, 2e-2 */
    float diffusion_weight;    /* 20 (x 0.5 x sqrt(a (1 - a))) */
    float code_stats_momentum; /* of the normalised tanh's running statistics; paper 0.001 */
    float prior_code_weight;   /* factor on the diffusion gradient reaching the codes; paper 1 */
    float ema_kimg, ema_rampup;                      /* 4, 0.05 */
    int prior_iterations;      /* diffusion-only iterations after the fitting loop */
} e3g_fit_config;

/* The [train] section (and [pipeline] seed) of a validated config. */
int e3g_fit_config_from(const e3g_config *cfg, e3g_fit_config *c, e3g_err *err);
/* What ties a run's files (checkpoint.npz's train.fingerprint, model.npz's model.fingerprint)
 * to what made them: every field of c that decides the result (not iterations,
 * prior_iterations, eval_every, checkpoint_every, fit_image_views), the anchors' hash and the
 * subjects' ids in order. c must come from e3g_fit_config_from (its padding is zeroed). */
e3g_hash128 e3g_fit_fingerprint(const e3g_fit_config *c, e3g_hash128 template_hash,
                                const e3g_subjects *subjects);

typedef struct e3g_fit e3g_fit;

typedef struct e3g_fit_inputs {
    const e3g_body *body;
    const e3g_dense *dense;
    const e3g_skin_volume *vol;
    e3g_hash128 template_hash;  /* of bake/anchors.npz */
    const e3g_subjects *subjects;
    const e3g_subjects *novel;  /* the same subjects in a novel pose (views_novel/), or NULL */
} e3g_fit_inputs;

/* out_dir: train/. Resumes from out_dir/checkpoint.npz + codes.npz when both exist and match
 * this config and these subjects (a mismatch or a corrupt file is an error that names it; with
 * restart = 1 they are ignored and overwritten; with restart = 2 a checkpoint of another
 * configuration is replaced, with a warning, but a corrupt one is still an error). */
e3g_fit *e3g_fit_new(const e3g_fit_config *c, const e3g_fit_inputs *in, const char *out_dir,
                     int restart, e3g_err *err);
void e3g_fit_free(e3g_fit *f);

/* Runs to c->iterations (or until *stop becomes non-zero, checked between iterations: then a
 * checkpoint is written and 1 returned). Writes checkpoint.npz, codes.npz, metrics.csv, loss.png
 * on the way and, at the end, fit/<id>.npz and fit/<id>.png for every subject. 0 when done. */
int e3g_fit_run(e3g_fit *f, volatile int *stop, e3g_err *err);

/* Timings of the last iteration's parts, seconds (for the benchmark and the logs). */
typedef struct e3g_fit_times {
    double decode, deform, render_fwd, render_bwd, decoder_bwd, optim, prior, total;
} e3g_fit_times;
/* One iteration without writing anything (benchmark). */
int e3g_fit_iteration(e3g_fit *f, e3g_fit_times *t, e3g_err *err);

/* Held-out metrics now (eval-mode decoder): means over subjects of PSNR and SSIM on the held-out
 * views, and on the novel-pose views when given (NaN without). */
typedef struct e3g_fit_eval {
    double psnr, ssim, novel_psnr, novel_ssim;
} e3g_fit_eval;
int e3g_fit_evaluate(e3g_fit *f, e3g_fit_eval *ev, e3g_err *err);
/* The metrics at the current iteration: the last row's when it was evaluated there, else
 * e3g_fit_evaluate. */
int e3g_fit_final_eval(e3g_fit *f, e3g_fit_eval *ev, e3g_err *err);

#endif

/* model.h — train/model.npz: what sampling and export need from a training run, the EMA copies
 * of the decoders (with the code statistics buffer and the BatchNorm running statistics, which
 * sampling uses in eval mode) and of the diffusion UNet (reference §6: "EMA copies used at
 * test"). e3g-train writes it next to every checkpoint; e3g-sample reads it.
 *
 * Keys (a user can open it with numpy): every parameter and buffer of the avatar model
 * (e3g_am_new: "dec.geo....", "dec.app....", "code.running") and, when the run trained a prior,
 * of the UNet built by e3g_unet_create(P, "unet", &config.unet) ("unet...."), all with their EMA
 * values and shapes as nn_optim.h stores them; "model.iteration" (int64, iterations done),
 * "model.template_hash" (16 x u1: the hash of bake/anchors.npz the Gaussians follow),
 * "model.fingerprint" (16 x u1: e3g_fit_fingerprint of the run, as the checkpoint's);
 * with [train] prior_center, E3G_MODEL_CODE_MEAN (1, C, H, W): the per-texel mean of the
 * training subjects' activated codes, which the prior's samples are relative to.
 * The configuration itself is not stored: the reader passes the same [train] section (the
 * driver passes the same config file to both programs), and the loader refuses a model whose
 * fingerprint is not the one of that section, anchors and subjects. */
#ifndef E3G_TRAIN_MODEL_H
#define E3G_TRAIN_MODEL_H

#include "avatar_model.h"
#include "diffusion.h"
#include "fit.h"

/* The UNet buffer of [train] prior_center (a buffer of the UNet's parameter set, so checkpoints
 * and model.npz carry it with the UNet). */
#define E3G_MODEL_CODE_MEAN "unet.code_mean"

typedef struct e3g_model {
    e3g_am *am;                /* decoders in EMA values; BatchNorm: use training = 0 */
    e3g_nn_params *unet_params;
    e3g_unet *unet;            /* NULL when the run trained no prior */
    const float *code_mean;    /* prior_center: C x H x W added to every sample; else NULL */
    e3g_diffusion sched;       /* the schedule of c->diffusion_T, beta_start, beta_end */
    int64_t iteration;
    e3g_hash128 template_hash;
} e3g_model;

/* Writes path atomically from live parameter sets (the caller swaps EMA values in before and
 * back after). unet_params may be NULL (no prior). */
int e3g_model_save(const char *path, const e3g_nn_params *am_params,
                   const e3g_nn_params *unet_params, int64_t iteration,
                   e3g_hash128 template_hash, e3g_hash128 fingerprint, e3g_err *err);

/* Builds the model of configuration c over body, dense template and skinning volume (which must
 * outlive it) and loads path into it. template_hash: the hash of the anchors the caller loaded;
 * a model made over other anchors is refused (the Gaussians would not match). fingerprint:
 * e3g_fit_fingerprint(c, template_hash, training subjects); a model of another [train]
 * configuration, seed or subject list is refused, even where the shapes would agree (other
 * diffusion betas, learning rates). A file without UNet keys loads with unet NULL when
 * c->prior is 0 and is an error otherwise. */
e3g_model *e3g_model_load(const char *path, const e3g_fit_config *c, const e3g_body *body,
                          const e3g_dense *dense, const e3g_skin_volume *vol,
                          e3g_hash128 template_hash, e3g_hash128 fingerprint, e3g_err *err);
void e3g_model_free(e3g_model *m);

#endif

/* avatar_model.h — E3Gen's avatar model on the CPU: raw UV codes -> normalised tanh -> the
 * geometry and appearance decoders (train/nn) -> the 13 decoded maps sampled at every Gaussian's
 * UV -> per-Gaussian canonical attributes -> the part-aware deformation (core/body/deform.h) and
 * base scales of the posed centres -> Gaussians the core rasterizer draws; and the way back, from
 * the rasterizer's gradients to the gradient of the sampled maps (reference §3-§5).
 *
 * Sampled channels (per item, N Gaussians each): 0 opacity (sigmoid), 1-3 offset (linear),
 * 4-6 rgb, 7-9 scale factor, 10-12 rotation (all sigmoid); transforms as the reference:
 * rgb' = 1.002 rgb - 0.001, rho = 2 (s - 0.5), r = pi (s - 0.5), x_c = mu0 + offset. */
#ifndef E3G_TRAIN_AVATAR_MODEL_H
#define E3G_TRAIN_AVATAR_MODEL_H

#include "avatar.h"
#include "deform.h"
#include "gaussians.h"
#include "nn.h"
#include "nn_unet.h"

#define E3G_AM_CHANNELS 13
#define E3G_AM_DECODER_GROUP 1   /* optimiser group of the decoder parameters */

typedef struct e3g_am {
    e3g_nn_params *P;          /* decoders + the code statistics buffer ("code.running") */
    e3g_decoder *geo, *app;
    e3g_nn_ntanh nt;
    int c, h, w;               /* code extents: c channels, half geometry, half appearance */
    int64_t n;                 /* Gaussians */
    const e3g_dense *dense;
    e3g_deformer *def;
    float *grid;               /* n x 2: 2 uv - 1, the grid_sample coordinates */
} e3g_am;

/* The model over a dense template (anchors), a body model and a skinning volume, which must
 * outlive it. Parameters from seed. c even, >= 2. */
e3g_am *e3g_am_new(const e3g_body *body, const e3g_dense *dense, const e3g_skin_volume *vol,
                   int c, int h, int w, uint64_t seed, e3g_err *err);
void e3g_am_free(e3g_am *m);

/* raw (B, c, h, w) -> code (normalised tanh; running statistics updated when update_stats and
 * the graph records) -> sampled (B, 13, 1, N). training: BatchNorm batch statistics. The
 * activated code is stored in *code when code is non-NULL. NULL on error (graph message). */
e3g_nn_tensor *e3g_am_decode(e3g_nn_graph *g, const e3g_am *m, e3g_nn_tensor *raw, int training,
                             int update_stats, e3g_nn_tensor **code);
/* The same from an activated code (B, c, h, w) (what the diffusion prior models and samples). */
e3g_nn_tensor *e3g_am_decode_code(e3g_nn_graph *g, const e3g_am *m, e3g_nn_tensor *code,
                                  int training);

/* Per-Gaussian canonical attributes of one item. */
typedef struct e3g_am_attrs {
    int64_t n;
    float *xc, *offset;        /* n x 3 */
    float *opacity;            /* n */
    float *rgb, *rho, *rot;    /* n x 3 */
} e3g_am_attrs;

void e3g_am_attrs_alloc(e3g_am_attrs *a, int64_t n);
void e3g_am_attrs_release(e3g_am_attrs *a);
/* Item b of sampled (B, 13, 1, N). */
void e3g_am_attrs_from_sampled(const e3g_am *m, const e3g_nn_tensor *sampled, int b,
                               e3g_am_attrs *a);

/* The avatar posed: what the rasterizer draws (g: pos, cov3, opacity, rgb) and what backward
 * needs again (R, base). */
typedef struct e3g_am_posed {
    e3g_gaussians *g;
    float *R;                  /* n x 9 */
    float *s;                  /* n x 3 scales */
    float *base;               /* n base scales (posed 3-NN, no gradient) */
} e3g_am_posed;

void e3g_am_posed_alloc(e3g_am_posed *p, int64_t n);
void e3g_am_posed_release(e3g_am_posed *p);
int e3g_am_pose(const e3g_am *m, const e3g_am_attrs *a, const e3g_deform_pose *dp,
                e3g_am_posed *out, e3g_err *err);

/* From the rasterizer's gradients (dpos n x 3, dcov n x 6, dopacity n, drgb n x 3) of a posed
 * avatar to the gradient of item b's sampled channels: seed row b of a (B, 13, 1, N) buffer
 * (overwritten), plus extra_doffset (n x 3, may be NULL) added to the offset channels (the
 * offset regulariser's gradient). */
int e3g_am_pose_backward(const e3g_am *m, const e3g_am_attrs *a, const e3g_deform_pose *dp,
                         const e3g_am_posed *p, const float *dpos, const float *dcov,
                         const float *dopacity, const float *drgb, const float *extra_doffset,
                         float *seed_row, e3g_err *err);

/* The avatar file's Gaussian arrays (position, opacity, rgb, scale factor, rotation) from a
 * decoded item's attributes; the code and hash are the caller's. */
void e3g_am_attrs_to_avatar(const e3g_am_attrs *a, e3g_avatar *out);

#endif

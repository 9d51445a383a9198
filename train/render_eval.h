/* render_eval.h — rendering decoded avatars for evaluation: an activated code decoded in eval
 * mode (BatchNorm running statistics) into per-Gaussian attributes, posed with a prepared
 * deformation, drawn from a camera over white, and the image scores against a ground truth
 * (PSNR, and SSIM as nn.h computes it: 11x11 Gaussian window, per channel).
 *
 * Used by e3g-sample (train/sample.c). fit.c's evaluation statics (decode_eval, image_psnr,
 * image_ssim, render_view) compute the same and could call these instead.
 * Not here: training-mode decoding, gradients, the choice of views or poses. */
#ifndef E3G_TRAIN_RENDER_EVAL_H
#define E3G_TRAIN_RENDER_EVAL_H

#include "avatar_model.h"
#include "camera.h"
#include "deform.h"
#include "e3g.h"
#include "splat.h"

typedef struct e3g_render_eval {
    const e3g_am *am;          /* not owned; must outlive this */
    e3g_nn_graph *g;           /* decoding and SSIM */
    e3g_splat_ws *ws;
    e3g_am_attrs attrs;        /* the last decoded avatar */
    e3g_am_posed posed;        /* it posed by the last e3g_render_eval_pose */
} e3g_render_eval;

e3g_render_eval *e3g_render_eval_new(const e3g_am *am);
void e3g_render_eval_free(e3g_render_eval *r);

/* code: one activated code (am->c x am->h x am->w floats) -> r->attrs. */
int e3g_render_eval_decode(e3g_render_eval *r, const float *code, e3g_err *err);
/* Sets r->attrs directly (an avatar decoded elsewhere): copies a. */
void e3g_render_eval_set_attrs(e3g_render_eval *r, const e3g_am_attrs *a);
/* Poses r->attrs with dp into r->posed (base scales from the posed centres). */
int e3g_render_eval_pose(e3g_render_eval *r, const e3g_deform_pose *dp, e3g_err *err);
/* Draws r->posed seen by cam over white: rgb (H x W x 3) clamped to [0, 1]; alpha (H x W, the
 * coverage 1 - T) when non-NULL. */
int e3g_render_eval_view(e3g_render_eval *r, const e3g_camera *cam, float *rgb, float *alpha,
                         e3g_err *err);

/* PSNR in dB of images a and b (n floats each, in [0, 1]) for a peak of 1; 100 when equal. */
double e3g_image_psnr(const float *a, const float *b, int64_t n);
/* SSIM of two w x h x 3 images in [0, 1] (nn.h's e3g_nn_ssim, on r's graph); NaN on error. */
double e3g_render_eval_ssim(e3g_render_eval *r, const float *a, const float *b, int w, int h);

#endif

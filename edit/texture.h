/* texture.h — local editing by texture optimisation (reference tools/edit.py, which does not run
 * as released: it needs visibility masks the released decoder never computes). The appearance
 * half of an avatar's code is optimised so that the avatar, in one pose and seen from one camera,
 * matches a target image; the geometry half is never touched.
 *
 * As the reference (§8):
 *   - visibility: the decoded avatar posed, drawn with opacity 1 and colours = posed centres over
 *     black; every `stride`-th pixel (raster order) covered with alpha > 0.5 gives a surface point
 *     (colour / alpha); a Gaussian is visible when its posed centre lies within `radius` of one.
 *     Only visible Gaussians are drawn while optimising (the others at opacity 0).
 *   - the texels that may change: those whose canonical surface point (the UV map's, under the
 *     texel centre) lies within `radius` of a visible Gaussian's canonical anchor, and inside the
 *     caller's mask when there is one; the gradient is zeroed elsewhere.
 *   - loss = pixel_weight MSE(render, target) + image term + tv_weight TV(tex) +
 *     reg_weight mean(tex^2), tex = the appearance channels of the activated code; the image term
 *     is perceptual_weight x LPIPS-VGG16 (perceptual.h, the whole image clamped to [0, 1] x 255,
 *     cropped to a multiple of 16) with VGG weights, else dssim_weight x (1 - SSIM) / 2, as
 *     e3g-train does; TV = mean over channels and texels of ((d_h)^2 + (d_w)^2)^0.75, forward
 *     differences with the last row's and column's difference 0.
 *   - Adam (lr, betas 0.9 / 0.999, eps 1e-8) on tex for `iterations` steps; renders over white;
 *     decoders in eval mode.
 * Departure: after each step the code is clamped to the activation's range [-2, 2] (the reference
 * optimises the activated code unbounded; an avatar file holds codes within the clip).
 * Deterministic for any thread count. */
#ifndef E3G_EDIT_TEXTURE_H
#define E3G_EDIT_TEXTURE_H

#include "edit.h"
#include "perceptual.h"
#include "uvmap.h"

typedef struct e3g_edit_texture_config {
    int iterations;           /* 100 */
    double lr;                /* 5e-3 */
    double pixel_weight;      /* 10 */
    double perceptual_weight; /* 0.01, with vgg */
    double dssim_weight;      /* without vgg */
    double tv_weight;         /* 5e-3 */
    double reg_weight;        /* 3e-3 */
    double radius;            /* 0.01 (metres) */
    int stride;               /* 10 */
    const e3g_vgg *vgg;       /* NULL: D-SSIM */
} e3g_edit_texture_config;

typedef struct e3g_edit_texture_result {
    double loss_first, loss_last;   /* the loss before the first step and after the last */
    double mse_first, mse_last;     /* their pixel MSE (unweighted) */
    int64_t visible;                /* visible Gaussians */
    int64_t texels;                 /* texels the gradient may change */
    e3g_edit_stats st;              /* the re-decoding */
} e3g_edit_texture_result;

/* Optimises a's appearance code against target (cam->height x cam->width x 3, in [0, 1], over
 * white) in pose dp, decoded by dec; mask (a->h x a->w) limits the texels further (NULL: all
 * visible ones). Then a's Gaussians are re-decoded (edit.h). */
int e3g_edit_texture_optimise(e3g_edit_decoder *dec, const e3g_dense *dense,
                              const e3g_uvmap *um, const e3g_deform_pose *dp,
                              const e3g_camera *cam, const float *target, const uint8_t *mask,
                              const e3g_edit_texture_config *c, e3g_avatar *a,
                              e3g_edit_texture_result *res, e3g_err *err);

/* The visibility rule above for the posed Gaussians g (n): vis[i] = 1 when visible. Returns the
 * visible count, or -1 (no pixel of the view sees the avatar, or a render error). */
int64_t e3g_edit_visible(const e3g_gaussians *g, const e3g_camera *cam, double radius,
                         int stride, uint8_t *vis, e3g_err *err);

/* TV of x (c x h x w) as above; weight x its gradient is added into grad when non-NULL.
 * Returns the TV (unweighted). */
double e3g_edit_tv(const float *x, int c, int h, int w, double weight, float *grad);

#endif

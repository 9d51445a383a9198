/* splat.h — the project's 3D Gaussian splat rasterizer: tile-based forward and
 * backward passes with the semantics and constants of the graphdeco-inria reference rasterizer
 * (constants in splat_config.h), on the CPU, multithreaded across tiles and deterministic for any
 * thread count. Images are row-major H x W, rgb interleaved (H x W x 3), float32.
 *
 * Pixel convention (core/camera/camera.h): a camera point projects to u = fx x/z + cx, v = fy y/z + cy;
 * pixel (i, j) covers [i, i+1) x [j, j+1) and is evaluated at its centre (i + 0.5, j + 0.5).
 * With cx = W/2, cy = H/2 this is exactly what the reference computes.
 *
 * Usage:
 *   e3g_splat_ws *ws = e3g_splat_ws_new();
 *   e3g_splat_forward(ws, &cam, g, bg, rgb, alpha, NULL, &err);          // render
 *   e3g_splat_backward(ws, &cam, g, bg, dL_drgb, dL_dalpha, &grads, &err); // gradients
 *   e3g_splat_ws_free(ws);
 * A workspace is not thread-safe (one call at a time); its buffers grow on demand and are reused,
 * so repeated calls at the same or a smaller size allocate nothing. */
#ifndef E3G_SPLAT_H
#define E3G_SPLAT_H

#include "camera.h"
#include "e3g.h"
#include "gaussians.h"

typedef struct e3g_splat_ws e3g_splat_ws;

e3g_splat_ws *e3g_splat_ws_new(void);
void e3g_splat_ws_free(e3g_splat_ws *ws);

/* Renders g seen by cam over the background colour bg (rgb, 3 floats). Each Gaussian's 3D
 * covariance is R diag(scale^2) R^T with R the rotation of rot, or, where g->cov3 is set, the
 * stored one (the reference's cov3D_precomp; scale and rot are then not read and may be NULL),
 * built symmetric from its six entries. Either way the 0.3 px^2 low-pass, the culling and the
 * radius follow as before.
 *   rgb   : H x W x 3, out = sum_k c_k a_k T_k + T_final bg            (required)
 *   alpha : H x W, 1 - T_final                                          (or NULL)
 *   depth : H x W, sum_k a_k T_k z_k: the expected camera depth of the blended splats, NOT
 *           normalised by alpha (divide by alpha for the mean depth of covered pixels) (or NULL)
 * Gaussians with camera z <= 0.2, a singular 2D covariance or a zero radius are skipped, and so
 * is one whose 2D covariance is negative definite (only a precomputed covariance that is not
 * positive semi-definite gives one; it draws no pixel in the reference either). A precomputed
 * covariance is not checked for being positive semi-definite: one that is not draws what the
 * reference draws for it (an indefinite 2D covariance is evaluated on all its tiles' pixels).
 * Fails (nothing written to the outputs) on a bad camera (see e3g_camera_validate), a NULL
 * required pointer, or a non-finite position / scale / rotation / cov3 / opacity / colour, a
 * negative scale or a zero quaternion (scale and rotation only without cov3), naming the
 * Gaussian index and field. Keeps in ws what e3g_splat_backward needs. */
int e3g_splat_forward(e3g_splat_ws *ws, const e3g_camera *cam, const e3g_gaussians *g,
                      const float bg[3], float *rgb, float *alpha, float *depth, e3g_err *err);

/* Gradients of a loss L, given dL/d(rgb) (H x W x 3, required) and dL/d(alpha) (H x W, or NULL
 * for zero), with respect to the Gaussian parameters, caller-allocated, overwritten (not added):
 *   pos n x 3, scale n x 3 (linear scale), opacity n, rgb n x 3,
 *   rot n x 4 (w x y z): the exact derivative through the normalisation q / |q| the renderer
 *     applies (so it is orthogonal to q); the reference differentiates its un-normalised matrix
 *     and leaves the normalisation to PyTorch, which amounts to the same;
 *   mean2d n x 2 (optional, may be NULL): dL/d(u, v) of the projected centre, in pixels;
 *   cov3 n x 6 (xx xy xz yy yz zz): with precomputed covariances (g->cov3 set), dL/d of each
 *     stored entry: for an off-diagonal one, as it stands for both Sigma_ij and Sigma_ji,
 *     dL/dSigma_ij + dL/dSigma_ji. Required then, and scale and rot may be NULL (zeroed where
 *     given: Sigma does not depend on them); without g->cov3 it is ignored (may be NULL).
 * As the reference: replayed back to front per pixel; the alpha = min(0.99, o G) clamp passes
 * the gradient through as if unclamped; where the 1.3 tan(fov) clamp of x/z (y/z) was active the
 * covariance's dependence on camera x (y) is dropped, and its z term uses the clamped value. The
 * background (dL/dT bg) and the alpha output are folded in. Depth is not differentiated.
 * pos, opacity and rgb are required, and scale and rot (without g->cov3) or cov3 (with it).
 * Must follow e3g_splat_forward on the same ws with the same cam, g (unchanged) and bg; fails
 * otherwise (checked by count, camera, background and whether g->cov3 is set). Gaussians the
 * forward skipped get zeros.
 * Deterministic: every (tile, Gaussian) pair has its own gradient slot, summed per Gaussian in
 * key order, so the bits do not depend on the thread count. */
typedef struct e3g_splat_grads {
    float *pos, *scale, *rot, *opacity, *rgb;
    float *mean2d;
    float *cov3; /* with g->cov3 only; last, so positional initialisers keep their meaning */
} e3g_splat_grads;

int e3g_splat_backward(e3g_splat_ws *ws, const e3g_camera *cam, const e3g_gaussians *g,
                       const float bg[3], const float *dL_drgb, const float *dL_dalpha,
                       e3g_splat_grads *out, e3g_err *err);

/* Where the last calls spent their time (seconds) and how much work they did: for benchmarks and
 * progress logs. Filled by every forward / backward call on ws. */
typedef struct e3g_splat_stats {
    /* forward: projection, offsets (prefix of tiles touched), depth sort (with the gather of the
     * records into depth order), binning into tile lists, blending */
    double t_preprocess, t_keys, t_sort, t_ranges, t_raster;
    double t_bwd_raster;   /* backward: per-tile replay into per-(tile, Gaussian) slots */
    double t_bwd_chain;    /* backward: per-Gaussian slot sums and chain rule to parameters */
    int64_t n_visible;     /* Gaussians that survived culling */
    int64_t n_keys;        /* (tile, Gaussian) pairs */
} e3g_splat_stats;

void e3g_splat_get_stats(const e3g_splat_ws *ws, e3g_splat_stats *st);

#endif

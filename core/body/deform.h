/* deform.h — the part-aware deformation of decoded Gaussians (E3Gen's deformation module), shared
 * by train (fitting, sampling) and export (posing avatars): forward and backward.
 *
 * Per Gaussian g (one per anchor = dense triangle), with canonical centre x_c = mu0 + offset
 * (mu0 the anchor position, offset decoded) and decoded axis-angle r (3):
 *   w     = trilinear skinning-volume weights at x_c (skin_volume.h; border padding) for body
 *           Gaussians; the triangle's weights (dense anchor_weights) for face and hand Gaussians
 *   Tinv  = sum_j w_j A0_j^-1            (A0: the joint transforms of the canonical pose)
 *   x_s   = Tinv x_c + c_g,  c_g = S_g + P_g - P0_g   (per-triangle means of the shape/expression
 *           offsets S, pose correctives P of the target pose, P0 of the canonical pose)
 *   T     = sum_j w_j A_j                (A: the target pose's joint transforms, transl included)
 *   x_d   = T x_s                        (the posed centre)
 *   M     = T Tinv (3x3 part, not re-orthonormalised)
 *   R     = M R0 Rodrigues(r)            R0 = the anchor frame as columns (tangent, bitangent,
 *                                         normal), right-handed (the reference's is a reflection);
 *                                         Rodrigues exact, by series below |r| = 0.05 (smooth at
 *                                         r = 0; no 1e-8 on the angle as smplx's)
 * and, once the base scales of the posed centres are known (scales.h, e3g_posed_scales),
 *   s     = (rho + 1) * base,  Sigma = R diag(s^2) R^T   (e3g_deform_cov)
 * as the reference code (olivia23333/E3Gen, smplx_deformer.py) computes it. Arithmetic in double,
 * results float32. Parallel over Gaussians with fixed chunks: bit-identical for any thread count.
 * Gradients flow to x_c (including through the volume weights of body Gaussians) and to r; the
 * pose is a constant (no gradient to SMPL-X parameters). */
#ifndef E3G_DEFORM_H
#define E3G_DEFORM_H

#include "body.h"
#include "dense.h"
#include "e3g.h"
#include "skin_volume.h"

#include <stdint.h>

typedef struct e3g_deformer e3g_deformer;

/* The canonical side, built once per template. body: the model (J_regressor, shapedirs for the
 * joints of each subject's shape); dense: the anchors (position, frame, part, weights, shapedirs,
 * posedirs); vol: the skinning volume; canonical: the canonical pose (NULL = the zero pose with
 * flat hands, betas 0, transl 0: A0 = identity, P0 = 0; the reference's canonical pose has posed
 * hands and transl (0, 0.35, 0), so callers pass theirs). The deformer keeps pointers to body,
 * dense and vol: they must outlive it. Errors: a dense template whose K split does not fit the
 * body, inconsistent counts, a non-finite canonical pose. */
e3g_deformer *e3g_deformer_new(const e3g_body *body, const e3g_dense *dense,
                               const e3g_skin_volume *vol, const e3g_pose_params *canonical,
                               e3g_err *err);
void e3g_deformer_free(e3g_deformer *d);
int64_t e3g_deformer_count(const e3g_deformer *d);   /* Gaussians = dense triangles */

/* One target pose, prepared per subject and pose (cheap: one LBS of the joints, the per-triangle
 * offsets c_g). Betas and expression beyond what the dense template keeps are ignored. */
typedef struct e3g_deform_pose {
    int64_t n;
    double A[E3G_NJOINTS * 12];   /* target joint transforms, 3x4 row-major, transl included */
    double *offset;               /* n x 3: c_g = S_g + P_g - P0_g */
} e3g_deform_pose;

int e3g_deform_pose_prepare(const e3g_deformer *d, const e3g_pose_params *p,
                            e3g_deform_pose *out, e3g_err *err);
void e3g_deform_pose_release(e3g_deform_pose *p);   /* frees offset; the struct may be reused */

/* xc, r: n x 3. Writes xd (n x 3) and R (n x 9, row-major). Fails (nothing written) on a
 * non-finite input, naming the Gaussian and the field. */
int e3g_deform_forward(const e3g_deformer *d, const e3g_deform_pose *p, const float *xc,
                       const float *r, float *xd, float *R, e3g_err *err);
/* From dL/dxd (n x 3) and dL/dR (n x 9) (either may be NULL for zero) the gradients dL/dxc and
 * dL/dr (n x 3 each, overwritten). Same inputs as the forward (recomputed, nothing cached). */
int e3g_deform_backward(const e3g_deformer *d, const e3g_deform_pose *p, const float *xc,
                        const float *r, const float *dxd, const float *dR, float *dxc, float *dr,
                        e3g_err *err);

/* Sigma = R diag(s^2) R^T for n Gaussians: R n x 9 row-major, s n x 3 -> cov n x 6 stored as
 * (xx, xy, xz, yy, yz, zz), the layout of e3g_gaussians.cov3. */
void e3g_deform_cov(int64_t n, const float *R, const float *s, float *cov);
/* Its backward: dcov n x 6 holds dL/d of each STORED entry (an off-diagonal entry stands for both
 * Sigma_ij and Sigma_ji, as in the rasterizer's gradient). dR (n x 9) and ds (n x 3) are
 * overwritten; either may be NULL. */
void e3g_deform_cov_backward(int64_t n, const float *R, const float *s, const float *dcov,
                             float *dR, float *ds);

#endif

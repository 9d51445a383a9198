/* pose.h — an avatar file posed into Gaussians that writers and the rasterizer take, exactly as
 * train poses it (train/avatar_model.c e3g_am_pose), with no neural network: the part-aware
 * deformation of deform.h on the file's canonical attributes, the base scales of the posed
 * centres (scales.h), s = (rho + 1) * base, Sigma = R diag(s^2) R^T (e3g_deform_cov).
 *
 * R = M R0 Rod(r) is not orthonormal (M is a blend of joint transforms), so the Gaussians' own
 * rotation and scale are not R's: they come from the symmetric eigendecomposition of Sigma,
 * Sigma = V diag(l) V^T with V a rotation (det +1) and scale = sqrt(l), so that formats holding
 * only a quaternion and three scales (PLY, glTF, SPZ) carry train's covariance up to float
 * rounding. The posed set keeps Sigma itself in cov3, which the rasterizer then draws as train
 * does. Not here: reading poses or motions (body_params.c, motion.h), writing files. */
#ifndef E3G_EXPORT_POSE_H
#define E3G_EXPORT_POSE_H

#include "avatar.h"
#include "body.h"
#include "deform.h"
#include "dense.h"
#include "e3g.h"
#include "skin_volume.h"
#include "gaussians.h"

/* The posed avatar: pos, scale, rot (unit w x y z, w >= 0), opacity, rgb and cov3 (train's
 * covariance) for every Gaussian. d: a deformer on the template the avatar was decoded on,
 * with the canonical pose train uses (NULL in e3g_deformer_new); a's count must be d's.
 * *out is a fresh set (e3g_gaussians_free), NULL on failure (a non-finite pose or result,
 * naming the Gaussian). Bit-identical for any thread count. */
int e3g_pose_avatar(const e3g_deformer *d, const e3g_avatar *a, const e3g_pose_params *p,
                    e3g_gaussians **out, e3g_err *err);

/* The same with a pose already prepared (e3g_deform_pose_prepare on d): for many avatars in one
 * pose. */
int e3g_pose_avatar_prepared(const e3g_deformer *d, const e3g_avatar *a,
                             const e3g_deform_pose *dp, e3g_gaussians **out, e3g_err *err);

/* The skinning weights deform.h blends for each Gaussian of an avatar (a->n x 55, float): the
 * skinning volume at the canonical centre for body Gaussians, the triangle's weights for face
 * and hand Gaussians. For skinned exports (runtimes that animate the canonical Gaussians). */
void e3g_pose_skin_weights(const e3g_dense *dense, const e3g_skin_volume *vol,
                           const e3g_avatar *a, float *w);

/* Sigma (xx, xy, xz, yy, yz, zz) = V diag(l) V^T by cyclic Jacobi in double: l descending,
 * V's columns the eigenvectors, V a rotation (det +1). Negative eigenvalues of rounding are
 * returned as they are (the caller clamps). */
void e3g_sym3_eigen(const double cov[6], double l[3], double V[9]);

/* The unit quaternion (w >= 0) and linear scales (sqrt of the eigenvalues, negatives clamped
 * to 0) of one covariance: R(q) diag(scale^2) R(q)^T = cov up to rounding. */
void e3g_cov_to_scale_rot(const float cov[6], float scale[3], float q[4]);

#endif

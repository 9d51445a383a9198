/* deform_internal.h — the per-Gaussian kernels of deform.c in double precision, for the unit tests
 * (finite differences need more than float32 outputs) and the exact Rodrigues map they share. Not
 * for programs: they go through deform.h. */
#ifndef E3G_DEFORM_INTERNAL_H
#define E3G_DEFORM_INTERNAL_H

#include "deform.h"

/* Rodrigues(r) row-major, exact: I + a K + b K^2 with K = [r]x, a = sin t / t, b = (1 - cos t) / t^2
 * (t = |r|), both by their Taylor series below |r| = 0.05 (so r = 0 is smooth, with no epsilon as
 * smplx's batch_rodrigues adds). dQ (9 x 3, may be NULL): dQ[e * 3 + m] = d Q[e] / d r[m]. */
void e3g_deform_rodrigues(const double r[3], double Q[9], double *dQ);

/* Gaussian g of the forward (xd, R row-major) and of the backward (gxc, gr from gxd, gR), exactly
 * the arithmetic of e3g_deform_forward / e3g_deform_backward before their float rounding. */
void e3g_deform_one(const e3g_deformer *d, const e3g_deform_pose *p, int64_t g,
                    const double xc[3], const double r[3], double xd[3], double R[9]);
void e3g_deform_one_backward(const e3g_deformer *d, const e3g_deform_pose *p, int64_t g,
                             const double xc[3], const double r[3], const double gxd[3],
                             const double gR[9], double gxc[3], double gr[3]);

/* The canonical joint transforms' inverses (55 x 12, 3x4 row-major). */
const double *e3g_deformer_canonical_inverse(const e3g_deformer *d);

#endif

/* synth_rig.h — rigging of the synthetic body: skinning weights (synth_skin.c), the joint
 * regressor (synth_regressor.c) and the hand pose basis (synth_hands.c).
 * Internal to subdiv/synth_*.c. */
#ifndef E3G_SYNTH_RIG_H
#define E3G_SYNTH_RIG_H

#include "synth_parts.h"

/* weights: nv x 55, rows non-negative and summing to 1. */
void e3g_synth_skin(const e3g_smesh *m, const e3g_synth_skel *sk, const e3g_synth_face *face,
                    double *weights);

/* reg: 55 x nv dense, rows non-negative, summing to 1, and reg . v = the skeleton's joints.
 * Fails (naming the joint) only if no vertex set around a joint can reproduce it. */
int e3g_synth_regressor(const e3g_smesh *m, const e3g_synth_skel *sk, double *reg, e3g_err *err);

/* Hand pose basis (rows are components, orthonormal) and mean pose, SMPL-X layout: 15 joints
 * (index, middle, pinky, ring, thumb; 3 each) x axis-angle. Right = mirror of left. */
void e3g_synth_hands(const e3g_synth_skel *sk, double comp_l[45 * 45], double comp_r[45 * 45],
                     double mean_l[45], double mean_r[45]);

#endif

/* synth_skeleton.h — the synthetic body's skeleton: the 55 SMPL-X joints in a T-pose from
 * Drillis & Contini's segment fractions of stature, plus the landmarks (bone ends, head centre,
 * floor) that the geometry, the skinning and the shape components are built around.
 * Axes as SMPL-X: metres, y up, +z forward, the body's left is +x; the pelvis joint is at the
 * origin, so the soles are at y = floor_y (about -0.99 m for 1.70 m). */
#ifndef E3G_SYNTH_SKELETON_H
#define E3G_SYNTH_SKELETON_H

#include "body.h"

typedef struct e3g_synth_skel {
    double H;                   /* stature, metres */
    double s;                   /* H / 1.70: every absolute size below is scaled by it */
    double J[E3G_NJOINTS][3];   /* joint positions */
    double tip[E3G_NJOINTS][3]; /* far end of the bone each joint drives (child, or a leaf end:
                                   finger tips, toe tips, head top, chin, eye front) */
    double floor_y;             /* soles */
    double head_c[3];           /* centre of the head shell (all head features are relative) */
    double hand_len;            /* wrist to middle finger tip */
} e3g_synth_skel;

/* Left eyeball centre relative to head_c, metres for a 1.70 m body (the head shell sets its
 * eyeballs here, the skeleton its eye joints). */
#define E3G_SYNTH_EYE_X 0.032
#define E3G_SYNTH_EYE_Y 0.011
#define E3G_SYNTH_EYE_Z 0.077

/* Fills the skeleton for stature H (metres, > 0). */
void e3g_synth_skeleton(double H, e3g_synth_skel *sk);

/* y of a fraction f of stature (floor = 0) in body coordinates (pelvis at the origin). */
double e3g_synth_skel_y(const e3g_synth_skel *sk, double f);

/* Joint indices used by name in the synthetic body code. */
enum {
    E3G_J_PELVIS = 0, E3G_J_LHIP = 1, E3G_J_RHIP = 2, E3G_J_SPINE1 = 3, E3G_J_LKNEE = 4,
    E3G_J_RKNEE = 5, E3G_J_SPINE2 = 6, E3G_J_LANKLE = 7, E3G_J_RANKLE = 8, E3G_J_SPINE3 = 9,
    E3G_J_LFOOT = 10, E3G_J_RFOOT = 11, E3G_J_NECK = 12, E3G_J_LCOLLAR = 13, E3G_J_RCOLLAR = 14,
    E3G_J_HEAD = 15, E3G_J_LSHOULDER = 16, E3G_J_RSHOULDER = 17, E3G_J_LELBOW = 18,
    E3G_J_RELBOW = 19, E3G_J_LWRIST = 20, E3G_J_RWRIST = 21, E3G_J_JAW = 22, E3G_J_LEYE = 23,
    E3G_J_REYE = 24, E3G_J_LHAND0 = 25, E3G_J_RHAND0 = 40
};
/* Finger order within a hand, as SMPL-X: index, middle, pinky, ring, thumb (3 joints each). */
enum { E3G_FINGER_INDEX = 0, E3G_FINGER_MIDDLE, E3G_FINGER_PINKY, E3G_FINGER_RING,
       E3G_FINGER_THUMB, E3G_NFINGERS };

/* Joint of finger f (0..4), segment k (0..2), on side (0 left, 1 right). */
static inline int e3g_synth_finger_joint(int side, int f, int k)
{
    return (side ? E3G_J_RHAND0 : E3G_J_LHAND0) + 3 * f + k;
}

#endif

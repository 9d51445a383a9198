/* synth_skeleton.c — joint layout of the synthetic body: the 55 SMPL-X joints in a T-pose (arms
 * along +-x, palms down, thumbs forward), heights from Drillis & Contini's fractions of stature
 * (Winter, Biomechanics and Motor Control of Human Movement, fig. 4.1), left side built and
 * mirrored to the right. The pelvis joint is put at the origin, like SMPL-X's rest pose. */
#include "synth_skeleton.h"

#include <math.h>
#include <string.h>

static void set3(double *d, double x, double y, double z)
{
    d[0] = x;
    d[1] = y;
    d[2] = z;
}

/* Fingers of the left hand, in fractions of the hand length L (wrist to middle tip): knuckle
 * position (along the arm, across the palm), fan angle (degrees, toward +z) and the lengths of
 * the three phalanges (the third runs from joint 3 to the tip). Order as SMPL-X. */
static const struct {
    double along, across, fan, len[3];
} k_fingers[4] = {
    {0.43, 0.125, 3.0, {0.22, 0.135, 0.115}},   /* index */
    {0.45, 0.035, 0.0, {0.25, 0.165, 0.135}},   /* middle */
    {0.39, -0.140, -7.0, {0.18, 0.115, 0.11}},  /* pinky */
    {0.43, -0.055, -3.0, {0.23, 0.155, 0.125}}, /* ring */
};

static void lay_hand_left(e3g_synth_skel *sk)
{
    const double *w = sk->J[E3G_J_LWRIST];
    double L = sk->hand_len;
    for (int f = 0; f < 4; f++) {
        double a = k_fingers[f].fan * M_PI / 180.0;
        double d[3] = {cos(a), 0.0, sin(a)};
        double p[3] = {w[0] + k_fingers[f].along * L, w[1] - 0.012 * L,
                       w[2] + k_fingers[f].across * L};
        for (int k = 0; k < 3; k++) {
            int j = e3g_synth_finger_joint(0, f, k);
            memcpy(sk->J[j], p, sizeof p);
            for (int c = 0; c < 3; c++)
                p[c] += d[c] * k_fingers[f].len[k] * L;
            memcpy(sk->tip[j], p, sizeof p);
        }
    }
    /* Thumb: carpometacarpal joint near the wrist, pointing forward and out, slightly down,
     * turning toward the fingers' direction at each joint. */
    static const double dirs[3][3] = {
        {0.70, -0.30, 0.65}, {0.80, -0.20, 0.56}, {0.85, -0.12, 0.50}};
    static const double lens[3] = {0.20, 0.16, 0.145};
    double p[3] = {w[0] + 0.10 * L, w[1] - 0.05 * L, w[2] + 0.10 * L};
    for (int k = 0; k < 3; k++) {
        int j = e3g_synth_finger_joint(0, E3G_FINGER_THUMB, k);
        const double *d = dirs[k];
        double n = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        memcpy(sk->J[j], p, sizeof p);
        for (int c = 0; c < 3; c++)
            p[c] += dirs[k][c] / n * lens[k] * L;
        memcpy(sk->tip[j], p, sizeof p);
    }
}

/* Left-side and midline joints with the floor at y = 0. */
static void lay_body(e3g_synth_skel *sk)
{
    double H = sk->H, s = sk->s;
    double sx = 0.100 * H;      /* shoulder joint: inside the 0.259 H skin breadth (deltoid) */
    double sy = 0.818 * H, sz = -0.008 * s;
    set3(sk->J[E3G_J_PELVIS], 0.0, 0.582 * H, 0.0);
    set3(sk->J[E3G_J_LHIP], 0.048 * H, 0.530 * H, 0.0);
    set3(sk->J[E3G_J_LKNEE], 0.046 * H, 0.285 * H, 0.006 * s);
    set3(sk->J[E3G_J_LANKLE], 0.046 * H, 0.039 * H, -0.020 * s);
    set3(sk->J[E3G_J_LFOOT], 0.051 * H, 0.012 * H, 0.100 * s);
    set3(sk->J[E3G_J_SPINE1], 0.0, 0.645 * H, -0.008 * s);
    set3(sk->J[E3G_J_SPINE2], 0.0, 0.705 * H, -0.010 * s);
    set3(sk->J[E3G_J_SPINE3], 0.0, 0.745 * H, -0.008 * s);
    set3(sk->J[E3G_J_NECK], 0.0, 0.838 * H, -0.012 * s);
    set3(sk->J[E3G_J_LCOLLAR], 0.042 * H, 0.806 * H, -0.010 * s);
    set3(sk->J[E3G_J_LSHOULDER], sx, sy, sz);
    set3(sk->J[E3G_J_LELBOW], sx + 0.186 * H, sy, sz);
    set3(sk->J[E3G_J_LWRIST], sx + 0.332 * H, sy, sz);
    /* Head: everything relative to the head centre, 12 cm under the crown. */
    set3(sk->head_c, 0.0, H - 0.120 * s, 0.012 * s);
    const double *c = sk->head_c;
    set3(sk->J[E3G_J_HEAD], 0.0, c[1] - 0.058 * s, c[2] - 0.012 * s);
    set3(sk->J[E3G_J_JAW], 0.0, c[1] - 0.046 * s, c[2] + 0.020 * s);
    set3(sk->J[E3G_J_LEYE], E3G_SYNTH_EYE_X * s, c[1] + E3G_SYNTH_EYE_Y * s,
         c[2] + E3G_SYNTH_EYE_Z * s);
    sk->hand_len = 0.108 * H;
    lay_hand_left(sk);
}

/* Leaf-bone ends and the joint -> child ends of the main chain (fingers done in lay_hand). */
static void lay_tips(e3g_synth_skel *sk)
{
    static const int child[][2] = {
        {E3G_J_PELVIS, E3G_J_SPINE1}, {E3G_J_LHIP, E3G_J_LKNEE}, {E3G_J_LKNEE, E3G_J_LANKLE},
        {E3G_J_LANKLE, E3G_J_LFOOT}, {E3G_J_SPINE1, E3G_J_SPINE2}, {E3G_J_SPINE2, E3G_J_SPINE3},
        {E3G_J_SPINE3, E3G_J_NECK}, {E3G_J_NECK, E3G_J_HEAD}, {E3G_J_LCOLLAR, E3G_J_LSHOULDER},
        {E3G_J_LSHOULDER, E3G_J_LELBOW}, {E3G_J_LELBOW, E3G_J_LWRIST},
        {E3G_J_LWRIST, E3G_J_LHAND0 + 3 * E3G_FINGER_MIDDLE},
    };
    for (size_t i = 0; i < E3G_ARRAY_LEN(child); i++)
        memcpy(sk->tip[child[i][0]], sk->J[child[i][1]], 3 * sizeof(double));
    const double *c = sk->head_c;
    double s = sk->s;
    const double *a = sk->J[E3G_J_LANKLE];
    set3(sk->tip[E3G_J_LFOOT], a[0] + 0.006 * s, sk->J[E3G_J_LFOOT][1], a[2] + 0.205 * s);
    set3(sk->tip[E3G_J_HEAD], 0.0, c[1] + 0.120 * s, c[2]);
    set3(sk->tip[E3G_J_JAW], 0.0, c[1] - 0.100 * s, c[2] + 0.075 * s);
    const double *e = sk->J[E3G_J_LEYE];
    set3(sk->tip[E3G_J_LEYE], e[0], e[1], e[2] + 0.013 * s);
}

/* Right side = mirror of the left across x = 0. */
static void mirror_right(e3g_synth_skel *sk)
{
    static const int pairs[][2] = {
        {E3G_J_LHIP, E3G_J_RHIP}, {E3G_J_LKNEE, E3G_J_RKNEE}, {E3G_J_LANKLE, E3G_J_RANKLE},
        {E3G_J_LFOOT, E3G_J_RFOOT}, {E3G_J_LCOLLAR, E3G_J_RCOLLAR},
        {E3G_J_LSHOULDER, E3G_J_RSHOULDER}, {E3G_J_LELBOW, E3G_J_RELBOW},
        {E3G_J_LWRIST, E3G_J_RWRIST}, {E3G_J_LEYE, E3G_J_REYE},
    };
    for (size_t i = 0; i < E3G_ARRAY_LEN(pairs) + 15; i++) {
        int l, r;
        if (i < E3G_ARRAY_LEN(pairs)) {
            l = pairs[i][0];
            r = pairs[i][1];
        } else {
            l = E3G_J_LHAND0 + (int)(i - E3G_ARRAY_LEN(pairs));
            r = l + 15;
        }
        set3(sk->J[r], -sk->J[l][0], sk->J[l][1], sk->J[l][2]);
        set3(sk->tip[r], -sk->tip[l][0], sk->tip[l][1], sk->tip[l][2]);
    }
}

void e3g_synth_skeleton(double H, e3g_synth_skel *sk)
{
    memset(sk, 0, sizeof *sk);
    sk->H = H;
    sk->s = H / 1.70;
    lay_body(sk);
    lay_tips(sk);
    mirror_right(sk);
    double dy = sk->J[E3G_J_PELVIS][1];
    for (int j = 0; j < E3G_NJOINTS; j++) {
        sk->J[j][1] -= dy;
        sk->tip[j][1] -= dy;
    }
    sk->head_c[1] -= dy;
    sk->floor_y = -dy;
}

double e3g_synth_skel_y(const e3g_synth_skel *sk, double f)
{
    return sk->floor_y + f * sk->H;
}

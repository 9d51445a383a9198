/* synth_parts.c — torso, neck, arms, legs, feet, palms and fingers of the synthetic body as swept
 * tubes around the skeleton's bones. Each is a separate closed shell that starts inside its
 * neighbour, so joins overlap instead of leaving gaps. Cross-section keys are anthropometric
 * radii in metres for a 1.70 m body, scaled with stature; the right side mirrors the left. */
#include "synth_parts.h"

#include "synth_tube.h"

#include <math.h>
#include <string.h>

/* Texture density of the hand charts relative to the body's (hands are small but seen). */
#define HAND_UV_SCALE 1.3

static void set3(double *d, const double *a, double dx, double dy, double dz)
{
    d[0] = a[0] + dx;
    d[1] = a[1] + dy;
    d[2] = a[2] + dz;
}

static void tube_init(e3g_tube *t, const e3g_synth_skel *sk, const e3g_tube_key *keys, int nkeys)
{
    memset(t, 0, sizeof *t);
    t->keys = keys;
    t->nkeys = nkeys;
    t->scale = sk->s;
    t->user = sk;
}

static void add(e3g_smesh *m, e3g_shell_kind kind, int side, int finger, double uv_scale,
                const e3g_tube *t)
{
    e3g_smesh_add_shell(m, kind, side, finger, e3g_tube_rings(t), t->nu, uv_scale,
                        e3g_tube_eval, t);
}

/* ---- torso: along +y from the crotch to the base of the neck; N = back, B = right (-x). ---- */

#define TORSO_F0 0.470 /* crotch, fraction of stature */
#define TORSO_F1 0.820 /* top of the cylindrical part */

/* s = (fraction - 0.47) * 1.70; radii back, front, right, left. */
static const e3g_tube_key k_torso[] = {
    {0.000, 0.085, 0.075, 0.120, 0.120, 0, 0, 2.3},
    {0.051, 0.112, 0.090, 0.150, 0.150, 0, 0, 2.5},
    {0.102, 0.118, 0.095, 0.162, 0.162, 0, 0, 2.5},
    {0.170, 0.104, 0.094, 0.155, 0.155, 0, 0, 2.4},
    {0.238, 0.092, 0.094, 0.138, 0.138, 0, 0, 2.3},
    {0.306, 0.088, 0.096, 0.135, 0.135, 0, 0, 2.3},
    {0.374, 0.092, 0.100, 0.145, 0.145, 0, 0, 2.4},
    {0.442, 0.098, 0.104, 0.152, 0.152, 0, 0, 2.5},
    {0.510, 0.100, 0.100, 0.156, 0.156, 0, 0, 2.6},
    {0.561, 0.094, 0.090, 0.155, 0.155, 0, 0, 2.6},
    {0.595, 0.085, 0.072, 0.145, 0.145, 0, 0, 2.5},
};

/* Shoulder slope: the top cap is low at the front (the sternal notch), higher and nearly
 * conical at the sides (trapezius), rounder at the back (7th vertebra). theta = 0 is the back. */
static void torso_cap(const e3g_tube *t, int end, double theta, double *len, double *q)
{
    double S = t->scale;
    if (end == 0) {
        *len = 0.045 * S;
        return;
    }
    double back = 0.5 * (1.0 + cos(theta)), side = sin(theta) * sin(theta);
    *len = (0.022 + 0.016 * back + 0.040 * side) * S;
    *q = 1.9 - 0.55 * side;
}

static double torso_bump(const e3g_tube *t, double s, const double p[3], const double d[3])
{
    (void)s;
    const e3g_synth_skel *sk = t->user;
    double S = sk->s, ax = fabs(p[0]);
    double front = d[2] > 0 ? d[2] * d[2] : 0.0, back = d[2] < 0 ? d[2] * d[2] : 0.0;
    double y = p[1];
    double pecs = 0.012 * e3g_gauss(ax - 0.062 * S, 0.045 * S) *
                  e3g_gauss(y - e3g_synth_skel_y(sk, 0.728), 0.040 * S) * front;
    double belly = 0.006 * e3g_gauss(p[0], 0.07 * S) *
                   e3g_gauss(y - e3g_synth_skel_y(sk, 0.600), 0.05 * S) * front;
    double glutes = 0.018 * e3g_gauss(ax - 0.060 * S, 0.055 * S) *
                    e3g_gauss(y - e3g_synth_skel_y(sk, 0.515), 0.055 * S) * back;
    double blades = 0.006 * e3g_gauss(ax - 0.075 * S, 0.04 * S) *
                    e3g_gauss(y - e3g_synth_skel_y(sk, 0.770), 0.04 * S) * back;
    double spine = -0.006 * e3g_gauss(p[0], 0.012 * S) * back * back *
                   e3g_smoothstep(e3g_synth_skel_y(sk, 0.56), e3g_synth_skel_y(sk, 0.62), y);
    return pecs + belly + glutes + blades + spine;
}

static void add_torso(e3g_smesh *m, const e3g_synth_skel *sk)
{
    e3g_tube t;
    tube_init(&t, sk, k_torso, (int)E3G_ARRAY_LEN(k_torso));
    double o[3] = {0, 0, 0};
    set3(t.P[0], o, 0, e3g_synth_skel_y(sk, TORSO_F0), 0);
    set3(t.P[1], o, 0, e3g_synth_skel_y(sk, TORSO_F1), 0);
    t.np = 2;
    t.ref[2] = -1.0;
    t.s0 = 0.0;
    t.s1 = (TORSO_F1 - TORSO_F0) * sk->H;
    t.cap_fn = torso_cap;
    t.bump = torso_bump;
    t.nc0 = 4, t.nc1 = 5, t.nb = 30, t.nu = 40;
    add(m, E3G_SHELL_TORSO, 0, -1, 1.0, &t);
}

/* ---- neck: from inside the torso up into the head, leaning slightly forward. ---- */

static const e3g_tube_key k_neck[] = {
    {0.000, 0.066, 0.064, 0.074, 0.074, 0, 0, 2.2},
    {0.040, 0.060, 0.056, 0.062, 0.062, 0, 0, 2.1},
    {0.080, 0.058, 0.054, 0.058, 0.058, 0, 0, 2.0},
    {0.130, 0.056, 0.052, 0.056, 0.056, 0, 0, 2.0},
    {0.180, 0.056, 0.052, 0.056, 0.056, 0, 0, 2.0},
};

static void add_neck(e3g_smesh *m, const e3g_synth_skel *sk)
{
    e3g_tube t;
    tube_init(&t, sk, k_neck, (int)E3G_ARRAY_LEN(k_neck));
    double o[3] = {0, 0, 0};
    set3(t.P[0], o, 0, e3g_synth_skel_y(sk, 0.800), -0.018 * sk->s);
    set3(t.P[1], o, 0, e3g_synth_skel_y(sk, 0.905), 0.0);
    t.np = 2;
    t.ref[2] = -1.0;
    double dy = t.P[1][1] - t.P[0][1], dz = t.P[1][2] - t.P[0][2];
    t.s0 = 0.0;
    t.s1 = sqrt(dy * dy + dz * dz);
    t.cap0 = t.cap1 = 0.02 * sk->s;
    t.nc0 = 2, t.nc1 = 2, t.nb = 8, t.nu = 20;
    add(m, E3G_SHELL_NECK, 0, -1, 1.0, &t);
}

/* ---- arms: shoulder to past the wrist along +x; N = down, B = back. s = d + 0.085, d from the
 * shoulder joint (elbow at 0.316, wrist at 0.564). Palms face down, so the wrist is wide in z. */

static const e3g_tube_key k_arm[] = {
    {0.000, 0.045, 0.045, 0.045, 0.045, 0, 0, 2.0},
    {0.055, 0.046, 0.054, 0.052, 0.052, -0.003, 0, 2.0},
    {0.085, 0.044, 0.058, 0.054, 0.055, -0.004, 0, 2.0},
    {0.145, 0.044, 0.050, 0.048, 0.049, -0.002, 0, 2.0},
    {0.215, 0.042, 0.044, 0.044, 0.045, 0, 0, 2.0},
    {0.305, 0.038, 0.040, 0.040, 0.041, 0, 0, 2.0},
    {0.401, 0.034, 0.036, 0.040, 0.038, 0, 0, 2.0},
    {0.455, 0.036, 0.040, 0.041, 0.042, 0, 0, 2.0},
    {0.535, 0.031, 0.034, 0.035, 0.036, 0, 0, 2.1},
    {0.620, 0.022, 0.024, 0.030, 0.031, 0, 0, 2.2},
    {0.647, 0.020, 0.021, 0.029, 0.030, 0, 0, 2.2},
    {0.670, 0.020, 0.021, 0.029, 0.030, 0, 0, 2.2},
};

static void add_arm(e3g_smesh *m, const e3g_synth_skel *sk, int side)
{
    e3g_tube t;
    tube_init(&t, sk, k_arm, (int)E3G_ARRAY_LEN(k_arm));
    set3(t.P[0], sk->J[E3G_J_LSHOULDER], -0.085 * sk->s, 0, 0);
    set3(t.P[1], sk->J[E3G_J_LSHOULDER], 0, 0, 0);
    set3(t.P[2], sk->J[E3G_J_LELBOW], 0, 0, 0);
    set3(t.P[3], sk->J[E3G_J_LWRIST], 0.021 * sk->s, 0, 0);
    t.np = 4;
    t.ref[1] = -1.0;
    t.s0 = 0.0;
    t.s1 = 0.670 * sk->s;
    t.cap0 = 0.040 * sk->s;
    t.cap1 = 0.020 * sk->s;
    t.nc0 = 3, t.nc1 = 2, t.nb = 32, t.nu = 20;
    t.mirror = side;
    add(m, E3G_SHELL_ARM, side, -1, 1.0, &t);
}

/* ---- legs: from inside the pelvis to below the ankle along -y; N = inner (-x), B = back.
 * s = d + 0.04, d below the hip joint (knee at 0.4165, ankle at 0.835). */

static const e3g_tube_key k_leg[] = {
    {0.000, 0.074, 0.078, 0.082, 0.078, 0, 0, 2.0},
    {0.040, 0.080, 0.084, 0.088, 0.084, 0, 0, 2.0},
    {0.120, 0.078, 0.082, 0.086, 0.083, 0, 0, 2.0},
    {0.240, 0.070, 0.075, 0.077, 0.077, 0, 0, 2.0},
    {0.370, 0.059, 0.064, 0.064, 0.066, 0, 0, 2.0},
    {0.4565, 0.054, 0.057, 0.056, 0.060, 0, 0, 2.0},
    {0.520, 0.054, 0.057, 0.064, 0.053, 0, 0, 2.0},
    {0.600, 0.053, 0.055, 0.068, 0.050, 0, 0, 2.0},
    {0.700, 0.044, 0.045, 0.050, 0.042, 0, 0, 2.0},
    {0.800, 0.033, 0.033, 0.036, 0.032, 0, 0, 2.0},
    {0.8725, 0.034, 0.035, 0.035, 0.032, 0, 0, 2.0},
    {0.900, 0.033, 0.034, 0.034, 0.032, 0, 0, 2.0},
};

static double leg_bump(const e3g_tube *t, double s, const double p[3], const double d[3])
{
    (void)p;
    double front = d[2] > 0 ? d[2] * d[2] : 0.0;
    return 0.008 * e3g_gauss(s / t->scale - 0.450, 0.025) * front * front;
}

static void add_leg(e3g_smesh *m, const e3g_synth_skel *sk, int side)
{
    e3g_tube t;
    tube_init(&t, sk, k_leg, (int)E3G_ARRAY_LEN(k_leg));
    set3(t.P[0], sk->J[E3G_J_LHIP], 0, 0.04 * sk->s, 0);
    set3(t.P[1], sk->J[E3G_J_LHIP], 0, 0, 0);
    set3(t.P[2], sk->J[E3G_J_LKNEE], 0, 0, 0);
    set3(t.P[3], sk->J[E3G_J_LANKLE], 0, -0.03 * sk->s, 0);
    t.np = 4;
    t.ref[0] = -1.0;
    t.s0 = 0.0;
    t.s1 = 0.900 * sk->s;
    t.cap0 = 0.050 * sk->s;
    t.cap1 = 0.025 * sk->s;
    t.bump = leg_bump;
    t.nc0 = 3, t.nc1 = 2, t.nb = 38, t.nu = 24;
    t.mirror = side;
    add(m, E3G_SHELL_LEG, side, -1, 1.0, &t);
}

/* ---- feet: heel to toes along +z on the floor; N = down (sole), B = outer (+x). The section
 * centre sits half its height above the floor (offset -h/2 along N), so the sole is flat. */

#define FOOT_KEY(s, h, wo, wi) {s, 0.5 * (h), 0.5 * (h), wo, wi, -0.5 * (h), 0, 3.0}
static const e3g_tube_key k_foot[] = {
    FOOT_KEY(0.000, 0.072, 0.028, 0.027), FOOT_KEY(0.050, 0.085, 0.031, 0.031),
    FOOT_KEY(0.100, 0.070, 0.036, 0.036), FOOT_KEY(0.150, 0.048, 0.043, 0.042),
    FOOT_KEY(0.190, 0.036, 0.046, 0.045), FOOT_KEY(0.225, 0.028, 0.044, 0.040),
    FOOT_KEY(0.240, 0.025, 0.041, 0.035),
};

/* Toes: five small ridges across the front of the foot. */
static double foot_bump(const e3g_tube *t, double s, const double p[3], const double d[3])
{
    const e3g_synth_skel *sk = t->user;
    double up = d[1] > 0 ? d[1] : 0.0;
    double u = (p[0] - sk->J[E3G_J_LANKLE][0]) / sk->s; /* across the foot, outer > 0 */
    double ridge = 0.5 + 0.5 * cos(2.0 * M_PI * (u + 0.040) / 0.019);
    return 0.003 * ridge * up * e3g_smoothstep(0.200, 0.225, s / t->scale);
}

static void add_foot(e3g_smesh *m, const e3g_synth_skel *sk, int side)
{
    e3g_tube t;
    tube_init(&t, sk, k_foot, (int)E3G_ARRAY_LEN(k_foot));
    const double *a = sk->J[E3G_J_LANKLE];
    t.P[0][0] = a[0];
    t.P[0][1] = sk->floor_y;
    t.P[0][2] = a[2] - 0.050 * sk->s;
    t.P[1][0] = sk->tip[E3G_J_LFOOT][0];
    t.P[1][1] = sk->floor_y;
    t.P[1][2] = sk->tip[E3G_J_LFOOT][2];
    t.np = 2;
    t.ref[1] = -1.0;
    t.s0 = 0.0;
    t.s1 = 0.240 * sk->s;
    t.cap0 = 0.028 * sk->s;
    t.cap1 = 0.018 * sk->s;
    t.bump = foot_bump;
    t.nc0 = 3, t.nc1 = 3, t.nb = 14, t.nu = 20;
    t.mirror = side;
    add(m, E3G_SHELL_FOOT, side, -1, 1.0, &t);
}

/* ---- palms: from inside the wrist to the knuckles along +x; N = pinky side (-z), B = back of
 * the hand (+y). */

static const e3g_tube_key k_palm[] = {
    {0.000, 0.030, 0.030, 0.016, 0.016, 0, 0, 2.6},
    {0.040, 0.035, 0.035, 0.016, 0.018, 0, 0, 3.0},
    {0.070, 0.041, 0.041, 0.015, 0.019, 0, 0, 3.0},
    {0.095, 0.044, 0.043, 0.014, 0.016, 0, 0, 3.0},
    {0.112, 0.043, 0.042, 0.012, 0.013, 0, 0, 3.0},
};

static void add_palm(e3g_smesh *m, const e3g_synth_skel *sk, int side)
{
    e3g_tube t;
    tube_init(&t, sk, k_palm, (int)E3G_ARRAY_LEN(k_palm));
    const double *w = sk->J[E3G_J_LWRIST];
    set3(t.P[0], w, -0.020 * sk->s, -0.003 * sk->s, -0.002 * sk->s);
    set3(t.P[1], w, 0.092 * sk->s, -0.003 * sk->s, -0.002 * sk->s);
    t.np = 2;
    t.ref[2] = -1.0;
    t.s0 = 0.0;
    t.s1 = 0.112 * sk->s;
    t.cap0 = 0.015 * sk->s;
    t.cap1 = 0.013 * sk->s;
    t.nc0 = 2, t.nc1 = 3, t.nb = 8, t.nu = 20;
    t.mirror = side;
    add(m, E3G_SHELL_PALM, side, -1, HAND_UV_SCALE, &t);
}

/* ---- fingers: three phalanges from inside the palm to a rounded tip; N = palm side. ---- */

static double dist(const double *a, const double *b)
{
    double d0 = a[0] - b[0], d1 = a[1] - b[1], d2 = a[2] - b[2];
    return sqrt(d0 * d0 + d1 * d1 + d2 * d2);
}

static void finger_key(e3g_tube_key k, double s, double r)
{
    k[E3G_KEY_S] = s;
    k[E3G_KEY_RNP] = 0.88 * r;
    k[E3G_KEY_RNN] = 0.85 * r;
    k[E3G_KEY_RBP] = k[E3G_KEY_RBN] = r;
    k[E3G_KEY_ON] = k[E3G_KEY_OB] = 0.0;
    k[E3G_KEY_P] = 2.0;
}

static void add_finger(e3g_smesh *m, const e3g_synth_skel *sk, int side, int f)
{
    /* Base radius (metres, 1.70 m body) and how far the tube starts inside the palm. */
    static const double base_r[E3G_NFINGERS] = {0.0098, 0.0102, 0.0084, 0.0094, 0.0125};
    static const double taper[6] = {1.0, 1.0, 0.92, 0.90, 0.84, 0.80};
    int j1 = e3g_synth_finger_joint(0, f, 0);
    const double *J1 = sk->J[j1], *J2 = sk->J[j1 + 1], *J3 = sk->J[j1 + 2], *tip = sk->tip[j1 + 2];
    double back = (f == E3G_FINGER_THUMB ? 0.030 : 0.012) * sk->s, dir[3];
    double l1 = dist(J1, J2), l2 = dist(J2, J3), l3 = dist(J3, tip);
    for (int c = 0; c < 3; c++)
        dir[c] = (J2[c] - J1[c]) / l1;
    e3g_tube t;
    e3g_tube_key keys[6];
    double S = sk->s, r = base_r[f], at[6];
    at[0] = 0.0;
    at[1] = back;
    at[2] = back + 0.5 * l1;
    at[3] = back + l1;
    at[4] = back + l1 + 0.5 * l2;
    at[5] = back + l1 + l2;
    for (int k = 0; k < 6; k++)
        finger_key(keys[k], at[k] / S, r * taper[k] * (f == E3G_FINGER_THUMB && k < 2 ? 1.3 : 1.0));
    tube_init(&t, sk, keys, 6);
    set3(t.P[0], J1, -back * dir[0], -back * dir[1], -back * dir[2]);
    set3(t.P[1], J1, 0, 0, 0);
    set3(t.P[2], J2, 0, 0, 0);
    set3(t.P[3], J3, 0, 0, 0);
    set3(t.P[4], tip, 0, 0, 0);
    t.np = 5;
    t.ref[1] = -1.0;
    double rtip = r * taper[5] * S;
    t.s0 = 0.0;
    t.s1 = back + l1 + l2 + l3 - 0.8 * rtip;
    t.cap0 = 0.6 * r * S;
    t.cap1 = 0.8 * rtip;
    t.nc0 = 1, t.nc1 = 3, t.nb = 10, t.nu = 10;
    t.mirror = side;
    add(m, E3G_SHELL_FINGER, side, f, HAND_UV_SCALE, &t);
}

void e3g_synth_add_limbs(e3g_smesh *m, const e3g_synth_skel *sk)
{
    add_torso(m, sk);
    add_neck(m, sk);
    for (int side = 0; side < 2; side++) {
        add_arm(m, sk, side);
        add_leg(m, sk, side);
        add_foot(m, sk, side);
        add_palm(m, sk, side);
        for (int f = 0; f < E3G_NFINGERS; f++)
            add_finger(m, sk, side, f);
    }
}

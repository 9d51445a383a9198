/* synth_tube.h — a swept tube: a centreline polyline, superelliptic cross-sections whose radii
 * vary smoothly (cubic Hermite through keys) along the arc length, rounded caps at both ends
 * and optional bumps (muscles, kneecaps, ...). Evaluated as an e3g_shell_fn.
 * Internal to subdiv/synth_*.c. */
#ifndef E3G_SYNTH_TUBE_H
#define E3G_SYNTH_TUBE_H

#include "e3g_math.h" /* e3g_smoothstep, used by every synth_*.c */

/* One cross-section key: arc length s, radii toward +N, -N, +B, -B, centre offset along N and
 * B, superellipse exponent (2 = ellipse, larger = boxier). Lengths in metres for a 1.70 m body. */
enum { E3G_KEY_S, E3G_KEY_RNP, E3G_KEY_RNN, E3G_KEY_RBP, E3G_KEY_RBN, E3G_KEY_ON, E3G_KEY_OB,
       E3G_KEY_P, E3G_KEY_N };
typedef double e3g_tube_key[E3G_KEY_N];

typedef struct e3g_tube e3g_tube;
/* Extra outward displacement at an (unbumped, left-side) surface point with outward direction. */
typedef double (*e3g_tube_bump_fn)(const e3g_tube *t, double s, const double pos[3],
                                   const double dir[3]);
/* Cap at end (0 start, 1 end) for the column at angle theta: its length, and the exponent q of
 * its superelliptic profile (2 = round, toward 1 = conical). */
typedef void (*e3g_tube_cap_fn)(const e3g_tube *t, int end, double theta, double *len, double *q);

struct e3g_tube {
    const e3g_tube_key *keys;
    int nkeys;
    double P[6][3];      /* centreline points (already scaled, body coordinates) */
    int np;
    double ref[3];       /* N = ref made perpendicular to the tangent; theta = 0 there */
    double s0, s1;       /* the cylindrical part, arc length from P[0] (may be < 0 or > length) */
    double cap0, cap1;   /* cap lengths, round profile (used when cap_fn is NULL) */
    int nc0, nc1, nb;    /* rings in each cap (poles excluded) and in the body */
    int nu;              /* vertices around */
    double scale;        /* multiplies the keys' lengths */
    int mirror;          /* 1: negate x of the output (right side built from the left) */
    e3g_tube_bump_fn bump;
    e3g_tube_cap_fn cap_fn;
    const void *user;    /* for bump / cap functions */
};

/* Rings of the tube: 2 poles + nc0 + nb + nc1. */
int e3g_tube_rings(const e3g_tube *t);
/* e3g_shell_fn over a const e3g_tube. */
void e3g_tube_eval(const void *ctx, int k, int i, double pos[3], double axis[3]);

/* exp(-0.5 (x / sigma)^2) */
double e3g_gauss(double x, double sigma);

#endif

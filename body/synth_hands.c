/* synth_hands.c — hand pose basis of the synthetic body, standing in for SMPL-X's PCA of real
 * hand poses: a deterministic orthonormal 45x45 basis whose first rows are meaningful synergies
 * (all fingers curl, spread, thumb opposition, point, grip with the little fingers, hook) and
 * whose remaining rows complete it by Gram-Schmidt over the unit vectors; the mean pose is a
 * mild natural curl. Built for the left hand; the right is its mirror image (x -> -x), under
 * which an axis-angle (x, y, z) becomes (x, -y, -z). */
#include "synth_rig.h"

#include <math.h>
#include <string.h>

/* Flexion axis of finger f's joint k on the left hand: the rotation that turns the bone toward
 * the palm (-y), i.e. dir x (0, -1, 0) normalised. */
static void flex_axis(const e3g_synth_skel *sk, int f, int k, double a[3])
{
    int j = e3g_synth_finger_joint(0, f, k);
    double d[3], n = 0.0;
    for (int c = 0; c < 3; c++)
        d[c] = sk->tip[j][c] - sk->J[j][c];
    a[0] = d[2];
    a[1] = 0.0;
    a[2] = -d[0];
    n = sqrt(a[0] * a[0] + a[2] * a[2]);
    a[0] /= n;
    a[2] /= n;
}

/* Adds angle * axis to joint (f, k) of the 45-vector. */
static void put(double *v, int f, int k, const double axis[3], double angle)
{
    for (int c = 0; c < 3; c++)
        v[(3 * f + k) * 3 + c] += angle * axis[c];
}

/* The designed synergies, left hand; rows of syn are not yet orthonormal. */
static int synergies(const e3g_synth_skel *sk, double syn[][45])
{
    static const double spread[4] = {-0.25, 0.0, 0.45, 0.2}; /* index, middle, pinky, ring */
    const double up[3] = {0.0, 1.0, 0.0};
    int n = 6;
    memset(syn, 0, (size_t)n * 45 * sizeof(double));
    for (int f = 0; f < E3G_NFINGERS; f++) {
        for (int k = 0; k < 3; k++) {
            double a[3];
            flex_axis(sk, f, k, a);
            int thumb = f == E3G_FINGER_THUMB;
            int little = f == E3G_FINGER_PINKY || f == E3G_FINGER_RING;
            put(syn[0], f, k, a, thumb ? 0.5 : 1.0);                  /* curl */
            if (!thumb && k == 0)
                put(syn[1], f, k, up, spread[f]);                      /* spread */
            if (thumb)
                put(syn[2], f, k, a, k == 0 ? 1.0 : 0.6);              /* opposition */
            if (!thumb)
                put(syn[3], f, k, a, f == E3G_FINGER_INDEX ? -1.0 : 0.6); /* point */
            if (little)
                put(syn[4], f, k, a, 1.0);                             /* grip */
            if (!thumb && k > 0)
                put(syn[5], f, k, a, 1.0);                             /* hook */
        }
    }
    return n;
}

/* Gram-Schmidt (twice, for accuracy) of v against the first n rows of B; returns its norm. */
static double orthogonalise(double B[][45], int n, double *v)
{
    for (int pass = 0; pass < 2; pass++)
        for (int r = 0; r < n; r++) {
            double d = 0.0;
            for (int c = 0; c < 45; c++)
                d += B[r][c] * v[c];
            for (int c = 0; c < 45; c++)
                v[c] -= d * B[r][c];
        }
    double nn = 0.0;
    for (int c = 0; c < 45; c++)
        nn += v[c] * v[c];
    return sqrt(nn);
}

static void basis_left(const e3g_synth_skel *sk, double B[45][45])
{
    double syn[6][45], v[45];
    int nsyn = synergies(sk, syn), n = 0;
    for (int i = 0; i < nsyn + 45 && n < 45; i++) {
        if (i < nsyn) {
            memcpy(v, syn[i], sizeof v);
        } else {
            memset(v, 0, sizeof v);
            v[i - nsyn] = 1.0;
        }
        double norm = orthogonalise(B, n, v);
        if (norm < 1e-6)
            continue;
        for (int c = 0; c < 45; c++)
            B[n][c] = v[c] / norm;
        n++;
    }
}

static void mirror45(const double *l, double *r)
{
    for (int k = 0; k < 15; k++) {
        r[3 * k] = l[3 * k];
        r[3 * k + 1] = -l[3 * k + 1];
        r[3 * k + 2] = -l[3 * k + 2];
    }
}

void e3g_synth_hands(const e3g_synth_skel *sk, double comp_l[45 * 45], double comp_r[45 * 45],
                     double mean_l[45], double mean_r[45])
{
    /* Mean curl (radians) per joint: more toward the little finger, as a relaxed hand. */
    static const double curl[E3G_NFINGERS][3] = {
        {0.10, 0.18, 0.10}, {0.14, 0.22, 0.12}, {0.24, 0.30, 0.18}, {0.20, 0.27, 0.15},
        {0.05, 0.10, 0.10},
    };
    double B[45][45];
    basis_left(sk, B);
    memset(mean_l, 0, 45 * sizeof(double));
    for (int f = 0; f < E3G_NFINGERS; f++)
        for (int k = 0; k < 3; k++) {
            double a[3];
            flex_axis(sk, f, k, a);
            put(mean_l, f, k, a, curl[f][k]);
        }
    mirror45(mean_l, mean_r);
    for (int r = 0; r < 45; r++) {
        memcpy(&comp_l[45 * r], B[r], 45 * sizeof(double));
        mirror45(B[r], &comp_r[45 * r]);
    }
}

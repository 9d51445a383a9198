/* synth_tube.c — evaluation of a swept tube (see synth_tube.h): ring k maps to an arc length and
 * a radial scale (quarter-circle profile in the caps, so the ends are rounded), the cross-section
 * is interpolated from the keys with cubic Hermite (Catmull-Rom tangents), and the frame turns
 * smoothly through the centreline's corners. */
#include "synth_tube.h"

#include <math.h>

double e3g_gauss(double x, double sigma)
{
    double u = x / sigma;
    return exp(-0.5 * u * u);
}

int e3g_tube_rings(const e3g_tube *t)
{
    return 2 + t->nc0 + t->nb + t->nc1;
}

static void normalize(double *v)
{
    double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    if (n > 0.0)
        for (int c = 0; c < 3; c++)
            v[c] /= n;
}

static double seg_len(const e3g_tube *t, int i)
{
    double d0 = t->P[i + 1][0] - t->P[i][0], d1 = t->P[i + 1][1] - t->P[i][1];
    double d2 = t->P[i + 1][2] - t->P[i][2];
    return sqrt(d0 * d0 + d1 * d1 + d2 * d2);
}

static void seg_dir(const e3g_tube *t, int i, double d[3])
{
    for (int c = 0; c < 3; c++)
        d[c] = t->P[i + 1][c] - t->P[i][c];
    normalize(d);
}

/* Centre and tangent at arc length s; straight extrapolation beyond the ends, and a tangent that
 * blends the two segment directions within `blend` of each interior point. */
static void centreline(const e3g_tube *t, double s, double c[3], double T[3])
{
    const double blend = 0.03 * t->scale;
    int nseg = t->np - 1, i = 0;
    double acc = 0.0;
    while (i < nseg - 1 && s > acc + seg_len(t, i)) {
        acc += seg_len(t, i);
        i++;
    }
    double d[3];
    seg_dir(t, i, d);
    for (int k = 0; k < 3; k++)
        c[k] = t->P[i][k] + (s - acc) * d[k];
    double L = seg_len(t, i), dprev[3], dnext[3];
    for (int k = 0; k < 3; k++)
        T[k] = d[k];
    if (i > 0 && s - acc < blend) {
        seg_dir(t, i - 1, dprev);
        double a = 0.5 + 0.5 * (s - acc) / blend;
        for (int k = 0; k < 3; k++)
            T[k] = a * d[k] + (1.0 - a) * dprev[k];
    } else if (i < nseg - 1 && acc + L - s < blend) {
        seg_dir(t, i + 1, dnext);
        double a = 0.5 + 0.5 * (acc + L - s) / blend;
        for (int k = 0; k < 3; k++)
            T[k] = a * d[k] + (1.0 - a) * dnext[k];
    }
    normalize(T);
}

/* Cross-section at arc length s (clamped to the keys): cubic Hermite with Catmull-Rom tangents. */
static void xsec(const e3g_tube *t, double s, double out[E3G_KEY_N])
{
    const e3g_tube_key *K = t->keys;
    int n = t->nkeys;
    double u = s / t->scale;
    if (u <= K[0][E3G_KEY_S] || n == 1) {
        for (int c = 0; c < E3G_KEY_N; c++)
            out[c] = K[0][c];
        return;
    }
    if (u >= K[n - 1][E3G_KEY_S]) {
        for (int c = 0; c < E3G_KEY_N; c++)
            out[c] = K[n - 1][c];
        return;
    }
    int i = 0;
    while (u > K[i + 1][E3G_KEY_S])
        i++;
    double t0 = K[i][E3G_KEY_S], t1 = K[i + 1][E3G_KEY_S], h = t1 - t0, x = (u - t0) / h;
    double h00 = (1 + 2 * x) * (1 - x) * (1 - x), h10 = x * (1 - x) * (1 - x);
    double h01 = x * x * (3 - 2 * x), h11 = x * x * (x - 1);
    int a = i > 0 ? i - 1 : i, b = i + 2 < n ? i + 2 : i + 1;
    for (int c = 1; c < E3G_KEY_N; c++) {
        double m0 = (K[i + 1][c] - K[a][c]) / (K[i + 1][E3G_KEY_S] - K[a][E3G_KEY_S]);
        double m1 = (K[b][c] - K[i][c]) / (K[b][E3G_KEY_S] - K[i][E3G_KEY_S]);
        out[c] = h00 * K[i][c] + h10 * h * m0 + h01 * K[i + 1][c] + h11 * h * m1;
    }
    out[E3G_KEY_S] = u;
}

static void cap_at(const e3g_tube *t, int end, double theta, double *len, double *q)
{
    *q = 2.0;
    *len = end ? t->cap1 : t->cap0;
    if (t->cap_fn)
        t->cap_fn(t, end, theta, len, q);
}

/* Mean cap length over the columns: where the pole goes when the cap varies with theta. */
static double cap_mean(const e3g_tube *t, int end)
{
    double sum = 0.0, len, q;
    for (int i = 0; i < t->nu; i++) {
        cap_at(t, end, 2.0 * M_PI * i / t->nu, &len, &q);
        sum += len;
    }
    return sum / t->nu;
}

/* Ring k -> arc length and radial scale, at column angle theta. Caps follow a quarter
 * superellipse (|along / len|^q + r^q = 1), sampled uniformly in angle. */
static void ring_param(const e3g_tube *t, int k, double theta, double *s, double *r)
{
    int last = e3g_tube_rings(t) - 1;
    double len, q;
    if (k == 0 || k == last) {
        *s = k == 0 ? t->s0 - cap_mean(t, 0) : t->s1 + cap_mean(t, 1);
        *r = 0.0;
    } else if (k <= t->nc0) {
        double psi = 0.5 * M_PI * k / (t->nc0 + 1);
        cap_at(t, 0, theta, &len, &q);
        *s = t->s0 - len * pow(cos(psi), 2.0 / q);
        *r = pow(sin(psi), 2.0 / q);
    } else if (k <= t->nc0 + t->nb) {
        int j = k - t->nc0 - 1;
        *s = t->s0 + (t->s1 - t->s0) * j / (t->nb > 1 ? t->nb - 1 : 1);
        *r = 1.0;
    } else {
        int j = k - t->nc0 - t->nb;
        double psi = 0.5 * M_PI * j / (t->nc1 + 1);
        cap_at(t, 1, theta, &len, &q);
        *s = t->s1 + len * pow(sin(psi), 2.0 / q);
        *r = pow(cos(psi), 2.0 / q);
    }
}

static double spow(double x, double e)
{
    return x < 0.0 ? -pow(-x, e) : pow(x, e);
}

void e3g_tube_eval(const void *ctx, int k, int i, double pos[3], double axis[3])
{
    const e3g_tube *t = ctx;
    double theta = 2.0 * M_PI * i / t->nu, s, r;
    ring_param(t, k, theta, &s, &r);
    double c[3], T[3], N[3], B[3], X[E3G_KEY_N];
    centreline(t, s, c, T);
    double rd = t->ref[0] * T[0] + t->ref[1] * T[1] + t->ref[2] * T[2];
    for (int j = 0; j < 3; j++)
        N[j] = t->ref[j] - rd * T[j];
    normalize(N);
    B[0] = T[1] * N[2] - T[2] * N[1];
    B[1] = T[2] * N[0] - T[0] * N[2];
    B[2] = T[0] * N[1] - T[1] * N[0];
    double sc = s < t->s0 ? t->s0 : s > t->s1 ? t->s1 : s;
    xsec(t, sc, X);
    double ct = cos(theta), st = sin(theta), e = 2.0 / X[E3G_KEY_P];
    double eN = (ct >= 0 ? X[E3G_KEY_RNP] : X[E3G_KEY_RNN]) * spow(ct, e) * t->scale;
    double eB = (st >= 0 ? X[E3G_KEY_RBP] : X[E3G_KEY_RBN]) * spow(st, e) * t->scale;
    double oN = X[E3G_KEY_ON] * t->scale, oB = X[E3G_KEY_OB] * t->scale;
    double dir[3];
    for (int j = 0; j < 3; j++) {
        axis[j] = c[j] + oN * N[j] + oB * B[j];
        dir[j] = eN * N[j] + eB * B[j];
        pos[j] = axis[j] + r * dir[j];
    }
    normalize(dir);
    if (t->bump && r > 0.0) {
        double d = t->bump(t, sc, pos, dir) * t->scale * r;
        for (int j = 0; j < 3; j++)
            pos[j] += d * dir[j];
    }
    if (t->mirror) {
        pos[0] = -pos[0];
        axis[0] = -axis[0];
    }
}

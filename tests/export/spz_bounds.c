/* spz_bounds.c — per-attribute error bounds of an SPZ round trip (see spz_bounds.h), derived from
 * the encoding rather than measured:
 *   position  int24 = round(p 2^b): |p' - p| <= 2^-(b+1), plus float32 rounding of p' (|p| 2^-24)
 *   opacity   round(o 255) / 255: 1/510
 *   rgb       byte = round(sh 38.25 + 127.5), rgb = 0.5 + C0 sh: C0 / (2 38.25) inside the range
 *             the bytes reach, [0.5 - C0 127.5/38.25, 0.5 + C0 127.5/38.25]
 *   scale     round((ln s + 10) 16): |ln s' - ln s| <= 1/32 inside [e^-10, e^(255/16 - 10)]
 *   sh        round(x 128 + 128) then to a bucket of B (8 for degree 1, 16 above):
 *             (B/2 + 1/2) / 128 inside [-1, 127/128]
 *   rotation  see spz_rot_bound: the three stored components are each off by at most d (version
 *             2: 0.5 / 127.5; version 3: 0.5 sqrt(1/2) / 511), so the stored vector moves by
 *             e1 <= sqrt(3) d; the derived component (w, or the largest) c = sqrt(1 - |v|^2)
 *             moves by |c' - c| <= min(sqrt(X), X / c) with X = ||v'|^2 - |v|^2| <=
 *             sum(2 |v_i| d + d^2) (since |a - b| <= sqrt|a^2 - b^2| and = |a^2 - b^2| / (a + b)).
 *             The decoded q' is off by e = e1 + |c' - c| before normalising, 2e after, and for
 *             unit vectors 1 - |q . q'| = |q - q'|^2 / 2 <= 2 e^2. Version 3's largest component
 *             is >= 1/2, so its X / c term stays small; version 2's w can be near 0, where only
 *             sqrt(X) holds (the worst case, ~28 degrees of rotation, for plain rounding; the
 *             encoder's search only does better). */
#include "spz_bounds.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#define COLOR_STEP 38.25 /* 0.15 * 255 */

double spz_rot_bound(const float qf[4], int version)
{
    double q[4], n = 0;
    for (int k = 0; k < 4; k++)
        n += (double)qf[k] * qf[k];
    n = sqrt(n);
    for (int k = 0; k < 4; k++)
        q[k] = qf[k] / n;
    if (version <= 2) {
        double d = 0.5 / 127.5, w = fabs(q[0]), v2 = 0;
        for (int k = 1; k < 4; k++)
            v2 += q[k] * q[k];
        double X = 0;
        for (int k = 1; k < 4; k++)
            X += 2 * fabs(q[k]) * d + d * d;
        double dw = sqrt(X);
        if (w > 0 && X / w < dw)
            dw = X / w;
        double e = sqrt(3.0) * d + dw;
        return 2 * e * e;
    }
    double d = 0.5 * M_SQRT1_2 / 511.0;
    int il = 0;
    for (int k = 1; k < 4; k++)
        if (fabs(q[k]) > fabs(q[il]))
            il = k;
    double X = 0;
    for (int k = 0; k < 4; k++)
        if (k != il)
            X += 2 * fabs(q[k]) * d + d * d;
    double e = sqrt(3.0) * d + fmin(sqrt(X), X / fabs(q[il]));
    return 2 * e * e;
}

static void note(spz_errors *e, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

static void note(spz_errors *e, const char *fmt, ...)
{
    if (e->failures++ == 0) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(e->first, sizeof e->first, fmt, ap);
        va_end(ap);
    }
}

static double clampd(double x, double lo, double hi) { return x < lo ? lo : x > hi ? hi : x; }

void spz_compare(const e3g_gaussians *ref, const e3g_gaussians *dec, int version, int frac_bits,
                 spz_errors *e)
{
    memset(e, 0, sizeof *e);
    if (ref->n != dec->n) {
        note(e, "count %lld vs %lld", (long long)dec->n, (long long)ref->n);
        return;
    }
    const double c0 = 0.28209479177387814;
    const double rgb_lo = 0.5 - c0 * 127.5 / COLOR_STEP, rgb_hi = 0.5 + c0 * 127.5 / COLOR_STEP;
    const double ls_lo = -10.0, ls_hi = 255.0 / 16.0 - 10.0;
    const double b_pos = ldexp(1.0, -(frac_bits + 1)), b_op = 1.0 / 510 + 1e-7;
    const double b_rgb = c0 / (2 * COLOR_STEP) + 1e-6, b_ls = 1.0 / 32 + 1e-6;
    double rot_sum = 0;
    for (int64_t i = 0; i < ref->n; i++) {
        for (int k = 0; k < 3; k++) {
            double p = ref->pos[3 * i + k], d = fabs(dec->pos[3 * i + k] - p);
            e->pos = fmax(e->pos, d);
            if (d > b_pos * (1 + 1e-9) + fabs(p) * ldexp(1.0, -23))
                note(e, "Gaussian %lld position %d: %.9g vs %.9g (bound %g)", (long long)i, k,
                     dec->pos[3 * i + k], p, b_pos);
            double c = clampd(ref->rgb[3 * i + k], rgb_lo, rgb_hi);
            d = fabs(dec->rgb[3 * i + k] - c);
            e->rgb = fmax(e->rgb, d);
            if (d > b_rgb)
                note(e, "Gaussian %lld rgb %d: %.9g vs %.9g (bound %g)", (long long)i, k,
                     dec->rgb[3 * i + k], c, b_rgb);
            double s = ref->scale[3 * i + k];
            double ls = s > 0 ? clampd(log(s), ls_lo, ls_hi) : ls_lo;
            d = fabs(log(dec->scale[3 * i + k]) - ls);
            e->log_scale = fmax(e->log_scale, d);
            if (d > b_ls)
                note(e, "Gaussian %lld scale %d: %.9g vs %.9g (bound: factor e^%g)", (long long)i,
                     k, dec->scale[3 * i + k], s, b_ls);
        }
        double d = fabs(dec->opacity[i] - ref->opacity[i]);
        e->opacity = fmax(e->opacity, d);
        if (d > b_op)
            note(e, "Gaussian %lld opacity: %.9g vs %.9g (bound %g)", (long long)i,
                 dec->opacity[i], ref->opacity[i], b_op);
        double dot = 0, na = 0, nb = 0;
        for (int k = 0; k < 4; k++) {
            dot += (double)ref->rot[4 * i + k] * dec->rot[4 * i + k];
            na += (double)ref->rot[4 * i + k] * ref->rot[4 * i + k];
            nb += (double)dec->rot[4 * i + k] * dec->rot[4 * i + k];
        }
        double cosh = fmin(1.0, fabs(dot) / sqrt(na * nb));
        double deg = 2 * acos(cosh) * 180 / M_PI, bound = spz_rot_bound(ref->rot + 4 * i, version);
        e->rot_deg = fmax(e->rot_deg, deg);
        rot_sum += deg;
        if (1 - cosh > bound + 1e-6)
            note(e, "Gaussian %lld rotation: off by %.4g degrees (1 - |q.q'| = %.3g, bound %.3g)",
                 (long long)i, deg, 1 - cosh, bound);
    }
    e->rot_deg_mean = ref->n ? rot_sum / (double)ref->n : 0;
    if (ref->sh_rest_count != dec->sh_rest_count) {
        note(e, "sh_rest_count %d vs %d", dec->sh_rest_count, ref->sh_rest_count);
        return;
    }
    int K3 = ref->sh_rest_count, K = K3 / 3;
    for (int64_t i = 0; i < ref->n && K3; i++)
        for (int r = 0; r < K3; r++) {
            int k = r % K; /* channel-major: coefficient index within the channel */
            double b = ((k < 3 ? 8 : 16) / 2.0 + 0.5) / 128 + 1e-6;
            double x = clampd(ref->sh_rest[i * K3 + r], -1, 127.0 / 128);
            double d = fabs(dec->sh_rest[i * K3 + r] - x);
            e->sh = fmax(e->sh, d);
            if (d > b)
                note(e, "Gaussian %lld sh_rest %d: %.9g vs %.9g (bound %g)", (long long)i, r,
                     dec->sh_rest[i * K3 + r], x, b);
        }
}

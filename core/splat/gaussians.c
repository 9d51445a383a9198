/* gaussians.c — allocation of a Gaussian set (structure of arrays, with the optional precomputed
 * covariances) and the quaternion helpers declared in gaussians.h: unit quaternion (w, x, y, z)
 * to and from a row-major rotation matrix, axis-angle to quaternion, Hamilton product.
 * Computed in double, stored in float. File formats live elsewhere (gaussians_ply.c); nothing
 * here validates values. */
#include "gaussians.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

e3g_gaussians *e3g_gaussians_alloc(int64_t n)
{
    e3g_gaussians *g = e3g_calloc(1, sizeof *g);
    size_t m = n > 0 ? (size_t)n : 0;
    g->n = n > 0 ? n : 0;
    /* calloc(1, ...) at least, so an empty set still has valid pointers. */
    g->pos = e3g_calloc(m * 3 + 1, sizeof(float));
    g->scale = e3g_calloc(m * 3 + 1, sizeof(float));
    g->rot = e3g_calloc(m * 4 + 1, sizeof(float));
    g->opacity = e3g_calloc(m + 1, sizeof(float));
    g->rgb = e3g_calloc(m * 3 + 1, sizeof(float));
    for (size_t i = 0; i < m; i++)
        g->rot[4 * i] = 1.0f;
    return g;
}

void e3g_gaussians_free(e3g_gaussians *g)
{
    if (!g)
        return;
    free(g->pos);
    free(g->scale);
    free(g->rot);
    free(g->opacity);
    free(g->rgb);
    free(g->sh_rest);
    free(g->cov3);
    free(g);
}

void e3g_gaussians_alloc_cov3(e3g_gaussians *g)
{
    size_t m = g->n > 0 ? (size_t)g->n : 0;
    free(g->cov3); /* a second call starts again from zeros */
    g->cov3 = e3g_calloc(m * 6 + 1, sizeof(float));
}

void e3g_quat_to_matrix(const float q[4], float R[9])
{
    double w = q[0], x = q[1], y = q[2], z = q[3];
    double n = sqrt(w * w + x * x + y * y + z * z);
    if (!(n > 0)) { /* a zero (or NaN) quaternion has no rotation: give the identity */
        static const float I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
        memcpy(R, I, sizeof I);
        return;
    }
    w /= n, x /= n, y /= n, z /= n;
    R[0] = (float)(1 - 2 * (y * y + z * z));
    R[1] = (float)(2 * (x * y - w * z));
    R[2] = (float)(2 * (x * z + w * y));
    R[3] = (float)(2 * (x * y + w * z));
    R[4] = (float)(1 - 2 * (x * x + z * z));
    R[5] = (float)(2 * (y * z - w * x));
    R[6] = (float)(2 * (x * z - w * y));
    R[7] = (float)(2 * (y * z + w * x));
    R[8] = (float)(1 - 2 * (x * x + y * y));
}

/* Shepperd's method: take the square root of the largest of the four diagonal combinations
 * (4w², 4x², 4y², 4z²), so the division below is never by a small number. The result is
 * normalised and given w >= 0 (q and -q are the same rotation; one canonical sign helps tests
 * and makes files reproducible). */
void e3g_quat_from_matrix(const float R[9], float q[4])
{
    double m00 = R[0], m01 = R[1], m02 = R[2];
    double m10 = R[3], m11 = R[4], m12 = R[5];
    double m20 = R[6], m21 = R[7], m22 = R[8];
    double tr = m00 + m11 + m22;
    double w, x, y, z;
    if (tr >= m00 && tr >= m11 && tr >= m22) {
        double s = 2 * sqrt(fmax(1 + tr, 0)); /* s = 4w */
        w = 0.25 * s;
        x = (m21 - m12) / s;
        y = (m02 - m20) / s;
        z = (m10 - m01) / s;
    } else if (m00 >= m11 && m00 >= m22) {
        double s = 2 * sqrt(fmax(1 + m00 - m11 - m22, 0)); /* s = 4x */
        w = (m21 - m12) / s;
        x = 0.25 * s;
        y = (m01 + m10) / s;
        z = (m02 + m20) / s;
    } else if (m11 >= m22) {
        double s = 2 * sqrt(fmax(1 + m11 - m00 - m22, 0)); /* s = 4y */
        w = (m02 - m20) / s;
        x = (m01 + m10) / s;
        y = 0.25 * s;
        z = (m12 + m21) / s;
    } else {
        double s = 2 * sqrt(fmax(1 + m22 - m00 - m11, 0)); /* s = 4z */
        w = (m10 - m01) / s;
        x = (m02 + m20) / s;
        y = (m12 + m21) / s;
        z = 0.25 * s;
    }
    double n = sqrt(w * w + x * x + y * y + z * z);
    if (!(n > 0) || !isfinite(n)) { /* only for a zero or non-finite matrix */
        q[0] = 1, q[1] = q[2] = q[3] = 0;
        return;
    }
    if (w < 0)
        n = -n;
    q[0] = (float)(w / n);
    q[1] = (float)(x / n);
    q[2] = (float)(y / n);
    q[3] = (float)(z / n);
}

/* q = (cos(θ/2), sin(θ/2)·r/θ) with θ = |r|. For small θ, sin(θ/2)/θ is taken from its Taylor
 * series (1/2 − θ²/48 + θ⁴/3840), which is exact to double precision below 1e-4 and avoids 0/0. */
void e3g_quat_from_axis_angle(const float r[3], float q[4])
{
    double x = r[0], y = r[1], z = r[2];
    double t2 = x * x + y * y + z * z;
    double t = sqrt(t2);
    double k, c;
    if (t < 1e-4) {
        k = 0.5 - t2 / 48.0 + t2 * t2 / 3840.0;
        c = 1.0 - t2 / 8.0 + t2 * t2 / 384.0;
    } else {
        k = sin(0.5 * t) / t;
        c = cos(0.5 * t);
    }
    q[0] = (float)c;
    q[1] = (float)(k * x);
    q[2] = (float)(k * y);
    q[3] = (float)(k * z);
}

/* Hamilton product: out = a ⊗ b, the rotation "b first, then a" (R(out) = R(a) R(b)). */
void e3g_quat_mul(const float a[4], const float b[4], float out[4])
{
    double aw = a[0], ax = a[1], ay = a[2], az = a[3];
    double bw = b[0], bx = b[1], by = b[2], bz = b[3];
    double w = aw * bw - ax * bx - ay * by - az * bz;
    double x = aw * bx + ax * bw + ay * bz - az * by;
    double y = aw * by - ax * bz + ay * bw + az * bx;
    double z = aw * bz + ax * by - ay * bx + az * bw;
    out[0] = (float)w, out[1] = (float)x, out[2] = (float)y, out[3] = (float)z;
}

/* gaussians.h — a set of 3D Gaussians as plain arrays (structure of arrays, float32): what the
 * rasterizer draws, what sample/edit write and what export poses. Also the small conversions the
 * whole project shares: quaternions (w, x, y, z, unit), axis-angle, SH degree 0. */
#ifndef E3G_GAUSSIANS_H
#define E3G_GAUSSIANS_H

#include "e3g.h"

#define E3G_SH_C0 0.28209479177387814

typedef struct e3g_gaussians {
    int64_t n;
    float *pos;      /* n x 3, world units */
    float *scale;    /* n x 3, linear (not log) standard deviations */
    float *rot;      /* n x 4, unit quaternion w, x, y, z */
    float *opacity;  /* n, 0..1 (not logit) */
    float *rgb;      /* n x 3, colour (= 0.5 + C0 * sh_dc) */
    float *cov3;     /* n x 6 precomputed 3D covariance (xx, xy, xz, yy, yz, zz), or NULL. When
                      * set, the rasterizer uses it instead of scale and rot (which may then be
                      * NULL), as the reference's cov3D_precomp. Owned: e3g_gaussians_free frees
                      * it. */
    int sh_rest_count; /* f_rest_* coefficients per Gaussian kept for PLY round trips (0 if none) */
    float *sh_rest;  /* n x sh_rest_count, as stored in the PLY (channel-major), or NULL */
} e3g_gaussians;

/* Allocates n Gaussians (arrays zeroed, rotations identity, no sh_rest). */
e3g_gaussians *e3g_gaussians_alloc(int64_t n);
void e3g_gaussians_free(e3g_gaussians *g);
/* Allocates g->cov3 (zeroed) for precomputed covariances; freed by e3g_gaussians_free. */
void e3g_gaussians_alloc_cov3(e3g_gaussians *g);

static inline float e3g_sh0_to_rgb(float sh) { return (float)(0.5 + E3G_SH_C0 * sh); }
static inline float e3g_rgb_to_sh0(float rgb) { return (float)((rgb - 0.5) / E3G_SH_C0); }

/* q = (w, x, y, z); R row-major. Quaternions need not be normalised on input to _to_matrix. */
void e3g_quat_to_matrix(const float q[4], float R[9]);
void e3g_quat_from_matrix(const float R[9], float q[4]);
void e3g_quat_from_axis_angle(const float r[3], float q[4]);
void e3g_quat_mul(const float a[4], const float b[4], float out[4]);

#endif

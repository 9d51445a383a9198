/* splat_common.h — internals shared by splat_forward.c and splat_backward.c (not a public header):
 * the workspace layout, the per-Gaussian record the tile loops read, the 4-lane vector type and
 * the exp() both passes must evaluate bit-identically, and the projection helpers. */
#ifndef E3G_SPLAT_COMMON_H
#define E3G_SPLAT_COMMON_H

#include "splat.h"
#include "splat_config.h"

#include <stdint.h>
#include <string.h>

/* The record of one projected Gaussian, as the tile loops read it. ext_x / ext_y bound the
 * ellipse outside which alpha < 1/255 (with a safety margin), so whole rows and lane groups can
 * be skipped without changing any result. */
enum { SPLAT_U, SPLAT_V, SPLAT_CA, SPLAT_CB, SPLAT_CC, SPLAT_OP, SPLAT_R, SPLAT_G, SPLAT_B,
       SPLAT_Z, SPLAT_EXTX, SPLAT_EXTY, SPLAT_REC };

/* Per-(tile, Gaussian) gradient slot of the backward pass: d/d(u, v), d/d(conic A, B, C),
 * d/d(opacity), d/d(rgb). */
enum { SG_U, SG_V, SG_A, SG_B, SG_C, SG_OP, SG_R, SG_G, SG_B2, SG_COUNT };

struct e3g_splat_ws {
    /* what the last forward saw; backward checks it */
    int valid;
    int64_t n;
    e3g_camera cam;
    float bg[3];
    int tiles_x, tiles_y;
    int64_t n_keys, n_visible;

    /* per Gaussian (capacity cap_g) */
    int64_t cap_g;
    float *rec;          /* n x SPLAT_REC */
    int32_t *rect;       /* n x 4: tile x0, y0, x1, y1 (exclusive ends) */
    int64_t *offset;     /* n + 1: prefix of tiles touched, in Gaussian order */
    uint32_t *depth_key, *depth_tmp, *order, *order_tmp; /* depth sort */

    /* per key (capacity cap_k) */
    int64_t cap_k;
    uint32_t *list;      /* Gaussian index of each key, sorted by (tile, depth, index) */
    uint32_t *gkey;      /* Gaussian g's keys: gkey[offset[g] + k] = position in list */
    float *slots;        /* backward: n_keys x SG_COUNT */

    /* per tile (capacity cap_t) */
    int64_t cap_t;
    uint32_t *tile_start; /* tiles + 1 */
    uint32_t *tile_fill;

    /* per pixel (capacity cap_p) */
    int64_t cap_p;
    float *t_final;
    int32_t *n_contrib;  /* per pixel: keys of its tile processed up to the last one blended */

    e3g_splat_stats stats;
};

/* Grows *p to hold `need` elements of `size` bytes (contents not kept); returns 0. */
void e3g_splat_grow(void **p, int64_t *cap, int64_t need, size_t size);

/* Checks camera, pointers and every Gaussian parameter; fills err naming the field. */
int e3g_splat_validate(const e3g_camera *cam, const e3g_gaussians *g, const float bg[3],
                       e3g_err *err);

/* The camera as floats, as the per-Gaussian code uses it. */
typedef struct splat_cam {
    float R[9], t[3];
    float fx, fy, cx, cy;
    float lim_x, lim_y; /* 1.3 tan(fov/2) with tan_fovx = W / (2 fx), as the reference */
} splat_cam;

void splat_cam_init(const e3g_camera *cam, splat_cam *sc);

/* Rotation matrix (row-major) of the normalised quaternion q (w, x, y, z); qn receives q/|q|. */
void splat_quat_matrix(const float q[4], float qn[4], float Rq[9]);

/* Everything the projection of one Gaussian computes that backward needs again. */
typedef struct splat_proj {
    float t[3];        /* camera-space mean */
    float tc[2];       /* clamped tx, ty (lim * tz at the clamp) */
    int clamp_x, clamp_y;
    float J[4];        /* J00, J02, J11, J12 */
    float M[6];        /* rows of J W (2 x 3) */
    float cov3[6];     /* xx xy xz yy yz zz */
    float Rq[9], qn[4];
    float a, b, c;     /* 2D covariance including the low-pass */
} splat_proj;

/* Projects Gaussian i; returns 0 when culled by the near plane. */
int splat_project(const splat_cam *sc, const e3g_gaussians *g, int64_t i, splat_proj *p);

/* ---- 4-lane vectors (GCC/Clang vector extensions: SSE2 on x86-64, NEON on arm64, scalar
 * code elsewhere; every lane is plain IEEE float arithmetic, so results do not depend on it) --- */
typedef float v4f __attribute__((vector_size(16)));
typedef int32_t v4i __attribute__((vector_size(16)));

static inline v4f v4f_set1(float x) { return (v4f){x, x, x, x}; }
static inline v4i v4i_set1(int32_t x) { return (v4i){x, x, x, x}; }
static inline v4f v4f_sel(v4i m, v4f a, v4f b) { return (v4f)(((v4i)a & m) | ((v4i)b & ~m)); }
static inline v4i v4i_sel(v4i m, v4i a, v4i b) { return (a & m) | (b & ~m); }
static inline v4f v4f_min(v4f a, v4f b) { return v4f_sel(a < b, a, b); }
static inline int v4i_any(v4i m) { return (m[0] | m[1] | m[2] | m[3]) != 0; }

/* exp(x) for the Gaussian falloff: x clamped to [-87, 0], Cody-Waite reduction by ln 2 and a
 * degree-6 polynomial (relative error about 2e-7). Written once for 4 lanes so forward and
 * backward get bit-identical values (libm's expf is not vectorised, libmvec varies by CPU). */
static inline v4f splat_exp4(v4f x)
{
    const v4f magic = v4f_set1(12582912.0f); /* 1.5 * 2^23: adding it rounds to an integer */
    x = v4f_sel(x < v4f_set1(-87.0f), v4f_set1(-87.0f), x);
    x = v4f_sel(x > v4f_set1(0.0f), v4f_set1(0.0f), x);
    v4f nf = (x * v4f_set1(1.44269504088896341f) + magic) - magic;
    v4f r = x - nf * v4f_set1(0.693359375f);          /* ln 2, high part (exact product) */
    r = r - nf * v4f_set1(-2.12194440e-4f);            /* ln 2, low part */
    v4f p = v4f_set1(1.0f / 720.0f);
    p = p * r + v4f_set1(1.0f / 120.0f);
    p = p * r + v4f_set1(1.0f / 24.0f);
    p = p * r + v4f_set1(1.0f / 6.0f);
    p = p * r + v4f_set1(0.5f);
    p = p * r + v4f_set1(1.0f);
    p = p * r + v4f_set1(1.0f);
    v4i n = __builtin_convertvector(nf, v4i);
    v4f scale = (v4f)((n + v4i_set1(127)) << 23);
    return p * scale;
}

/* Scalar form for tests: lane 0 of splat_exp4. */
static inline float splat_exp(float x) { return splat_exp4(v4f_set1(x))[0]; }

#endif

/* splat_common.h — internals shared by splat_forward.c and splat_backward.c (not a public header):
 * the workspace layout, the per-Gaussian record the tile loops read, the 4-lane vector type and
 * the exp() both passes must evaluate bit-identically, and the projection helpers. */
#ifndef E3G_SPLAT_COMMON_H
#define E3G_SPLAT_COMMON_H

#include "splat.h"
#include "splat_config.h"

#include <math.h>
#include <stdint.h>
#include <string.h>

/* The record of one projected Gaussian, as the tile loops read it. K = 2 ln(255 o), enlarged a
 * little, bounds the ellipse d^T conic d <= K outside which alpha < 1/255 (K = -1 when the
 * splat can never reach 1/255), so lane groups outside can be skipped without changing any
 * result (splat_key_rows). */
enum { SPLAT_U, SPLAT_V, SPLAT_CA, SPLAT_CB, SPLAT_CC, SPLAT_OP, SPLAT_R, SPLAT_G, SPLAT_B,
       SPLAT_Z, SPLAT_K, SPLAT_IA /* 1 / A */, SPLAT_EXTY /* half height of the ellipse */,
       SPLAT_EXTX /* half width of the ellipse (infinite: never skip a tile by it) */,
       SPLAT_REC = 16 /* padded to 64 bytes */ };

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
    float *rec;          /* n x SPLAT_REC, by Gaussian index */
    float *srec;         /* the visible records again, in depth order (rank), which is the
                          * order a tile reads them in: nearly sequential memory access */
    int32_t *rect;       /* n x 4: tile x0, y0, x1, y1 (exclusive ends) */
    int64_t *offset;     /* n + 1: prefix of tiles touched, in Gaussian order */
    uint32_t *depth_key, *depth_tmp, *order, *order_tmp; /* depth sort */

    /* per key (capacity cap_k) */
    int64_t cap_k;
    uint32_t *list;      /* depth rank (index into srec) of each key, sorted by (tile, rank) */
    uint32_t *kslot;     /* per list position: the key's index in Gaussian order, offset[g] + k,
                          * where backward puts its gradient slot (so the sums read in order) */
    float *slots;        /* backward: n_keys x SG_COUNT */

    /* per tile (capacity cap_t) */
    int64_t cap_t;
    uint32_t *tile_start; /* tiles + 1 */
    int64_t cap_cc;
    uint32_t *chunk_cnt; /* binning: per (chunk of the depth order, tile) counts, then slots */

    /* per pixel (capacity cap_p) */
    int64_t cap_p;
    float *t_final;
    int32_t *n_contrib;  /* per pixel: keys of its tile it considered (up to where it stopped) */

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

/* ---- 8-lane vectors (GCC/Clang vector extensions: two SSE2 ops on baseline x86-64, one AVX op
 * in the AVX2 clones of the tile loops, NEON pairs on arm64). Every lane is plain IEEE float
 * arithmetic with no contraction (ISO C mode), so results do not depend on which is used. ------ */
#define SPLAT_VL 8
/* The 32-byte vectors only pass between inlined static functions: no ABI is involved. */
#pragma GCC diagnostic ignored "-Wpsabi"
#define SPLAT_NGRP (E3G_SPLAT_TILE / SPLAT_VL) /* lane groups per tile row */
/* Everything the tile loops call is forced inline, so the AVX2 clones compile it for AVX2. */
#define SPLAT_INLINE static inline __attribute__((always_inline))
typedef float vf __attribute__((vector_size(4 * SPLAT_VL)));
typedef int32_t vi __attribute__((vector_size(4 * SPLAT_VL)));
typedef uint64_t vu64 __attribute__((vector_size(4 * SPLAT_VL)));

/* GCC 12 expands the initializer {x, x, ...} of a non-constant x into a chain of 7 inserts in
 * the AVX2 clones (it does not see the clone's target there); a 4-lane value in an SSE register
 * (the empty asm only hands x over to a vector register, lane 0) shuffled to all 8 lanes becomes
 * one vbroadcastss. Same bits either way: it only moves x. */
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__) && __GNUC__ >= 12
typedef float splat_vf4 __attribute__((vector_size(16)));
SPLAT_INLINE vf vf_set1(float x)
{
    if (__builtin_constant_p(x)) /* constants: a vector constant in memory, as before */
        return (vf){x, x, x, x, x, x, x, x};
    splat_vf4 h;
    __asm__("" : "=x"(h) : "0"(x));
    return __builtin_shufflevector(h, h, 0, 0, 0, 0, 0, 0, 0, 0);
}
SPLAT_INLINE vi vi_set1(int32_t x)
{
    if (__builtin_constant_p(x))
        return (vi){x, x, x, x, x, x, x, x};
    float f;
    memcpy(&f, &x, sizeof f);
    return (vi)vf_set1(f);
}
#else
SPLAT_INLINE vf vf_set1(float x) { return (vf){x, x, x, x, x, x, x, x}; }
SPLAT_INLINE vi vi_set1(int32_t x) { return (vi){x, x, x, x, x, x, x, x}; }
#endif
SPLAT_INLINE vf vf_sel(vi m, vf a, vf b) { return (vf)(((vi)a & m) | ((vi)b & ~m)); }
SPLAT_INLINE vi vi_sel(vi m, vi a, vi b) { return (a & m) | (b & ~m); }
SPLAT_INLINE vf vf_and(vi m, vf a) { return (vf)((vi)a & m); } /* a where m, else +0 */
SPLAT_INLINE vf vf_min(vf a, vf b) { return vf_sel(a < b, a, b); }
SPLAT_INLINE int vi_any(vi m)
{
    vu64 w = (vu64)m;
    return ((w[0] | w[1]) | (w[2] | w[3])) != 0;
}
SPLAT_INLINE float vf_hsum(vf a)
{
    return ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]));
}
/* Pixel centres x + 0.5 ... x + 7.5 (exact in float). */
SPLAT_INLINE vf splat_lane_centres(int x)
{
    return vf_set1((float)x) + (vf){0.5f, 1.5f, 2.5f, 3.5f, 4.5f, 5.5f, 6.5f, 7.5f};
}

/* exp(x) for the Gaussian falloff. Only x >= -ln 255 (about -5.55) can give alpha >= 1/255, so
 * x is clamped at -8 without changing any decision (o e^-8 < 1/255 is skipped as the exact value
 * would be). 2^(x log2 e): round to n, 2^f on [-1/2, 1/2] by a degree-5 polynomial in Estrin's
 * form (short dependency chains; relative-error least-squares fit, 1.8e-7 on [-1/2, 1/2]), times
 * 2^n; relative error below 6e-7 on [-8, 0] in float, mostly from rounding x log2 e. Written once
 * for the lanes so forward and backward get bit-identical values (libm's expf is not
 * vectorised, libmvec varies by CPU). */
#define SPLAT_LOG2E 1.44269504088896341f

/* 2^t for t = x log2 e, t >= -8 log2 e (the clamp of splat_exp). */
SPLAT_INLINE vf splat_exp2_core(vf t)
{
    const vf magic = vf_set1(12582912.0f); /* 1.5 * 2^23: adding it rounds to an integer */
    vf nf = (t + magic) - magic;
    vf f = t - nf, f2 = f * f, f4 = f2 * f2;
    vf p0 = vf_set1(1.0f) + f * vf_set1(0.693146967f);
    vf p1 = vf_set1(0.240221198f) + f * vf_set1(0.0555071331f);
    vf p2 = vf_set1(0.00967553977f) + f * vf_set1(0.00132764521f);
    vf p = (p0 + f2 * p1) + f4 * p2;
    /* 2^n: the low bits of t + magic are n (two's complement), so shifting them to the exponent
     * field drops the rest: the same n as converting nf, one instruction less */
    return p * (vf)(((vi)(t + magic) << 23) + vi_set1(127 << 23));
}

SPLAT_INLINE vf splat_exp(vf x)
{
    x = vf_sel(x < vf_set1(-8.0f), vf_set1(-8.0f), x);
    return splat_exp2_core(x * vf_set1(SPLAT_LOG2E));
}

/* e^x for t = x log2 e given (the tile loops fold log2 e into the exponent's terms); the same
 * values as splat_exp(t / log2 e) up to the rounding of t. */
SPLAT_INLINE vf splat_exp2(vf t)
{
    const vf lo = vf_set1(-8.0f * SPLAT_LOG2E);
    return splat_exp2_core(vf_sel(t < lo, lo, t));
}

/* Which lane groups of a tile the splat's alpha >= 1/255 ellipse meets, and the row terms.
 * Row y (pixel centre y0 + y + 0.5) meets the ellipse d^T conic d <= K (K the enlarged
 * threshold of the record) in the chord c +- hw, solving A dx^2 + 2 B dy dx + C dy^2 = K; bit
 * (SPLAT_NGRP y + q) is set when that chord, widened by a margin, reaches the pixel centres of
 * lane group q (the bit layout assumes SPLAT_NGRP = 2). Skipping the other groups changes no result: their lanes fail the 1/255 test.
 * Computed the same way by both passes, which then read the base-2 row terms cl / bl for the
 * lanes: t = (-log2(e) A dx dx / 2 + cl) - bl dx, the exponent -(A dx^2 + C dy^2) / 2 - B dx dy
 * times log2 e. */
typedef struct splat_rows {
    float cd[E3G_SPLAT_TILE], bd[E3G_SPLAT_TILE]; /* per row: C dy dy, B dy */
    float cl[E3G_SPLAT_TILE], bl[E3G_SPLAT_TILE]; /* the same times -log2(e) / 2 and log2(e) */
} splat_rows;

/* x <= hw + margin, for hw = sqrt(h2) >= 0, without the square root (margin 0.1% + 0.02 px). */
SPLAT_INLINE vi splat_within(vf x, vf h2)
{
    vf t = x - vf_set1(0.02f);
    return (t <= vf_set1(0.0f)) | (t * t <= h2 * vf_set1(1.0021f));
}

SPLAT_INLINE uint32_t splat_key_rows(const float *rec, int x0, int y0, splat_rows *rt)
{
    const vf A = vf_set1(rec[SPLAT_CA]), B = vf_set1(rec[SPLAT_CB]), C = vf_set1(rec[SPLAT_CC]);
    const vf K = vf_set1(rec[SPLAT_K]), iA = vf_set1(rec[SPLAT_IA]);
    const vf cu = vf_set1(rec[SPLAT_U] - (float)x0);
    const vi shift = {0, 2, 4, 6, 8, 10, 12, 14};
    uint32_t mask = 0;
    /* the ellipse's columns miss the tile's pixel centres: no lane can reach 1/255 */
    if (rec[SPLAT_U] + rec[SPLAT_EXTX] < (float)x0 + 0.5f ||
        rec[SPLAT_U] - rec[SPLAT_EXTX] > (float)x0 + ((float)E3G_SPLAT_TILE - 0.5f))
        return 0;
    for (int h = 0; h < E3G_SPLAT_TILE / SPLAT_VL; h++) {
        float top = (float)(y0 + SPLAT_VL * h) + 0.5f, bottom = top + (float)(SPLAT_VL - 1);
        if (rec[SPLAT_V] + rec[SPLAT_EXTY] < top || rec[SPLAT_V] - rec[SPLAT_EXTY] > bottom)
            continue; /* these rows miss the ellipse: their bits stay 0, cd / bd are not read */
        vf dy = vf_set1(rec[SPLAT_V]) - splat_lane_centres(y0 + SPLAT_VL * h);
        vf bd = B * dy, cd = (C * dy) * dy;
        memcpy(rt->bd + SPLAT_VL * h, &bd, sizeof bd);
        memcpy(rt->cd + SPLAT_VL * h, &cd, sizeof cd);
        vf bl = bd * vf_set1(SPLAT_LOG2E), cl = cd * vf_set1(-0.5f * SPLAT_LOG2E);
        memcpy(rt->bl + SPLAT_VL * h, &bl, sizeof bl);
        memcpy(rt->cl + SPLAT_VL * h, &cl, sizeof cl);
        if (rec[SPLAT_IA] < 0) { /* not an ellipse (see preprocess_one): no skipping */
            mask = ~0u;
            continue;
        }
        vf disc = bd * bd - A * (cd - K);
        vf h2 = disc * iA * iA; /* squared half chord */
        vi valid = disc >= vf_set1(0.0f);
        vf c = cu + bd * iA;
        vi bits = vi_set1(0);
        for (int q = 0; q < SPLAT_NGRP; q++) {
            float g0 = (float)(SPLAT_VL * q) + 0.5f, g1 = g0 + (float)(SPLAT_VL - 1);
            vi meet = valid & splat_within(c - vf_set1(g1), h2) & splat_within(vf_set1(g0) - c, h2);
            bits |= meet & vi_set1(1 << q);
        }
        vu64 w = (vu64)(bits << shift); /* lane l's two bits at 2 l: OR the lanes together */
        uint64_t o = (w[0] | w[1]) | (w[2] | w[3]);
        mask |= (uint32_t)((o | (o >> 32)) & 0xFFFF) << (16 * h);
    }
    return mask;
}

/* Multiversioned tile loops: an AVX2 clone where the CPU has it (same bits, see above). */
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__) && !defined(__SANITIZE_ADDRESS__)
#define SPLAT_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define SPLAT_CLONES
#endif

#endif

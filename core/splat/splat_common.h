/* splat_common.h — internals shared by splat_forward.c and splat_backward.c (not a public header):
 * the workspace layout, the per-Gaussian record the tile loops read, the 4-lane vector type, the
 * exponentials both passes must evaluate bit-identically, the per-(tile, Gaussian) setup (rows to
 * visit, row recurrence) and the projection. */
#ifndef E3G_SPLAT_COMMON_H
#define E3G_SPLAT_COMMON_H

#include "splat.h"
#include "splat_config.h"

#include <math.h>
#include <stdint.h>
#include <string.h>

/* The record of one projected Gaussian, as the tile loops read it. K = 2 ln(255 o), enlarged a
 * little, bounds the ellipse d^T conic d <= K outside which alpha < 1/255 (K = -1 when the
 * splat can never reach 1/255), so pixels outside can be skipped without changing any result
 * (splat_key_setup). */
enum { SPLAT_U, SPLAT_V, SPLAT_CA, SPLAT_CB, SPLAT_CC, SPLAT_OP, SPLAT_R, SPLAT_G, SPLAT_B,
       SPLAT_Z, SPLAT_K, SPLAT_IC /* 1 / C, or -1: not an ellipse */,
       SPLAT_DET /* conic determinant A C - B^2 */, SPLAT_EXTY /* half height of the ellipse */,
       SPLAT_EXTX /* half width of the ellipse (infinite: never skip a tile by it) */,
       SPLAT_STEP /* bound on a row step's exponent terms, or -1: no row recurrence */,
       SPLAT_REC = 16 /* 64 bytes */ };

/* Per-(tile, Gaussian) gradient slot of the backward pass: d/d(u, v), d/d(conic A, B, C),
 * d/d(opacity), d/d(rgb). */
enum { SG_U, SG_V, SG_A, SG_B, SG_C, SG_OP, SG_R, SG_G, SG_B2, SG_COUNT };

/* One (tile, Gaussian) key in the tile lists: the Gaussian's depth rank (index into srec) and the
 * key's index in Gaussian order, offset[g] + k, where backward puts its gradient slot (so the
 * per-Gaussian sums read in order). */
typedef struct splat_keyref {
    uint32_t rank, slot;
} splat_keyref;

struct e3g_splat_ws {
    /* what the last forward saw; backward checks it */
    int valid;
    int64_t n;
    int pre_cov;         /* the Gaussians had precomputed covariances (g->cov3) */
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
    int32_t *srect;      /* the visible ones' rects again, in depth order (binning reads them) */
    uint32_t *soff;      /* and their first key index in Gaussian order, offset[g] */
    int64_t *offset;     /* n + 1: prefix of tiles touched, in Gaussian order */
    uint32_t *depth_key, *order; /* depth sort: keys by Gaussian, visible Gaussians by index */
    uint64_t *sort_a, *sort_b;   /* depth sort: (depth << 32 | index) items */
    const uint64_t *sorted;      /* the one of them holding the result */
    int64_t cap_sh;
    int64_t *sort_hist;  /* depth sort: per (chunk, digit) counts, then places */

    /* per key (capacity cap_k) */
    int64_t cap_k;
    splat_keyref *list;  /* the keys sorted by (tile, rank): one array, so binning writes each
                          * key to one place */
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

/* Checks camera, count, pointers and background; fills err naming the field. */
int e3g_splat_validate_args(const e3g_camera *cam, const e3g_gaussians *g, const float bg[3],
                            e3g_err *err);

/* Checks every Gaussian parameter (finite; scale >= 0; quaternion not zero; opacity 0..1; with
 * g->cov3 set, cov3 finite in place of the scale and rotation tests) in field order, then
 * Gaussian order; fills err naming the first bad one. The forward runs the same
 * tests four lanes at a time inside its preprocessing (splat_bad4) and calls this only to word
 * the error. */
int e3g_splat_validate_gaussians(const e3g_gaussians *g, e3g_err *err);

/* min of two finite floats: one instruction (libm's fminf, which must treat NaN specially, is a
 * call here). */
static inline float splat_minf(float a, float b) { return a < b ? a : b; }

/* The camera as floats, as the per-Gaussian code uses it. */
typedef struct splat_cam {
    float R[9], t[3];
    float fx, fy, cx, cy;
    float lim_x, lim_y; /* 1.3 tan(fov/2) with tan_fovx = W / (2 fx), as the reference */
} splat_cam;

void splat_cam_init(const e3g_camera *cam, splat_cam *sc);

/* Everything the projection of one Gaussian computes that backward needs again. */
typedef struct splat_proj {
    float t[3];        /* camera-space mean */
    float tc[2];       /* clamped tx, ty (lim * tz at the clamp) */
    int clamp_x, clamp_y;
    float J[4];        /* J00, J02, J11, J12 */
    float M[6];        /* rows of J W (2 x 3) */
    float cov3[6];     /* xx xy xz yy yz zz: from scale and rotation, or g->cov3 as loaded */
    float Rq[9], qn[4]; /* rotation matrix and unit quaternion (zeros with g->cov3) */
    float a, b, c;     /* 2D covariance including the low-pass */
} splat_proj;

/* Projects Gaussian i; returns 0 when culled by the near plane. One lane of splat_project4. */
int splat_project(const splat_cam *sc, const e3g_gaussians *g, int64_t i, splat_proj *p);

/* ---- 4-lane vectors (GCC/Clang vector extensions: one SSE op on x86-64, VEX-encoded in the
 * AVX2 clones of the tile loops, one NEON op on arm64). Every lane is plain IEEE float arithmetic
 * with no contraction (ISO C mode), so results do not depend on which is used. Four lanes, not
 * eight: a splat's chord in a tile row is a few pixels long, so narrower groups waste fewer lanes
 * outside it, and on CPUs that split 256-bit operations in two halves (Zen 1, this project's
 * machine) eight lanes cost as much per lane as four. ------------------------------------- */
#define SPLAT_VL 4
#define SPLAT_NGRP (E3G_SPLAT_TILE / SPLAT_VL) /* lane groups (of columns) per tile row */
/* Everything the tile loops call is forced inline, so the AVX2 clones compile it for AVX2. */
#define SPLAT_INLINE static inline __attribute__((always_inline))
typedef float vf __attribute__((vector_size(4 * SPLAT_VL)));
typedef int32_t vi __attribute__((vector_size(4 * SPLAT_VL)));

#if defined(__SSE__)
#include <xmmintrin.h>
#define SPLAT_X86 1
#endif

/* One vshufps from the lane-0 register (an initializer {x, x, x, x} of a non-constant x can
 * become a chain of inserts in the target clones). Same bits either way: it only moves x. */
#if defined(SPLAT_X86) && defined(__GNUC__) && !defined(__clang__)
SPLAT_INLINE vf vf_set1(float x)
{
    if (__builtin_constant_p(x)) /* constants: a vector constant in memory */
        return (vf){x, x, x, x};
    vf h;
    __asm__("" : "=x"(h) : "0"(x));
    return __builtin_shufflevector(h, h, 0, 0, 0, 0);
}
#else
SPLAT_INLINE vf vf_set1(float x) { return (vf){x, x, x, x}; }
#endif
SPLAT_INLINE vi vi_set1(int32_t x) { return (vi){x, x, x, x}; }
/* *p in every lane: one broadcast load where the target has one. */
SPLAT_INLINE vf vf_load1(const float *p)
{
    vf v;
    memcpy(&v, p, sizeof(float));
    return __builtin_shufflevector(v, v, 0, 0, 0, 0);
}
SPLAT_INLINE vf vf_sel(vi m, vf a, vf b) { return (vf)(((vi)a & m) | ((vi)b & ~m)); }
SPLAT_INLINE vi vi_sel(vi m, vi a, vi b) { return (a & m) | (b & ~m); }
SPLAT_INLINE vi vi_min(vi a, vi b) { return vi_sel(a < b, a, b); }
SPLAT_INLINE vi vi_max(vi a, vi b) { return vi_sel(a > b, a, b); }
SPLAT_INLINE vf vf_and(vi m, vf a) { return (vf)((vi)a & m); }     /* a where m, else +0 */
SPLAT_INLINE vf vf_andnot(vi m, vf a) { return (vf)((vi)a & ~m); } /* a where not m, else +0 */
#ifdef SPLAT_X86
/* minps / maxps: b where a, b compare false (NaN), as the generic forms below */
SPLAT_INLINE vf vf_min(vf a, vf b) { return (vf)_mm_min_ps((__m128)a, (__m128)b); }
SPLAT_INLINE vf vf_max(vf a, vf b) { return (vf)_mm_max_ps((__m128)a, (__m128)b); }
SPLAT_INLINE vf vf_sqrt(vf a) { return (vf)_mm_sqrt_ps((__m128)a); }
SPLAT_INLINE int vi_any(vi m) { return _mm_movemask_ps((__m128)m) != 0; }
#else
SPLAT_INLINE vf vf_min(vf a, vf b) { return vf_sel(a < b, a, b); }
SPLAT_INLINE vf vf_max(vf a, vf b) { return vf_sel(a > b, a, b); }
SPLAT_INLINE vf vf_sqrt(vf a) { return (vf){sqrtf(a[0]), sqrtf(a[1]), sqrtf(a[2]), sqrtf(a[3])}; }
SPLAT_INLINE int vi_any(vi m) { return (m[0] | m[1] | m[2] | m[3]) != 0; }
#endif
SPLAT_INLINE float vf_hsum(vf a) { return (a[0] + a[1]) + (a[2] + a[3]); }
SPLAT_INLINE float vf_hmin(vf a)
{
    vf b = vf_min(a, __builtin_shufflevector(a, a, 2, 3, 0, 1));
    return vf_min(b, __builtin_shufflevector(b, b, 1, 0, 3, 2))[0];
}
/* Four rgb pixels between planar vectors (r, g, b) and their interleaved layout r0 g0 b0 r1 ... */
SPLAT_INLINE void splat_store_rgb4(float *dst, vf r, vf g, vf b)
{
    vf rg01 = __builtin_shufflevector(r, g, 0, 4, 1, 5);
    vf rg23 = __builtin_shufflevector(r, g, 2, 6, 3, 7);
    vf v0 = __builtin_shufflevector(rg01, b, 0, 1, 4, 2);
    vf v1 = __builtin_shufflevector(__builtin_shufflevector(rg01, b, 3, 5, 3, 5), rg23, 0, 1, 4, 5);
    vf v2 = __builtin_shufflevector(b, rg23, 2, 6, 7, 3);
    memcpy(dst, &v0, sizeof v0);
    memcpy(dst + 4, &v1, sizeof v1);
    memcpy(dst + 8, &v2, sizeof v2);
}
SPLAT_INLINE void splat_load_rgb4(const float *src, vf *r, vf *g, vf *b)
{
    vf v0, v1, v2; /* r0 g0 b0 r1 | g1 b1 r2 g2 | b2 r3 g3 b3 */
    memcpy(&v0, src, sizeof v0);
    memcpy(&v1, src + 4, sizeof v1);
    memcpy(&v2, src + 8, sizeof v2);
    *r = __builtin_shufflevector(__builtin_shufflevector(v0, v1, 0, 3, 6, 6),
                                 v2, 0, 1, 2, 5);
    *g = __builtin_shufflevector(__builtin_shufflevector(v0, v1, 1, 4, 7, 7),
                                 v2, 0, 1, 2, 6);
    *b = __builtin_shufflevector(__builtin_shufflevector(v0, v1, 2, 5, 5, 5),
                                 v2, 0, 1, 4, 7);
}

/* A 16-byte store that bypasses the caches where the CPU has it (dst 16-byte aligned), for data
 * written once and read only by a later loop; splat_stream_fence orders them before the loop's
 * end. */
SPLAT_INLINE void splat_stream4(float *dst, vf v)
{
#ifdef SPLAT_X86
    _mm_stream_ps(dst, (__m128)v);
#else
    memcpy(dst, &v, sizeof v);
#endif
}
SPLAT_INLINE void splat_stream_fence(void)
{
#ifdef SPLAT_X86
    _mm_sfence();
#endif
}

/* Pixel centres x + 0.5 ... x + 3.5 (exact in float). */
SPLAT_INLINE vf splat_lane_centres(int x)
{
    return vf_set1((float)x) + (vf){0.5f, 1.5f, 2.5f, 3.5f};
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
    vf tm = t + magic;
    vf nf = tm - magic;
    vf f = t - nf, f2 = f * f, f4 = f2 * f2;
    vf p0 = vf_set1(1.0f) + f * vf_set1(0.693146967f);
    vf p1 = vf_set1(0.240221198f) + f * vf_set1(0.0555071331f);
    vf p2 = vf_set1(0.00967553977f) + f * vf_set1(0.00132764521f);
    vf p = (p0 + f2 * p1) + f4 * p2;
    /* 2^n: the low bits of t + magic are n (two's complement), so shifting them to the exponent
     * field drops the rest: the same n as converting nf, one instruction less */
    return p * (vf)(((vi)tm << 23) + vi_set1(127 << 23));
}

SPLAT_INLINE vf splat_exp(vf x)
{
    return splat_exp2_core(vf_max(x, vf_set1(-8.0f)) * vf_set1(SPLAT_LOG2E));
}

/* e^x for t = x log2 e given (the tile loops fold log2 e into the exponent's terms); the same
 * values as splat_exp(t / log2 e) up to the rounding of t. */
SPLAT_INLINE vf splat_exp2(vf t)
{
    return splat_exp2_core(vf_max(t, vf_set1(-8.0f * SPLAT_LOG2E)));
}

/* 2^t, t in [-60, 60], to 1.7 ulp (degree-6 relative-error fit, 2.0e-9, in Horner's form): the
 * factors of the row recurrence (splat_key), whose error a recurrence repeats once per row. */
SPLAT_INLINE vf splat_exp2_fine(vf t)
{
    const vf magic = vf_set1(12582912.0f);
    vf tm = t + magic;
    vf f = t - (tm - magic);
    vf p = vf_set1(0.000153540896f) * f + vf_set1(0.00133987877f);
    p = p * f + vf_set1(0.00961843319f);
    p = p * f + vf_set1(0.0555033274f);
    p = p * f + vf_set1(0.240226477f);
    p = p * f + vf_set1(0.693147182f);
    p = p * f + vf_set1(1.0f);
    return p * (vf)(((vi)tm << 23) + vi_set1(127 << 23));
}

/* What both passes need of one (tile, Gaussian) pair: which pixels to evaluate and how to get
 * their Gaussian values G = e^power. Column group q (pixels x0 + 4q .. x0 + 4q + 3) is evaluated
 * on rows j0[q] .. j0[q] + len[q] - 1: the rows its four columns' chords of the ellipse
 * d^T conic d <= K meet (K the enlarged threshold of the record), widened by a margin; skipping
 * every other pixel changes no result: there alpha < 1/255. Both passes read the same values
 * and make the same choices, so they compute the same G to the bit.
 *
 * G itself, two ways. The general way, as the reference: pixel (x, y) has the base-2 exponent
 *   t = (adx[q] + cl[y]) - bl[y] dx[q],   i.e. -log2(e) ((A dx^2 + C dy^2) / 2 + B dx dy),
 * dx = u - (x + 0.5), dy = v - (y + 0.5), and G = 2^t (splat_exp2). The fast way: down a column
 * t changes by log2(e) (B dx + C (dy - 1/2)) from row y to y + 1, a column term plus a row term,
 * so G(y + 1) = G(y) ec[q] er[y] from G(j0) = 2^t (carried as o G): two multiplications per
 * pixel group instead of an exponential. The factors come from splat_exp2_fine. A group goes the
 * fast way only where that keeps G about as accurate as the general way (splat_group_fast): a
 * true ellipse whose step terms sum to at most SPLAT_STEP_MAX in magnitude over the rows (each
 * step's rounding is relative to them), and t >= SPLAT_T_START at both ends of every column (no
 * underflow on the way: t is concave along a column). test_splat's test_key_setup measures the
 * error against double precision. */
#define SPLAT_STEP_MAX 64.0f
#define SPLAT_T_START -24.0f
typedef struct splat_key {
    int fast; /* the key's step terms allow the fast way (each group still checks its ends) */
    int j0[SPLAT_NGRP], len[SPLAT_NGRP];
    vf dx[SPLAT_NGRP], adx[SPLAT_NGRP], ec[SPLAT_NGRP];
    float cl[E3G_SPLAT_TILE], bl[E3G_SPLAT_TILE], dy[E3G_SPLAT_TILE], er[E3G_SPLAT_TILE];
} splat_key;

/* Lane q of the result: the smallest (largest, for max) lane of v[q]. A 4 x 4 transpose folded
 * into the reduction: 9 operations for the four column groups at once. */
SPLAT_INLINE vf splat_pick(vf a, vf b, int max) { return max ? vf_max(a, b) : vf_min(a, b); }
SPLAT_INLINE vf splat_reduce_each(const vf v[4], int max)
{
    vf ab = splat_pick(__builtin_shufflevector(v[0], v[1], 0, 4, 1, 5),
                       __builtin_shufflevector(v[0], v[1], 2, 6, 3, 7), max);
    vf cd = splat_pick(__builtin_shufflevector(v[2], v[3], 0, 4, 1, 5),
                       __builtin_shufflevector(v[2], v[3], 2, 6, 3, 7), max);
    return splat_pick(__builtin_shufflevector(ab, cd, 0, 1, 4, 5),
                      __builtin_shufflevector(ab, cd, 2, 3, 6, 7), max);
}

SPLAT_INLINE vf vf_abs(vf a) { return (vf)((vi)a & vi_set1(0x7FFFFFFF)); }

/* The general exponent of column group q's lanes on row y. */
SPLAT_INLINE vf splat_power(const splat_key *k, int q, int y)
{
    return (k->adx[q] + vf_load1(k->cl + y)) - vf_load1(k->bl + y) * k->dx[q];
}

/* The fast way's factors, where the key allows it (see splat_key): 2^(LB dx) for group 0 and the
 * group offsets 2^(-4 q LB), whose products give every group's column factors; the row factors
 * 2^(LC (dy - 1/2)) likewise from rows 0..3 and the offsets 2^(-4 b LC) (LB, LC: log2(e) B, C);
 * three exponentials in all.
 * The record's step bound keeps every argument within +-60 (splat_forward.c). */
SPLAT_INLINE void splat_key_fast(const float *rec, splat_key *k)
{
    vi l4;
    memcpy(&l4, k->len, sizeof l4);
    vi m = vi_max(l4, __builtin_shufflevector(l4, l4, 2, 3, 0, 1));
    m = vi_max(m, __builtin_shufflevector(m, m, 1, 0, 3, 2));
    k->fast = rec[SPLAT_STEP] >= 0 && (float)(m[0] - 1) * rec[SPLAT_STEP] <= SPLAT_STEP_MAX;
    if (!k->fast)
        return;
    const vf LB = vf_set1(SPLAT_LOG2E * rec[SPLAT_CB]), LC = vf_set1(SPLAT_LOG2E * rec[SPLAT_CC]);
    vf dy0;
    memcpy(&dy0, k->dy, sizeof dy0);
    vf ec0 = splat_exp2_fine(LB * k->dx[0]), er0 = splat_exp2_fine(LC * (dy0 - vf_set1(0.5f)));
    /* the offsets 2^(-4 LB), 2^(-8 LB), 2^(-4 LC), 2^(-8 LC); the 12-step ones are products */
    vf off = splat_exp2_fine(__builtin_shufflevector(LB, LC, 0, 1, 4, 5) *
                             (vf){-4.0f, -8.0f, -4.0f, -8.0f});
    const float ecq[3] = {off[0], off[1], off[0] * off[1]};
    const float erb[3] = {off[2], off[3], off[2] * off[3]};
    k->ec[0] = ec0;
    memcpy(k->er, &er0, sizeof er0);
    for (int q = 1; q < SPLAT_NGRP; q++) {
        k->ec[q] = ec0 * vf_set1(ecq[q - 1]);
        vf er = er0 * vf_set1(erb[q - 1]);
        memcpy(k->er + SPLAT_VL * q, &er, sizeof er);
    }
}

/* Whether column group q (len[q] > 0) goes the fast way; if so *oG is o G on row j0[q] (the
 * recurrence carries the opacity along: alpha = min(0.99, oG)). */
SPLAT_INLINE int splat_group_fast(const splat_key *k, int q, vf op, vf *oG)
{
    if (!k->fast)
        return 0;
    int ya = k->j0[q], yb = ya + k->len[q] - 1;
    vf ta = splat_power(k, q, ya), tb = splat_power(k, q, yb);
    if (vi_any((ta < vf_set1(SPLAT_T_START)) | (tb < vf_set1(SPLAT_T_START))))
        return 0;
    *oG = op * splat_exp2_core(ta);
    return 1;
}

/* One step of the fast way: G on the next row. */
SPLAT_INLINE vf splat_step(vf G, vf ec, const float *er) { return G * (ec * vf_load1(er)); }

/* Fills k for the record at the tile whose top-left pixel is (x0, y0); returns 0 when no pixel of
 * the tile can reach alpha 1/255. The rows of the four column groups are found branch-free. */
SPLAT_INLINE int splat_key_setup(const float *rec, int x0, int y0, splat_key *k)
{
    _Static_assert(SPLAT_NGRP == 4, "splat_reduce_each reduces four column groups");
    const float u = rec[SPLAT_U], v = rec[SPLAT_V], ex = rec[SPLAT_EXTX], ey = rec[SPLAT_EXTY];
    if (rec[SPLAT_K] < 0 || u + ex < (float)x0 + 0.5f ||
        u - ex > (float)x0 + ((float)E3G_SPLAT_TILE - 0.5f) || v + ey < (float)y0 + 0.5f ||
        v - ey > (float)y0 + ((float)E3G_SPLAT_TILE - 0.5f))
        return 0; /* the ellipse's box misses the tile's pixel centres */
    const vf A = vf_set1(rec[SPLAT_CA]), B = vf_set1(rec[SPLAT_CB]), C = vf_set1(rec[SPLAT_CC]);
    const vf CK = vf_set1(rec[SPLAT_CC] * rec[SPLAT_K]), D = vf_set1(rec[SPLAT_DET]);
    const vf iC = vf_set1(rec[SPLAT_IC]), uu = vf_set1(u), zero = vf_set1(0.0f);
    const vf vy = vf_set1(v - ((float)y0 + 0.5f)); /* row j's centre is v - dy = y0 + j + 0.5 */
    vf top[SPLAT_NGRP], bot[SPLAT_NGRP];
    for (int q = 0; q < SPLAT_NGRP; q++) {
        vf dx = uu - splat_lane_centres(x0 + SPLAT_VL * q), dx2 = dx * dx;
        k->dx[q] = dx;
        k->adx[q] = (A * dx2) * vf_set1(-0.5f * SPLAT_LOG2E);
        /* column dx meets the ellipse at dy = (-B dx +- sqrt(C K - det dx^2)) / C, i.e. at rows
         * j = vy + (B dx -+ sqrt(...)) / C; widened by 0.1% + 0.02 px */
        vf disc = CK - D * dx2;
        vf hw = (vf_sqrt(vf_max(disc, zero)) * iC) * vf_set1(1.001f) + vf_set1(0.02f);
        vf cen = vy + (B * dx) * iC;
        vi miss = disc < zero;
        top[q] = vf_sel(miss, vf_set1(64.0f), cen - hw);
        bot[q] = vf_sel(miss, vf_set1(-64.0f), cen + hw);
    }
    /* rows [ceil(top), floor(bot)] per group, clamped to the tile; the conversions round up at
     * worst (x + 32 may round to the next integer): one row more, never one less */
    vf t = vf_min(vf_max(splat_reduce_each(top, 0), zero), vf_set1(16.0f));
    vf b = vf_min(vf_max(splat_reduce_each(bot, 1), vf_set1(-1.0f)), vf_set1(15.5f));
    vi j0 = vi_set1(32) - __builtin_convertvector(vf_set1(32.0f) - t, vi);
    vi j1 = __builtin_convertvector(b + vf_set1(32.0f), vi) - vi_set1(32);
    if (rec[SPLAT_IC] < 0) /* not an ellipse (see preprocess4): every row of every group */
        j0 = vi_set1(0), j1 = vi_set1(E3G_SPLAT_TILE - 1);
    vi len = j1 - j0 + vi_set1(1);
    len &= len > vi_set1(0);
    if (!vi_any(len != vi_set1(0)))
        return 0;
    memcpy(k->j0, &j0, sizeof j0);
    memcpy(k->len, &len, sizeof len);
    for (int r = 0; r < E3G_SPLAT_TILE / SPLAT_VL; r++) { /* row terms, 4 rows at a time */
        vf dy = vf_set1(v) - splat_lane_centres(y0 + SPLAT_VL * r);
        vf bl = (B * dy) * vf_set1(SPLAT_LOG2E);
        vf cl = ((C * dy) * dy) * vf_set1(-0.5f * SPLAT_LOG2E);
        memcpy(k->bl + SPLAT_VL * r, &bl, sizeof bl);
        memcpy(k->cl + SPLAT_VL * r, &cl, sizeof cl);
        memcpy(k->dy + SPLAT_VL * r, &dy, sizeof dy);
    }
    splat_key_fast(rec, k);
    return 1;
}

/* splat_proj for four Gaussians, lane l holding Gaussian i + l (the last one again in lanes
 * >= count). The one projection: splat_project is lane 0 of it, so forward and backward see the
 * same bits. The 3D covariance is g->cov3 where that is set (scale and rot unread), else
 * Rq S^2 Rq^T. Returns the lanes in front of the near plane (-1) and the others (0). */
typedef struct splat_proj4 {
    vf pos[3], scale[3], rot[4]; /* the inputs, as loaded (scale, rot zeros with g->cov3) */
    vf t[3], tc[2];
    vi clamp_x, clamp_y;
    vf J[4], M[6], cov3[6], Rq[9], qn[4];
    vf a, b, c;
} splat_proj4;

vi splat_project4(const splat_cam *sc, const e3g_gaussians *g, int64_t i, int count,
                  splat_proj4 *p);

/* Lane l of p4 as a splat_proj. */
void splat_proj_lane(const splat_proj4 *p4, int l, splat_proj *p);

/* Multiversioned tile loops: an AVX2 clone where the CPU has it (same bits, see above). */
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__) && !defined(__SANITIZE_ADDRESS__)
#define SPLAT_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define SPLAT_CLONES
#endif

#endif

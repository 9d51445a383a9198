/* splat_forward.c — the forward pass of the splat rasterizer, step for step as the reference's
 * forward.cu + rasterizer_impl.cu: project every Gaussian (parallel, static chunks; the 3D
 * covariance from scale and rotation or precomputed, see splat_project4), order the
 * (tile, Gaussian) pairs by (tile, depth, index), and blend each 16x16 tile front to back on its
 * own (tiles in parallel, 4 pixels per vector op). It keeps in the workspace what
 * splat_backward.c replays; it computes no gradients. */
#include "splat_common.h"

#include "log.h"
#include "threads.h"

#include <math.h>
#include <stdatomic.h>
#include <stdlib.h>

#define TS E3G_SPLAT_TILE
#define NGRP SPLAT_NGRP

/* ---- workspace sizing ------------------------------------------------------------------- */

static void ensure_gaussians(e3g_splat_ws *ws, int64_t n)
{
    if (n <= ws->cap_g && ws->rec)
        return;
    int64_t c;
    c = 0, e3g_splat_grow((void **)&ws->rec, &c, n, sizeof(float) * SPLAT_REC);
    c = 0, e3g_splat_grow((void **)&ws->srec, &c, n, sizeof(float) * SPLAT_REC);
    c = 0, e3g_splat_grow((void **)&ws->rect, &c, n, sizeof(int32_t) * 4);
    c = 0, e3g_splat_grow((void **)&ws->srect, &c, n, sizeof(int32_t) * 4);
    c = 0, e3g_splat_grow((void **)&ws->soff, &c, n, sizeof(uint32_t));
    c = 0, e3g_splat_grow((void **)&ws->offset, &c, n + 1, sizeof(int64_t));
    c = 0, e3g_splat_grow((void **)&ws->depth_key, &c, n, sizeof(uint32_t));
    c = 0, e3g_splat_grow((void **)&ws->order, &c, n, sizeof(uint32_t));
    c = 0, e3g_splat_grow((void **)&ws->sort_a, &c, n, sizeof(uint64_t));
    c = 0, e3g_splat_grow((void **)&ws->sort_b, &c, n, sizeof(uint64_t));
    ws->cap_g = n;
}

static void ensure_keys(e3g_splat_ws *ws, int64_t nk)
{
    if (nk <= ws->cap_k && ws->list)
        return;
    int64_t c;
    c = 0, e3g_splat_grow((void **)&ws->list, &c, nk, sizeof(splat_keyref));
    free(ws->slots); /* backward allocates it on first use */
    ws->slots = NULL;
    ws->cap_k = nk;
}

static void ensure_image(e3g_splat_ws *ws, int64_t tiles, int64_t pixels)
{
    int64_t c;
    if (tiles + 1 > ws->cap_t || !ws->tile_start) {
        c = 0, e3g_splat_grow((void **)&ws->tile_start, &c, tiles + 1, sizeof(uint32_t));
        ws->cap_t = tiles + 1;
    }
    if (pixels > ws->cap_p || !ws->t_final) {
        c = 0, e3g_splat_grow((void **)&ws->t_final, &c, pixels, sizeof(float));
        c = 0, e3g_splat_grow((void **)&ws->n_contrib, &c, pixels, sizeof(int32_t));
        ws->cap_p = pixels;
    }
}

/* ---- preprocessing: one Gaussian at a time (reference preprocessCUDA) -------------------- */

typedef struct pre_ctx {
    e3g_splat_ws *ws;
    const e3g_gaussians *g;
    splat_cam sc;
    atomic_int bad; /* some Gaussian failed the parameter checks */
} pre_ctx;

SPLAT_INLINE vi vi_trunc(vf x) { return __builtin_convertvector(x, vi); } /* as C's (int) */
/* floor / ceil of x in [-2^30, 2^30] */
SPLAT_INLINE vi vi_floor(vf x)
{
    vi i = vi_trunc(x);
    return i + (__builtin_convertvector(i, vf) > x); /* true is -1 */
}
SPLAT_INLINE vi vi_ceil(vf x)
{
    vi i = vi_trunc(x);
    return i - (__builtin_convertvector(i, vf) < x);
}

/* Transposes the 4 x 4 block (rows a..d: one field each, lane l = Gaussian l). */
SPLAT_INLINE void transpose4(vf v[4])
{
    vf ab0 = __builtin_shufflevector(v[0], v[1], 0, 4, 1, 5);
    vf ab1 = __builtin_shufflevector(v[0], v[1], 2, 6, 3, 7);
    vf cd0 = __builtin_shufflevector(v[2], v[3], 0, 4, 1, 5);
    vf cd1 = __builtin_shufflevector(v[2], v[3], 2, 6, 3, 7);
    v[0] = __builtin_shufflevector(ab0, cd0, 0, 1, 4, 5);
    v[1] = __builtin_shufflevector(ab0, cd0, 2, 3, 6, 7);
    v[2] = __builtin_shufflevector(ab1, cd1, 0, 1, 4, 5);
    v[3] = __builtin_shufflevector(ab1, cd1, 2, 3, 6, 7);
}

/* Projects Gaussians i .. i + count - 1 (count <= 4) into their records and tile rectangles,
 * four at a time; offset[j + 1] receives the number of tiles Gaussian j touches (0: culled). The
 * reference's getRect is computed in its pixel coordinates (pixel i sampled at i: ours - 0.5). */
static void preprocess4(pre_ctx *c, int64_t i, int count)
{
    e3g_splat_ws *ws = c->ws;
    const e3g_gaussians *g = c->g;
    splat_proj4 p;
    vi live = splat_project4(&c->sc, g, i, count, &p);
    const vf zero = vf_set1(0.0f), one = vf_set1(1.0f), ts = vf_set1((float)TS);
    vf det = p.a * p.c - p.b * p.b;
    live &= det != zero;
    /* a negative definite 2D covariance (det > 0, a < 0) has no pixel with power <= 0 (the
     * reference draws none): culled, before its NaN extents below could list tiles. Only a
     * precomputed 3D covariance that is not positive semi-definite can give one (a >= 0.3
     * otherwise), so the scale / rotation path is unchanged. */
    live &= (det < zero) | (p.a > zero);
    vf det_inv = one / det;
    vf mid = vf_set1(0.5f) * (p.a + p.c);
    vf disc = vf_sqrt(vf_max(vf_set1(E3G_SPLAT_LAMBDA_FLOOR), mid * mid - det));
    vf lmax = vf_max(mid + disc, mid - disc);
    vf rad = vf_min(vf_set1(E3G_SPLAT_RADIUS_SIGMAS) * vf_sqrt(lmax), vf_set1(1e9f));
    vi radius = vi_ceil(rad);
    vf tz = p.t[2];
    vf u = vf_set1(c->sc.fx) * p.t[0] / tz + vf_set1(c->sc.cx);
    vf v = vf_set1(c->sc.fy) * p.t[1] / tz + vf_set1(c->sc.cy);
    /* getRect, clamped to the tile grid */
    const vi tx = vi_set1(ws->tiles_x), ty = vi_set1(ws->tiles_y), z0 = vi_set1(0);
    vf rr = __builtin_convertvector(radius, vf), pu = u - vf_set1(0.5f), pv = v - vf_set1(0.5f);
    const vf big = vf_set1(1e9f);
    vi r0 = vi_min(vi_max(vi_trunc(vf_min(vf_max((pu - rr) / ts, -big), big)), z0), tx);
    vi r1 = vi_min(vi_max(vi_trunc(vf_min(vf_max((pv - rr) / ts, -big), big)), z0), ty);
    vi r2 = vi_min(vi_max(vi_trunc(vf_min(vf_max((pu + rr + vf_set1(TS - 1)) / ts, -big), big)),
                          z0), tx);
    vi r3 = vi_min(vi_max(vi_trunc(vf_min(vf_max((pv + rr + vf_set1(TS - 1)) / ts, -big), big)),
                          z0), ty);
    live &= (radius > z0) & (r2 > r0) & (r3 > r1);
    vf op, col[3];
    const vf *pos = p.pos, *sca = p.scale, *rot = p.rot; /* as the projection loaded them */
    for (int l = 0; l < SPLAT_VL; l++) {
        int64_t j = i + (l < count ? l : count - 1);
        op[l] = g->opacity[j];
        for (int k = 0; k < 3; k++)
            col[k][l] = g->rgb[3 * j + k];
    }
    /* e3g_splat_validate_gaussians' tests: finite (x - x is 0 only for finite x), scale >= 0,
     * |q|^2 >= 1e-20 (the same sum), 0 <= o <= 1; with precomputed covariances, those finite in
     * place of the scale and rotation tests */
    vi ok = (op - op == zero) & (op >= zero) & (op <= one);
    for (int k = 0; k < 3; k++)
        ok &= (col[k] - col[k] == zero) & (pos[k] - pos[k] == zero);
    if (g->cov3) {
        for (int k = 0; k < 6; k++)
            ok &= p.cov3[k] - p.cov3[k] == zero;
    } else {
        for (int k = 0; k < 3; k++)
            ok &= (sca[k] - sca[k] == zero) & (sca[k] >= zero);
        for (int k = 0; k < 4; k++)
            ok &= rot[k] - rot[k] == zero;
        ok &= rot[0] * rot[0] + rot[1] * rot[1] + rot[2] * rot[2] + rot[3] * rot[3] >=
              vf_set1(1e-20f);
    }
    if (vi_any(~ok))
        atomic_store_explicit(&c->bad, 1, memory_order_relaxed);
    vf A = p.c * det_inv, B = -p.b * det_inv, C = p.a * det_inv;
    /* alpha >= 1/255 needs d^T conic d <= 2 ln(255 o); the enlarged bound and the margins of
     * splat_key_setup cover float rounding of the lane tests; -1: can never reach 1/255, and
     * then no pixel takes the splat */
    vf K = vf_set1(-1.0f);
    for (int l = 0; l < SPLAT_VL; l++)
        if (op[l] * 255.0f > 1.0f)
            K[l] = 2.0f * logf(op[l] * 255.0f) * 1.002f + 1e-3f;
    vi reach = K >= zero, ell = det > zero;
    live &= reach;
    /* 1 / C and the conic's determinant (1 / det) for the column chords; 1 / C = -1 marks the
     * (float-rounding) case det < 0, where the conic is no ellipse and every pixel of the
     * splat's tiles is evaluated, as the reference evaluates every pixel */
    vf IC = vf_sel(ell, one / C, vf_set1(-1.0f));
    /* rows |dy| > sqrt(K cov_yy) miss the ellipse d^T conic d <= K (cov = conic^-1), columns
     * |dx| > sqrt(K cov_xx) likewise; infinite (nothing skipped) when it is no ellipse */
    const vf inf = vf_set1(INFINITY);
    vf ey = vf_sel(ell, vf_sqrt(K * p.c) * vf_set1(1.001f) + vf_set1(0.02f), inf);
    vf ex = vf_sel(ell, vf_sqrt(K * p.a) * vf_set1(1.001f) + vf_set1(0.02f), inf);
    /* the row recurrence (splat_key): in the tiles listed below |dx| <= EXTX + 20 and
     * |dy| <= EXTY + 20 px, so its factors' arguments stay within +-60 where these bounds hold;
     * on the pixels evaluated |dx| <= EXTX + 4, |dy - 1/2| <= EXTY + 1.5, which bounds one step's
     * exponent terms */
    vf lb = vf_abs(vf_set1(SPLAT_LOG2E) * B), lc = vf_abs(vf_set1(SPLAT_LOG2E) * C);
    vi stepok = ell & (lb * (ex + vf_set1(20.0f)) <= vf_set1(60.0f)) &
                (lc * (ey + vf_set1(20.0f)) <= vf_set1(60.0f));
    vf step = vf_sel(stepok, lb * (ex + vf_set1(4.0f)) + lc * (ey + vf_set1(1.5f)),
                     vf_set1(-1.0f));
    /* only the tiles whose pixel centres the ellipse's box meets: splat_key_setup rejects the
     * others by the same test, so leaving them out of the lists changes no pixel (widened by
     * 0.01 px for the rounding of these divisions) */
    const vf e1 = vf_set1(0.01f), lo = vf_set1(-2.0f);
    const vf hx = vf_set1((float)ws->tiles_x + 2.0f), hy = vf_set1((float)ws->tiles_y + 2.0f);
    vf ex1 = ex + e1, ey1 = ey + e1;
    vi t0 = vi_ceil(vf_min(vf_max((u - ex1 - vf_set1(TS - 0.5f)) / ts, lo), hx));
    vi t1 = vi_floor(vf_min(vf_max((u + ex1 - vf_set1(0.5f)) / ts, lo), hx)) + vi_set1(1);
    vi t2 = vi_ceil(vf_min(vf_max((v - ey1 - vf_set1(TS - 0.5f)) / ts, lo), hy));
    vi t3 = vi_floor(vf_min(vf_max((v + ey1 - vf_set1(0.5f)) / ts, lo), hy)) + vi_set1(1);
    r0 = vi_sel(ell, vi_max(r0, t0), r0), r1 = vi_sel(ell, vi_max(r1, t2), r1);
    r2 = vi_sel(ell, vi_min(r2, t1), r2), r3 = vi_sel(ell, vi_min(r3, t3), r3);
    live &= (r2 > r0) & (r3 > r1);
    r0 &= live, r1 &= live, r2 &= live, r3 &= live; /* culled: an empty rectangle */
    vf rows[4][4] = {{u, v, A, B}, {C, op, col[0], col[1]}, {col[2], tz, K, IC},
                     {det_inv, ey, ex, step}};
    for (int b = 0; b < 4; b++)
        transpose4(rows[b]);
    vf rect[4] = {(vf)r0, (vf)r1, (vf)r2, (vf)r3};
    transpose4(rect);
    for (int l = 0; l < count; l++) {
        int64_t j = i + l;
        for (int b = 0; b < 4; b++) /* 64-byte aligned, read back only after the sort */
            splat_stream4(ws->rec + SPLAT_REC * j + 4 * b, rows[b][l]);
        splat_stream4((float *)(ws->rect + 4 * j), rect[l]);
        float zl = tz[l];
        memcpy(&ws->depth_key[j], &zl, sizeof zl); /* positive floats order like their bits */
        ws->offset[j + 1] = live[l] ? (int64_t)(r2[l] - r0[l]) * (r3[l] - r1[l]) : 0;
    }
}

static void gather_range(void *vctx, int64_t b, int64_t e, int64_t ci)
{
    (void)ci;
    e3g_splat_ws *ws = vctx;
    for (int64_t k = b; k < e; k++) {
        if (k + 16 < e) { /* random reads: keep several in flight */
            uint32_t gp = (uint32_t)ws->sorted[k + 16];
            __builtin_prefetch(ws->rec + (size_t)SPLAT_REC * gp);
            __builtin_prefetch(ws->rect + 4 * gp);
            __builtin_prefetch(ws->offset + gp);
        }
        uint32_t gi = (uint32_t)ws->sorted[k]; /* the Gaussian of depth rank k */
        memcpy(ws->srec + (size_t)SPLAT_REC * k, ws->rec + (size_t)SPLAT_REC * gi,
               sizeof(float) * SPLAT_REC);
        memcpy(ws->srect + 4 * k, ws->rect + 4 * gi, sizeof(int32_t) * 4);
        ws->soff[k] = (uint32_t)ws->offset[gi];
    }
}

static void preprocess_range(void *vctx, int64_t b, int64_t e, int64_t ci)
{
    (void)ci;
    for (int64_t i = b; i < e; i += SPLAT_VL)
        preprocess4(vctx, i, e - i < SPLAT_VL ? (int)(e - i) : SPLAT_VL);
    splat_stream_fence(); /* the streamed records are visible before the loop reports done */
}

/* ---- ordering: depth sort of the visible Gaussians, then a stable bucket pass by tile ------ */

/* Stable LSD radix sort of the visible Gaussians ws->order[0..m) by ws->depth_key[order[k]] into
 * ws->sorted (depth << 32 | index, by depth, then index), 8-bit digits (256
 * buckets: the scatter's write streams stay in L1; a digit every key shares is skipped, as the
 * exponent byte of depths within a factor of two usually is), in
 * parallel over fixed chunks: each chunk counts its digits, a serial prefix (digit-major, then
 * chunk) places every chunk's run of each digit, and each chunk scatters its keys in its own
 * order: the same order as one serial pass, for any thread count. */
#define SORT_CHUNK 16384
#define SORT_DIGITS 256
#define SORT_BITS 8

typedef struct sort_ctx {
    e3g_splat_ws *ws;
    const uint64_t *src;
    uint64_t *dst;
    int shift, first;
} sort_ctx;

/* The items are depth bits << 32 | Gaussian index: one array, so one write stream per digit. */
static void sort_count(void *vctx, int64_t b, int64_t e, int64_t ci)
{
    const sort_ctx *c = vctx;
    e3g_splat_ws *ws = c->ws;
    int64_t *h = ws->sort_hist + ci * SORT_DIGITS;
    memset(h, 0, sizeof(int64_t) * SORT_DIGITS);
    uint64_t *src = (uint64_t *)c->src;
    for (int64_t k = b; k < e; k++) {
        if (c->first) /* the items in visible order, made on the first pass */
            src[k] = (uint64_t)ws->depth_key[ws->order[k]] << 32 | ws->order[k];
        h[(src[k] >> (32 + c->shift)) & (SORT_DIGITS - 1)]++;
    }
}

static void sort_scatter(void *vctx, int64_t b, int64_t e, int64_t ci)
{
    const sort_ctx *c = vctx;
    int64_t *pos = c->ws->sort_hist + ci * SORT_DIGITS; /* now this chunk's next place */
    for (int64_t k = b; k < e; k++)
        c->dst[pos[(c->src[k] >> (32 + c->shift)) & (SORT_DIGITS - 1)]++] = c->src[k];
}

static void sort_by_depth(e3g_splat_ws *ws, int64_t m)
{
    int64_t nch = e3g_parallel_chunks(m, SORT_CHUNK);
    e3g_splat_grow((void **)&ws->sort_hist, &ws->cap_sh, nch * SORT_DIGITS, sizeof(int64_t));
    uint64_t *src = ws->sort_a, *dst = ws->sort_b;
    for (int shift = 0; shift < 32; shift += SORT_BITS) {
        sort_ctx c = {ws, src, dst, shift, shift == 0};
        e3g_parallel_for(m, SORT_CHUNK, sort_count, &c);
        int64_t sum = 0, maxb = 0;
        for (int d = 0; d < SORT_DIGITS; d++) {
            int64_t before = sum;
            for (int64_t ch = 0; ch < nch; ch++) {
                int64_t *h = ws->sort_hist + ch * SORT_DIGITS + d, cnt = *h;
                *h = sum;
                sum += cnt;
            }
            maxb = sum - before > maxb ? sum - before : maxb;
        }
        if (maxb == m)
            continue; /* every key has this digit: the pass would not move anything */
        e3g_parallel_for(m, SORT_CHUNK, sort_scatter, &c);
        uint64_t *t = src; src = dst; dst = t;
    }
    ws->sorted = src; /* the gather reads the Gaussian of each rank from the low bits */
}

/* Fills tile_start and list: for each tile, the depth ranks of its Gaussians in order (ties by
 * index, since the depth sort is stable over index order), each with its slot: the
 * key's index in Gaussian order. In parallel over fixed chunks of the depth order: each chunk
 * counts its keys per tile, a serial prefix (tile-major, then chunk) gives every chunk its place in
 * each tile, and each chunk writes its keys there in its own order: the same list as one pass. */
#define BIN_CHUNK 16384

typedef struct bin_ctx {
    e3g_splat_ws *ws;
    int64_t ntiles;
} bin_ctx;

static void bin_count(void *vctx, int64_t b, int64_t e, int64_t ci)
{
    const bin_ctx *c = vctx;
    e3g_splat_ws *ws = c->ws;
    uint32_t *cnt = ws->chunk_cnt + ci * c->ntiles;
    memset(cnt, 0, sizeof(uint32_t) * (size_t)c->ntiles);
    for (int64_t k = b; k < e; k++) {
        const int32_t *r = ws->srect + 4 * k;
        for (int y = r[1]; y < r[3]; y++)
            for (int x = r[0]; x < r[2]; x++)
                cnt[(int64_t)y * ws->tiles_x + x]++;
    }
}

static void bin_write(void *vctx, int64_t b, int64_t e, int64_t ci)
{
    const bin_ctx *c = vctx;
    e3g_splat_ws *ws = c->ws;
    uint32_t *pos = ws->chunk_cnt + ci * c->ntiles; /* now this chunk's next slot per tile */
    for (int64_t k = b; k < e; k++) {
        const int32_t *r = ws->srect + 4 * k;
        uint32_t slot = ws->soff[k];
        for (int y = r[1]; y < r[3]; y++)
            for (int x = r[0]; x < r[2]; x++) {
                uint32_t p = pos[(int64_t)y * ws->tiles_x + x]++;
                ws->list[p] = (splat_keyref){(uint32_t)k, slot++};
            }
    }
}

static void bin_tiles(e3g_splat_ws *ws, int64_t m)
{
    bin_ctx c = {.ws = ws, .ntiles = (int64_t)ws->tiles_x * ws->tiles_y};
    int64_t nch = e3g_parallel_chunks(m, BIN_CHUNK);
    e3g_splat_grow((void **)&ws->chunk_cnt, &ws->cap_cc, nch * c.ntiles, sizeof(uint32_t));
    e3g_parallel_for(m, BIN_CHUNK, bin_count, &c);
    uint32_t sum = 0;
    for (int64_t t = 0; t < c.ntiles; t++) {
        ws->tile_start[t] = sum;
        for (int64_t ch = 0; ch < nch; ch++) {
            uint32_t *cc = ws->chunk_cnt + ch * c.ntiles + t, n = *cc;
            *cc = sum;
            sum += n;
        }
    }
    ws->tile_start[c.ntiles] = sum;
    e3g_parallel_for(m, BIN_CHUNK, bin_write, &c);
}

/* ---- blending: one tile, front to back (reference renderCUDA) ---------------------------- */

typedef struct fwd_ctx {
    e3g_splat_ws *ws;
    const float *bg;
    float *rgb, *alpha, *depth;
} fwd_ctx;

/* The tile's pixels in lane groups, flat index 16 q + y for column group q, row y (a splat's
 * pixels are visited column group by column group). stop: the list index of the splat at which
 * the pixel stopped (T would fall below 1e-4), or INT32_MAX while it runs; the pixel blends every
 * splat before it that reaches 1/255. */
#define NLG (NGRP * TS)
typedef struct tile_px {
    vf T, C[3];
} tile_px;

typedef struct tile_state {
    tile_px px[NLG];
    vf D[NLG];
    vi stop[NLG], done[NLG];
    float min_t; /* a lower bound of every T of the tile (see SAFE_T) */
} tile_state;

static int tile_all_done(const tile_state *s)
{
    vi live = vi_set1(0);
    for (int i = 0; i < NLG; i++)
        live |= ~s->done[i];
    return !vi_any(live);
}

/* What one splat blends: its colour, depth, list index and the constants of the loop. */
typedef struct blend_src {
    vf col[3], z, op;
    int jj;
} blend_src;

/* Blends alpha a (where ok) into lane group g, front to back. Lanes that do not take it add +0
 * and multiply T by 1, which leaves them bit-unchanged. Checked: the done / stop bookkeeping;
 * unchecked (the tile's T is >= SAFE_T everywhere, so no pixel is done and none can stop now):
 * none, but the new T joins *mn, the tile's running minimum. */
SPLAT_INLINE void blend_px(tile_state *s, int g, vf a, vi ok, const blend_src *b, int with_depth,
                           int checked, vf *mn)
{
    const vf one = vf_set1(1.0f);
    tile_px *p = &s->px[g];
    vf T = p->T;
    vi take = (a >= vf_set1(E3G_SPLAT_ALPHA_MIN)) & ok;
    if (checked)
        take &= ~s->done[g];
    vf at = vf_and(take, a);
    vf Tn = T * (one - at);
    if (checked) {
        vi stop = take & (Tn < vf_set1(E3G_SPLAT_T_MIN)); /* on taken lanes Tn = T (1 - a) */
        if (__builtin_expect(vi_any(stop), 0)) { /* rare: the bookkeeping only here */
            s->done[g] |= stop;
            s->stop[g] = vi_sel(stop, vi_set1(b->jj), s->stop[g]);
            at = vf_andnot(stop, at);
            Tn = vf_sel(stop, T, Tn);
        }
    } else {
        *mn = vf_min(*mn, Tn);
    }
    vf w = at * T;
    for (int ch = 0; ch < 3; ch++)
        p->C[ch] += b->col[ch] * w;
    if (with_depth)
        s->D[g] += b->z * w;
    p->T = Tn;
}

/* A pixel stops where T (1 - alpha) < 1e-4 with alpha <= 0.99, so only below T = 0.01 (0.011
 * covers the rounding of 1 - 0.99f and of the product): while every T of a tile is above it, no
 * pixel of it is done (tile_init marks the pixels outside the image done, and sets min_t 0 there)
 * and the next splat cannot stop one. */
#define SAFE_T 0.011f

SPLAT_INLINE void blend_groups(tile_state *s, const splat_key *k, const blend_src *b,
                               int with_depth, int checked)
{
    const vf amax = vf_set1(E3G_SPLAT_ALPHA_MAX), zero = vf_set1(0.0f);
    const vi all = vi_set1(-1);
    vf mn = vf_set1(1.0f);
    for (int q = 0; q < NGRP; q++) {
        int y = k->j0[q], end = y + k->len[q];
        vf G;
        if (y >= end)
            continue;
        if (splat_group_fast(k, q, b->op, &G)) {
            for (; y < end; y++) {
                vf a = vf_min(amax, G);
                G = splat_step(G, k->ec[q], k->er + y);
                blend_px(s, TS * q + y, a, all, b, with_depth, checked, &mn);
            }
        } else {
            for (; y < end; y++) {
                vf power = splat_power(k, q, y); /* > 0 is skipped, as alpha 0 is */
                vf a = vf_min(amax, b->op * splat_exp2(power));
                blend_px(s, TS * q + y, a, power <= zero, b, with_depth, checked, &mn);
            }
        }
    }
    if (!checked)
        s->min_t = splat_minf(s->min_t, vf_hmin(mn));
}

/* Blends one Gaussian (record rec, list index jj within the tile) into the tile state over the
 * pixels splat_key_setup names, alpha = min(0.99, o G). The cap is always applied: for o <= 0.99
 * it is a no-op (o G <= 0.99 where power <= 0, G <= 1 there). */
SPLAT_INLINE void blend_one(tile_state *s, const float *rec, int jj, int x0, int y0,
                            int with_depth)
{
    splat_key k;
    if (!splat_key_setup(rec, x0, y0, &k))
        return;
    const blend_src b = {.col = {vf_set1(rec[SPLAT_R]), vf_set1(rec[SPLAT_G]),
                                 vf_set1(rec[SPLAT_B])},
                         .z = vf_set1(rec[SPLAT_Z]), .op = vf_set1(rec[SPLAT_OP]), .jj = jj};
    if (s->min_t >= SAFE_T)
        blend_groups(s, &k, &b, with_depth, 0);
    else
        blend_groups(s, &k, &b, with_depth, 1);
}

/* stop is read only where done is set, which also sets stop; D only where depth is asked for. */
static void tile_init(tile_state *s, int x0, int y0, int W, int H, int with_depth)
{
    int full = x0 + TS <= W && y0 + TS <= H;
    s->min_t = full ? 1.0f : 0.0f; /* pixels outside start done: keep the bookkeeping */
    for (int q = 0; q < NGRP; q++)
        for (int y = 0; y < TS; y++) {
            int g = TS * q + y;
            s->px[g].T = vf_set1(1.0f);
            s->px[g].C[0] = s->px[g].C[1] = s->px[g].C[2] = vf_set1(0.0f);
            if (with_depth)
                s->D[g] = vf_set1(0.0f);
            s->done[g] = vi_set1(0);
            if (!full) /* pixels outside the image start done */
                for (int l = 0; l < SPLAT_VL; l++)
                    s->done[g][l] = (x0 + SPLAT_VL * q + l >= W || y0 + y >= H) ? -1 : 0;
        }
}

/* n_contrib: the splats of the tile list a pixel considered, [0, stop) or all `count` of them; the
 * backward replays those that reach 1/255 there, exactly the ones blended. */
static void tile_store(const fwd_ctx *c, const tile_state *s, int x0, int y0, int32_t count)
{
    e3g_splat_ws *ws = c->ws;
    int W = ws->cam.width, H = ws->cam.height;
    if (x0 + TS <= W && y0 + TS <= H) { /* a whole tile: four pixels at a time */
        const vf bg0 = vf_set1(c->bg[0]), bg1 = vf_set1(c->bg[1]), bg2 = vf_set1(c->bg[2]);
        const vi cnt = vi_set1(count);
        for (int y = 0; y < TS; y++)
            for (int q = 0; q < NGRP; q++) {
                const tile_px *p = &s->px[TS * q + y];
                int64_t pix = (int64_t)(y0 + y) * W + x0 + SPLAT_VL * q;
                vf T = p->T, one_t = vf_set1(1.0f) - T;
                splat_store_rgb4(c->rgb + 3 * pix, p->C[0] + T * bg0, p->C[1] + T * bg1,
                                 p->C[2] + T * bg2);
                if (c->alpha)
                    memcpy(c->alpha + pix, &one_t, sizeof one_t);
                if (c->depth)
                    memcpy(c->depth + pix, &s->D[TS * q + y], sizeof(vf));
                memcpy(ws->t_final + pix, &T, sizeof T);
                vi nc = vi_sel(s->done[TS * q + y], s->stop[TS * q + y], cnt);
                memcpy(ws->n_contrib + pix, &nc, sizeof nc);
            }
        return;
    }
    for (int y = 0; y < TS && y0 + y < H; y++)
        for (int x = 0; x < TS && x0 + x < W; x++) {
            int g = TS * (x / SPLAT_VL) + y, l = x % SPLAT_VL;
            int64_t pix = (int64_t)(y0 + y) * W + x0 + x;
            float T = s->px[g].T[l];
            for (int ch = 0; ch < 3; ch++)
                c->rgb[3 * pix + ch] = s->px[g].C[ch][l] + T * c->bg[ch];
            if (c->alpha)
                c->alpha[pix] = 1.0f - T;
            if (c->depth)
                c->depth[pix] = s->D[g][l];
            ws->t_final[pix] = T;
            ws->n_contrib[pix] = s->done[g][l] ? s->stop[g][l] : count;
        }
}

SPLAT_CLONES static void raster_range(void *vctx, int64_t b, int64_t e, int64_t ci)
{
    (void)ci;
    const fwd_ctx *c = vctx;
    e3g_splat_ws *ws = c->ws;
    tile_state s;
    for (int64_t t = b; t < e; t++) {
        int x0 = (int)(t % ws->tiles_x) * TS, y0 = (int)(t / ws->tiles_x) * TS;
        tile_init(&s, x0, y0, ws->cam.width, ws->cam.height, c->depth != NULL);
        uint32_t start = ws->tile_start[t], end = ws->tile_start[t + 1];
        for (uint32_t j = start; j < end; j++) {
            if (((j - start) & 15) == 0 && tile_all_done(&s))
                break;
            if (j + 8 < end)
                __builtin_prefetch(ws->srec + (size_t)SPLAT_REC * ws->list[j + 8].rank);
            const float *rec = ws->srec + (size_t)SPLAT_REC * ws->list[j].rank;
            if (c->depth) /* two instances of the loop: no depth work when none is asked for */
                blend_one(&s, rec, (int)(j - start), x0, y0, 1);
            else
                blend_one(&s, rec, (int)(j - start), x0, y0, 0);
        }
        tile_store(c, &s, x0, y0, (int32_t)(end - start));
    }
}

/* ---- the pass ---------------------------------------------------------------------------- */

int e3g_splat_forward(e3g_splat_ws *ws, const e3g_camera *cam, const e3g_gaussians *g,
                      const float bg[3], float *rgb, float *alpha, float *depth, e3g_err *err)
{
    if (!ws || !rgb)
        return e3g_fail(err, "splat forward: workspace and rgb output are required");
    ws->valid = 0; /* a failed call leaves nothing for backward to use */
    if (e3g_splat_validate_args(cam, g, bg, err))
        return -1;
    int64_t n = g->n;
    ws->n = n;
    ws->pre_cov = g->cov3 != NULL;
    ws->cam = *cam;
    memcpy(ws->bg, bg, sizeof ws->bg);
    ws->tiles_x = (cam->width + TS - 1) / TS;
    ws->tiles_y = (cam->height + TS - 1) / TS;
    int64_t ntiles = (int64_t)ws->tiles_x * ws->tiles_y;
    ensure_gaussians(ws, n);
    ensure_image(ws, ntiles, (int64_t)cam->width * cam->height);

    double t0 = e3g_now();
    pre_ctx pc = {.ws = ws, .g = g};
    splat_cam_init(cam, &pc.sc);
    e3g_parallel_for(n, 2048, preprocess_range, &pc);
    if (atomic_load(&pc.bad)) { /* a bad parameter: the serial check names the first one */
        if (e3g_splat_validate_gaussians(g, err))
            return -1;
        return e3g_fail(err, "splat forward: a Gaussian parameter failed the preprocessing check "
                        "but not the serial one (internal error)");
    }
    double t1 = e3g_now();

    ws->offset[0] = 0;
    int64_t m = 0;
    for (int64_t i = 0; i < n; i++) {
        if (ws->offset[i + 1] > 0)
            ws->order[m++] = (uint32_t)i;
        ws->offset[i + 1] += ws->offset[i];
    }
    int64_t nk = ws->offset[n];
    if (nk >= (int64_t)UINT32_MAX)
        return e3g_fail(err, "splat forward: %lld (tile, Gaussian) pairs: expected fewer than "
                        "2^32 (splats too large for this image?)", (long long)nk);
    ensure_keys(ws, nk);
    double t2 = e3g_now();
    sort_by_depth(ws, m);
    e3g_parallel_for(m, 8192, gather_range, ws);
    double t3 = e3g_now();
    bin_tiles(ws, m);
    double t4 = e3g_now();

    fwd_ctx fc = {.ws = ws, .bg = bg, .rgb = rgb, .alpha = alpha, .depth = depth};
    e3g_parallel_for(ntiles, 4, raster_range, &fc);
    double t5 = e3g_now();

    ws->n_keys = nk;
    ws->n_visible = m;
    ws->stats.t_preprocess = t1 - t0;
    ws->stats.t_keys = t2 - t1;
    ws->stats.t_sort = t3 - t2;
    ws->stats.t_ranges = t4 - t3;
    ws->stats.t_raster = t5 - t4;
    ws->stats.n_visible = m;
    ws->stats.n_keys = nk;
    ws->valid = 1;
    return 0;
}

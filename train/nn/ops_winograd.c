/* ops_winograd.c — the 3x3, stride-1, pad-1 convolution through Winograd F(4x4, 3x3) (Lavin &
 * Gray 2015, points 0, +-1, +-2, infinity): each 4x4 output tile comes from a 6x6 input patch
 * with 36 multiplications per (input, output) channel pair instead of 144, the sums over input
 * channels being 36 products of (Cout x Cin) x (Cin x tiles) per image by our own register-
 * blocked kernels (gemm.c). The transforms write their tiles straight into the panel layout those
 * kernels read (nn_gemm.h: panels of 16 tiles x every channel, per image and transformed
 * element), and the kernel transform writes the packed A, so nothing is packed or copied between
 * the transforms and the products. Called by conv2d (ops_conv.c) for that shape; every other
 * shape stays on im2col.
 *   forward        Y = A^T [ (G w G^T) (.) (B^T d B) ] A, summed over input channels
 *   input grad     the same convolution of dy with the flipped, transposed kernel (writes are
 *                  per tile, so no two work items touch the same dx element)
 *   weight grad    dw = G^T [ sum over tiles (A dY A^T) (.) (B^T d B) ] G
 * The forward and the input gradient are fused per item (image, group of tile rows, part of
 * the output channels: apply), through per-thread panels; the weight gradient transforms whole
 * images into op scratch, then one product per (image, element). Work items are fixed by the
 * shapes only, and each output is the same sum in the same order whatever the split, so an
 * image gets the same bits in any batch and for any thread count; the weight gradient has one
 * partial per image, combined in image order as ops_conv.c does (so neither the thread count
 * nor a data-parallel split changes it).
 * Why F(4,3) and not F(2,3): 4x fewer multiplications instead of 2.25x, and a transformed tile
 * of 36 values per 16 outputs (2.25x the data) instead of 16 per 4 (4x), so less memory traffic
 * too; its rounding is still within ~1e-6 relative of im2col for these channel counts.
 * Rounding differs from im2col in the low bits (transform constants up to 8 and 1/24):
 * tests/train/nn/test_nn_fast.c compares the two paths, test_nn.c checks finite differences. */
#include "nn_gemm.h"
#include "nn_impl.h"

#include <stdint.h>
#include <string.h>
#if defined(__SSE__)
#include <xmmintrin.h>
#endif

#define WT 36 /* transformed tile: 6 x 6 */


static int winograd_on = 1;

void e3g_nn_set_conv_winograd_for_tests(int on) { winograd_on = on; }

int nn_conv_winograd_applies(const e3g_nn_tensor *x, const e3g_nn_tensor *w, int stride, int pad)
{
    return winograd_on && w->h == 3 && w->w == 3 && stride == 1 && pad == 1 && x->h >= 2 &&
           x->w >= 2;
}

typedef struct {
    e3g_nn_tensor *x, *w, *b, *y;
    int cin, cout, h, wd;
    int tw, th;          /* tiles per row, tile rows */
    int rb, nb;          /* tile rows per band, bands per image */
    int Timg;            /* tiles per image */
    int tblk;            /* panels of NB tiles per image (the last one padded with zeros) */
    /* transformed data in panel layout (nn_gemm.h), op scratch 0 and 1: element e of tile t of
     * image n, channel ch at X[e * panel_plane(C) + img_at(C, n) + panel_at(C, t, ch)] */
    float *V, *D, *M;
    const float *U;      /* transformed kernel: 36 packed A's (nn_gemm.h) of rows x cols */
    /* one application: src (n, cs, h, wd) -> dst (n, cd, h, wd) with U 36 x cd x cs */
    const float *src;
    float *dst;
    int cs, cd, accumulate;
    int gr, ng;          /* fused application: tile rows per group, groups per image */
    int parts, prow;     /* output-channel parts per group and rows per part (apply) */
    const float *bias;
    /* weight grad per image (op scratch 3): pairs (o, i) in groups of NB inputs, the 36
     * elements of a group together: dU[n][o][i / NB][e][i % NB] (dw_at) */
    float *dU_part;
    const float *dy;
} wino_ctx;

/* ------------------------------------------------------------------ the 1-D transforms */

/* B^T d for 6 values at stride s. */
static inline void bt6(const float *d, int s, float *r, int rs)
{
    float d0 = d[0], d1 = d[s], d2 = d[2 * s], d3 = d[3 * s], d4 = d[4 * s], d5 = d[5 * s];
    r[0] = 4.0f * d0 - 5.0f * d2 + d4;
    r[rs] = -4.0f * (d1 + d2) + d3 + d4;
    r[2 * rs] = 4.0f * (d1 - d2) - d3 + d4;
    r[3 * rs] = 2.0f * (d3 - d1) - d2 + d4;
    r[4 * rs] = 2.0f * (d1 - d3) - d2 + d4;
    r[5 * rs] = 4.0f * d1 - 5.0f * d3 + d5;
}

/* A^T m: 6 values -> 4. */
static inline void at6(const float *m, int s, float *o, int os)
{
    float m0 = m[0], m1 = m[s], m2 = m[2 * s], m3 = m[3 * s], m4 = m[4 * s], m5 = m[5 * s];
    float p12 = m1 + m2, n12 = m1 - m2, p34 = m3 + m4, n34 = m3 - m4;
    o[0] = m0 + p12 + p34;
    o[os] = n12 + 2.0f * n34;
    o[2 * os] = p12 + 4.0f * p34;
    o[3 * os] = n12 + 8.0f * n34 + m5;
}

/* A d: 4 values -> 6. */
static inline void a4(const float *d, int s, float *r, int rs)
{
    float d0 = d[0], d1 = d[s], d2 = d[2 * s], d3 = d[3 * s];
    float p02 = d0 + d2, p13 = d1 + d3, q02 = d0 + 4.0f * d2, q13 = 2.0f * d1 + 8.0f * d3;
    r[0] = d0;
    r[rs] = p02 + p13;
    r[2 * rs] = p02 - p13;
    r[3 * rs] = q02 + q13;
    r[4 * rs] = q02 - q13;
    r[5 * rs] = d3;
}

/* G g: 3 values -> 6. */
static inline void g3(const float *g, int s, float *u, int us)
{
    float g0 = g[0], g1 = g[s], g2 = g[2 * s];
    const float s6 = 1.0f / 6.0f, s12 = 1.0f / 12.0f, s24 = 1.0f / 24.0f;
    u[0] = 0.25f * g0;
    u[us] = -s6 * (g0 + g1 + g2);
    u[2 * us] = -s6 * (g0 - g1 + g2);
    u[3 * us] = s24 * g0 + s12 * g1 + s6 * g2;
    u[4 * us] = s24 * g0 - s12 * g1 + s6 * g2;
    u[5 * us] = g2;
}

/* G^T e: 6 values -> 3 (the weight gradient's last step). */
static inline void gt6(const float *e, int s, float *w, int ws)
{
    float e0 = e[0], e1 = e[s], e2 = e[2 * s], e3 = e[3 * s], e4 = e[4 * s], e5 = e[5 * s];
    const float s6 = 1.0f / 6.0f, s12 = 1.0f / 12.0f, s24 = 1.0f / 24.0f;
    w[0] = 0.25f * e0 - s6 * (e1 + e2) + s24 * (e3 + e4);
    w[ws] = s6 * (e2 - e1) + s12 * (e3 - e4);
    w[2 * ws] = s6 * (e3 + e4 - e1 - e2) + e5;
}

/* Tiles (or kernel pairs) are handled in runs of NB: the 36 transformed values of a run go to
 * 36 rows of NB contiguous floats, so a store touches whole cache lines instead of 36 lines a
 * plane apart (planes of a power-of-two size would all fall in one cache set). NB is the width
 * of the products' panels, so a run of a tile row is (part of) one panel row. */
#define NB NN_GEMM_NR

/* Offset of (tile t, channel ch) in one image's panels of C channels. */
static inline size_t panel_at(int C, int t, int ch)
{
    return (t / NB) * nn_gemm_panel_floats(C) + (size_t)ch * NB + (size_t)(t % NB);
}

/* Op scratch aligned to 64 bytes, so every panel row is one cache line. */
static float *scratch64(e3g_nn_graph *g, int slot, size_t floats)
{
    float *p = nn_op_scratch(g, slot, floats + 16);
    return (float *)(((uintptr_t)p + 63) & ~(uintptr_t)63);
}

/* Lanes [n, NB) of rows[0..count) set to 0 (a short run's unused lanes, computed, never
 * stored). */
static inline void zero_lanes(float (*rows)[NB], int count, int n)
{
    for (int e = 0; e < count && n < NB; e++)
        for (int q = n; q < NB; q++)
            rows[e][q] = 0.0f;
}

/* n <= NB floats, in vector moves of 4 written out: GCC turns a memcpy or a copy loop into
 * `rep movs`, slow to start for 16 to 64 bytes (runs are that short at 32x32 and below). */
static inline void copy_run(float *restrict dst, const float *restrict src, int n)
{
    int q = 0;
#if defined(__SSE__)
    for (; q + 4 <= n; q += 4)
        _mm_storeu_ps(dst + q, _mm_loadu_ps(src + q));
#endif
    for (; q < n; q++)
        dst[q] = src[q];
}

/* copy_run for the transformed data, which the products read only after every transform of the
 * batch is done: full, 16-byte aligned runs go out as streaming stores (no read of the cache
 * line first, no eviction of what the transform still reads). Callers end with stream_fence. */
static inline void stream_run(float *restrict dst, const float *restrict src, int n)
{
#if defined(__SSE__)
    if (n == NB && ((uintptr_t)dst & 15) == 0) {
        for (int q = 0; q < NB; q += 4)
            _mm_stream_ps(dst + q, _mm_loadu_ps(src + q));
        return;
    }
#endif
    copy_run(dst, src, n);
}

static inline void stream_fence(void)
{
#if defined(__SSE__)
    _mm_sfence();
#endif
}

/* Runs of transformed tiles into panels: buf[e][q] is tile t0 + q of channel ch, for q < nt,
 * stored at X + e * plane + panel_at(C, t0 + q, ch), split where the run crosses a panel;
 * streamed (stream_run) when X is only read after the whole batch is transformed. */
static inline void store_tiles(float *X, size_t plane, int C, int ch, int t0, float (*buf)[NB],
                               int nt, int stream)
{
    for (int q = 0; q < nt;) {
        int t = t0 + q, lane = t % NB, len = nt - q < NB - lane ? nt - q : NB - lane;
        float *dst = X + panel_at(C, t, ch);
        for (int e = 0; e < WT; e++)
            if (stream)
                stream_run(dst + e * plane, buf[e] + q, len);
            else
                copy_run(dst + e * plane, buf[e] + q, len);
        q += len;
    }
}

/* The lanes of the last panel past the image's T tiles set to 0: the weight gradient sums over
 * every lane, and unset scratch could hold anything (NaN times 0 is not 0). */
static void pad_tiles(float *X, size_t plane, int C, int T)
{
    if (T % NB == 0)
        return;
    for (int e = 0; e < WT; e++)
        for (int ch = 0; ch < C; ch++) {
            float *p = X + e * plane + panel_at(C, T, ch);
            for (int q = T % NB; q < NB; q++)
                p[q - T % NB] = 0.0f;
        }
}

/* ------------------------------------------------------------------ kernel transform */

/* U[e] (a packed A of rows x cols, nn_gemm.h) = G k G^T for the kernel k of (row r, column c):
 * k = w[r][c] (forward), or w[c][r] flipped in both axes (the input gradient's kernel). */
typedef struct {
    const float *w;
    float *U;
    int rows, cols, flip;
    size_t plane;        /* floats of one packed U[e] */
} kt_ctx;

NN_SIMD_CLONES
static void kernel_transform(void *vk, int64_t r0, int64_t r1, int64_t ci)
{
    (void)ci;
    kt_ctx *k = vk;
    for (int64_t r = r0; r < r1; r++) {
        float *row = k->U + (size_t)(r / NN_GEMM_MR) * k->cols * NN_GEMM_MR + r % NN_GEMM_MR;
        for (int c0 = 0; c0 < k->cols; c0 += NB) {
            int nc = k->cols - c0 < NB ? k->cols - c0 : NB;
            float g[9][NB], t[18][NB], u[WT][NB];
            zero_lanes(g, 9, nc);
            for (int q = 0; q < nc; q++) {
                int c = c0 + q;
                const float *src = k->flip ? k->w + ((size_t)c * k->rows + r) * 9
                                           : k->w + ((size_t)r * k->cols + c) * 9;
                for (int i = 0; i < 9; i++)
                    g[i][q] = k->flip ? src[8 - i] : src[i];
            }
            for (int j = 0; j < 3; j++)          /* columns: t (6 x 3) = G g */
                for (int q = 0; q < NB; q++)
                    g3(&g[j][q], 3 * NB, &t[j][q], 3 * NB);
            for (int i = 0; i < 6; i++)          /* rows: u (6 x 6) = t G^T */
                for (int q = 0; q < NB; q++)
                    g3(&t[3 * i][q], NB, &u[6 * i][q], NB);
            for (int e = 0; e < WT; e++)
                for (int q = 0; q < nc; q++)
                    row[e * k->plane + (size_t)(c0 + q) * NN_GEMM_MR] = u[e][q];
        }
    }
}

/* Into op scratch slot 2: 36 x the kernel's size would otherwise stay in the arena all step.
 * The packed rows past `rows` are zeroed here, the rest written by the transform. */
static float *transform_kernel(e3g_nn_graph *g, const float *w, int rows, int cols, int flip)
{
    size_t plane = nn_gemm_packed_floats(rows, cols);
    kt_ctx k = {w, scratch64(g, 2, WT * plane), rows, cols, flip, plane};
    if (rows % NN_GEMM_MR)
        for (int e = 0; e < WT; e++) {
            float *last = k.U + e * plane + (size_t)(rows / NN_GEMM_MR) * cols * NN_GEMM_MR;
            for (int c = 0; c < cols; c++)
                for (int r = rows % NN_GEMM_MR; r < NN_GEMM_MR; r++)
                    last[(size_t)c * NN_GEMM_MR + r] = 0.0f;
        }
    e3g_parallel_for(rows, 8, kernel_transform, &k);
    return k.U;
}

/* ------------------------------------------------------------------ data transforms */

/* The band's tiles: t = ty * tw + tx (image order) for tile rows [ty0, ty0 + T / tw), stored
 * as tile t - tb of the panels they go to (tb 0: panels of the whole image). */
typedef struct {
    int h, wd, tw, ty0, T, tb;
} tiles;

/* Rows 4 ty - 1 + i (i < 6; zero outside the plane) of plane p, each padded with zero columns
 * on both sides to Wp = 4 tw + 2 floats (padded column 0 is input column -1), transformed along
 * y: r[k][xp] = (B^T rows)_k. Contiguous loops, vector code. */
static inline void rows_bt(const float *p, int h, int wd, int ty, int Wp, float *in, float *r)
{
    for (int i = 0; i < 6; i++) {
        int iy = 4 * ty - 1 + i;
        float *row = in + (size_t)i * Wp;
        if (iy < 0 || iy >= h) {
            for (int x = 0; x < Wp; x++)
                row[x] = 0.0f;
            continue;
        }
        row[0] = 0.0f;
        const float *pr = p + (size_t)iy * wd;
        for (int x = 0; x < wd; x++)   /* not memcpy: `rep movs` to an unaligned row is slow */
            row[x + 1] = pr[x];
        for (int x = wd + 1; x < Wp; x++)
            row[x] = 0.0f;
    }
    for (int x = 0; x < Wp; x++)
        bt6(in + x, Wp, r + x, Wp);
}

/* V (one image's panels of C channels, element e a plane further each) = (B^T d B)_e for the
 * 6x6 input patches of the band's tiles: per tile row, the y transform of whole rows
 * (rows_bt), then the x transform per tile, in runs of NB tiles staged in buf. */
NN_SIMD_CLONES
static void input_transform(const float *src, int C, const tiles *tl, float *V, size_t plane,
                            int stream)
{
    int tw = tl->tw, Wp = 4 * tw + 2, nrows = tl->T / tw;
    float *in = nn_workspace(2, (size_t)12 * Wp), *r = in + (size_t)6 * Wp;
    for (int ch = 0; ch < C; ch++) {
        const float *p = src + (size_t)ch * tl->h * tl->wd;
        for (int ty = tl->ty0; ty < tl->ty0 + nrows; ty++) {
            rows_bt(p, tl->h, tl->wd, ty, Wp, in, r);
            for (int tx0 = 0; tx0 < tw; tx0 += NB) {
                int nt = tw - tx0 < NB ? tw - tx0 : NB;
                float buf[WT][NB];
                for (int q = 0; q < nt; q++) {
                    const float *rq = r + 4 * (tx0 + q);
                    for (int k = 0; k < 6; k++)
                        bt6(rq + (size_t)k * Wp, 1, &buf[6 * k][q], NB);
                }
                store_tiles(V, plane, C, ch, ty * tw + tx0 - tl->tb, buf, nt, stream);
            }
        }
    }
    if (stream)
        stream_fence();
}

/* D (one image's panels) = (A dY A^T)_e for the 4x4 output-gradient tiles: the y transform of
 * whole rows, then the x transform per tile. */
NN_SIMD_CLONES
static void grad_transform(const float *dy, int C, const tiles *tl, float *D, size_t plane)
{
    int tw = tl->tw, Wp = 4 * tw, nrows = tl->T / tw;
    float *in = nn_workspace(2, (size_t)10 * Wp), *r = in + (size_t)4 * Wp;
    for (int ch = 0; ch < C; ch++) {
        const float *p = dy + (size_t)ch * tl->h * tl->wd;
        for (int ty = tl->ty0; ty < tl->ty0 + nrows; ty++) {
            for (int i = 0; i < 4; i++) {
                int iy = 4 * ty + i;
                float *row = in + (size_t)i * Wp;
                int nx = iy < tl->h ? tl->wd : 0;
                const float *pr = p + (size_t)iy * tl->wd;
                for (int x = 0; x < nx; x++)
                    row[x] = pr[x];
                for (int x = nx; x < Wp; x++)
                    row[x] = 0.0f;
            }
            for (int x = 0; x < Wp; x++)
                a4(in + x, Wp, r + x, Wp);
            for (int tx0 = 0; tx0 < tw; tx0 += NB) {
                int nt = tw - tx0 < NB ? tw - tx0 : NB;
                float buf[WT][NB];
                for (int q = 0; q < nt; q++) {
                    const float *rq = r + 4 * (tx0 + q);
                    for (int k = 0; k < 6; k++)
                        a4(rq + (size_t)k * Wp, 1, &buf[6 * k][q], NB);
                }
                store_tiles(D, plane, C, ch, ty * tw + tx0, buf, nt, 1);
            }
        }
    }
    stream_fence();
}

/* dst tiles (+)= A^T M A (+ bias) for the band's tiles of M (one image's panels), cropped to
 * the plane; runs of tiles end at panel ends, so each reads one panel row per element. */
NN_SIMD_CLONES
static void output_transform(const float *M, int C, const tiles *tl, size_t plane,
                             const float *bias, int accumulate, float *dst)
{
    int h = tl->h, wd = tl->wd, b0 = tl->ty0 * tl->tw, b1 = b0 + tl->T;
    for (int ch = 0; ch < C; ch++) {
        float *p = dst + (size_t)ch * h * wd, bo = bias ? bias[ch] : 0.0f;
        for (int t0 = b0; t0 < b1;) {
            int nt = b1 - t0 < NB - t0 % NB ? b1 - t0 : NB - t0 % NB;
            float m[WT][NB], t[24][NB], o[16][NB];
            zero_lanes(m, WT, nt);
            const float *src = M + panel_at(C, t0 - tl->tb, ch);
            for (int e = 0; e < WT; e++)
                copy_run(m[e], src + e * plane, nt);
            for (int j = 0; j < 6; j++)           /* t (4 x 6) = A^T m */
                for (int q = 0; q < NB; q++)
                    at6(&m[j][q], 6 * NB, &t[j][q], 6 * NB);
            for (int i = 0; i < 4; i++)
                for (int q = 0; q < NB; q++)
                    at6(&t[6 * i][q], NB, &o[4 * i][q], NB);
            for (int q = 0; q < nt; q++) {
                int ty = (t0 + q) / tl->tw, tx = (t0 + q) % tl->tw;
                int ny = h - 4 * ty < 4 ? h - 4 * ty : 4, nx = wd - 4 * tx < 4 ? wd - 4 * tx : 4;
                for (int i = 0; i < ny; i++) {
                    float *r = p + (size_t)(4 * ty + i) * wd + 4 * tx;
                    if (accumulate)
                        for (int j = 0; j < nx; j++)
                            r[j] += o[4 * i + j][q];
                    else
                        for (int j = 0; j < nx; j++)
                            r[j] = o[4 * i + j][q] + bo;
                }
            }
            t0 += nt;
        }
    }
}

/* ------------------------------------------------------------------ work items
 * Three phases, each a parallel loop of items fixed by the shapes: the data transforms per
 * (image, band of tile rows) into one buffer for the whole batch (image n's panels after
 * those of images 0..n-1 in each element's plane), the products per (image, transformed element e), and
 * the output transform per (image, band). */

/* Band `it`'s tiles; *n its image, *last whether it holds the image's last tile row. */
static tiles band_tiles(const wino_ctx *c, int64_t it, int *n, int *last)
{
    *n = (int)(it / c->nb);
    int ty0 = (int)(it % c->nb) * c->rb, ty1 = ty0 + c->rb < c->th ? ty0 + c->rb : c->th;
    *last = ty1 == c->th;
    return (tiles){c->h, c->wd, c->tw, ty0, (ty1 - ty0) * c->tw, 0};
}

/* Floats of one element's plane of a panel buffer of C channels; image n's panels start at
 * img_at(c, C, n) in it. */
static size_t img_at(const wino_ctx *c, int C, int n)
{
    return (size_t)n * c->tblk * nn_gemm_panel_floats(C);
}
static size_t panel_plane(const wino_ctx *c, int C) { return img_at(c, C, c->y->n); }

static void input_item(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    (void)ci;
    const wino_ctx *c = vc;
    size_t hw = (size_t)c->h * c->wd, plane = panel_plane(c, c->cs);
    for (int64_t it = i0; it < i1; it++) {
        int n, last;
        tiles tl = band_tiles(c, it, &n, &last);
        float *V = c->V + img_at(c, c->cs, n);
        input_transform(c->src + n * c->cs * hw, c->cs, &tl, V, plane, 1);
        if (last)
            pad_tiles(V, plane, c->cs, c->Timg);
    }
}

static void grad_item(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    (void)ci;
    const wino_ctx *c = vc;
    size_t hw = (size_t)c->h * c->wd, plane = panel_plane(c, c->cout);
    for (int64_t it = i0; it < i1; it++) {
        int n, last;
        tiles tl = band_tiles(c, it, &n, &last);
        float *D = c->D + img_at(c, c->cout, n);
        grad_transform(c->dy + n * c->cout * hw, c->cout, &tl, D, plane);
        if (last)
            pad_tiles(D, plane, c->cout, c->Timg);
    }
}

/* Groups of NB input channels per output channel, and the floats of one image's dU. */
static int dw_groups(const wino_ctx *c) { return (c->cin + NB - 1) / NB; }
static size_t dw_image(const wino_ctx *c) { return (size_t)c->cout * dw_groups(c) * WT * NB; }

/* dU[n][e] (cout x cin) = D[e] V[e]^T over image n's tiles (padded lanes are 0 in both),
 * written with rows dw_groups * 36 * NB floats apart and column groups 36 * NB apart, so the
 * 36 elements of a group of pairs end up side by side for dweight_image. */
static void dweight_item(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    (void)ci;
    const wino_ctx *c = vc;
    for (int64_t it = i0; it < i1; it++) {
        int n = (int)(it / WT);
        size_t e = (size_t)(it % WT);
        nn_gemm_dot(c->cout, c->cin, c->tblk,
                    c->D + e * panel_plane(c, c->cout) + img_at(c, c->cout, n),
                    c->V + e * panel_plane(c, c->cin) + img_at(c, c->cin, n),
                    c->dU_part + n * dw_image(c) + e * NB, dw_groups(c) * WT * NB, WT * NB,
                    nn_workspace(3, nn_gemm_dot_scratch_floats(c->cin)));
    }
}

/* Per-thread workspace aligned to 64 bytes (panel rows on cache lines). */
static float *workspace64(int slot, size_t floats)
{
    float *p = nn_workspace(slot, floats + 16);
    return (float *)(((uintptr_t)p + 63) & ~(uintptr_t)63);
}

/* One application src -> dst (the forward, or the input gradient), fused per work item
 * (image, group of tile rows, part of the output channels): the group's input transform into
 * per-thread panels (cache-resident, never a batch-sized buffer), then per chunk of MCH output
 * channels the 36 products into per-thread panels and their output transform (+ bias) straight
 * into dst. Neither the transformed input nor the products go through memory; the transformed
 * kernel (op scratch) is read once per item. Each output value is the same sum, in the same
 * order, whatever the items, so neither the split nor the batch changes a bit. */
#define MCH 48  /* output channels per chunk: 36 x 48 x 16 tiles of products = 110 KiB */

static void apply_item(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    (void)ci;
    const wino_ctx *c = vc;
    size_t hw = (size_t)c->h * c->wd, uplane = nn_gemm_packed_floats(c->cd, c->cs);
    for (int64_t it = i0; it < i1; it++) {
        int part = (int)(it % c->parts), grp = (int)(it / c->parts % c->ng);
        int n = (int)(it / c->parts / c->ng);
        int ty0 = grp * c->gr, ty1 = ty0 + c->gr < c->th ? ty0 + c->gr : c->th;
        tiles tl = {c->h, c->wd, c->tw, ty0, (ty1 - ty0) * c->tw, ty0 * c->tw};
        int gblk = (tl.T + NB - 1) / NB;
        size_t vplane = gblk * nn_gemm_panel_floats(c->cs);
        float *V = workspace64(0, WT * vplane);
        input_transform(c->src + n * c->cs * hw, c->cs, &tl, V, vplane, 0);
        pad_tiles(V, vplane, c->cs, tl.T);
        int m1 = (part + 1) * c->prow < c->cd ? (part + 1) * c->prow : c->cd;
        /* MCH / panels output channels per chunk: its products stay ~110 KiB (L2) */
        int mch = MCH / gblk / NN_GEMM_MR * NN_GEMM_MR;
        mch = mch < 2 * NN_GEMM_MR ? 2 * NN_GEMM_MR : mch;
        for (int m0 = part * c->prow; m0 < m1; m0 += mch) {
            int rows = m1 - m0 < mch ? m1 - m0 : mch;
            size_t mplane = gblk * nn_gemm_panel_floats(rows);
            float *M = workspace64(1, WT * mplane);
            for (int e = 0; e < WT; e++)
                nn_gemm_panels(rows, c->cs, gblk, c->U + e * uplane + (size_t)m0 * c->cs,
                               V + e * vplane, M + e * mplane);
            output_transform(M, rows, &tl, mplane, c->bias ? c->bias + m0 : NULL, c->accumulate,
                             c->dst + ((size_t)n * c->cd + m0) * hw);
        }
    }
}

static void apply(e3g_nn_graph *g, wino_ctx *c)
{
    (void)g;
    /* Groups: the fewest whole tile rows that fill whole panels (16 / gcd(tw, 16) rows), or the
     * whole image. Parts: split the output channels (multiples of MCH) where there are fewer
     * than 8 groups in the batch, so small images still give every thread work. */
    int r = 1;
    while (r < c->th && (r * c->tw) % NB != 0)
        r++;
    c->gr = r;
    c->ng = (c->th + r - 1) / r;
    int64_t groups = (int64_t)c->y->n * c->ng;
    int parts = groups >= 8 ? 1 : (int)((8 + groups - 1) / groups);
    int most = (c->cd + MCH - 1) / MCH;
    parts = parts < most ? parts : most;
    c->prow = (c->cd + parts - 1) / parts;
    c->prow = (c->prow + MCH - 1) / MCH * MCH;
    c->parts = (c->cd + c->prow - 1) / c->prow;
    e3g_parallel_for(groups * c->parts, 1, apply_item, c);
}

/* Per image: dw = G^T dU G (float), kept in double for the combination over images. */
typedef struct {
    const wino_ctx *c;
    double *img_part;          /* images x cout*cin*9 */
    const double *rows;
    int total;
} wred_ctx;

NN_SIMD_CLONES
static void dweight_image(void *vr, int64_t g0, int64_t g1, int64_t ci)
{
    (void)ci;
    wred_ctx *r = vr;
    const wino_ctx *c = r->c;
    int64_t pairs = (int64_t)c->cout * c->cin;
    int ng = dw_groups(c);
    for (int n = 0; n < c->y->n; n++)
        for (int64_t grp = g0; grp < g1; grp++) {   /* pairs (o, i0 .. i0 + nq) */
            int64_t o = grp / ng, i0 = grp % ng * NB, q0 = o * c->cin + i0;
            int nq = c->cin - i0 < NB ? (int)(c->cin - i0) : NB;
            float acc[WT][NB];
            const float *src = c->dU_part + n * dw_image(c) + grp * WT * NB;
            for (int k = 0; k < WT; k++)
                for (int q = 0; q < NB; q++)
                    acc[k][q] = q < nq ? src[k * NB + q] : 0.0f;
            float t[18][NB], w[9][NB];
            for (int j = 0; j < 6; j++)                /* t (3 x 6) = G^T e */
                for (int q = 0; q < NB; q++)
                    gt6(&acc[j][q], 6 * NB, &t[j][q], 6 * NB);
            for (int i = 0; i < 3; i++)                /* w (3 x 3) = t G */
                for (int q = 0; q < NB; q++)
                    gt6(&t[6 * i][q], NB, &w[3 * i][q], NB);
            for (int q = 0; q < nq; q++)
                for (int k = 0; k < 9; k++)
                    r->img_part[(size_t)n * pairs * 9 + (size_t)(q0 + q) * 9 + k] = w[k][q];
        }
}

static void dweight_reduce(void *vr, int64_t j0, int64_t j1, int64_t ci)
{
    (void)ci;
    wred_ctx *r = vr;
    int64_t len = (int64_t)r->c->cout * r->c->cin * 9;
    for (int64_t j = j0; j < j1; j++) {
        double s = 0.0;
        for (int n = 0; n < r->total; n++)
            s += r->rows[(int64_t)n * len + j];
        r->c->w->g[j] += (float)s;
    }
}

typedef struct {
    const wino_ctx *c;
    double *img_part;
} bred_ctx;

static void dbias_image(void *vr, int64_t o0, int64_t o1, int64_t ci)
{
    (void)ci;
    bred_ctx *r = vr;
    const wino_ctx *c = r->c;
    size_t hw = (size_t)c->h * c->wd;
    for (int64_t o = o0; o < o1; o++)
        for (int n = 0; n < c->y->n; n++) {
            const float *d = c->dy + ((size_t)n * c->cout + o) * hw;
            double s = 0.0;
            for (size_t j = 0; j < hw; j++)
                s += d[j];
            r->img_part[(int64_t)n * c->cout + o] = s;
        }
}

static void wino_backward(e3g_nn_graph *g, nn_node *nd)
{
    wino_ctx c = *(const wino_ctx *)nd->ptr;
    int64_t items = (int64_t)c.y->n * c.nb;
    c.dy = c.y->g;
    int fresh;
    float *dx = nn_grad_fresh(g, c.x, &fresh);   /* the output transform writes every pixel */
    if (nn_grad(g, c.w)) {
        c.src = c.x->v, c.cs = c.cin;
        c.V = scratch64(g, 0, WT * panel_plane(&c, c.cin));
        c.D = scratch64(g, 1, WT * panel_plane(&c, c.cout));
        e3g_parallel_for(items, 1, input_item, &c);
        e3g_parallel_for(items, 1, grad_item, &c);
        c.dU_part = scratch64(g, 3, c.y->n * dw_image(&c));
        e3g_parallel_for((int64_t)c.y->n * WT, 1, dweight_item, &c);
        int64_t L = (int64_t)c.cout * c.cin * 9;
        wred_ctx r = {&c, nn_alloc_raw(g, (size_t)c.y->n * L * sizeof(double)), NULL, 0};
        e3g_parallel_for((int64_t)c.cout * dw_groups(&c), 16, dweight_image, &r);
        if (!(r.rows = nn_items_gather(g, r.img_part, c.y->n, L, &r.total)))
            return; /* the error is in the graph */
        e3g_parallel_for(L, 4096, dweight_reduce, &r);
    }
    if (c.b && nn_grad(g, c.b)) {
        bred_ctx r = {&c, nn_alloc_raw(g, (size_t)c.y->n * c.cout * sizeof(double))};
        e3g_parallel_for(c.cout, 1, dbias_image, &r);
        int total;
        const double *rows = nn_items_gather(g, r.img_part, c.y->n, c.cout, &total);
        if (!rows)
            return;
        double *sum = nn_alloc(g, (size_t)c.cout * sizeof *sum);
        nn_items_sum(rows, total, c.cout, sum);
        for (int o = 0; o < c.cout; o++)
            c.b->g[o] += (float)sum[o];
    }
    if (dx) {
        c.U = transform_kernel(g, c.w->v, c.cin, c.cout, 1);
        c.src = c.dy, c.cs = c.cout;
        c.dst = dx, c.cd = c.cin;
        c.accumulate = !fresh, c.bias = NULL;
        apply(g, &c);
    }
}

e3g_nn_tensor *nn_conv3x3_winograd(e3g_nn_graph *g, e3g_nn_tensor *x, e3g_nn_tensor *w,
                                   e3g_nn_tensor *b, int band_cols)
{
    wino_ctx c = {.x = x, .w = w, .b = b, .cin = x->c, .cout = w->n, .h = x->h, .wd = x->w};
    c.tw = (x->w + 3) / 4, c.th = (x->h + 3) / 4;
    /* About band_cols output pixels per item: band_cols / 16 tiles. */
    c.rb = (band_cols / 16 + c.tw - 1) / c.tw;
    if (c.rb < 1)
        c.rb = 1;
    if (c.rb > c.th)
        c.rb = c.th;
    c.nb = (c.th + c.rb - 1) / c.rb;
    c.Timg = c.tw * c.th;
    c.tblk = (c.Timg + NB - 1) / NB;
    c.y = nn_out(g, x->n, c.cout, x->h, x->w, x, w, b);
    if (!c.y)
        return NULL;
    wino_ctx f = c;
    f.U = transform_kernel(g, w->v, c.cout, c.cin, 0);
    f.src = x->v, f.cs = c.cin, f.dst = c.y->v, f.cd = c.cout;
    f.bias = b ? b->v : NULL;
    apply(g, &f);
    nn_node *nd = nn_record(g, wino_backward, c.y, x, w, b);
    if (nd) {
        wino_ctx *saved = nn_alloc(g, sizeof c);
        *saved = c;
        nd->ptr = saved;
    }
    return c.y;
}

/* ops_winograd.c — the 3x3, stride-1, pad-1 convolution through Winograd F(4x4, 3x3) (Lavin &
 * Gray 2015, points 0, +-1, +-2, infinity): each 4x4 output tile comes from a 6x6 input patch
 * with 36 multiplications per (input, output) channel pair instead of 144, the sums over input
 * channels being 36 OpenBLAS sgemm calls of (Cout x Cin) x (Cin x tiles). Called by conv2d
 * (ops_conv.c) for that shape; every other shape stays on im2col.
 *   forward        Y = A^T [ (G w G^T) (.) (B^T d B) ] A, summed over input channels
 *   input grad     the same convolution of dy with the flipped, transposed kernel (writes are
 *                  per tile, so no two work items touch the same dx element)
 *   weight grad    dw = G^T [ sum over tiles (A dY A^T) (.) (B^T d B) ] G
 * Work items are (image, band of tile rows), sized by the shapes only; the weight gradient has
 * one partial per item, summed over bands in band order per image, the images combined in
 * image order as ops_conv.c does (so thread count and data-parallel splits do not change it).
 * Rounding differs from im2col in the low bits (F(4,3) has transform constants up to 8 and
 * 1/24): tests/train/nn/test_nn.c compares the two paths. */
#include "nn_impl.h"

#include <cblas.h>
#include <string.h>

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
    const float *U;      /* transformed kernel: 36 x rows x cols */
    /* one application: src (n, cs, h, wd) -> dst (n, cd, h, wd) with U 36 x cd x cs */
    const float *src;
    float *dst;
    int cs, cd, accumulate;
    const float *bias;
    float *dU_part;      /* weight grad: items x 36 x cout x cin */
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

/* G^T e: 6 values -> 3, in double (the weight gradient's last step). */
static inline void gt6(const double *e, int s, double *w, int ws)
{
    double e0 = e[0], e1 = e[s], e2 = e[2 * s], e3 = e[3 * s], e4 = e[4 * s], e5 = e[5 * s];
    const double s6 = 1.0 / 6.0, s12 = 1.0 / 12.0, s24 = 1.0 / 24.0;
    w[0] = 0.25 * e0 - s6 * (e1 + e2) + s24 * (e3 + e4);
    w[ws] = s6 * (e2 - e1) + s12 * (e3 - e4);
    w[2 * ws] = s6 * (e3 + e4 - e1 - e2) + e5;
}

/* Tiles (or kernel pairs) are handled in runs of NB: the 36 transformed values of a run go to
 * 36 rows of NB contiguous floats, so a store touches whole cache lines instead of 36 lines a
 * plane apart (planes of a power-of-two size would all fall in one cache set). */
#define NB 16

/* ------------------------------------------------------------------ kernel transform */

/* U[e][r][c] = G k G^T for the kernel k of (row r, column c): k = w[r][c] (forward), or
 * w[c][r] flipped in both axes (the input gradient's kernel). */
typedef struct {
    const float *w;
    float *U;
    int rows, cols, flip;
} kt_ctx;

static void kernel_transform(void *vk, int64_t r0, int64_t r1, int64_t ci)
{
    (void)ci;
    kt_ctx *k = vk;
    size_t plane = (size_t)k->rows * k->cols;
    for (int64_t r = r0; r < r1; r++)
        for (int c0 = 0; c0 < k->cols; c0 += NB) {
            int nc = k->cols - c0 < NB ? k->cols - c0 : NB;
            float g[9][NB] = {{0}}, t[18][NB], u[WT][NB];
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
                memcpy(k->U + e * plane + (size_t)r * k->cols + c0, u[e],
                       (size_t)nc * sizeof(float));
        }
}

static float *transform_kernel(e3g_nn_graph *g, const float *w, int rows, int cols, int flip)
{
    kt_ctx k = {w, nn_alloc_raw(g, (size_t)WT * rows * cols * sizeof(float)), rows, cols, flip};
    e3g_parallel_for(rows, 8, kernel_transform, &k);
    return k.U;
}

/* ------------------------------------------------------------------ data transforms */

/* d[6 * i + j][q] = pixel (y0 + i, x0 + j) of plane p (h x wd) for i < ny, j < nx; zero
 * outside the plane. */
static inline void load_patch(const float *p, int h, int wd, int y0, int x0, int ny, int nx,
                              float (*d)[NB], int q)
{
    if (y0 >= 0 && x0 >= 0 && y0 + ny <= h && x0 + nx <= wd) {
        for (int i = 0; i < ny; i++)
            for (int j = 0; j < nx; j++)
                d[6 * i + j][q] = p[(size_t)(y0 + i) * wd + x0 + j];
        return;
    }
    for (int i = 0; i < ny; i++) {
        int yy = y0 + i;
        for (int j = 0; j < nx; j++) {
            int xx = x0 + j;
            d[6 * i + j][q] = yy >= 0 && yy < h && xx >= 0 && xx < wd ? p[(size_t)yy * wd + xx]
                                                                       : 0.0f;
        }
    }
}

/* The band's tiles: t = (ty - ty0) * tw + tx for tile rows [ty0, ty0 + T / tw). */
typedef struct {
    int h, wd, tw, ty0, T;
} tiles;

/* V[e][ch][t] = (B^T d B)_e for the 6x6 input patches of the tiles. The transforms run on NB
 * tiles at once (the inner loops over q), which the compiler turns into vector code. */
static void input_transform(const float *src, int C, const tiles *tl, float *V)
{
    size_t plane = (size_t)C * tl->T;
    for (int ch = 0; ch < C; ch++) {
        const float *p = src + (size_t)ch * tl->h * tl->wd;
        for (int t0 = 0; t0 < tl->T; t0 += NB) {
            int nt = tl->T - t0 < NB ? tl->T - t0 : NB;
            float d[WT][NB] = {{0}}, t[WT][NB], v[WT][NB];
            for (int q = 0; q < nt; q++) {
                int ty = tl->ty0 + (t0 + q) / tl->tw, tx = (t0 + q) % tl->tw;
                load_patch(p, tl->h, tl->wd, 4 * ty - 1, 4 * tx - 1, 6, 6, d, q);
            }
            for (int j = 0; j < 6; j++)
                for (int q = 0; q < NB; q++)
                    bt6(&d[j][q], 6 * NB, &t[j][q], 6 * NB);
            for (int i = 0; i < 6; i++)
                for (int q = 0; q < NB; q++)
                    bt6(&t[6 * i][q], NB, &v[6 * i][q], NB);
            for (int e = 0; e < WT; e++)
                memcpy(V + e * plane + (size_t)ch * tl->T + t0, v[e], (size_t)nt * sizeof(float));
        }
    }
}

/* D[e][ch][t] = (A dY A^T)_e for the 4x4 output-gradient tiles. */
static void grad_transform(const float *dy, int C, const tiles *tl, float *D)
{
    size_t plane = (size_t)C * tl->T;
    for (int ch = 0; ch < C; ch++) {
        const float *p = dy + (size_t)ch * tl->h * tl->wd;
        for (int t0 = 0; t0 < tl->T; t0 += NB) {
            int nt = tl->T - t0 < NB ? tl->T - t0 : NB;
            float d[WT][NB] = {{0}}, t[24][NB], v[WT][NB];
            for (int q = 0; q < nt; q++) {
                int ty = tl->ty0 + (t0 + q) / tl->tw, tx = (t0 + q) % tl->tw;
                load_patch(p, tl->h, tl->wd, 4 * ty, 4 * tx, 4, 4, d, q); /* 6-wide layout */
            }
            for (int j = 0; j < 4; j++)           /* t (6 x 4) = A dY */
                for (int q = 0; q < NB; q++)
                    a4(&d[j][q], 6 * NB, &t[j][q], 4 * NB);
            for (int i = 0; i < 6; i++)
                for (int q = 0; q < NB; q++)
                    a4(&t[4 * i][q], NB, &v[6 * i][q], NB);
            for (int e = 0; e < WT; e++)
                memcpy(D + e * plane + (size_t)ch * tl->T + t0, v[e], (size_t)nt * sizeof(float));
        }
    }
}

/* dst tiles (+)= A^T M A (+ bias), cropped to the plane. */
static void output_transform(const float *M, int C, const tiles *tl, const float *bias,
                             int accumulate, float *dst)
{
    size_t plane = (size_t)C * tl->T;
    int h = tl->h, wd = tl->wd;
    for (int ch = 0; ch < C; ch++) {
        float *p = dst + (size_t)ch * h * wd, bo = bias ? bias[ch] : 0.0f;
        for (int t0 = 0; t0 < tl->T; t0 += NB) {
            int nt = tl->T - t0 < NB ? tl->T - t0 : NB;
            float m[WT][NB] = {{0}}, t[24][NB], o[16][NB];
            for (int e = 0; e < WT; e++)
                memcpy(m[e], M + e * plane + (size_t)ch * tl->T + t0, (size_t)nt * sizeof(float));
            for (int j = 0; j < 6; j++)           /* t (4 x 6) = A^T m */
                for (int q = 0; q < NB; q++)
                    at6(&m[j][q], 6 * NB, &t[j][q], 6 * NB);
            for (int i = 0; i < 4; i++)
                for (int q = 0; q < NB; q++)
                    at6(&t[6 * i][q], NB, &o[4 * i][q], NB);
            for (int q = 0; q < nt; q++) {
                int ty = tl->ty0 + (t0 + q) / tl->tw, tx = (t0 + q) % tl->tw;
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
        }
    }
}

/* ------------------------------------------------------------------ work items */

static tiles band_tiles(const wino_ctx *c, int64_t it, int *n)
{
    *n = (int)(it / c->nb);
    int ty0 = (int)(it % c->nb) * c->rb, ty1 = ty0 + c->rb < c->th ? ty0 + c->rb : c->th;
    return (tiles){c->h, c->wd, c->tw, ty0, (ty1 - ty0) * c->tw};
}

/* One application src -> dst (the forward, or the input gradient). */
static void apply_item(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    (void)ci;
    const wino_ctx *c = vc;
    size_t hw = (size_t)c->h * c->wd;
    for (int64_t it = i0; it < i1; it++) {
        int n;
        tiles tl = band_tiles(c, it, &n);
        int T = tl.T;
        float *V = nn_workspace(0, (size_t)WT * c->cs * T);
        float *M = nn_workspace(1, (size_t)WT * c->cd * T);
        input_transform(c->src + n * c->cs * hw, c->cs, &tl, V);
        for (int e = 0; e < WT; e++)
            cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, c->cd, T, c->cs, 1.0f,
                        c->U + (size_t)e * c->cd * c->cs, c->cs, V + (size_t)e * c->cs * T, T,
                        0.0f, M + (size_t)e * c->cd * T, T);
        output_transform(M, c->cd, &tl, c->bias, c->accumulate, c->dst + n * c->cd * hw);
    }
}

/* The weight gradient's partial of one item, in the transformed domain. */
static void dweight_item(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    (void)ci;
    const wino_ctx *c = vc;
    size_t hw = (size_t)c->h * c->wd, part = (size_t)WT * c->cout * c->cin;
    for (int64_t it = i0; it < i1; it++) {
        int n;
        tiles tl = band_tiles(c, it, &n);
        int T = tl.T;
        float *V = nn_workspace(0, (size_t)WT * c->cin * T);
        float *D = nn_workspace(1, (size_t)WT * c->cout * T);
        input_transform(c->x->v + n * c->cin * hw, c->cin, &tl, V);
        grad_transform(c->dy + n * c->cout * hw, c->cout, &tl, D);
        float *out = c->dU_part + (size_t)it * part;
        for (int e = 0; e < WT; e++)
            cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, c->cout, c->cin, T, 1.0f,
                        D + (size_t)e * c->cout * T, T, V + (size_t)e * c->cin * T, T, 0.0f,
                        out + (size_t)e * c->cout * c->cin, c->cin);
    }
}

/* Per image: the bands' partials summed in band order, then dw = G^T dU G, in double. */
typedef struct {
    const wino_ctx *c;
    double *img_part;          /* images x cout*cin*9 */
    const double *rows;
    int total;
} wred_ctx;

static void dweight_image(void *vr, int64_t p0, int64_t p1, int64_t ci)
{
    (void)ci;
    wred_ctx *r = vr;
    const wino_ctx *c = r->c;
    int64_t pairs = (int64_t)c->cout * c->cin;
    size_t part = (size_t)WT * pairs;
    for (int n = 0; n < c->y->n; n++)
        for (int64_t q0 = p0; q0 < p1; q0 += NB) {
            int nq = p1 - q0 < NB ? (int)(p1 - q0) : NB;
            double acc[WT][NB];
            memset(acc, 0, sizeof acc);
            for (int band = 0; band < c->nb; band++) {
                const float *src = c->dU_part + ((size_t)n * c->nb + band) * part + q0;
                for (int k = 0; k < WT; k++)
                    for (int q = 0; q < nq; q++)
                        acc[k][q] += src[(size_t)k * pairs + q];
            }
            double t[18][NB], w[9][NB];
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
    float *dx = nn_grad(g, c.x);
    if (nn_grad(g, c.w)) {
        c.dU_part = nn_alloc_raw(g, (size_t)items * WT * c.cout * c.cin * sizeof(float));
        e3g_parallel_for(items, 1, dweight_item, &c);
        int64_t L = (int64_t)c.cout * c.cin * 9;
        wred_ctx r = {&c, nn_alloc(g, (size_t)c.y->n * L * sizeof(double)), NULL, 0};
        e3g_parallel_for((int64_t)c.cout * c.cin, 256, dweight_image, &r);
        if (!(r.rows = nn_items_gather(g, r.img_part, c.y->n, L, &r.total)))
            return; /* the error is in the graph */
        e3g_parallel_for(L, 4096, dweight_reduce, &r);
    }
    if (c.b && nn_grad(g, c.b)) {
        bred_ctx r = {&c, nn_alloc(g, (size_t)c.y->n * c.cout * sizeof(double))};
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
        c.accumulate = 1, c.bias = NULL;
        e3g_parallel_for(items, 1, apply_item, &c);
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
    c.y = nn_out(g, x->n, c.cout, x->h, x->w, x, w, b);
    if (!c.y)
        return NULL;
    wino_ctx f = c;
    f.U = transform_kernel(g, w->v, c.cout, c.cin, 0);
    f.src = x->v, f.cs = c.cin, f.dst = c.y->v, f.cd = c.cout;
    f.bias = b ? b->v : NULL;
    e3g_parallel_for((int64_t)x->n * c.nb, 1, apply_item, &f);
    nn_node *nd = nn_record(g, wino_backward, c.y, x, w, b);
    if (nd) {
        wino_ctx *saved = nn_alloc(g, sizeof c);
        *saved = c;
        nd->ptr = saved;
    }
    return c.y;
}

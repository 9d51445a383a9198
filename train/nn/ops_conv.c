/* ops_conv.c — conv2d (k x k, stride, zero padding) through im2col + OpenBLAS sgemm, the 1x1
 * case straight through sgemm, and linear; 3x3 stride-1 pad-1 convolutions go to Winograd
 * (ops_winograd.c). Work is split into (image, band of output rows)
 * items whose size depends on the shapes only; each item builds its own im2col slice in a
 * per-thread workspace. Backward scatters into the input gradient in two passes (even bands, then
 * odd bands) so neighbouring bands, which share input rows, never write at the same time; weight
 * and bias gradients are per-image partials combined in image order (across processes when the
 * graph has a gather, nn.h). */
#include "nn_impl.h"

#include <cblas.h>
#include <string.h>

/* Target output pixels per work item. A variable only so tests can force many small bands
 * (e3g_nn_set_conv_band_cols_for_tests, declared in nn_impl.h, not in nn.h). */
static int conv_band_cols = 2048;

void e3g_nn_set_conv_band_cols_for_tests(int cols) { conv_band_cols = cols > 0 ? cols : 2048; }

typedef struct {
    e3g_nn_tensor *x, *w, *b, *y;
    int cin, h, wd, cout, k, s, p, ho, wo, K;
    int hb, nb;               /* band height in output rows, bands per image */
    int direct;               /* 1x1, stride 1, no padding: x itself is the column matrix */
    int parity;               /* backward pass: which bands run */
    float *dw_part;           /* backward: items x cout x K */
} conv_ctx;

/* Output columns [lo, hi) whose input column ox * s - p + kx lies inside [0, W): the rest
 * reads zero padding. Computed once per kernel column so the inner loops have no branches. */
static void valid_cols(const conv_ctx *c, int kx, int *lo, int *hi)
{
    int a = c->p - kx, b = c->wd - 1 + c->p - kx;
    *lo = a <= 0 ? 0 : (a + c->s - 1) / c->s;
    *hi = b < 0 ? 0 : b / c->s + 1;
    if (*hi > c->wo)
        *hi = c->wo;
    if (*lo > *hi)
        *lo = *hi;
}

static void im2col(const conv_ctx *c, const float *x, int oy0, int oy1, float *col)
{
    int pc = (oy1 - oy0) * c->wo;
    for (int ci = 0; ci < c->cin; ci++)
        for (int ky = 0; ky < c->k; ky++)
            for (int kx = 0; kx < c->k; kx++) {
                float *row = col + (size_t)((ci * c->k + ky) * c->k + kx) * pc;
                const float *xc = x + (size_t)ci * c->h * c->wd;
                int lo, hi;
                valid_cols(c, kx, &lo, &hi);
                for (int oy = oy0; oy < oy1; oy++) {
                    int iy = oy * c->s - c->p + ky;
                    float *r = row + (size_t)(oy - oy0) * c->wo;
                    if (iy < 0 || iy >= c->h) {
                        memset(r, 0, (size_t)c->wo * sizeof(float));
                        continue;
                    }
                    const float *xr = xc + (size_t)iy * c->wd;
                    int off = kx - c->p;   /* input column = ox * s + off */
                    for (int ox = 0; ox < lo; ox++)
                        r[ox] = 0.0f;
                    if (c->s == 1 && hi > lo)
                        memcpy(r + lo, xr + lo + off, (size_t)(hi - lo) * sizeof(float));
                    else
                        for (int ox = lo; ox < hi; ox++)
                            r[ox] = xr[ox * c->s + off];
                    for (int ox = hi; ox < c->wo; ox++)
                        r[ox] = 0.0f;
                }
            }
}

static void col2im(const conv_ctx *c, const float *col, int oy0, int oy1, float *dx)
{
    int pc = (oy1 - oy0) * c->wo;
    for (int ci = 0; ci < c->cin; ci++)
        for (int ky = 0; ky < c->k; ky++)
            for (int kx = 0; kx < c->k; kx++) {
                const float *row = col + (size_t)((ci * c->k + ky) * c->k + kx) * pc;
                float *dc = dx + (size_t)ci * c->h * c->wd;
                int lo, hi;
                valid_cols(c, kx, &lo, &hi);
                for (int oy = oy0; oy < oy1; oy++) {
                    int iy = oy * c->s - c->p + ky;
                    if (iy < 0 || iy >= c->h)
                        continue;
                    const float *r = row + (size_t)(oy - oy0) * c->wo;
                    int off = kx - c->p;
                    if (c->s == 1) {
                        float *dr = dc + (size_t)iy * c->wd + lo + off;
                        for (int ox = 0; ox < hi - lo; ox++)
                            dr[ox] += r[lo + ox];
                    } else {
                        float *dr = dc + (size_t)iy * c->wd;
                        for (int ox = lo; ox < hi; ox++)
                            dr[ox * c->s + off] += r[ox];
                    }
                }
            }
}

static void conv_fwd_item(void *vc, int64_t b0, int64_t b1, int64_t ci)
{
    (void)ci;
    conv_ctx *c = vc;
    int hwo = c->ho * c->wo;
    for (int64_t it = b0; it < b1; it++) {
        int n = (int)(it / c->nb), band = (int)(it % c->nb);
        int oy0 = band * c->hb, oy1 = oy0 + c->hb < c->ho ? oy0 + c->hb : c->ho;
        int pc = (oy1 - oy0) * c->wo;
        const float *x = c->x->v + (size_t)n * c->cin * c->h * c->wd;
        float *y = c->y->v + (size_t)n * c->cout * hwo + (size_t)oy0 * c->wo;
        const float *B;
        int ldb;
        if (c->direct) {
            B = x + (size_t)oy0 * c->wo, ldb = hwo;
        } else {
            float *col = nn_workspace(0, (size_t)c->K * pc);
            im2col(c, x, oy0, oy1, col);
            B = col, ldb = pc;
        }
        cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, c->cout, pc, c->K, 1.0f, c->w->v,
                    c->K, B, ldb, 0.0f, y, hwo);
        if (c->b)
            for (int o = 0; o < c->cout; o++) {
                float bo = c->b->v[o], *yr = y + (size_t)o * hwo;
                for (int j = 0; j < pc; j++)
                    yr[j] += bo;
            }
    }
}

static void conv_bwd_item(void *vc, int64_t b0, int64_t b1, int64_t ci)
{
    (void)ci;
    conv_ctx *c = vc;
    int hwo = c->ho * c->wo, hw = c->h * c->wd;
    for (int64_t it = b0; it < b1; it++) {
        int n = (int)(it / c->nb), band = (int)(it % c->nb);
        if ((band & 1) != c->parity)
            continue;
        int oy0 = band * c->hb, oy1 = oy0 + c->hb < c->ho ? oy0 + c->hb : c->ho;
        int pc = (oy1 - oy0) * c->wo;
        const float *x = c->x->v + (size_t)n * c->cin * hw;
        const float *dy = c->y->g + (size_t)n * c->cout * hwo + (size_t)oy0 * c->wo;
        float *dx = c->x->g ? c->x->g + (size_t)n * c->cin * hw : NULL;
        if (c->direct) {
            const float *B = x + (size_t)oy0 * c->wo;
            if (c->dw_part)
                cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, c->cout, c->K, pc, 1.0f, dy,
                            hwo, B, hwo, 0.0f, c->dw_part + (size_t)it * c->cout * c->K, c->K);
            if (dx)
                cblas_sgemm(CblasRowMajor, CblasTrans, CblasNoTrans, c->K, pc, c->cout, 1.0f,
                            c->w->v, c->K, dy, hwo, 1.0f, dx + (size_t)oy0 * c->wo, hw);
            continue;
        }
        if (c->dw_part) {
            float *col = nn_workspace(0, (size_t)c->K * pc);
            im2col(c, x, oy0, oy1, col);
            cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, c->cout, c->K, pc, 1.0f, dy, hwo,
                        col, pc, 0.0f, c->dw_part + (size_t)it * c->cout * c->K, c->K);
        }
        if (dx) {
            float *dcol = nn_workspace(1, (size_t)c->K * pc);
            cblas_sgemm(CblasRowMajor, CblasTrans, CblasNoTrans, c->K, pc, c->cout, 1.0f, c->w->v,
                        c->K, dy, hwo, 0.0f, dcol, pc);
            col2im(c, dcol, oy0, oy1, dx);
        }
    }
}

/* Weight and bias gradients: one partial per image (its bands summed in band order), the images'
 * partials combined in image order (nn_items_gather: across processes when the graph has a
 * gather), so neither the thread count nor the split of a batch over processes changes them. */
typedef struct {
    const conv_ctx *c;
    double *img_part;        /* images x cout*K (weights) or images x cout (bias) */
    const double *rows;      /* the gathered partials */
    int total;
} reduce_ctx;

static void conv_image_dw(void *vr, int64_t j0, int64_t j1, int64_t ci)
{
    (void)ci;
    reduce_ctx *r = vr;
    const conv_ctx *c = r->c;
    int64_t stride = (int64_t)c->cout * c->K;
    for (int n = 0; n < c->y->n; n++)
        for (int64_t j = j0; j < j1; j++) {
            float s = 0.0f;
            for (int band = 0; band < c->nb; band++)
                s += c->dw_part[((int64_t)n * c->nb + band) * stride + j];
            r->img_part[(int64_t)n * stride + j] = s;
        }
}

static void conv_reduce_dw(void *vr, int64_t j0, int64_t j1, int64_t ci)
{
    (void)ci;
    reduce_ctx *r = vr;
    int64_t stride = (int64_t)r->c->cout * r->c->K;
    for (int64_t j = j0; j < j1; j++) {
        float s = 0.0f;
        for (int n = 0; n < r->total; n++)
            s += (float)r->rows[(int64_t)n * stride + j];
        r->c->w->g[j] += s;
    }
}

static void conv_image_db(void *vr, int64_t o0, int64_t o1, int64_t ci)
{
    (void)ci;
    reduce_ctx *r = vr;
    const conv_ctx *c = r->c;
    int hwo = c->ho * c->wo;
    for (int64_t o = o0; o < o1; o++)
        for (int n = 0; n < c->y->n; n++) {
            const float *d = c->y->g + ((size_t)n * c->cout + o) * hwo;
            double s = 0.0;
            for (int j = 0; j < hwo; j++)
                s += d[j];
            r->img_part[(int64_t)n * c->cout + o] = s;
        }
}

static void conv_backward(e3g_nn_graph *g, nn_node *nd)
{
    conv_ctx c = *(const conv_ctx *)nd->ptr;
    int64_t items = (int64_t)c.y->n * c.nb;
    nn_grad(g, c.x);
    c.dw_part = nn_grad(g, c.w)
                    ? nn_alloc_raw(g, (size_t)(items * c.cout * c.K) * sizeof(float)) : NULL;
    for (c.parity = 0; c.parity < 2; c.parity++)
        e3g_parallel_for(items, 1, conv_bwd_item, &c);
    int64_t L = (int64_t)c.cout * c.K;
    if (c.dw_part) {
        reduce_ctx r = {&c, nn_alloc_raw(g, (size_t)c.y->n * L * sizeof(double)), NULL, 0};
        e3g_parallel_for(L, 4096, conv_image_dw, &r);
        if (!(r.rows = nn_items_gather(g, r.img_part, c.y->n, L, &r.total)))
            return; /* the error is in the graph */
        e3g_parallel_for(L, 4096, conv_reduce_dw, &r);
    }
    if (c.b && nn_grad(g, c.b)) {
        reduce_ctx r = {&c, nn_alloc_raw(g, (size_t)c.y->n * c.cout * sizeof(double)), NULL, 0};
        e3g_parallel_for(c.cout, 1, conv_image_db, &r);
        if (!(r.rows = nn_items_gather(g, r.img_part, c.y->n, c.cout, &r.total)))
            return;
        double *sum = nn_alloc(g, (size_t)c.cout * sizeof *sum);
        nn_items_sum(r.rows, r.total, c.cout, sum);
        for (int o = 0; o < c.cout; o++)
            c.b->g[o] += (float)sum[o];
    }
}

e3g_nn_tensor *e3g_nn_conv2d(e3g_nn_graph *g, e3g_nn_tensor *x, e3g_nn_tensor *w,
                             e3g_nn_tensor *b, int stride, int pad)
{
    if (!x || !w)
        return nn_fail(g, "nn conv2d: missing input");
    if (w->c != x->c || w->h != w->w || stride < 1 || pad < 0)
        return nn_fail(g, "nn conv2d: weight (%d,%d,%d,%d), stride %d, pad %d for input "
                       "channels %d: expected (Cout,%d,k,k), stride >= 1, pad >= 0",
                       w->n, w->c, w->h, w->w, stride, pad, x->c, x->c);
    if (b && (b->n != w->n || e3g_nn_numel(b) != w->n))
        return nn_fail(g, "nn conv2d: bias (%d,%d,%d,%d): expected (%d,1,1,1)", b->n, b->c,
                       b->h, b->w, w->n);
    if (nn_conv_winograd_applies(x, w, stride, pad))
        return nn_conv3x3_winograd(g, x, w, b, conv_band_cols);
    conv_ctx c = {.x = x, .w = w, .b = b, .cin = x->c, .h = x->h, .wd = x->w, .cout = w->n,
                  .k = w->h, .s = stride, .p = pad};
    c.ho = (x->h + 2 * pad - c.k) / stride + 1;
    c.wo = (x->w + 2 * pad - c.k) / stride + 1;
    if (x->h + 2 * pad < c.k || x->w + 2 * pad < c.k)
        return nn_fail(g, "nn conv2d: input %dx%d with pad %d is smaller than the %dx%d kernel",
                       x->h, x->w, pad, c.k, c.k);
    c.K = c.cin * c.k * c.k;
    c.direct = c.k == 1 && stride == 1 && pad == 0;
    /* Bands of at least k rows: even bands (and odd bands) then never share input rows. */
    c.hb = (conv_band_cols + c.wo - 1) / c.wo;
    if (c.hb < c.k)
        c.hb = c.k;
    if (c.hb > c.ho)
        c.hb = c.ho;
    c.nb = (c.ho + c.hb - 1) / c.hb;
    c.y = nn_out(g, x->n, c.cout, c.ho, c.wo, x, w, b);
    if (!c.y)
        return NULL;
    e3g_parallel_for((int64_t)x->n * c.nb, 1, conv_fwd_item, &c);
    nn_node *nd = nn_record(g, conv_backward, c.y, x, w, b);
    if (nd) {
        conv_ctx *saved = nn_alloc(g, sizeof c);
        *saved = c;
        nd->ptr = saved;
    }
    return c.y;
}

/* ------------------------------------------------------------------ linear */

static void linear_backward(e3g_nn_graph *g, nn_node *nd)
{
    e3g_nn_tensor *x = nd->in[0], *w = nd->in[1], *b = nd->in[2], *y = nd->out;
    int n = x->n, in = x->c, out = w->n;
    float *dx = nn_grad(g, x), *dw = nn_grad(g, w), *db = b ? nn_grad(g, b) : NULL;
    if (dx)
        cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, n, in, out, 1.0f, y->g, out,
                    w->v, in, 1.0f, dx, in);
    if (dw)
        cblas_sgemm(CblasRowMajor, CblasTrans, CblasNoTrans, out, in, n, 1.0f, y->g, out, x->v,
                    in, 1.0f, dw, in);
    if (db)
        for (int o = 0; o < out; o++) {
            double s = 0.0;
            for (int i = 0; i < n; i++)
                s += y->g[(size_t)i * out + o];
            db[o] += (float)s;
        }
}

e3g_nn_tensor *e3g_nn_linear(e3g_nn_graph *g, e3g_nn_tensor *x, e3g_nn_tensor *w,
                             e3g_nn_tensor *b)
{
    if (!x || !w)
        return nn_fail(g, "nn linear: missing input");
    if (x->h != 1 || x->w != 1 || w->c != x->c || w->h != 1 || w->w != 1 ||
        (b && e3g_nn_numel(b) != w->n))
        return nn_fail(g, "nn linear: input (%d,%d,%d,%d), weight (%d,%d,%d,%d): expected "
                       "(N,In,1,1), (Out,In,1,1), bias (Out,1,1,1)", x->n, x->c, x->h, x->w,
                       w->n, w->c, w->h, w->w);
    e3g_nn_tensor *y = nn_out(g, x->n, w->n, 1, 1, x, w, b);
    if (!y)
        return NULL;
    cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, x->n, w->n, x->c, 1.0f, x->v, x->c,
                w->v, w->c, 0.0f, y->v, w->n);
    if (b)
        for (int i = 0; i < x->n; i++)
            for (int o = 0; o < w->n; o++)
                y->v[(size_t)i * w->n + o] += b->v[o];
    nn_record(g, linear_backward, y, x, w, b);
    return y;
}

/* ops_loss.c — scalar losses: mean squared error and mean SSIM (Gaussian 11x11 window, sigma
 * 1.5, zero-padded "same" filtering as the common PyTorch ssim used by 3D Gaussian splatting).
 * Per-chunk partial sums are combined in chunk order. SSIM's backward recomputes the filtered
 * maps per plane instead of storing them. */
#include "nn_impl.h"

#include <math.h>
#include <string.h>

/* ------------------------------------------------------------------ MSE */

typedef struct {
    e3g_nn_tensor *a, *b, *y;
    double *part;
} mse_ctx;

static void mse_fwd(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    mse_ctx *c = vc;
    double s = 0.0;
    for (int64_t i = i0; i < i1; i++) {
        double d = (double)c->a->v[i] - c->b->v[i];
        s += d * d;
    }
    c->part[ci] = s;
}

static void mse_bwd(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    (void)ci;
    mse_ctx *c = vc;
    float k = 2.0f * c->y->g[0] / (float)e3g_nn_numel(c->a);
    for (int64_t i = i0; i < i1; i++) {
        float d = k * (c->a->v[i] - c->b->v[i]);
        if (c->a->g)
            c->a->g[i] += d;
        if (c->b->g)
            c->b->g[i] -= d;
    }
}

static void mse_backward(e3g_nn_graph *g, nn_node *nd)
{
    mse_ctx *c = (mse_ctx *)nd->ptr;
    nn_grad(g, c->a);
    nn_grad(g, c->b);
    e3g_parallel_for(e3g_nn_numel(c->a), NN_ELEM_CHUNK, mse_bwd, c);
}

e3g_nn_tensor *e3g_nn_mse(e3g_nn_graph *g, e3g_nn_tensor *a, e3g_nn_tensor *b)
{
    if (!a || !b)
        return nn_fail(g, "nn mse: missing input");
    if (!nn_same_shape(a, b))
        return nn_fail(g, "nn mse: shapes (%d,%d,%d,%d) and (%d,%d,%d,%d): expected equal", a->n,
                       a->c, a->h, a->w, b->n, b->c, b->h, b->w);
    mse_ctx *c = nn_alloc(g, sizeof *c);
    *c = (mse_ctx){.a = a, .b = b};
    c->y = nn_out(g, 1, 1, 1, 1, a, b, NULL);
    if (!c->y)
        return NULL;
    int64_t n = e3g_nn_numel(a), chunks = e3g_parallel_chunks(n, NN_ELEM_CHUNK);
    c->part = nn_alloc(g, (size_t)chunks * sizeof(double));
    e3g_parallel_for(n, NN_ELEM_CHUNK, mse_fwd, c);
    double s = 0.0;
    for (int64_t i = 0; i < chunks; i++)
        s += c->part[i];
    c->y->v[0] = (float)(s / (double)n);
    nn_node *nd = nn_record(g, mse_backward, c->y, a, b, NULL);
    if (nd)
        nd->ptr = c;
    return c->y;
}

/* ------------------------------------------------------------------ SSIM */

#define SSIM_R 5              /* window 2R+1 = 11 */
#define SSIM_C1 (0.01f * 0.01f)
#define SSIM_C2 (0.03f * 0.03f)

typedef struct {
    e3g_nn_tensor *a, *b, *y;
    float win[2 * SSIM_R + 1];
    double *part;         /* per plane: sum of the SSIM map */
} ssim_ctx;

/* out = G * in (separable, zero outside), tmp holds the row pass. */
static void gauss(const float *win, const float *in, float *out, float *tmp, int H, int W)
{
    for (int i = 0; i < H; i++)
        for (int j = 0; j < W; j++) {
            float s = 0.0f;
            for (int k = -SSIM_R; k <= SSIM_R; k++)
                if (j + k >= 0 && j + k < W)
                    s += win[k + SSIM_R] * in[i * W + j + k];
            tmp[i * W + j] = s;
        }
    for (int i = 0; i < H; i++)
        for (int j = 0; j < W; j++) {
            float s = 0.0f;
            for (int k = -SSIM_R; k <= SSIM_R; k++)
                if (i + k >= 0 && i + k < H)
                    s += win[k + SSIM_R] * tmp[(i + k) * W + j];
            out[i * W + j] = s;
        }
}

/* Workspace per plane: mu_a, mu_b, e_aa, e_bb, e_ab, product scratch, row tmp (7 planes). */
static void ssim_maps(const ssim_ctx *c, const float *a, const float *b, float *ws, int H, int W)
{
    int64_t hw = (int64_t)H * W;
    float *ma = ws, *mb = ws + hw, *eaa = ws + 2 * hw, *ebb = ws + 3 * hw, *eab = ws + 4 * hw;
    float *prod = ws + 5 * hw, *tmp = ws + 6 * hw;
    gauss(c->win, a, ma, tmp, H, W);
    gauss(c->win, b, mb, tmp, H, W);
    for (int64_t j = 0; j < hw; j++)
        prod[j] = a[j] * a[j];
    gauss(c->win, prod, eaa, tmp, H, W);
    for (int64_t j = 0; j < hw; j++)
        prod[j] = b[j] * b[j];
    gauss(c->win, prod, ebb, tmp, H, W);
    for (int64_t j = 0; j < hw; j++)
        prod[j] = a[j] * b[j];
    gauss(c->win, prod, eab, tmp, H, W);
}

static void ssim_fwd(void *vc, int64_t p0, int64_t p1, int64_t ci)
{
    (void)ci;
    ssim_ctx *c = vc;
    int H = c->a->h, W = c->a->w;
    int64_t hw = (int64_t)H * W;
    float *ws = nn_workspace(0, (size_t)(7 * hw));
    for (int64_t p = p0; p < p1; p++) {
        ssim_maps(c, c->a->v + p * hw, c->b->v + p * hw, ws, H, W);
        const float *ma = ws, *mb = ws + hw, *eaa = ws + 2 * hw, *ebb = ws + 3 * hw,
                    *eab = ws + 4 * hw;
        double s = 0.0;
        for (int64_t j = 0; j < hw; j++) {
            float A1 = 2 * ma[j] * mb[j] + SSIM_C1, A2 = 2 * (eab[j] - ma[j] * mb[j]) + SSIM_C2;
            float B1 = ma[j] * ma[j] + mb[j] * mb[j] + SSIM_C1;
            float B2 = eaa[j] - ma[j] * ma[j] + ebb[j] - mb[j] * mb[j] + SSIM_C2;
            s += (double)(A1 * A2) / (double)(B1 * B2);
        }
        c->part[p] = s;
    }
}

static void ssim_bwd(void *vc, int64_t p0, int64_t p1, int64_t ci)
{
    (void)ci;
    ssim_ctx *c = vc;
    int H = c->a->h, W = c->a->w;
    int64_t hw = (int64_t)H * W;
    float *ws = nn_workspace(0, (size_t)(7 * hw));
    float *gw = nn_workspace(1, (size_t)(6 * hw));
    float k = c->y->g[0] / (float)e3g_nn_numel(c->a);
    for (int64_t p = p0; p < p1; p++) {
        const float *a = c->a->v + p * hw, *b = c->b->v + p * hw;
        ssim_maps(c, a, b, ws, H, W);
        const float *ma = ws, *mb = ws + hw, *eaa = ws + 2 * hw, *ebb = ws + 3 * hw,
                    *eab = ws + 4 * hw;
        float *tmp = ws + 6 * hw;
        float *gma = gw, *gmb = gw + hw, *gaa = gw + 2 * hw, *gbb = gw + 3 * hw,
              *gab = gw + 4 * hw, *f = gw + 5 * hw;
        /* d(mean ssim) / d(filtered maps), per pixel. */
        for (int64_t j = 0; j < hw; j++) {
            float A1 = 2 * ma[j] * mb[j] + SSIM_C1, A2 = 2 * (eab[j] - ma[j] * mb[j]) + SSIM_C2;
            float B1 = ma[j] * ma[j] + mb[j] * mb[j] + SSIM_C1;
            float B2 = eaa[j] - ma[j] * ma[j] + ebb[j] - mb[j] * mb[j] + SSIM_C2;
            float s = A1 * A2 / (B1 * B2);
            float dA1 = k * A2 / (B1 * B2), dA2 = k * A1 / (B1 * B2);
            float dB1 = -k * s / B1, dB2 = -k * s / B2;
            gma[j] = dA1 * 2 * mb[j] - dA2 * 2 * mb[j] + dB1 * 2 * ma[j] - dB2 * 2 * ma[j];
            gmb[j] = dA1 * 2 * ma[j] - dA2 * 2 * ma[j] + dB1 * 2 * mb[j] - dB2 * 2 * mb[j];
            gaa[j] = dB2, gbb[j] = dB2, gab[j] = 2 * dA2;
        }
        /* The window filter is its own transpose (symmetric kernel, zero padding). */
        float *outs[5] = {gma, gmb, gaa, gbb, gab};
        for (int q = 0; q < 5; q++) {
            gauss(c->win, outs[q], f, tmp, H, W);
            memcpy(outs[q], f, (size_t)hw * sizeof(float));
        }
        float *da = c->a->g ? c->a->g + p * hw : NULL, *db = c->b->g ? c->b->g + p * hw : NULL;
        for (int64_t j = 0; j < hw; j++) {
            if (da)
                da[j] += gma[j] + 2 * a[j] * gaa[j] + b[j] * gab[j];
            if (db)
                db[j] += gmb[j] + 2 * b[j] * gbb[j] + a[j] * gab[j];
        }
    }
}

static void ssim_backward(e3g_nn_graph *g, nn_node *nd)
{
    ssim_ctx *c = (ssim_ctx *)nd->ptr;
    nn_grad(g, c->a);
    nn_grad(g, c->b);
    e3g_parallel_for((int64_t)c->a->n * c->a->c, 1, ssim_bwd, c);
}

e3g_nn_tensor *e3g_nn_ssim(e3g_nn_graph *g, e3g_nn_tensor *a, e3g_nn_tensor *b)
{
    if (!a || !b)
        return nn_fail(g, "nn ssim: missing input");
    if (!nn_same_shape(a, b))
        return nn_fail(g, "nn ssim: shapes (%d,%d,%d,%d) and (%d,%d,%d,%d): expected equal", a->n,
                       a->c, a->h, a->w, b->n, b->c, b->h, b->w);
    ssim_ctx *c = nn_alloc(g, sizeof *c);
    *c = (ssim_ctx){.a = a, .b = b};
    double z = 0.0;
    for (int k = -SSIM_R; k <= SSIM_R; k++)
        z += exp(-(double)(k * k) / (2.0 * 1.5 * 1.5));
    for (int k = -SSIM_R; k <= SSIM_R; k++)
        c->win[k + SSIM_R] = (float)(exp(-(double)(k * k) / (2.0 * 1.5 * 1.5)) / z);
    c->y = nn_out(g, 1, 1, 1, 1, a, b, NULL);
    if (!c->y)
        return NULL;
    int64_t planes = (int64_t)a->n * a->c;
    c->part = nn_alloc(g, (size_t)planes * sizeof(double));
    e3g_parallel_for(planes, 1, ssim_fwd, c);
    double s = 0.0;
    for (int64_t p = 0; p < planes; p++)
        s += c->part[p];
    c->y->v[0] = (float)(s / (double)e3g_nn_numel(a));
    nn_node *nd = nn_record(g, ssim_backward, c->y, a, b, NULL);
    if (nd)
        nd->ptr = c;
    return c->y;
}

/* ops_norm.c — GroupNorm and BatchNorm (training with batch statistics and running-stat
 * updates, eval with running statistics), forward and backward. Statistics are summed in double
 * within one chunk per group or channel, so they do not depend on the thread count; BatchNorm's
 * as per-item partials combined in item order, across processes when the graph has a gather. */
#include "nn_impl.h"

#include <math.h>

/* ------------------------------------------------------------------ GroupNorm */

typedef struct {
    e3g_nn_tensor *x, *gm, *bt, *y;
    int groups, cpg;
    int64_t hw;
    float eps;
    float *mean, *rstd;   /* N * groups */
} gn_ctx;

static void gn_fwd(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    (void)ci;
    gn_ctx *c = vc;
    int64_t m = c->cpg * c->hw;
    for (int64_t i = i0; i < i1; i++) {
        const float *x = c->x->v + i * m;
        float *y = c->y->v + i * m;
        double s = 0.0, s2 = 0.0;
        for (int64_t j = 0; j < m; j++)
            s += x[j];
        double mu = s / (double)m;
        for (int64_t j = 0; j < m; j++)
            s2 += (x[j] - mu) * (x[j] - mu);
        float rs = (float)(1.0 / sqrt(s2 / (double)m + c->eps));
        c->mean[i] = (float)mu, c->rstd[i] = rs;
        int cbase = (int)(i % c->groups) * c->cpg;
        for (int k = 0; k < c->cpg; k++) {
            float ga = c->gm ? c->gm->v[cbase + k] : 1.0f, be = c->bt ? c->bt->v[cbase + k] : 0.0f;
            float a = rs * ga, b = be - (float)mu * a;
            const float *xr = x + k * c->hw;
            float *yr = y + k * c->hw;
            for (int64_t j = 0; j < c->hw; j++)
                yr[j] = xr[j] * a + b;
        }
    }
}

static void gn_bwd_dx(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    (void)ci;
    gn_ctx *c = vc;
    int64_t m = c->cpg * c->hw;
    for (int64_t i = i0; i < i1; i++) {
        const float *x = c->x->v + i * m, *dy = c->y->g + i * m;
        float *dx = c->x->g + i * m;
        float mu = c->mean[i], rs = c->rstd[i];
        int cbase = (int)(i % c->groups) * c->cpg;
        double sd = 0.0, sdx = 0.0;   /* sums of dxhat and dxhat * xhat */
        for (int k = 0; k < c->cpg; k++) {
            float ga = c->gm ? c->gm->v[cbase + k] : 1.0f;
            for (int64_t j = k * c->hw; j < (k + 1) * c->hw; j++) {
                double d = dy[j] * ga;
                sd += d;
                sdx += d * (x[j] - mu) * rs;
            }
        }
        float a = (float)(sd / m), b = (float)(sdx / m);
        for (int k = 0; k < c->cpg; k++) {
            float ga = c->gm ? c->gm->v[cbase + k] : 1.0f;
            for (int64_t j = k * c->hw; j < (k + 1) * c->hw; j++) {
                float xh = (x[j] - mu) * rs;
                dx[j] += rs * (dy[j] * ga - a - xh * b);
            }
        }
    }
}

static void gn_bwd_affine(void *vc, int64_t c0, int64_t c1, int64_t ci)
{
    (void)ci;
    gn_ctx *c = vc;
    int C = c->x->c;
    for (int64_t ch = c0; ch < c1; ch++) {
        double sg = 0.0, sb = 0.0;
        for (int n = 0; n < c->x->n; n++) {
            int64_t gi = (int64_t)n * c->groups + ch / c->cpg;
            const float *x = c->x->v + ((int64_t)n * C + ch) * c->hw;
            const float *dy = c->y->g + ((int64_t)n * C + ch) * c->hw;
            for (int64_t j = 0; j < c->hw; j++) {
                sg += (double)dy[j] * (x[j] - c->mean[gi]) * c->rstd[gi];
                sb += dy[j];
            }
        }
        if (c->gm && c->gm->g)
            c->gm->g[ch] += (float)sg;
        if (c->bt && c->bt->g)
            c->bt->g[ch] += (float)sb;
    }
}

static void gn_backward(e3g_nn_graph *g, nn_node *nd)
{
    gn_ctx *c = (gn_ctx *)nd->ptr;
    if (nn_grad(g, c->x))
        e3g_parallel_for((int64_t)c->x->n * c->groups, 1, gn_bwd_dx, c);
    int wg = c->gm && nn_grad(g, c->gm);
    int wb = c->bt && nn_grad(g, c->bt);
    if (wg || wb)
        e3g_parallel_for(c->x->c, 1, gn_bwd_affine, c);
}

e3g_nn_tensor *e3g_nn_group_norm(e3g_nn_graph *g, e3g_nn_tensor *x, int groups,
                                 e3g_nn_tensor *gamma, e3g_nn_tensor *beta, float eps)
{
    if (!x)
        return nn_fail(g, "nn group_norm: missing input");
    if (groups < 1 || x->c % groups)
        return nn_fail(g, "nn group_norm: %d channels in %d groups: expected a divisor", x->c,
                       groups);
    if ((gamma && e3g_nn_numel(gamma) != x->c) || (beta && e3g_nn_numel(beta) != x->c))
        return nn_fail(g, "nn group_norm: gamma/beta: expected %d values", x->c);
    gn_ctx *c = nn_alloc(g, sizeof *c);
    *c = (gn_ctx){.x = x, .gm = gamma, .bt = beta, .groups = groups, .cpg = x->c / groups,
                  .hw = (int64_t)x->h * x->w, .eps = eps};
    c->y = nn_out(g, x->n, x->c, x->h, x->w, x, gamma, beta);
    if (!c->y)
        return NULL;
    c->mean = e3g_nn_scratch(g, (int64_t)x->n * groups);
    c->rstd = e3g_nn_scratch(g, (int64_t)x->n * groups);
    e3g_parallel_for((int64_t)x->n * groups, 1, gn_fwd, c);
    nn_node *nd = nn_record(g, gn_backward, c->y, x, gamma, beta);
    if (nd)
        nd->ptr = c;
    return c->y;
}

/* ------------------------------------------------------------------ BatchNorm
 * Batch statistics and the backward sums are per-item partials (double) combined in item order
 * (nn_items_gather: across processes when the graph has a gather), so a batch split over
 * processes gives the bits of the whole batch in one. */

typedef struct {
    e3g_nn_tensor *x, *gm, *bt, *rm, *rv, *y;
    int training, update;
    float momentum, eps;
    int64_t hw;
    float *mean, *rstd;   /* per channel: the statistics used */
    double *part;         /* per item x channel partials (x 2 in backward) */
    const double *sum;    /* per channel: the combined partials */
    double *mu;           /* per channel, double */
    double cnt;           /* backward: elements per channel in the (global) batch */
} bn_ctx;

/* part[n][ch] = sum_j x (pass 0) or sum_j (x - mu)^2 (pass 1). */
static void bn_fwd_part(void *vc, int64_t c0, int64_t c1, int64_t pass)
{
    bn_ctx *c = vc;
    int C = c->x->c, N = c->x->n;
    for (int64_t ch = c0; ch < c1; ch++)
        for (int n = 0; n < N; n++) {
            const float *x = c->x->v + ((int64_t)n * C + ch) * c->hw;
            double s = 0.0;
            if (pass == 0)
                for (int64_t j = 0; j < c->hw; j++)
                    s += x[j];
            else {
                double mu = c->mu[ch];
                for (int64_t j = 0; j < c->hw; j++)
                    s += (x[j] - mu) * (x[j] - mu);
            }
            c->part[(int64_t)n * C + ch] = s;
        }
}

static void bn_fwd_part0(void *vc, int64_t c0, int64_t c1, int64_t ci)
{
    (void)ci;
    bn_fwd_part(vc, c0, c1, 0);
}

static void bn_fwd_part1(void *vc, int64_t c0, int64_t c1, int64_t ci)
{
    (void)ci;
    bn_fwd_part(vc, c0, c1, 1);
}

static void bn_fwd(void *vc, int64_t c0, int64_t c1, int64_t ci)
{
    (void)ci;
    bn_ctx *c = vc;
    int C = c->x->c, N = c->x->n;
    for (int64_t ch = c0; ch < c1; ch++) {
        float rs = c->rstd[ch], mu = c->mean[ch];
        float ga = c->gm ? c->gm->v[ch] : 1.0f, be = c->bt ? c->bt->v[ch] : 0.0f;
        float a = rs * ga, b = be - mu * a;
        for (int n = 0; n < N; n++) {
            const float *x = c->x->v + ((int64_t)n * C + ch) * c->hw;
            float *y = c->y->v + ((int64_t)n * C + ch) * c->hw;
            for (int64_t j = 0; j < c->hw; j++)
                y[j] = x[j] * a + b;
        }
    }
}

/* The statistics of the (global) batch; 0, or -1 with the error in the graph. */
static int bn_stats(e3g_nn_graph *g, bn_ctx *c)
{
    int C = c->x->c, N = c->x->n, total = N;
    if (!c->training) {
        for (int ch = 0; ch < C; ch++) {
            c->mean[ch] = c->rm->v[ch];
            c->rstd[ch] = (float)(1.0 / sqrt((double)c->rv->v[ch] + c->eps));
        }
        return 0;
    }
    c->part = nn_alloc(g, (size_t)N * C * sizeof *c->part);
    c->mu = nn_alloc(g, (size_t)C * sizeof *c->mu);
    double *s = nn_alloc(g, (size_t)C * sizeof *s), *s2 = nn_alloc(g, (size_t)C * sizeof *s2);
    e3g_parallel_for(C, 1, bn_fwd_part0, c);
    const double *rows = nn_items_gather(g, c->part, N, C, &total);
    if (!rows)
        return -1;
    nn_items_sum(rows, total, C, s);
    double cnt = (double)total * c->hw;
    for (int ch = 0; ch < C; ch++)
        c->mu[ch] = s[ch] / cnt;
    e3g_parallel_for(C, 1, bn_fwd_part1, c);
    if (!(rows = nn_items_gather(g, c->part, N, C, &total)))
        return -1;
    nn_items_sum(rows, total, C, s2);
    for (int ch = 0; ch < C; ch++) {
        double mu = c->mu[ch], var = s2[ch] / cnt;
        if (c->update) {
            float m = c->momentum;
            double unb = cnt > 1 ? s2[ch] / (cnt - 1) : var;
            c->rm->v[ch] = (1 - m) * c->rm->v[ch] + m * (float)mu;
            c->rv->v[ch] = (1 - m) * c->rv->v[ch] + m * (float)unb;
        }
        c->mean[ch] = (float)mu;
        c->rstd[ch] = (float)(1.0 / sqrt(var + c->eps));
    }
    return 0;
}

/* part[n][ch] = sum dy, part[n][C + ch] = sum dy * xhat over item n. */
static void bn_bwd_part(void *vc, int64_t c0, int64_t c1, int64_t ci)
{
    (void)ci;
    bn_ctx *c = vc;
    int C = c->x->c, N = c->x->n;
    for (int64_t ch = c0; ch < c1; ch++) {
        float mu = c->mean[ch], rs = c->rstd[ch];
        for (int n = 0; n < N; n++) {
            const float *x = c->x->v + ((int64_t)n * C + ch) * c->hw;
            const float *dy = c->y->g + ((int64_t)n * C + ch) * c->hw;
            double sb = 0.0, sg = 0.0;
            for (int64_t j = 0; j < c->hw; j++) {
                sb += dy[j];
                sg += (double)dy[j] * (x[j] - mu) * rs;
            }
            c->part[(int64_t)n * 2 * C + ch] = sb;
            c->part[(int64_t)n * 2 * C + C + ch] = sg;
        }
    }
}

static void bn_bwd(void *vc, int64_t c0, int64_t c1, int64_t ci)
{
    (void)ci;
    bn_ctx *c = vc;
    int C = c->x->c, N = c->x->n;
    double cnt = c->cnt;
    for (int64_t ch = c0; ch < c1; ch++) {
        float mu = c->mean[ch], rs = c->rstd[ch], ga = c->gm ? c->gm->v[ch] : 1.0f;
        double sb = c->sum[ch], sg = c->sum[C + ch];
        if (c->gm && c->gm->g)
            c->gm->g[ch] += (float)sg;
        if (c->bt && c->bt->g)
            c->bt->g[ch] += (float)sb;
        if (!c->x->g)
            continue;
        /* Training: the statistics depend on x too; eval: a fixed affine map. */
        float a = c->training ? (float)(sb * ga / cnt) : 0.0f;
        float b = c->training ? (float)(sg * ga / cnt) : 0.0f;
        for (int n = 0; n < N; n++) {
            const float *x = c->x->v + ((int64_t)n * C + ch) * c->hw;
            const float *dy = c->y->g + ((int64_t)n * C + ch) * c->hw;
            float *dx = c->x->g + ((int64_t)n * C + ch) * c->hw;
            for (int64_t j = 0; j < c->hw; j++)
                dx[j] += rs * (dy[j] * ga - a - (x[j] - mu) * rs * b);
        }
    }
}

static void bn_backward(e3g_nn_graph *g, nn_node *nd)
{
    bn_ctx *c = (bn_ctx *)nd->ptr;
    int C = c->x->c, N = c->x->n, total = N;
    nn_grad(g, c->x);
    if (c->gm)
        nn_grad(g, c->gm);
    if (c->bt)
        nn_grad(g, c->bt);
    c->part = nn_alloc(g, (size_t)N * 2 * C * sizeof *c->part);
    e3g_parallel_for(C, 1, bn_bwd_part, c);
    const double *rows = nn_items_gather(g, c->part, N, 2 * C, &total);
    if (!rows)
        return; /* the error is in the graph */
    double *sum = nn_alloc(g, (size_t)2 * C * sizeof *sum);
    nn_items_sum(rows, total, 2 * C, sum);
    c->sum = sum;
    c->cnt = (double)total * c->hw;
    e3g_parallel_for(C, 1, bn_bwd, c);
}

e3g_nn_tensor *e3g_nn_batch_norm(e3g_nn_graph *g, e3g_nn_tensor *x, e3g_nn_tensor *gamma,
                                 e3g_nn_tensor *beta, e3g_nn_tensor *running_mean,
                                 e3g_nn_tensor *running_var, int training, float momentum,
                                 float eps)
{
    if (!x || !running_mean || !running_var)
        return nn_fail(g, "nn batch_norm: missing input or running statistics");
    if (e3g_nn_numel(running_mean) != x->c || e3g_nn_numel(running_var) != x->c ||
        (gamma && e3g_nn_numel(gamma) != x->c) || (beta && e3g_nn_numel(beta) != x->c))
        return nn_fail(g, "nn batch_norm: statistics/gamma/beta: expected %d values", x->c);
    bn_ctx *c = nn_alloc(g, sizeof *c);
    *c = (bn_ctx){.x = x, .gm = gamma, .bt = beta, .rm = running_mean, .rv = running_var,
                  .training = training, .update = training && g->record, .momentum = momentum,
                  .eps = eps, .hw = (int64_t)x->h * x->w};
    c->y = nn_out(g, x->n, x->c, x->h, x->w, x, gamma, beta);
    if (!c->y)
        return NULL;
    c->mean = e3g_nn_scratch(g, x->c);
    c->rstd = e3g_nn_scratch(g, x->c);
    if (bn_stats(g, c) != 0)
        return NULL;
    e3g_parallel_for(x->c, 1, bn_fwd, c);
    nn_node *nd = nn_record(g, bn_backward, c->y, x, gamma, beta);
    if (nd)
        nd->ptr = c;
    return c->y;
}

/* ------------------------------------------------------------------ fused GroupNorm, scale-shift,
 * SiLU (the UNet's norm layers): per (item, group) chunk, one pass for the statistics and one
 * for the output; backward recomputes the normalised values from x and the saved statistics
 * (two passes, the group's pre-activation gradients kept in a per-thread workspace), so none of
 * the three intermediate tensors of the separate ops, nor their gradients, exists. */

#define LANES 8        /* float accumulators of a vectorised sum */
#define GNA_BLOCK 256  /* elements per block of such a sum, each added in double */

typedef struct {
    e3g_nn_tensor *x, *gm, *bt, *ss, *y;
    int groups, cpg, silu;
    int dx_fresh;         /* backward: x->g just allocated, written (=) instead of added to */
    int64_t hw;
    float eps;
    float *mean, *rstd;   /* N * groups */
    double *pg, *pb;      /* backward: per (item, channel) partials of the gamma, beta gradients */
} gna_ctx;

/* The per-channel factors of chunk i: z = x * a + b before the activation; sc, u0 = 1 + scale
 * and the affine of x -> gamma * xhat + beta as (ua, ub). */
typedef struct {
    float a, b, sc, ua, ub;
} gna_chan;

static gna_chan gna_channel(const gna_ctx *c, int n, int ch, float mu, float rs)
{
    int C = c->x->c;
    float ga = c->gm ? c->gm->v[ch] : 1.0f, be = c->bt ? c->bt->v[ch] : 0.0f;
    float sc = c->ss ? 1.0f + c->ss->v[(int64_t)n * 2 * C + ch] : 1.0f;
    float sh = c->ss ? c->ss->v[(int64_t)n * 2 * C + C + ch] : 0.0f;
    gna_chan k;
    k.ua = rs * ga, k.ub = be - mu * k.ua;
    k.sc = sc;
    k.a = k.ua * sc, k.b = k.ub * sc + sh;
    return k;
}

/* sum of x (square 0) or of (x - shift)^2 (square 1): fixed float lanes per block (vector
 * code in an order set by m alone), the blocks added in double. */
static inline double lane_sum(const float *x, int64_t m, float shift, int square)
{
    double s = 0.0;
    for (int64_t j0 = 0; j0 < m; j0 += GNA_BLOCK) {
        int64_t j1 = j0 + GNA_BLOCK < m ? j0 + GNA_BLOCK : m, jv = j0;
        float a[LANES] = {0};
        if (square) {
            for (; jv + LANES <= j1; jv += LANES)
                for (int l = 0; l < LANES; l++)
                    a[l] += (x[jv + l] - shift) * (x[jv + l] - shift);
            for (; jv < j1; jv++)
                a[0] += (x[jv] - shift) * (x[jv] - shift);
        } else {
            for (; jv + LANES <= j1; jv += LANES)
                for (int l = 0; l < LANES; l++)
                    a[l] += x[jv + l];
            for (; jv < j1; jv++)
                a[0] += x[jv];
        }
        for (int l = 0; l < LANES; l++)
            s += a[l];
    }
    return s;
}

NN_SIMD_CLONES
static void gna_fwd(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    (void)ci;
    gna_ctx *c = vc;
    int64_t m = c->cpg * c->hw;
    for (int64_t i = i0; i < i1; i++) {
        const float *x = c->x->v + i * m;
        float *y = c->y->v + i * m;
        double mu = lane_sum(x, m, 0.0f, 0) / (double)m;
        double s2 = lane_sum(x, m, (float)mu, 1);
        float rs = (float)(1.0 / sqrt(s2 / (double)m + c->eps));
        c->mean[i] = (float)mu, c->rstd[i] = rs;
        int n = (int)(i / c->groups), cbase = (int)(i % c->groups) * c->cpg;
        for (int k = 0; k < c->cpg; k++) {
            gna_chan f = gna_channel(c, n, cbase + k, (float)mu, rs);
            const float *xr = x + k * c->hw;
            float *yr = y + k * c->hw;
            if (c->silu)
                for (int64_t j = 0; j < c->hw; j++) {
                    float z = xr[j] * f.a + f.b;
                    yr[j] = z / (1.0f + nn_expf(-z));
                }
            else
                for (int64_t j = 0; j < c->hw; j++)
                    yr[j] = xr[j] * f.a + f.b;
        }
    }
}

NN_SIMD_CLONES
static void gna_bwd(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    (void)ci;
    gna_ctx *c = vc;
    int C = c->x->c;
    int64_t m = c->cpg * c->hw;
    float *dxh = nn_workspace(0, (size_t)m);   /* gradient of xhat */
    for (int64_t i = i0; i < i1; i++) {
        const float *x = c->x->v + i * m, *dy = c->y->g + i * m;
        float mu = c->mean[i], rs = c->rstd[i];
        int n = (int)(i / c->groups), cbase = (int)(i % c->groups) * c->cpg;
        double sd = 0.0, sdx = 0.0;   /* sums of dxhat and dxhat * xhat over the group */
        for (int k = 0; k < c->cpg; k++) {
            int ch = cbase + k;
            gna_chan f = gna_channel(c, n, ch, mu, rs);
            float ga = c->gm ? c->gm->v[ch] : 1.0f;
            const float *xc = x + k * c->hw;
            float *dc = dxh + k * c->hw;
            if (c->silu)   /* dc = dL/dz */
                for (int64_t j = 0; j < c->hw; j++) {
                    float z = xc[j] * f.a + f.b, sg = 1.0f / (1.0f + nn_expf(-z));
                    dc[j] = dy[k * c->hw + j] * (sg * (1.0f + z * (1.0f - sg)));
                }
            else
                for (int64_t j = 0; j < c->hw; j++)
                    dc[j] = dy[k * c->hw + j];
            /* sums of dz, dz * u, du, du * xhat: LANES float accumulators over blocks of
             * GNA_BLOCK elements (vector code in a fixed order), each block added in double */
            double sz = 0.0, szu = 0.0, sdu = 0.0, sdux = 0.0;
            for (int64_t j0 = 0; j0 < c->hw; j0 += GNA_BLOCK) {
                int64_t j1 = j0 + GNA_BLOCK < c->hw ? j0 + GNA_BLOCK : c->hw, jv = j0;
                float a0[LANES] = {0}, a1[LANES] = {0}, a2[LANES] = {0}, a3[LANES] = {0};
                for (; jv + LANES <= j1; jv += LANES)
                    for (int l = 0; l < LANES; l++) {
                        float xv = xc[jv + l], dz = dc[jv + l];
                        float u = xv * f.ua + f.ub, xh = (xv - mu) * rs, du = dz * f.sc;
                        a0[l] += dz, a1[l] += dz * u, a2[l] += du, a3[l] += du * xh;
                        dc[jv + l] = du * ga;
                    }
                for (; jv < j1; jv++) {
                    float xv = xc[jv], dz = dc[jv];
                    float u = xv * f.ua + f.ub, xh = (xv - mu) * rs, du = dz * f.sc;
                    a0[0] += dz, a1[0] += dz * u, a2[0] += du, a3[0] += du * xh;
                    dc[jv] = du * ga;
                }
                for (int l = 0; l < LANES; l++)
                    sz += a0[l], szu += a1[l], sdu += a2[l], sdux += a3[l];
            }
            sd += ga * sdu, sdx += ga * sdux;
            if (c->ss && c->ss->g) {
                c->ss->g[(int64_t)n * 2 * C + ch] += (float)szu;
                c->ss->g[(int64_t)n * 2 * C + C + ch] += (float)sz;
            }
            c->pg[(int64_t)n * C + ch] = sdux;
            c->pb[(int64_t)n * C + ch] = sdu;
        }
        if (c->x->g) {
            float *dx = c->x->g + i * m, a = (float)(sd / m), b = (float)(sdx / m);
            if (c->dx_fresh)
                for (int64_t j = 0; j < m; j++)
                    dx[j] = rs * (dxh[j] - a - (x[j] - mu) * rs * b);
            else
                for (int64_t j = 0; j < m; j++)
                    dx[j] += rs * (dxh[j] - a - (x[j] - mu) * rs * b);
        }
    }
}

static void gna_backward(e3g_nn_graph *g, nn_node *nd)
{
    gna_ctx *c = (gna_ctx *)nd->ptr;
    int N = c->x->n, C = c->x->c;
    nn_grad_fresh(g, c->x, &c->dx_fresh);
    if (c->ss)
        nn_grad(g, c->ss);
    c->pg = nn_alloc_raw(g, (size_t)N * C * sizeof(double));
    c->pb = nn_alloc_raw(g, (size_t)N * C * sizeof(double));
    e3g_parallel_for((int64_t)N * c->groups, 1, gna_bwd, c);
    float *dg = c->gm ? nn_grad(g, c->gm) : NULL, *db = c->bt ? nn_grad(g, c->bt) : NULL;
    for (int ch = 0; ch < C; ch++) {   /* items in order */
        double sg = 0.0, sb = 0.0;
        for (int n = 0; n < N; n++)
            sg += c->pg[(int64_t)n * C + ch], sb += c->pb[(int64_t)n * C + ch];
        if (dg)
            dg[ch] += (float)sg;
        if (db)
            db[ch] += (float)sb;
    }
}

e3g_nn_tensor *e3g_nn_group_norm_act(e3g_nn_graph *g, e3g_nn_tensor *x, int groups,
                                     e3g_nn_tensor *gamma, e3g_nn_tensor *beta, float eps,
                                     e3g_nn_tensor *ss, int silu)
{
    if (!x)
        return nn_fail(g, "nn group_norm_act: missing input");
    if (groups < 1 || x->c % groups)
        return nn_fail(g, "nn group_norm_act: %d channels in %d groups: expected a divisor",
                       x->c, groups);
    if ((gamma && e3g_nn_numel(gamma) != x->c) || (beta && e3g_nn_numel(beta) != x->c))
        return nn_fail(g, "nn group_norm_act: gamma/beta: expected %d values", x->c);
    if (ss && (ss->n != x->n || ss->c != 2 * x->c || ss->h != 1 || ss->w != 1))
        return nn_fail(g, "nn group_norm_act: scale-shift (%d,%d,%d,%d): expected (%d,%d,1,1)",
                       ss->n, ss->c, ss->h, ss->w, x->n, 2 * x->c);
    gna_ctx *c = nn_alloc(g, sizeof *c);
    *c = (gna_ctx){.x = x, .gm = gamma, .bt = beta, .ss = ss, .groups = groups,
                   .cpg = x->c / groups, .silu = silu != 0, .hw = (int64_t)x->h * x->w,
                   .eps = eps};
    c->y = nn_out(g, x->n, x->c, x->h, x->w, x, gamma, beta);
    if (!c->y)
        return NULL;
    c->y->needs_grad |= ss && ss->needs_grad;
    c->mean = e3g_nn_scratch(g, (int64_t)x->n * groups);
    c->rstd = e3g_nn_scratch(g, (int64_t)x->n * groups);
    e3g_parallel_for((int64_t)x->n * groups, 1, gna_fwd, c);
    nn_node *nd = nn_record(g, gna_backward, c->y, x, gamma, beta);
    if (nd)
        nd->ptr = c;
    return c->y;
}

/* ops_attn.c — multi-head self-attention over the H*W tokens of a (N, 3C, H, W) qkv tensor:
 * per (item, head) S = q^T k / sqrt(d), P = softmax over keys, out = v P^T, all through sgemm.
 * Computed in blocks of BQ queries x BK keys with an online softmax (FlashAttention, Dao et al.
 * 2022): the forward keeps only each query's log-sum-exp, the backward recomputes the blocks of
 * P from it, so memory is linear in the tokens (a few blocks per thread) instead of T^2 per
 * head. The plain version that keeps P stays for the tests (e3g_nn_set_attention_naive_for_tests
 * in nn_impl.h). Each (item, head) is one work item that visits its blocks in a fixed order. */
#include "nn_impl.h"

#include <cblas.h>
#include <math.h>

#define BQ 128
#define BK 128

static int attention_naive = 0;

void e3g_nn_set_attention_naive_for_tests(int on) { attention_naive = on; }

typedef struct {
    e3g_nn_tensor *qkv, *y;
    int heads, C, d, T;
    float scale;
    float *P;             /* plain: N * heads * T * T */
    float *lse;           /* blocked: N * heads * T log-sum-exp of each query's logits */
} attn_ctx;

static void attn_fwd(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    (void)ci;
    const attn_ctx *c = vc;
    int T = c->T, d = c->d;
    for (int64_t it = i0; it < i1; it++) {
        int n = (int)(it / c->heads), h = (int)(it % c->heads);
        const float *base = c->qkv->v + (int64_t)n * 3 * c->C * T;
        const float *Q = base + (int64_t)h * d * T, *K = Q + (int64_t)c->C * T,
                    *V = K + (int64_t)c->C * T;
        float *P = c->P + it * T * T;
        cblas_sgemm(CblasRowMajor, CblasTrans, CblasNoTrans, T, T, d, c->scale, Q, T, K, T, 0.0f,
                    P, T);
        for (int t = 0; t < T; t++) {
            float *r = P + (int64_t)t * T, mx = r[0];
            for (int s = 1; s < T; s++)
                mx = r[s] > mx ? r[s] : mx;
            double z = 0.0;
            for (int s = 0; s < T; s++) {
                r[s] = expf(r[s] - mx);
                z += r[s];
            }
            float iz = (float)(1.0 / z);
            for (int s = 0; s < T; s++)
                r[s] *= iz;
        }
        float *O = c->y->v + ((int64_t)n * c->C + (int64_t)h * d) * T;
        cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, d, T, T, 1.0f, V, T, P, T, 0.0f, O,
                    T);
    }
}

static void attn_bwd(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    (void)ci;
    const attn_ctx *c = vc;
    int T = c->T, d = c->d;
    float *dS = nn_workspace(0, (size_t)T * T);
    for (int64_t it = i0; it < i1; it++) {
        int n = (int)(it / c->heads), h = (int)(it % c->heads);
        int64_t off = (int64_t)n * 3 * c->C * T + (int64_t)h * d * T, cs = (int64_t)c->C * T;
        const float *Q = c->qkv->v + off, *K = Q + cs, *V = K + cs;
        float *dQ = c->qkv->g + off, *dK = dQ + cs, *dV = dK + cs;
        const float *P = c->P + it * T * T;
        const float *dO = c->y->g + ((int64_t)n * c->C + (int64_t)h * d) * T;
        cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, d, T, T, 1.0f, dO, T, P, T, 1.0f,
                    dV, T);
        cblas_sgemm(CblasRowMajor, CblasTrans, CblasNoTrans, T, T, d, 1.0f, dO, T, V, T, 0.0f, dS,
                    T);
        for (int t = 0; t < T; t++) {
            const float *p = P + (int64_t)t * T;
            float *r = dS + (int64_t)t * T;
            double dot = 0.0;
            for (int s = 0; s < T; s++)
                dot += (double)r[s] * p[s];
            for (int s = 0; s < T; s++)
                r[s] = p[s] * (r[s] - (float)dot);
        }
        cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, d, T, T, c->scale, K, T, dS, T, 1.0f,
                    dQ, T);
        cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, d, T, T, c->scale, Q, T, dS, T,
                    1.0f, dK, T);
    }
}

/* ------------------------------------------------------------------ blocked (flash) version */

/* The (item, head) pointers of item `it`. */
typedef struct {
    const float *Q, *K, *V;
    float *dQ, *dK, *dV;
    float *O;
    const float *dO;
    float *lse;
} attn_item;

static attn_item item_of(const attn_ctx *c, int64_t it, int grads)
{
    int n = (int)(it / c->heads), h = (int)(it % c->heads), T = c->T, d = c->d;
    int64_t off = (int64_t)n * 3 * c->C * T + (int64_t)h * d * T, cs = (int64_t)c->C * T;
    int64_t oo = ((int64_t)n * c->C + (int64_t)h * d) * T;
    attn_item a = {c->qkv->v + off, c->qkv->v + off + cs, c->qkv->v + off + 2 * cs,
                   NULL, NULL, NULL, c->y->v + oo, NULL, c->lse + it * T};
    if (grads) {
        a.dQ = c->qkv->g + off, a.dK = a.dQ + cs, a.dV = a.dK + cs;
        a.dO = c->y->g + oo;
    }
    return a;
}

static void flash_fwd(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    (void)ci;
    const attn_ctx *c = vc;
    int T = c->T, d = c->d;
    float *S = nn_workspace(0, (size_t)BQ * BK);
    float *acc = nn_workspace(1, (size_t)d * BQ);        /* d x bq, unnormalised output */
    float *mx = nn_workspace(2, (size_t)2 * BQ), *sum = mx + BQ;
    for (int64_t it = i0; it < i1; it++) {
        attn_item a = item_of(c, it, 0);
        for (int t0 = 0; t0 < T; t0 += BQ) {
            int bq = T - t0 < BQ ? T - t0 : BQ;
            for (int t = 0; t < bq; t++)
                mx[t] = -INFINITY, sum[t] = 0.0f;
            for (int s0 = 0; s0 < T; s0 += BK) {
                int bk = T - s0 < BK ? T - s0 : BK;
                cblas_sgemm(CblasRowMajor, CblasTrans, CblasNoTrans, bq, bk, d, c->scale,
                            a.Q + t0, T, a.K + s0, T, 0.0f, S, bk);
                for (int t = 0; t < bq; t++) {   /* online softmax: rescale what came before */
                    float *r = S + (size_t)t * bk, m = mx[t];
                    for (int s = 0; s < bk; s++)
                        m = r[s] > m ? r[s] : m;
                    float alpha = expf(mx[t] - m), z = 0.0f;   /* exp(-inf) = 0 at the start */
                    for (int s = 0; s < bk; s++) {
                        r[s] = expf(r[s] - m);
                        z += r[s];
                    }
                    sum[t] = sum[t] * alpha + z;
                    mx[t] = m;
                    if (s0 > 0)
                        for (int k = 0; k < d; k++)
                            acc[(size_t)k * bq + t] *= alpha;
                }
                /* acc (d x bq) += V_blk (d x bk) P^T (bk x bq) */
                cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, d, bq, bk, 1.0f, a.V + s0, T,
                            S, bk, s0 > 0 ? 1.0f : 0.0f, acc, bq);
            }
            for (int t = 0; t < bq; t++) {
                float iz = 1.0f / sum[t];
                for (int k = 0; k < d; k++)
                    a.O[(size_t)k * T + t0 + t] = acc[(size_t)k * bq + t] * iz;
                a.lse[t0 + t] = mx[t] + logf(sum[t]);
            }
        }
    }
}

static void flash_bwd(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    (void)ci;
    const attn_ctx *c = vc;
    int T = c->T, d = c->d;
    float *P = nn_workspace(0, (size_t)BQ * BK), *dS = nn_workspace(1, (size_t)BQ * BK);
    float *D = nn_workspace(2, (size_t)T);
    for (int64_t it = i0; it < i1; it++) {
        attn_item a = item_of(c, it, 1);
        for (int t = 0; t < T; t++) {   /* D_t = dO_t . O_t = sum_s P_ts dP_ts */
            double s = 0.0;
            for (int k = 0; k < d; k++)
                s += (double)a.dO[(size_t)k * T + t] * a.O[(size_t)k * T + t];
            D[t] = (float)s;
        }
        for (int t0 = 0; t0 < T; t0 += BQ) {
            int bq = T - t0 < BQ ? T - t0 : BQ;
            for (int s0 = 0; s0 < T; s0 += BK) {
                int bk = T - s0 < BK ? T - s0 : BK;
                cblas_sgemm(CblasRowMajor, CblasTrans, CblasNoTrans, bq, bk, d, c->scale,
                            a.Q + t0, T, a.K + s0, T, 0.0f, P, bk);
                for (int t = 0; t < bq; t++) {
                    float *r = P + (size_t)t * bk, l = a.lse[t0 + t];
                    for (int s = 0; s < bk; s++)
                        r[s] = expf(r[s] - l);
                }
                /* dV_blk (d x bk) += dO_blk (d x bq) P (bq x bk) */
                cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, d, bk, bq, 1.0f, a.dO + t0,
                            T, P, bk, 1.0f, a.dV + s0, T);
                /* dP = dO_blk^T V_blk (bq x bk); dS = P (dP - D) */
                cblas_sgemm(CblasRowMajor, CblasTrans, CblasNoTrans, bq, bk, d, 1.0f, a.dO + t0, T,
                            a.V + s0, T, 0.0f, dS, bk);
                for (int t = 0; t < bq; t++) {
                    const float *p = P + (size_t)t * bk;
                    float *r = dS + (size_t)t * bk, Dt = D[t0 + t];
                    for (int s = 0; s < bk; s++)
                        r[s] = p[s] * (r[s] - Dt);
                }
                /* dQ_blk (d x bq) += scale K_blk dS^T; dK_blk (d x bk) += scale Q_blk dS */
                cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, d, bq, bk, c->scale,
                            a.K + s0, T, dS, bk, 1.0f, a.dQ + t0, T);
                cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, d, bk, bq, c->scale,
                            a.Q + t0, T, dS, bk, 1.0f, a.dK + s0, T);
            }
        }
    }
}

static void attn_backward(e3g_nn_graph *g, nn_node *nd)
{
    attn_ctx *c = (attn_ctx *)nd->ptr;
    if (nn_grad(g, c->qkv))
        e3g_parallel_for((int64_t)c->qkv->n * c->heads, 1, c->P ? attn_bwd : flash_bwd, c);
}

e3g_nn_tensor *e3g_nn_attention(e3g_nn_graph *g, e3g_nn_tensor *qkv, int heads)
{
    if (!qkv)
        return nn_fail(g, "nn attention: missing input");
    if (heads < 1 || qkv->c % (3 * heads))
        return nn_fail(g, "nn attention: %d qkv channels with %d heads: expected a multiple of "
                       "3 x heads", qkv->c, heads);
    attn_ctx *c = nn_alloc(g, sizeof *c);
    *c = (attn_ctx){.qkv = qkv, .heads = heads, .C = qkv->c / 3, .T = qkv->h * qkv->w};
    c->d = c->C / heads;
    c->scale = 1.0f / sqrtf((float)c->d);
    c->y = nn_out(g, qkv->n, c->C, qkv->h, qkv->w, qkv, NULL, NULL);
    if (!c->y)
        return NULL;
    if (attention_naive) {
        c->P = e3g_nn_scratch(g, (int64_t)qkv->n * heads * c->T * c->T);
        e3g_parallel_for((int64_t)qkv->n * heads, 1, attn_fwd, c);
    } else {
        c->lse = nn_alloc_raw(g, (size_t)qkv->n * heads * c->T * sizeof(float));
        e3g_parallel_for((int64_t)qkv->n * heads, 1, flash_fwd, c);
    }
    nn_node *nd = nn_record(g, attn_backward, c->y, qkv, NULL, NULL);
    if (nd)
        nd->ptr = c;
    return c->y;
}

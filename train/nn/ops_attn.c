/* ops_attn.c — multi-head self-attention over the H*W tokens of a (N, 3C, H, W) qkv tensor:
 * per (item, head) S = q^T k / sqrt(d), P = softmax over keys, out = v P^T, all through sgemm.
 * The forward keeps P for backward (N * heads * T^2 floats); there is no flash-style tiling. */
#include "nn_impl.h"

#include <cblas.h>
#include <math.h>

typedef struct {
    e3g_nn_tensor *qkv, *y;
    int heads, C, d, T;
    float scale;
    float *P;             /* N * heads * T * T */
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

static void attn_backward(e3g_nn_graph *g, nn_node *nd)
{
    attn_ctx *c = (attn_ctx *)nd->ptr;
    if (nn_grad(g, c->qkv))
        e3g_parallel_for((int64_t)c->qkv->n * c->heads, 1, attn_bwd, c);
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
    c->P = e3g_nn_scratch(g, (int64_t)qkv->n * heads * c->T * c->T);
    e3g_parallel_for((int64_t)qkv->n * heads, 1, attn_fwd, c);
    nn_node *nd = nn_record(g, attn_backward, c->y, qkv, NULL, NULL);
    if (nd)
        nd->ptr = c;
    return c->y;
}

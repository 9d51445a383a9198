/* ops_elem.c — elementwise and layout ops: SiLU, sigmoid, tanh, affine, the normalised tanh of
 * the UV features, add / mul (same shape or (N,C,1,1) broadcast), channel concat / split,
 * nearest upsample x2, average pool, the sinusoidal timestep embedding and sum. Each op is one
 * forward and one backward; loops split into chunks fixed by the sizes. */
#include "nn_impl.h"

#include <math.h>
#include <string.h>

/* ------------------------------------------------------------------ unary */

typedef enum { U_SILU, U_SIGMOID, U_TANH, U_AFFINE, U_NTANH } unary_kind;

typedef struct {
    unary_kind kind;
    e3g_nn_tensor *x, *y;
    float a, b, clip;   /* affine: a x + b; ntanh: y = clip tanh(a x + b) */
} unary_ctx;

static inline float sigm(float x) { return 1.0f / (1.0f + expf(-x)); }

static void unary_fwd(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    (void)ci;
    const unary_ctx *c = vc;
    const float *x = c->x->v;
    float *y = c->y->v;
    for (int64_t i = i0; i < i1; i++) {
        switch (c->kind) {
        case U_SILU: y[i] = x[i] * sigm(x[i]); break;
        case U_SIGMOID: y[i] = sigm(x[i]); break;
        case U_TANH: y[i] = tanhf(x[i]); break;
        case U_AFFINE: y[i] = c->a * x[i] + c->b; break;
        case U_NTANH: y[i] = c->clip * tanhf(c->a * x[i] + c->b); break;
        }
    }
}

static void unary_bwd(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    (void)ci;
    const unary_ctx *c = vc;
    const float *x = c->x->v, *y = c->y->v, *dy = c->y->g;
    float *dx = c->x->g;
    for (int64_t i = i0; i < i1; i++) {
        float d = 0.0f;
        switch (c->kind) {
        case U_SILU: {
            float s = sigm(x[i]);
            d = s * (1.0f + x[i] * (1.0f - s));
            break;
        }
        case U_SIGMOID: d = y[i] * (1.0f - y[i]); break;
        case U_TANH: d = 1.0f - y[i] * y[i]; break;
        case U_AFFINE: d = c->a; break;
        case U_NTANH: {
            float t = y[i] / c->clip;
            d = c->clip * c->a * (1.0f - t * t);
            break;
        }
        }
        dx[i] += dy[i] * d;
    }
}

static void unary_backward(e3g_nn_graph *g, nn_node *nd)
{
    unary_ctx *c = (unary_ctx *)nd->ptr;
    if (nn_grad(g, c->x))
        e3g_parallel_for(e3g_nn_numel(c->x), NN_ELEM_CHUNK, unary_bwd, c);
}

static e3g_nn_tensor *unary(e3g_nn_graph *g, e3g_nn_tensor *x, unary_kind k, float a, float b,
                            float clip, const char *name)
{
    if (!x)
        return nn_fail(g, "nn %s: missing input", name);
    unary_ctx *c = nn_alloc(g, sizeof *c);
    *c = (unary_ctx){.kind = k, .x = x, .a = a, .b = b, .clip = clip};
    c->y = nn_out(g, x->n, x->c, x->h, x->w, x, NULL, NULL);
    if (!c->y)
        return NULL;
    e3g_parallel_for(e3g_nn_numel(x), NN_ELEM_CHUNK, unary_fwd, c);
    nn_node *nd = nn_record(g, unary_backward, c->y, x, NULL, NULL);
    if (nd)
        nd->ptr = c;
    return c->y;
}

e3g_nn_tensor *e3g_nn_silu(e3g_nn_graph *g, e3g_nn_tensor *x)
{
    return unary(g, x, U_SILU, 0, 0, 0, "silu");
}

e3g_nn_tensor *e3g_nn_sigmoid(e3g_nn_graph *g, e3g_nn_tensor *x)
{
    return unary(g, x, U_SIGMOID, 0, 0, 0, "sigmoid");
}

e3g_nn_tensor *e3g_nn_tanh(e3g_nn_graph *g, e3g_nn_tensor *x)
{
    return unary(g, x, U_TANH, 0, 0, 0, "tanh");
}

e3g_nn_tensor *e3g_nn_affine(e3g_nn_graph *g, e3g_nn_tensor *x, float alpha, float beta)
{
    return unary(g, x, U_AFFINE, alpha, beta, 0, "affine");
}

e3g_nn_tensor *e3g_nn_norm_tanh(e3g_nn_graph *g, e3g_nn_tensor *x, const e3g_nn_ntanh *nt,
                                int update_stats)
{
    if (!x || !nt || !nt->running || e3g_nn_numel(nt->running) != 2 || !(nt->clip > 0))
        return nn_fail(g, "nn norm_tanh: expected an input, a (2,1,1,1) running buffer and "
                       "clip > 0");
    float *run = nt->running->v;
    if (update_stats) {
        /* No gradient through the statistics (as SSDNeRF): they only steer the scale. */
        /* Per-item partials combined in item order (across processes with a gather, nn.h). */
        int64_t per = (int64_t)x->c * x->h * x->w;
        int total = x->n;
        double *part = nn_alloc(g, (size_t)x->n * sizeof *part), s = 0.0, s2 = 0.0;
        for (int b = 0; b < x->n; b++) {
            double t = 0.0;
            for (int64_t i = b * per; i < (b + 1) * per; i++)
                t += x->v[i];
            part[b] = t;
        }
        const double *rows = nn_items_gather(g, part, x->n, 1, &total);
        if (!rows)
            return NULL;
        nn_items_sum(rows, total, 1, &s);
        int64_t n = (int64_t)total * per;
        double mu = s / (double)n;
        for (int b = 0; b < x->n; b++) {
            double t = 0.0;
            for (int64_t i = b * per; i < (b + 1) * per; i++)
                t += (x->v[i] - mu) * (x->v[i] - mu);
            part[b] = t;
        }
        if (!(rows = nn_items_gather(g, part, x->n, 1, &total)))
            return NULL;
        nn_items_sum(rows, total, 1, &s2);
        double var = n > 1 ? s2 / (double)(n - 1) : 0.0;
        run[0] = (1 - nt->momentum) * run[0] + nt->momentum * (float)mu;
        run[1] = (1 - nt->momentum) * run[1] + nt->momentum * (float)var;
    }
    float s = nt->std / (sqrtf(run[1]) + nt->eps);
    float off = nt->mean - run[0] * s;
    return unary(g, x, U_NTANH, s / nt->clip, off / nt->clip, nt->clip, "norm_tanh");
}

/* ------------------------------------------------------------------ add, mul */

typedef struct {
    int mul;
    e3g_nn_tensor *a, *b, *y;
    int64_t hw, bhw;      /* plane size of a; of b (hw, or 1 when broadcast) */
    int a_fresh, b_fresh; /* backward: the gradient was just allocated: written, not added to */
} bin_ctx;

static void bin_fwd(void *vc, int64_t p0, int64_t p1, int64_t ci)
{
    (void)ci;
    const bin_ctx *c = vc;
    for (int64_t p = p0; p < p1; p++) {
        const float *a = c->a->v + p * c->hw, *b = c->b->v + p * c->bhw;
        float *y = c->y->v + p * c->hw;
        for (int64_t j = 0; j < c->hw; j++) {
            float bv = b[c->bhw == 1 ? 0 : j];
            y[j] = c->mul ? a[j] * bv : a[j] + bv;
        }
    }
}

static void bin_bwd(void *vc, int64_t p0, int64_t p1, int64_t ci)
{
    (void)ci;
    const bin_ctx *c = vc;
    for (int64_t p = p0; p < p1; p++) {
        const float *a = c->a->v + p * c->hw, *b = c->b->v + p * c->bhw;
        const float *dy = c->y->g + p * c->hw;
        float *da = c->a->g ? c->a->g + p * c->hw : NULL;
        float *db = c->b->g ? c->b->g + p * c->bhw : NULL;
        if (da && c->a_fresh)
            for (int64_t j = 0; j < c->hw; j++)
                da[j] = c->mul ? dy[j] * b[c->bhw == 1 ? 0 : j] : dy[j];
        else if (da)
            for (int64_t j = 0; j < c->hw; j++)
                da[j] += c->mul ? dy[j] * b[c->bhw == 1 ? 0 : j] : dy[j];
        if (!db)
            continue;
        if (c->bhw != 1 && !c->mul) {   /* a residual add: db = dy */
            if (c->b_fresh)
                for (int64_t j = 0; j < c->hw; j++)
                    db[j] = dy[j];
            else
                for (int64_t j = 0; j < c->hw; j++)
                    db[j] += dy[j];
            continue;
        }
        double acc = 0.0;
        for (int64_t j = 0; j < c->hw; j++) {
            float gb = c->mul ? dy[j] * a[j] : dy[j];
            if (c->bhw != 1)
                db[j] = c->b_fresh ? gb : db[j] + gb;
            acc += gb;
        }
        if (c->bhw == 1)
            db[0] = c->b_fresh ? (float)acc : db[0] + (float)acc;
    }
}

static void bin_backward(e3g_nn_graph *g, nn_node *nd)
{
    bin_ctx *c = (bin_ctx *)nd->ptr;
    nn_grad_fresh(g, c->a, &c->a_fresh);
    if (c->b == c->a) {   /* x + x: both halves add into one buffer */
        if (c->a_fresh)
            memset(c->a->g, 0, (size_t)e3g_nn_numel(c->a) * sizeof(float));
        c->a_fresh = c->b_fresh = 0;
    } else {
        nn_grad_fresh(g, c->b, &c->b_fresh);
    }
    int64_t planes = (int64_t)c->a->n * c->a->c;
    e3g_parallel_for(planes, NN_ELEM_CHUNK / c->hw + 1, bin_bwd, c);
}

static e3g_nn_tensor *binary(e3g_nn_graph *g, e3g_nn_tensor *a, e3g_nn_tensor *b, int mul)
{
    const char *name = mul ? "mul" : "add";
    if (!a || !b)
        return nn_fail(g, "nn %s: missing input", name);
    int bcast = !nn_same_shape(a, b);
    if (bcast && !(b->n == a->n && b->c == a->c && b->h == 1 && b->w == 1))
        return nn_fail(g, "nn %s: shapes (%d,%d,%d,%d) and (%d,%d,%d,%d): expected equal, or the "
                       "second (N,C,1,1)", name, a->n, a->c, a->h, a->w, b->n, b->c, b->h, b->w);
    bin_ctx *c = nn_alloc(g, sizeof *c);
    *c = (bin_ctx){.mul = mul, .a = a, .b = b, .hw = (int64_t)a->h * a->w};
    c->bhw = bcast ? 1 : c->hw;
    c->y = nn_out(g, a->n, a->c, a->h, a->w, a, b, NULL);
    if (!c->y)
        return NULL;
    e3g_parallel_for((int64_t)a->n * a->c, NN_ELEM_CHUNK / c->hw + 1, bin_fwd, c);
    nn_node *nd = nn_record(g, bin_backward, c->y, a, b, NULL);
    if (nd)
        nd->ptr = c;
    return c->y;
}

e3g_nn_tensor *e3g_nn_add(e3g_nn_graph *g, e3g_nn_tensor *a, e3g_nn_tensor *b)
{
    return binary(g, a, b, 0);
}

e3g_nn_tensor *e3g_nn_mul(e3g_nn_graph *g, e3g_nn_tensor *a, e3g_nn_tensor *b)
{
    return binary(g, a, b, 1);
}

/* ------------------------------------------------------------------ concat, split */

/* Copies channel block [c0, c0+cn) of every item between a tensor of ca channels and one of cb
 * channels at channel offset off; dir 0: src -> dst, accumulate 1: dst += src. */
static void copy_channels(float *dst, int cdst, int dst_off, const float *src, int csrc,
                          int src_off, int cn, int n, int64_t hw, int accumulate)
{
    for (int i = 0; i < n; i++) {
        float *d = dst + ((int64_t)i * cdst + dst_off) * hw;
        const float *s = src + ((int64_t)i * csrc + src_off) * hw;
        if (!accumulate) {
            memcpy(d, s, (size_t)(cn * hw) * sizeof(float));
            continue;
        }
        for (int64_t j = 0; j < cn * hw; j++)
            d[j] += s[j];
    }
}

static void concat_backward(e3g_nn_graph *g, nn_node *nd)
{
    e3g_nn_tensor *a = nd->in[0], *b = nd->in[1], *y = nd->out;
    int64_t hw = (int64_t)y->h * y->w;
    int fresh;
    if (nn_grad_fresh(g, a, &fresh))
        copy_channels(a->g, a->c, 0, y->g, y->c, 0, a->c, y->n, hw, !fresh);
    if (a == b)
        fresh = 0;   /* concat(x, x): the second half adds to the first */
    if ((a == b ? b->g : nn_grad_fresh(g, b, &fresh)))
        copy_channels(b->g, b->c, 0, y->g, y->c, a->c, b->c, y->n, hw, !fresh);
}

e3g_nn_tensor *e3g_nn_concat(e3g_nn_graph *g, e3g_nn_tensor *a, e3g_nn_tensor *b)
{
    if (!a || !b)
        return nn_fail(g, "nn concat: missing input");
    if (a->n != b->n || a->h != b->h || a->w != b->w)
        return nn_fail(g, "nn concat: (%d,%d,%d,%d) and (%d,%d,%d,%d): expected equal N, H, W",
                       a->n, a->c, a->h, a->w, b->n, b->c, b->h, b->w);
    e3g_nn_tensor *y = nn_out(g, a->n, a->c + b->c, a->h, a->w, a, b, NULL);
    if (!y)
        return NULL;
    int64_t hw = (int64_t)a->h * a->w;
    copy_channels(y->v, y->c, 0, a->v, a->c, 0, a->c, a->n, hw, 0);
    copy_channels(y->v, y->c, a->c, b->v, b->c, 0, b->c, a->n, hw, 0);
    nn_record(g, concat_backward, y, a, b, NULL);
    return y;
}

static void split_backward(e3g_nn_graph *g, nn_node *nd)
{
    e3g_nn_tensor *x = nd->in[0], *y = nd->out;
    if (nn_grad(g, x))
        copy_channels(x->g, x->c, nd->i[0], y->g, y->c, 0, y->c, y->n, (int64_t)y->h * y->w, 1);
}

e3g_nn_tensor *e3g_nn_split(e3g_nn_graph *g, e3g_nn_tensor *x, int c0, int c1)
{
    if (!x)
        return nn_fail(g, "nn split: missing input");
    if (c0 < 0 || c1 > x->c || c0 >= c1)
        return nn_fail(g, "nn split: channels [%d,%d) of %d: expected 0 <= c0 < c1 <= C", c0, c1,
                       x->c);
    e3g_nn_tensor *y = nn_out(g, x->n, c1 - c0, x->h, x->w, x, NULL, NULL);
    if (!y)
        return NULL;
    copy_channels(y->v, y->c, 0, x->v, x->c, c0, y->c, x->n, (int64_t)x->h * x->w, 0);
    nn_node *nd = nn_record(g, split_backward, y, x, NULL, NULL);
    if (nd)
        nd->i[0] = c0;
    return y;
}

/* ------------------------------------------------------------------ upsample, avgpool */

typedef struct {
    e3g_nn_tensor *x, *y;
    int k;                /* pool factor (upsample: 2) */
    int up;
} resample_ctx;

/* Both ops map output pixel (i, j) to input pixel (i / k, j / k) (upsample) or input block
 * (i k .. i k + k-1) to output (i, j) (pool); one plane per item. */
static void resample_fwd(void *vc, int64_t p0, int64_t p1, int64_t ci)
{
    (void)ci;
    const resample_ctx *c = vc;
    int H = c->x->h, W = c->x->w, Ho = c->y->h, Wo = c->y->w, k = c->k;
    for (int64_t p = p0; p < p1; p++) {
        const float *x = c->x->v + p * H * W;
        float *y = c->y->v + p * Ho * Wo;
        if (c->up) {
            for (int i = 0; i < Ho; i++)
                for (int j = 0; j < Wo; j++)
                    y[i * Wo + j] = x[(i / 2) * W + j / 2];
            continue;
        }
        float inv = 1.0f / (float)(k * k);
        for (int i = 0; i < Ho; i++)
            for (int j = 0; j < Wo; j++) {
                float s = 0.0f;
                for (int a = 0; a < k; a++)
                    for (int b = 0; b < k; b++)
                        s += x[(i * k + a) * W + j * k + b];
                y[i * Wo + j] = s * inv;
            }
    }
}

static void resample_bwd(void *vc, int64_t p0, int64_t p1, int64_t ci)
{
    (void)ci;
    const resample_ctx *c = vc;
    int H = c->x->h, W = c->x->w, Ho = c->y->h, Wo = c->y->w, k = c->k;
    for (int64_t p = p0; p < p1; p++) {
        float *dx = c->x->g + p * H * W;
        const float *dy = c->y->g + p * Ho * Wo;
        if (c->up) {
            for (int i = 0; i < Ho; i++)
                for (int j = 0; j < Wo; j++)
                    dx[(i / 2) * W + j / 2] += dy[i * Wo + j];
            continue;
        }
        float inv = 1.0f / (float)(k * k);
        for (int i = 0; i < Ho; i++)
            for (int j = 0; j < Wo; j++)
                for (int a = 0; a < k; a++)
                    for (int b = 0; b < k; b++)
                        dx[(i * k + a) * W + j * k + b] += dy[i * Wo + j] * inv;
    }
}

static void resample_backward(e3g_nn_graph *g, nn_node *nd)
{
    resample_ctx *c = (resample_ctx *)nd->ptr;
    if (nn_grad(g, c->x))
        e3g_parallel_for((int64_t)c->x->n * c->x->c, 1, resample_bwd, c);
}

static e3g_nn_tensor *resample(e3g_nn_graph *g, e3g_nn_tensor *x, int k, int up)
{
    if (!x)
        return nn_fail(g, "nn %s: missing input", up ? "upsample2" : "avgpool");
    if (!up && (k < 1 || x->h % k || x->w % k))
        return nn_fail(g, "nn avgpool: %dx%d by %d: expected H and W divisible by k", x->h, x->w,
                       k);
    resample_ctx *c = nn_alloc(g, sizeof *c);
    *c = (resample_ctx){.x = x, .k = k, .up = up};
    c->y = up ? nn_out(g, x->n, x->c, 2 * x->h, 2 * x->w, x, NULL, NULL)
              : nn_out(g, x->n, x->c, x->h / k, x->w / k, x, NULL, NULL);
    if (!c->y)
        return NULL;
    e3g_parallel_for((int64_t)x->n * x->c, 1, resample_fwd, c);
    nn_node *nd = nn_record(g, resample_backward, c->y, x, NULL, NULL);
    if (nd)
        nd->ptr = c;
    return c->y;
}

e3g_nn_tensor *e3g_nn_upsample2(e3g_nn_graph *g, e3g_nn_tensor *x) { return resample(g, x, 2, 1); }
e3g_nn_tensor *e3g_nn_avgpool(e3g_nn_graph *g, e3g_nn_tensor *x, int k)
{
    return resample(g, x, k, 0);
}

/* ------------------------------------------------------------------ timestep embedding, sum */

static float temb_freq(int i, int half) { return expf(-logf(10000.0f) * (float)i / (float)half); }

static void temb_backward(e3g_nn_graph *g, nn_node *nd)
{
    e3g_nn_tensor *t = nd->in[0], *y = nd->out;
    float *dt = nn_grad(g, t);
    int half = y->c / 2;
    for (int n = 0; n < y->n; n++) {
        double s = 0.0;
        for (int i = 0; i < half; i++) {
            float f = temb_freq(i, half), a = t->v[n] * f;
            s += -f * sinf(a) * y->g[n * y->c + i] + f * cosf(a) * y->g[n * y->c + half + i];
        }
        dt[n] += (float)s;
    }
}

e3g_nn_tensor *e3g_nn_timestep_embedding(e3g_nn_graph *g, e3g_nn_tensor *t, int dim)
{
    if (!t)
        return nn_fail(g, "nn timestep_embedding: missing input");
    if (t->c != 1 || t->h != 1 || t->w != 1 || dim < 2 || dim % 2)
        return nn_fail(g, "nn timestep_embedding: t (%d,%d,%d,%d), dim %d: expected (N,1,1,1) "
                       "and an even dim", t->n, t->c, t->h, t->w, dim);
    e3g_nn_tensor *y = nn_out(g, t->n, dim, 1, 1, t, NULL, NULL);
    if (!y)
        return NULL;
    int half = dim / 2;
    for (int n = 0; n < t->n; n++)
        for (int i = 0; i < half; i++) {
            float a = t->v[n] * temb_freq(i, half);
            y->v[n * dim + i] = cosf(a);
            y->v[n * dim + half + i] = sinf(a);
        }
    nn_record(g, temb_backward, y, t, NULL, NULL);
    return y;
}

static void sum_backward(e3g_nn_graph *g, nn_node *nd)
{
    e3g_nn_tensor *x = nd->in[0];
    float *dx = nn_grad(g, x), d = nd->out->g[0];
    for (int64_t i = 0; i < e3g_nn_numel(x); i++)
        dx[i] += d;
}

e3g_nn_tensor *e3g_nn_sum(e3g_nn_graph *g, e3g_nn_tensor *x)
{
    if (!x)
        return nn_fail(g, "nn sum: missing input");
    e3g_nn_tensor *y = nn_out(g, 1, 1, 1, 1, x, NULL, NULL);
    if (!y)
        return NULL;
    double s = 0.0;
    for (int64_t i = 0; i < e3g_nn_numel(x); i++)
        s += x->v[i];
    y->v[0] = (float)s;
    nn_record(g, sum_backward, y, x, NULL, NULL);
    return y;
}

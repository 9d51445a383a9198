/* graph.c — the arena (bump allocator reused step to step), the tape of recorded ops and the
 * backward pass that replays it in reverse. The ops themselves live in ops_*.c; parameters in
 * params.c. */
#include "nn_impl.h"

#include <cblas.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define NN_ALIGN 64

int64_t e3g_nn_numel(const e3g_nn_tensor *t)
{
    return (int64_t)t->n * t->c * t->h * t->w;
}

int nn_same_shape(const e3g_nn_tensor *a, const e3g_nn_tensor *b)
{
    return a->n == b->n && a->c == b->c && a->h == b->h && a->w == b->w;
}

static void block_init(nn_block *b, size_t cap)
{
    b->cap = cap;
    b->used = 0;
    b->mem = cap ? aligned_alloc(NN_ALIGN, cap) : NULL;
    if (cap && !b->mem) {
        fprintf(stderr, "e3gen: out of memory (nn arena of %zu bytes)\n", cap);
        abort(); /* the one thing we abort on, as e3g_malloc */
    }
}

e3g_nn_graph *e3g_nn_graph_create(size_t reserve_bytes)
{
    /* One BLAS thread: sgemm's blocking (and so its rounding) may depend on its thread count;
     * parallelism comes from our own fixed chunks instead. */
    openblas_set_num_threads(1);
    e3g_nn_graph *g = e3g_calloc(1, sizeof *g);
    block_init(&g->main, (reserve_bytes + NN_ALIGN - 1) / NN_ALIGN * NN_ALIGN);
    g->record = 1;
    return g;
}

void e3g_nn_graph_free(e3g_nn_graph *g)
{
    if (!g)
        return;
    free(g->main.mem);
    for (int i = 0; i < g->nextra; i++)
        free(g->extra[i].mem);
    free(g->extra);
    free(g->nodes);
    for (int i = 0; i < NN_OP_SCRATCH_SLOTS; i++)
        free(g->op_scratch[i]);
    free(g);
}

void e3g_nn_graph_reset(e3g_nn_graph *g)
{
    g->grew = g->nextra > 0;
    if (g->nextra) {
        /* The step overflowed: replace everything by one block of the high-water mark, so the
         * next step of the same shapes fits without allocating. */
        for (int i = 0; i < g->nextra; i++)
            free(g->extra[i].mem);
        g->nextra = 0;
        free(g->main.mem);
        block_init(&g->main, (g->peak + NN_ALIGN - 1) / NN_ALIGN * NN_ALIGN);
    }
    g->main.used = 0;
    g->used = 0;
    g->nnodes = 0;
    g->err[0] = 0;
}

void e3g_nn_graph_set_record(e3g_nn_graph *g, int on) { g->record = on; }
const char *e3g_nn_graph_error(const e3g_nn_graph *g) { return g->err; }
size_t e3g_nn_graph_used(const e3g_nn_graph *g) { return g->used; }
size_t e3g_nn_graph_peak(const e3g_nn_graph *g) { return g->peak; }
int e3g_nn_graph_grew(const e3g_nn_graph *g) { return g->grew; }

e3g_nn_tensor *nn_fail(e3g_nn_graph *g, const char *fmt, ...)
{
    if (g->err[0])
        return NULL;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(g->err, sizeof g->err, fmt, ap);
    va_end(ap);
    return NULL;
}

e3g_nn_tensor *e3g_nn_graph_fail(e3g_nn_graph *g, const char *fmt, ...)
{
    if (g->err[0])
        return NULL;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(g->err, sizeof g->err, fmt, ap);
    va_end(ap);
    return NULL;
}

/* Arena memory; zeroed unless raw (output values every op overwrites in full). */
static void *arena_take(e3g_nn_graph *g, size_t bytes, int raw)
{
    size_t n = (bytes + NN_ALIGN - 1) / NN_ALIGN * NN_ALIGN;
    if (n == 0)
        n = NN_ALIGN;
    g->used += n;
    if (g->used > g->peak)
        g->peak = g->used;
    nn_block *b = &g->main;
    if (b->used + n > b->cap) {
        b = g->nextra ? &g->extra[g->nextra - 1] : NULL;
        if (!b || b->used + n > b->cap) {
            if (g->nextra == g->capextra) {
                g->capextra = g->capextra ? 2 * g->capextra : 8;
                g->extra = e3g_realloc(g->extra, (size_t)g->capextra * sizeof *g->extra);
            }
            b = &g->extra[g->nextra++];
            size_t cap = n > ((size_t)64 << 20) ? n : ((size_t)64 << 20);
            block_init(b, cap);
        }
    }
    void *p = b->mem + b->used;
    b->used += n;
    if (!raw)
        memset(p, 0, n);
    return p;
}

void *nn_alloc(e3g_nn_graph *g, size_t bytes) { return arena_take(g, bytes, 0); }
void *nn_alloc_raw(e3g_nn_graph *g, size_t bytes) { return arena_take(g, bytes, 1); }

float *nn_op_scratch(e3g_nn_graph *g, int slot, size_t floats)
{
    if (g->op_cap[slot] < floats) {
        free(g->op_scratch[slot]);
        g->op_scratch[slot] = e3g_malloc(floats * sizeof(float));
        g->op_cap[slot] = floats;
    }
    return g->op_scratch[slot];
}

float *e3g_nn_scratch(e3g_nn_graph *g, int64_t count)
{
    return nn_alloc(g, (size_t)count * sizeof(float));
}

static e3g_nn_tensor *tensor_alloc(e3g_nn_graph *g, int n, int c, int h, int w, int raw)
{
    if (n <= 0 || c <= 0 || h <= 0 || w <= 0)
        return nn_fail(g, "nn: tensor shape (%d,%d,%d,%d): expected positive extents", n, c, h, w);
    e3g_nn_tensor *t = nn_alloc(g, sizeof *t);
    t->n = n, t->c = c, t->h = h, t->w = w;
    t->v = arena_take(g, (size_t)e3g_nn_numel(t) * sizeof(float), raw);
    return t;
}

e3g_nn_tensor *e3g_nn_tensor_new(e3g_nn_graph *g, int n, int c, int h, int w)
{
    return tensor_alloc(g, n, c, h, w, 1);
}

e3g_nn_tensor *e3g_nn_tensor_zeros(e3g_nn_graph *g, int n, int c, int h, int w)
{
    return tensor_alloc(g, n, c, h, w, 0);
}

e3g_nn_tensor *nn_out(e3g_nn_graph *g, int n, int c, int h, int w, e3g_nn_tensor *a,
                      e3g_nn_tensor *b, e3g_nn_tensor *c2)
{
    e3g_nn_tensor *t = tensor_alloc(g, n, c, h, w, 1); /* every op writes its whole output */
    if (t)
        t->needs_grad = (a && a->needs_grad) || (b && b->needs_grad) || (c2 && c2->needs_grad);
    return t;
}

nn_node *nn_record(e3g_nn_graph *g, nn_backward_fn bw, e3g_nn_tensor *out, e3g_nn_tensor *a,
                   e3g_nn_tensor *b, e3g_nn_tensor *c)
{
    if (!g->record || !out->needs_grad)
        return NULL;
    if (g->nnodes == g->capnodes) {
        g->capnodes = g->capnodes ? 2 * g->capnodes : 256;
        g->nodes = e3g_realloc(g->nodes, (size_t)g->capnodes * sizeof *g->nodes);
    }
    nn_node *nd = &g->nodes[g->nnodes++];
    memset(nd, 0, sizeof *nd);
    nd->backward = bw;
    nd->out = out;
    nd->in[0] = a, nd->in[1] = b, nd->in[2] = c;
    return nd;
}

float *nn_grad_fresh(e3g_nn_graph *g, e3g_nn_tensor *t, int *fresh)
{
    *fresh = 0;
    if (!t || !t->needs_grad)
        return NULL;
    if (!t->g) {
        t->g = nn_alloc_raw(g, (size_t)e3g_nn_numel(t) * sizeof(float));
        *fresh = 1;
    }
    return t->g;
}

float *nn_grad(e3g_nn_graph *g, e3g_nn_tensor *t)
{
    if (!t || !t->needs_grad)
        return NULL;
    if (!t->g)
        t->g = e3g_nn_scratch(g, e3g_nn_numel(t));
    return t->g;
}

static int run_backward(e3g_nn_graph *g, e3g_err *err)
{
    if (g->err[0])
        return e3g_fail(err, "%s", g->err);
    for (int i = g->nnodes - 1; i >= 0; i--) {
        nn_node *nd = &g->nodes[i];
        if (nd->out->g)
            nd->backward(g, nd);
    }
    return 0;
}

int e3g_nn_backward(e3g_nn_graph *g, e3g_nn_tensor *loss, e3g_err *err)
{
    if (!loss)
        return e3g_fail(err, "nn backward: no loss (%s)", g->err[0] ? g->err : "NULL tensor");
    if (e3g_nn_numel(loss) != 1)
        return e3g_fail(err, "nn backward: loss must be a scalar, got (%d,%d,%d,%d)", loss->n,
                        loss->c, loss->h, loss->w);
    float one = 1.0f;
    return e3g_nn_backward_seed(g, loss, &one, err);
}

int e3g_nn_backward_seed(e3g_nn_graph *g, e3g_nn_tensor *t, const float *seed, e3g_err *err)
{
    return e3g_nn_backward_multi(g, 1, &t, &seed, err);
}

int e3g_nn_backward_multi(e3g_nn_graph *g, int count, e3g_nn_tensor *const *ts,
                          const float *const *seeds, e3g_err *err)
{
    for (int k = 0; k < count; k++) {
        if (!ts[k])
            return e3g_fail(err, "nn backward: tensor %d missing (%s)", k,
                            g->err[0] ? g->err : "NULL");
        if (!ts[k]->needs_grad)
            return e3g_fail(err, "nn backward: tensor %d does not depend on any parameter", k);
    }
    for (int k = 0; k < count; k++) {
        float *gt = nn_grad(g, ts[k]);
        int64_t n = e3g_nn_numel(ts[k]);
        for (int64_t i = 0; i < n; i++)
            gt[i] += seeds[k][i];
    }
    return run_backward(g, err);
}

/* ------------------------------------------------------------------ batches over processes */

void e3g_nn_graph_set_gather(e3g_nn_graph *g, e3g_nn_gather_fn fn, void *ctx, int items,
                             int local, int total)
{
    g->gather = fn, g->gather_ctx = ctx;
    g->gather_items = items, g->gather_local = local, g->gather_total = total;
}

const double *nn_items_gather(e3g_nn_graph *g, const double *part, int items, int64_t len,
                              int *total)
{
    if (!g->gather) {
        *total = items;
        return part;
    }
    if (items != g->gather_items) {
        nn_fail(g, "nn: an op combining %d items while the graph's gather describes %d", items,
                g->gather_items);
        return NULL;
    }
    double *out = nn_alloc(g, (size_t)g->gather_total * (size_t)len * sizeof *out);
    g->gather(g->gather_ctx, part, g->gather_local, len, out);
    *total = g->gather_total;
    return out;
}

void nn_items_sum(const double *rows, int total, int64_t len, double *sum)
{
    for (int64_t j = 0; j < len; j++)
        sum[j] = 0.0;
    for (int n = 0; n < total; n++)
        for (int64_t j = 0; j < len; j++)
            sum[j] += rows[(int64_t)n * len + j];
}

/* ------------------------------------------------------------------ per-thread workspace */

/* Each thread's buffers, also chained in one global list so they stay reachable and are freed
 * at exit (the pool's threads live until then). */
typedef struct nn_ws {
    float *p[4];
    size_t cap[4];
    struct nn_ws *next;
} nn_ws;

static _Thread_local nn_ws *tls_ws;
static nn_ws *all_ws;
static pthread_mutex_t ws_mu = PTHREAD_MUTEX_INITIALIZER;

static void ws_free_all(void)
{
    pthread_mutex_lock(&ws_mu);
    while (all_ws) {
        nn_ws *w = all_ws;
        all_ws = w->next;
        for (int i = 0; i < 4; i++)
            free(w->p[i]);
        free(w);
    }
    pthread_mutex_unlock(&ws_mu);
}

float *nn_workspace(int slot, size_t floats)
{
    nn_ws *w = tls_ws;
    if (!w) {
        w = e3g_calloc(1, sizeof *w);
        pthread_mutex_lock(&ws_mu);
        if (!all_ws)
            atexit(ws_free_all);
        w->next = all_ws;
        all_ws = w;
        pthread_mutex_unlock(&ws_mu);
        tls_ws = w;
    }
    if (w->cap[slot] < floats) {
        free(w->p[slot]);
        w->p[slot] = e3g_malloc(floats * sizeof(float));
        w->cap[slot] = floats;
    }
    return w->p[slot];
}

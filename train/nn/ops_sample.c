/* ops_sample.c — bilinear grid sampling with border padding and the align_corners=False
 * convention (PyTorch's F.grid_sample(..., 'bilinear', 'border', align_corners=False)), with
 * gradients for the sampled map and for the sample coordinates. The map gradient is gathered
 * per (item, channel) plane and the coordinate gradient per point, so no two chunks write the
 * same value. */
#include "nn_impl.h"

#include <math.h>

typedef struct {
    e3g_nn_tensor *map, *grid, *y;
    int64_t P;            /* points per item: Ho * Wo */
} gs_ctx;

/* The four taps of one sample: flat indices (-1 when outside the map), weights, and the
 * derivative of the pixel coordinates w.r.t. the normalised ones (0 where clamped). */
typedef struct {
    int64_t idx[4];       /* (x0,y0) (x1,y0) (x0,y1) (x1,y1) */
    float w[4];
    float wx1, wy1;
    float dix, diy;
} gs_taps;

static float unnormalise(float g, int size, float *d)
{
    float p = ((g + 1.0f) * (float)size - 1.0f) * 0.5f;
    *d = 0.5f * (float)size;
    if (p < 0.0f) {
        *d = 0.0f;
        return 0.0f;
    }
    if (p > (float)(size - 1)) {
        *d = 0.0f;
        return (float)(size - 1);
    }
    return p;
}

static void taps(float gx, float gy, int W, int H, gs_taps *t)
{
    float ix = unnormalise(gx, W, &t->dix), iy = unnormalise(gy, H, &t->diy);
    int x0 = (int)floorf(ix), y0 = (int)floorf(iy);
    t->wx1 = ix - (float)x0, t->wy1 = iy - (float)y0;
    float wx0 = 1.0f - t->wx1, wy0 = 1.0f - t->wy1;
    int xs[4] = {x0, x0 + 1, x0, x0 + 1}, ys[4] = {y0, y0, y0 + 1, y0 + 1};
    float ws[4] = {wx0 * wy0, t->wx1 * wy0, wx0 * t->wy1, t->wx1 * t->wy1};
    for (int k = 0; k < 4; k++) {
        int in = xs[k] >= 0 && xs[k] < W && ys[k] >= 0 && ys[k] < H;
        t->idx[k] = in ? (int64_t)ys[k] * W + xs[k] : -1;
        t->w[k] = ws[k];
    }
}

static inline float tap(const float *plane, int64_t i) { return i >= 0 ? plane[i] : 0.0f; }

static void gs_fwd(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    (void)ci;
    const gs_ctx *c = vc;
    int C = c->map->c, H = c->map->h, W = c->map->w;
    for (int64_t it = i0; it < i1; it++) {
        int64_t n = it / c->P, p = it % c->P;
        const float *gp = c->grid->v + (n * c->P + p) * 2;
        gs_taps t;
        taps(gp[0], gp[1], W, H, &t);
        for (int ch = 0; ch < C; ch++) {
            const float *m = c->map->v + (n * C + ch) * H * W;
            float v = 0.0f;
            for (int k = 0; k < 4; k++)
                v += t.w[k] * tap(m, t.idx[k]);
            c->y->v[(n * C + ch) * c->P + p] = v;
        }
    }
}

static void gs_bwd_map(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    (void)ci;
    const gs_ctx *c = vc;
    int C = c->map->c, H = c->map->h, W = c->map->w;
    for (int64_t it = i0; it < i1; it++) {
        int64_t n = it / C;
        float *dm = c->map->g + it * H * W;
        const float *dy = c->y->g + it * c->P;
        for (int64_t p = 0; p < c->P; p++) {
            const float *gp = c->grid->v + (n * c->P + p) * 2;
            gs_taps t;
            taps(gp[0], gp[1], W, H, &t);
            for (int k = 0; k < 4; k++)
                if (t.idx[k] >= 0)
                    dm[t.idx[k]] += t.w[k] * dy[p];
        }
    }
}

static void gs_bwd_grid(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    (void)ci;
    const gs_ctx *c = vc;
    int C = c->map->c, H = c->map->h, W = c->map->w;
    for (int64_t it = i0; it < i1; it++) {
        int64_t n = it / c->P, p = it % c->P;
        const float *gp = c->grid->v + it * 2;
        gs_taps t;
        taps(gp[0], gp[1], W, H, &t);
        double sx = 0.0, sy = 0.0;
        for (int ch = 0; ch < C; ch++) {
            const float *m = c->map->v + (n * C + ch) * H * W;
            float v00 = tap(m, t.idx[0]), v10 = tap(m, t.idx[1]);
            float v01 = tap(m, t.idx[2]), v11 = tap(m, t.idx[3]);
            float d = c->y->g[(n * C + ch) * c->P + p];
            sx += d * ((v10 - v00) * (1.0f - t.wy1) + (v11 - v01) * t.wy1);
            sy += d * ((v01 - v00) * (1.0f - t.wx1) + (v11 - v10) * t.wx1);
        }
        c->grid->g[it * 2] += (float)sx * t.dix;
        c->grid->g[it * 2 + 1] += (float)sy * t.diy;
    }
}

static void gs_backward(e3g_nn_graph *g, nn_node *nd)
{
    gs_ctx *c = (gs_ctx *)nd->ptr;
    if (nn_grad(g, c->map))
        e3g_parallel_for((int64_t)c->map->n * c->map->c, 1, gs_bwd_map, c);
    if (nn_grad(g, c->grid))
        e3g_parallel_for((int64_t)c->map->n * c->P, 1024, gs_bwd_grid, c);
}

e3g_nn_tensor *e3g_nn_grid_sample(e3g_nn_graph *g, e3g_nn_tensor *map, e3g_nn_tensor *grid)
{
    if (!map || !grid)
        return nn_fail(g, "nn grid_sample: missing input");
    if (grid->n != map->n || grid->w != 2)
        return nn_fail(g, "nn grid_sample: grid (%d,%d,%d,%d) for map batch %d: expected "
                       "(N,Ho,Wo,2)", grid->n, grid->c, grid->h, grid->w, map->n);
    gs_ctx *c = nn_alloc(g, sizeof *c);
    *c = (gs_ctx){.map = map, .grid = grid, .P = (int64_t)grid->c * grid->h};
    c->y = nn_out(g, map->n, map->c, grid->c, grid->h, map, grid, NULL);
    if (!c->y)
        return NULL;
    e3g_parallel_for((int64_t)map->n * c->P, 1024, gs_fwd, c);
    nn_node *nd = nn_record(g, gs_backward, c->y, map, grid, NULL);
    if (nd)
        nd->ptr = c;
    return c->y;
}

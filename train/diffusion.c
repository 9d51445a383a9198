/* diffusion.c — the linear schedule, the v-prediction loss (nn ops with per-item scales held as
 * (B,C,1,1) tensors, which nn's mul broadcasts over H, W), the seeded draws of t and eps, DDIM
 * (eta 0) over a callback denoiser and the adapter for e3g_unet. It does not train: fit.c owns
 * the loop, the optimisers and the EMA. */
#include "diffusion.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "e3g_math.h"
#include "threads.h"

int e3g_diffusion_schedule_init(e3g_diffusion *d, int T, double beta0, double beta1)
{
    if (T < 2 || T > E3G_DIFFUSION_TMAX)
        return -1;
    if (!(beta0 > 0.0 && beta0 < 1.0 && beta1 > 0.0 && beta1 < 1.0))
        return -1;
    d->T = T;
    double ab = 1.0;
    for (int i = 0; i < T; i++) {
        d->betas[i] = beta0 + (double)i * (beta1 - beta0) / (double)(T - 1);
        ab *= 1.0 - d->betas[i];
        d->alphas_cumprod[i] = ab;
    }
    return 0;
}

/* ------------------------------------------------------------------ loss */

/* Fills item b of a (B,C,1,1) per-item scale tensor with s. */
static void item_fill(e3g_nn_tensor *y, int b, double s)
{
    for (int k = 0; k < y->c; k++)
        y->v[(int64_t)b * y->c + k] = (float)s;
}

e3g_nn_tensor *e3g_diffusion_loss(e3g_nn_graph *g, const e3g_diffusion *d, const e3g_unet *u,
                                  e3g_nn_tensor *x0, const int *t, const float *eps)
{
    if (!x0)
        return NULL;
    if (!t || !eps)
        return e3g_nn_graph_fail(g, "diffusion loss: missing timesteps or noise");
    int B = x0->n, C = x0->c;
    e3g_nn_tensor *e = e3g_nn_tensor_new(g, B, C, x0->h, x0->w);
    e3g_nn_tensor *ta = e3g_nn_tensor_new(g, B, C, 1, 1), *tb = e3g_nn_tensor_new(g, B, C, 1, 1);
    e3g_nn_tensor *tnb = e3g_nn_tensor_new(g, B, C, 1, 1), *tw = e3g_nn_tensor_new(g, B, C, 1, 1);
    e3g_nn_tensor *tt = e3g_nn_tensor_new(g, B, 1, 1, 1);
    if (!e || !ta || !tb || !tnb || !tw || !tt)
        return NULL;
    for (int b = 0; b < B; b++) {
        if (t[b] < 0 || t[b] >= d->T)
            return e3g_nn_graph_fail(g, "diffusion loss: item %d: timestep %d outside [0, %d)", b,
                                     t[b], d->T);
        double a = d->alphas_cumprod[t[b]];
        item_fill(ta, b, sqrt(a));
        item_fill(tb, b, sqrt(1.0 - a));
        item_fill(tnb, b, -sqrt(1.0 - a));
        /* The mean over all elements of (sqrt(w_b) r)^2 is mean_b w_b mean_chw r^2. */
        item_fill(tw, b, sqrt(sqrt(a * (1.0 - a))));
        tt->v[b] = (float)t[b];
    }
    memcpy(e->v, eps, (size_t)e3g_nn_numel(e) * sizeof(float));
    e3g_nn_tensor *xt = e3g_nn_add(g, e3g_nn_mul(g, x0, ta), e3g_nn_mul(g, e, tb));
    e3g_nn_tensor *v = e3g_nn_add(g, e3g_nn_mul(g, e, ta), e3g_nn_mul(g, x0, tnb));
    e3g_nn_tensor *vh = e3g_unet_forward(g, u, xt, tt);
    if (!vh || !v)
        return NULL;
    if (vh->c != C || vh->h != x0->h || vh->w != x0->w)
        return e3g_nn_graph_fail(g, "diffusion loss: UNet output (%d,%d,%d,%d) for codes "
                                 "(%d,%d,%d,%d)", vh->n, vh->c, vh->h, vh->w, B, C, x0->h, x0->w);
    e3g_nn_tensor *r = e3g_nn_mul(g, e3g_nn_add(g, vh, e3g_nn_affine(g, v, -1.0f, 0.0f)), tw);
    e3g_nn_tensor *zero = e3g_nn_tensor_zeros(g, B, C, x0->h, x0->w);
    return e3g_nn_affine(g, e3g_nn_mse(g, r, zero), 20.0f * 0.5f, 0.0f);
}

/* ------------------------------------------------------------------ random draws */

void e3g_diffusion_rng_seed(e3g_diffusion_rng *r, uint64_t seed)
{
    *r = (e3g_diffusion_rng){.state = seed};
}

/* Uniform in (0, 1] (never 0, so the logarithm is finite). */
static double unit_open0(e3g_diffusion_rng *r)
{
    return (double)((e3g_splitmix64(&r->state) >> 11) + 1) * 0x1.0p-53;
}

void e3g_diffusion_rng_normal(e3g_diffusion_rng *r, int64_t n, float *out)
{
    for (int64_t i = 0; i < n; i++) {
        if (r->has_spare) {
            r->has_spare = 0;
            out[i] = (float)r->spare;
            continue;
        }
        double u1 = unit_open0(r), u2 = unit_open0(r);
        double rad = sqrt(-2.0 * log(u1)), th = 2.0 * M_PI * u2;
        out[i] = (float)(rad * cos(th));
        r->spare = rad * sin(th);
        r->has_spare = 1;
    }
}

void e3g_diffusion_draw(e3g_diffusion_rng *r, const e3g_diffusion *d, int n_items,
                        int64_t item_numel, int *t, float *eps)
{
    for (int b = 0; b < n_items; b++) {
        /* floor(u T) with u a 53-bit uniform in [0, 1): uniform up to 2^-53 relative bias. */
        double u = e3g_splitmix_unit(&r->state);
        int tb = (int)(u * d->T);
        t[b] = tb < d->T ? tb : d->T - 1;
    }
    e3g_diffusion_rng_normal(r, (int64_t)n_items * item_numel, eps);
}

/* ------------------------------------------------------------------ DDIM */

typedef struct {
    float *x;
    const float *v;
    const int *t;
    int64_t item_numel;
    double sa[E3G_DIFFUSION_TMAX], sb[E3G_DIFFUSION_TMAX];   /* of t, per item */
    double pa[E3G_DIFFUSION_TMAX], pb[E3G_DIFFUSION_TMAX];   /* of the next timestep */
} ddim_ctx;

static void ddim_update(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    (void)ci;
    const ddim_ctx *c = vc;
    for (int64_t i = i0; i < i1; i++) {
        int64_t b = i / c->item_numel;
        double xt = c->x[i], sa = c->sa[b], sb = c->sb[b];
        double x0 = sa * xt - sb * (double)c->v[i];
        x0 = x0 < -2.0 ? -2.0 : x0 > 2.0 ? 2.0 : x0;
        double e = (xt - sa * x0) / sb;
        c->x[i] = (float)(c->pa[b] * x0 + c->pb[b] * e);
    }
}

int e3g_diffusion_ddim(const e3g_diffusion *d, int steps, int n_items, int64_t item_numel,
                       uint64_t seed, e3g_diffusion_vpred_fn vpred, void *ctx, float *x_out,
                       e3g_err *err)
{
    if (steps < 1 || steps > d->T)
        return e3g_fail(err, "ddim: %d steps for %d timesteps", steps, d->T);
    if (n_items < 1 || n_items > E3G_DIFFUSION_TMAX || item_numel < 1)
        return e3g_fail(err, "ddim: %d items of %lld values", n_items, (long long)item_numel);
    int stride = d->T / steps;
    int64_t n = (int64_t)n_items * item_numel;
    e3g_diffusion_rng r;
    e3g_diffusion_rng_seed(&r, seed);
    e3g_diffusion_rng_normal(&r, n, x_out);
    ddim_ctx *c = e3g_malloc(sizeof *c);
    float *v = e3g_malloc((size_t)n * sizeof(float));
    int *tt = e3g_malloc((size_t)n_items * sizeof(int));
    *c = (ddim_ctx){.x = x_out, .v = v, .t = tt, .item_numel = item_numel};
    int rc = 0;
    for (int t = d->T - 1; t >= 0; t -= stride) {
        int tn = t - stride;
        double a = d->alphas_cumprod[t], ap = tn >= 0 ? d->alphas_cumprod[tn] : 1.0;
        for (int b = 0; b < n_items; b++) {
            tt[b] = t;
            c->sa[b] = sqrt(a), c->sb[b] = sqrt(1.0 - a);
            c->pa[b] = sqrt(ap), c->pb[b] = sqrt(1.0 - ap);
        }
        if (vpred(ctx, x_out, n_items, tt, v, err) != 0) {
            rc = e3g_failwrap(err, "ddim: denoiser at timestep %d", t);
            break;
        }
        e3g_parallel_for(n, 1 << 16, ddim_update, c);
    }
    free(tt);
    free(v);
    free(c);
    return rc;
}

/* ------------------------------------------------------------------ UNet adapter */

int e3g_diffusion_unet_vpred(void *vctx, const float *x_t, int n_items, const int *t,
                             float *v_out, e3g_err *err)
{
    const e3g_diffusion_unet_ctx *c = vctx;
    const e3g_unet_config *cfg = e3g_unet_get_config(c->u);
    int C = cfg->in_channels, S = cfg->image_size;
    int64_t in_numel = (int64_t)C * S * S, out_numel = (int64_t)cfg->out_channels * S * S;
    if (cfg->out_channels != C)
        return e3g_fail(err, "unet denoiser: %d input and %d output channels (expected equal)",
                        C, cfg->out_channels);
    int chunk = c->max_items > 0 ? c->max_items : n_items;
    int rc = 0;
    e3g_nn_graph_set_record(c->g, 0);
    for (int b0 = 0; b0 < n_items && rc == 0; b0 += chunk) {
        int m = n_items - b0 < chunk ? n_items - b0 : chunk;
        e3g_nn_graph_reset(c->g);
        e3g_nn_tensor *x = e3g_nn_tensor_new(c->g, m, C, S, S);
        e3g_nn_tensor *tt = e3g_nn_tensor_new(c->g, m, 1, 1, 1);
        e3g_nn_tensor *y = NULL;
        if (x && tt) {
            memcpy(x->v, x_t + b0 * in_numel, (size_t)(m * in_numel) * sizeof(float));
            for (int b = 0; b < m; b++)
                tt->v[b] = (float)t[b0 + b];
            y = e3g_unet_forward(c->g, c->u, x, tt);
        }
        if (!y)
            rc = e3g_fail(err, "unet denoiser: %s", e3g_nn_graph_error(c->g));
        else
            memcpy(v_out + b0 * out_numel, y->v, (size_t)(m * out_numel) * sizeof(float));
    }
    e3g_nn_graph_set_record(c->g, 1);
    return rc;
}

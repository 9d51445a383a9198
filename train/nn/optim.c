/* optim.c — Adam (per-group learning rates, warm-up, step decay), parameter EMA, and npz
 * checkpoints of parameters, buffers, Adam moments and EMA shadows. Updates are elementwise, so
 * any thread count gives the same numbers. */
#include "nn_optim.h"
#include "nn_impl.h"
#include "npy.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

void e3g_nn_adam_config_default(e3g_nn_adam_config *c)
{
    memset(c, 0, sizeof *c);
    for (int i = 0; i < 8; i++)
        c->lr[i] = 1e-3f;
    c->beta1 = 0.9f, c->beta2 = 0.999f, c->eps = 1e-8f;
    c->decay_gamma = 1.0f;
}

struct e3g_nn_adam {
    e3g_nn_params *P;
    e3g_nn_adam_config cfg;
    int64_t step;
    int n;                 /* entries of P covered so far */
    float **m, **v;        /* per entry; NULL for buffers */
};

static void adam_cover(e3g_nn_adam *o)
{
    int n = e3g_nn_params_count(o->P);
    if (n == o->n)
        return;
    o->m = e3g_realloc(o->m, (size_t)n * sizeof *o->m);
    o->v = e3g_realloc(o->v, (size_t)n * sizeof *o->v);
    for (int i = o->n; i < n; i++) {
        int64_t k = e3g_nn_numel(e3g_nn_params_tensor(o->P, i));
        int param = e3g_nn_params_group(o->P, i) >= 0;
        o->m[i] = param ? e3g_calloc((size_t)k, sizeof(float)) : NULL;
        o->v[i] = param ? e3g_calloc((size_t)k, sizeof(float)) : NULL;
    }
    o->n = n;
}

e3g_nn_adam *e3g_nn_adam_create(e3g_nn_params *P, const e3g_nn_adam_config *c)
{
    e3g_nn_adam *o = e3g_calloc(1, sizeof *o);
    o->P = P;
    o->cfg = *c;
    adam_cover(o);
    return o;
}

void e3g_nn_adam_free(e3g_nn_adam *o)
{
    if (!o)
        return;
    for (int i = 0; i < o->n; i++) {
        free(o->m[i]);
        free(o->v[i]);
    }
    free(o->m);
    free(o->v);
    free(o);
}

float e3g_nn_adam_lr(const e3g_nn_adam *o, int group)
{
    const e3g_nn_adam_config *c = &o->cfg;
    double lr = c->lr[group & 7];
    if (c->warmup > 0 && o->step < c->warmup)
        lr *= (double)(o->step + 1) / c->warmup;
    if (c->decay_every > 0)
        lr *= pow(c->decay_gamma, (double)(o->step / c->decay_every));
    return (float)lr;
}

int64_t e3g_nn_adam_steps(const e3g_nn_adam *o) { return o->step; }

void e3g_nn_adam_set_lr(e3g_nn_adam *o, int group, float lr) { o->cfg.lr[group & 7] = lr; }

typedef struct {
    float *p, *m, *v;
    const float *g;
    float b1, b2, eps, step_size, inv_sqrt_bc2;
} adam_ctx;

static void adam_chunk(void *vc, int64_t i0, int64_t i1, int64_t ci)
{
    (void)ci;
    const adam_ctx *c = vc;
    for (int64_t i = i0; i < i1; i++) {
        float g = c->g[i];
        c->m[i] = c->b1 * c->m[i] + (1.0f - c->b1) * g;
        c->v[i] = c->b2 * c->v[i] + (1.0f - c->b2) * g * g;
        c->p[i] -= c->step_size * c->m[i] / (sqrtf(c->v[i]) * c->inv_sqrt_bc2 + c->eps);
    }
}

void e3g_nn_adam_update(float *p, const float *g, float *m, float *v, int64_t n, int64_t step,
                        float lr, float beta1, float beta2, float eps)
{
    double t = (double)(step + 1);
    double bc1 = 1.0 - pow(beta1, t), bc2 = 1.0 - pow(beta2, t);
    adam_ctx c = {.p = p, .g = g, .m = m, .v = v, .b1 = beta1, .b2 = beta2, .eps = eps,
                  .step_size = (float)(lr / bc1), .inv_sqrt_bc2 = (float)(1.0 / sqrt(bc2))};
    e3g_parallel_for(n, NN_ELEM_CHUNK, adam_chunk, &c);
}

void e3g_nn_adam_step(e3g_nn_adam *o)
{
    adam_cover(o);
    double t = (double)(o->step + 1);
    double bc1 = 1.0 - pow(o->cfg.beta1, t), bc2 = 1.0 - pow(o->cfg.beta2, t);
    for (int i = 0; i < o->n; i++) {
        int grp = e3g_nn_params_group(o->P, i);
        if (grp < 0)
            continue;
        e3g_nn_tensor *p = e3g_nn_params_tensor(o->P, i);
        adam_ctx c = {.p = p->v, .g = p->g, .m = o->m[i], .v = o->v[i], .b1 = o->cfg.beta1,
                      .b2 = o->cfg.beta2, .eps = o->cfg.eps,
                      .step_size = (float)(e3g_nn_adam_lr(o, grp) / bc1),
                      .inv_sqrt_bc2 = (float)(1.0 / sqrt(bc2))};
        e3g_parallel_for(e3g_nn_numel(p), NN_ELEM_CHUNK, adam_chunk, &c);
    }
    o->step++;
}

/* ------------------------------------------------------------------ EMA */

struct e3g_nn_ema {
    e3g_nn_params *P;
    unsigned mask;
    float decay;
    int n;
    float **shadow;        /* per entry; NULL when not tracked */
};

static int ema_tracks(const e3g_nn_ema *e, int i)
{
    int grp = e3g_nn_params_group(e->P, i);
    return grp >= 0 && (e->mask >> grp & 1u);
}

e3g_nn_ema *e3g_nn_ema_create(e3g_nn_params *P, unsigned group_mask, float decay)
{
    e3g_nn_ema *e = e3g_calloc(1, sizeof *e);
    e->P = P, e->mask = group_mask, e->decay = decay;
    e->n = e3g_nn_params_count(P);
    e->shadow = e3g_calloc((size_t)(e->n ? e->n : 1), sizeof *e->shadow);
    for (int i = 0; i < e->n; i++)
        if (ema_tracks(e, i)) {
            e3g_nn_tensor *t = e3g_nn_params_tensor(P, i);
            size_t k = (size_t)e3g_nn_numel(t);
            e->shadow[i] = e3g_malloc(k * sizeof(float));
            memcpy(e->shadow[i], t->v, k * sizeof(float));
        }
    return e;
}

void e3g_nn_ema_free(e3g_nn_ema *e)
{
    if (!e)
        return;
    for (int i = 0; i < e->n; i++)
        free(e->shadow[i]);
    free(e->shadow);
    free(e);
}

void e3g_nn_ema_set_decay(e3g_nn_ema *e, float decay) { e->decay = decay; }

void e3g_nn_ema_update(e3g_nn_ema *e)
{
    for (int i = 0; i < e->n; i++) {
        if (!e->shadow[i])
            continue;
        e3g_nn_tensor *t = e3g_nn_params_tensor(e->P, i);
        for (int64_t j = 0; j < e3g_nn_numel(t); j++)
            e->shadow[i][j] = e->decay * e->shadow[i][j] + (1.0f - e->decay) * t->v[j];
    }
}

void e3g_nn_ema_swap(e3g_nn_ema *e)
{
    for (int i = 0; i < e->n; i++) {
        if (!e->shadow[i])
            continue;
        e3g_nn_tensor *t = e3g_nn_params_tensor(e->P, i);
        float *tmp = t->v;
        t->v = e->shadow[i];
        e->shadow[i] = tmp;
    }
}

/* ------------------------------------------------------------------ checkpoints */

/* The stored shape: (n, c, h, w) with trailing unit axes dropped (at least one axis). */
static int stored_shape(const e3g_nn_tensor *t, int64_t shape[4])
{
    int64_t s[4] = {t->n, t->c, t->h, t->w};
    int nd = 4;
    while (nd > 1 && s[nd - 1] == 1)
        nd--;
    memcpy(shape, s, sizeof s);
    return nd;
}

static void put(e3g_npz *z, const char *prefix, const char *name, const e3g_nn_tensor *t,
                const float *data)
{
    char key[256];
    snprintf(key, sizeof key, "%s%s", prefix, name);
    int64_t shape[4];
    int nd = stored_shape(t, shape);
    e3g_array a;
    e3g_array_init(&a, key, E3G_F4, nd, shape);
    memcpy(a.data, data, (size_t)e3g_nn_numel(t) * sizeof(float));
    e3g_npz_take(z, &a);
}

/* ns + prefix: the key of an entry (ns "" for the plain layout). */
static const char *key_in(char *buf, size_t n, const char *ns, const char *prefix)
{
    snprintf(buf, n, "%s%s", ns, prefix);
    return buf;
}

void e3g_nn_checkpoint_to_npz_ns(e3g_npz *z, const char *ns, const e3g_nn_params *P,
                                 const e3g_nn_adam *adam, const e3g_nn_ema *ema)
{
    char k0[64], k1[64], k2[64], k3[64];
    for (int i = 0; i < e3g_nn_params_count(P); i++) {
        const char *name = e3g_nn_params_name(P, i);
        const e3g_nn_tensor *t = e3g_nn_params_tensor(P, i);
        put(z, key_in(k0, sizeof k0, ns, ""), name, t, t->v);
        if (adam && i < adam->n && adam->m[i]) {
            put(z, key_in(k1, sizeof k1, ns, "adam.m."), name, t, adam->m[i]);
            put(z, key_in(k2, sizeof k2, ns, "adam.v."), name, t, adam->v[i]);
        }
        if (ema && i < ema->n && ema->shadow[i])
            put(z, key_in(k3, sizeof k3, ns, "ema."), name, t, ema->shadow[i]);
    }
    if (adam) {
        /* int64 is not among the add helpers; the step count fits a double exactly. */
        double step = (double)adam->step;
        int64_t one = 1;
        e3g_npz_add_f64(z, key_in(k0, sizeof k0, ns, "adam.step"), E3G_I8, &step, 1, &one);
    }
}

void e3g_nn_checkpoint_to_npz(e3g_npz *z, const e3g_nn_params *P, const e3g_nn_adam *adam,
                              const e3g_nn_ema *ema)
{
    e3g_nn_checkpoint_to_npz_ns(z, "", P, adam, ema);
}

int e3g_nn_checkpoint_save(const char *path, const e3g_nn_params *P, const e3g_nn_adam *adam,
                           const e3g_nn_ema *ema, e3g_err *err)
{
    e3g_npz *z = e3g_npz_new();
    e3g_nn_checkpoint_to_npz(z, P, adam, ema);
    int rc = e3g_npz_save(z, path, 0, err);
    e3g_npz_free(z);
    return rc;
}

/* Fetches prefix+name with t's stored shape into a fresh buffer. */
static float *fetch(const e3g_npz *z, const char *prefix, const char *name,
                    const e3g_nn_tensor *t, e3g_err *err)
{
    char key[256];
    snprintf(key, sizeof key, "%s%s", prefix, name);
    int64_t shape[4];
    int nd = stored_shape(t, shape);
    float *out = NULL;
    if (e3g_npz_get_f32(z, key, nd, shape, &out, err) != 0)
        return NULL;
    return out;
}

int e3g_nn_checkpoint_load(const char *path, e3g_nn_params *P, e3g_nn_adam *adam,
                           e3g_nn_ema *ema, e3g_err *err)
{
    e3g_npz *z = NULL;
    if (e3g_npz_load(path, &z, err) != 0)
        return -1;
    int rc = e3g_nn_checkpoint_from_npz(z, P, adam, ema, err);
    e3g_npz_free(z); /* the getters' messages already name the file */
    return rc;
}

int e3g_nn_checkpoint_from_npz(const e3g_npz *z, e3g_nn_params *P, e3g_nn_adam *adam,
                               e3g_nn_ema *ema, e3g_err *err)
{
    return e3g_nn_checkpoint_from_npz_ns(z, "", P, adam, ema, err);
}

int e3g_nn_checkpoint_from_npz_ns(const e3g_npz *z, const char *ns, e3g_nn_params *P,
                                  e3g_nn_adam *adam, e3g_nn_ema *ema, e3g_err *err)
{
    char k0[64], k1[64], k2[64], k3[64];
    key_in(k0, sizeof k0, ns, ""), key_in(k1, sizeof k1, ns, "adam.m.");
    key_in(k2, sizeof k2, ns, "adam.v."), key_in(k3, sizeof k3, ns, "ema.");
    if (adam)
        adam_cover(adam);
    int n = e3g_nn_params_count(P), rc = -1;
    /* Everything is fetched before anything is replaced: 4 slots per entry. */
    float **bufs = e3g_calloc((size_t)(4 * n + 1), sizeof *bufs);
    int64_t *step = NULL;
    for (int i = 0; i < n; i++) {
        const char *name = e3g_nn_params_name(P, i);
        const e3g_nn_tensor *t = e3g_nn_params_tensor(P, i);
        if (!(bufs[4 * i] = fetch(z, k0, name, t, err)))
            goto done;
        if (adam && adam->m[i] && (!(bufs[4 * i + 1] = fetch(z, k1, name, t, err)) ||
                                   !(bufs[4 * i + 2] = fetch(z, k2, name, t, err))))
            goto done;
        if (ema && i < ema->n && ema->shadow[i] && !(bufs[4 * i + 3] = fetch(z, k3, name, t, err)))
            goto done;
    }
    int64_t one = 1;
    char ks[80];
    if (adam && e3g_npz_get_i64(z, key_in(ks, sizeof ks, ns, "adam.step"), 1, &one, &step, err) != 0)
        goto done;
    for (int i = 0; i < n; i++) {
        e3g_nn_tensor *t = e3g_nn_params_tensor(P, i);
        size_t bytes = (size_t)e3g_nn_numel(t) * sizeof(float);
        memcpy(t->v, bufs[4 * i], bytes);
        if (bufs[4 * i + 1]) {
            memcpy(adam->m[i], bufs[4 * i + 1], bytes);
            memcpy(adam->v[i], bufs[4 * i + 2], bytes);
        }
        if (bufs[4 * i + 3])
            memcpy(ema->shadow[i], bufs[4 * i + 3], bytes);
    }
    if (adam)
        adam->step = step[0];
    rc = 0;
done:
    for (int i = 0; i < 4 * n; i++)
        free(bufs[i]);
    free(bufs);
    free(step);
    return rc;
}

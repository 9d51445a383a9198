/* params.c — the named parameter store: values, gradients and group of every trainable tensor,
 * plus buffers (running statistics). Initial values are drawn from a generator seeded by
 * (seed, name), so they do not depend on creation order or thread count. Saving and the
 * optimiser are in optim.c. */
#include "nn_impl.h"

#include "e3g_math.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    char *name;
    e3g_nn_tensor t;
    int group;            /* -1: buffer */
} nn_entry;

struct e3g_nn_params {
    uint64_t seed;
    nn_entry **e;        /* entries are separate allocations: their tensors never move */
    int count, cap;
};

e3g_nn_params *e3g_nn_params_create(uint64_t seed)
{
    e3g_nn_params *P = e3g_calloc(1, sizeof *P);
    P->seed = seed;
    return P;
}

void e3g_nn_params_free(e3g_nn_params *P)
{
    if (!P)
        return;
    for (int i = 0; i < P->count; i++) {
        free(P->e[i]->name);
        free(P->e[i]->t.v);
        free(P->e[i]->t.g);
        free(P->e[i]);
    }
    free(P->e);
    free(P);
}

static double uniform01(uint64_t *s)
{
    return (double)(e3g_splitmix64(s) >> 11) * (1.0 / 9007199254740992.0);
}

static uint64_t name_seed(uint64_t seed, const char *name)
{
    uint64_t h = 1469598103934665603ull ^ seed; /* FNV-1a over the name, keyed by the seed */
    for (const unsigned char *p = (const unsigned char *)name; *p; p++)
        h = (h ^ *p) * 1099511628211ull;
    return h;
}

static void fill_init(float *v, int64_t n, int64_t fan_in, e3g_nn_init init, float scale,
                      uint64_t s)
{
    double bound = init == E3G_NN_INIT_FAN_IN ? scale / sqrt((double)fan_in) : scale;
    for (int64_t i = 0; i < n; i++) {
        switch (init) {
        case E3G_NN_INIT_ZERO: v[i] = 0.0f; break;
        case E3G_NN_INIT_ONE: v[i] = 1.0f; break;
        case E3G_NN_INIT_UNIFORM:
        case E3G_NN_INIT_FAN_IN: v[i] = (float)((2.0 * uniform01(&s) - 1.0) * bound); break;
        case E3G_NN_INIT_NORMAL: {
            double u1 = uniform01(&s), u2 = uniform01(&s);
            v[i] = (float)(scale * sqrt(-2.0 * log(1.0 - u1)) * cos(2.0 * M_PI * u2));
            break;
        }
        }
    }
}

static nn_entry *add_entry(e3g_nn_params *P, const char *name, int n, int c, int h, int w,
                           e3g_err *err)
{
    if (!name || !name[0] || strlen(name) > 200) {
        e3g_fail(err, "nn params: name '%s': expected 1 to 200 characters", name ? name : "");
        return NULL;
    }
    if (n <= 0 || c <= 0 || h <= 0 || w <= 0) {
        e3g_fail(err, "nn params: '%s': shape (%d,%d,%d,%d): expected positive extents", name, n,
                 c, h, w);
        return NULL;
    }
    if (e3g_nn_params_find(P, name)) {
        e3g_fail(err, "nn params: '%s' is defined twice", name);
        return NULL;
    }
    if (P->count == P->cap) {
        P->cap = P->cap ? 2 * P->cap : 64;
        P->e = e3g_realloc(P->e, (size_t)P->cap * sizeof *P->e);
    }
    nn_entry *e = e3g_calloc(1, sizeof *e);
    P->e[P->count++] = e;
    e->name = e3g_strdup(name);
    e->t.n = n, e->t.c = c, e->t.h = h, e->t.w = w;
    e->t.v = e3g_calloc((size_t)e3g_nn_numel(&e->t), sizeof(float));
    return e;
}

e3g_nn_tensor *e3g_nn_param(e3g_nn_params *P, const char *name, int n, int c, int h, int w,
                            int group, e3g_nn_init init, float scale, e3g_err *err)
{
    if (group < 0 || group > 7) {
        e3g_fail(err, "nn params: '%s': group %d: expected 0..7", name, group);
        return NULL;
    }
    nn_entry *e = add_entry(P, name, n, c, h, w, err);
    if (!e)
        return NULL;
    e->group = group;
    e->t.g = e3g_calloc((size_t)e3g_nn_numel(&e->t), sizeof(float));
    e->t.needs_grad = 1;
    fill_init(e->t.v, e3g_nn_numel(&e->t), (int64_t)c * h * w, init, scale,
              name_seed(P->seed, name));
    return &e->t;
}

e3g_nn_tensor *e3g_nn_buffer(e3g_nn_params *P, const char *name, int n, int c, int h, int w,
                             float fill, e3g_err *err)
{
    nn_entry *e = add_entry(P, name, n, c, h, w, err);
    if (!e)
        return NULL;
    e->group = -1;
    for (int64_t i = 0; i < e3g_nn_numel(&e->t); i++)
        e->t.v[i] = fill;
    return &e->t;
}

int e3g_nn_params_count(const e3g_nn_params *P) { return P->count; }
const char *e3g_nn_params_name(const e3g_nn_params *P, int i) { return P->e[i]->name; }
e3g_nn_tensor *e3g_nn_params_tensor(const e3g_nn_params *P, int i) { return &P->e[i]->t; }
int e3g_nn_params_group(const e3g_nn_params *P, int i) { return P->e[i]->group; }

e3g_nn_tensor *e3g_nn_params_find(const e3g_nn_params *P, const char *name)
{
    for (int i = 0; i < P->count; i++)
        if (strcmp(P->e[i]->name, name) == 0)
            return &P->e[i]->t;
    return NULL;
}

int64_t e3g_nn_params_numel(const e3g_nn_params *P, int group)
{
    int64_t n = 0;
    for (int i = 0; i < P->count; i++)
        if (P->e[i]->group >= 0 && (group < 0 || P->e[i]->group == group))
            n += e3g_nn_numel(&P->e[i]->t);
    return n;
}

void e3g_nn_params_zero_grad(e3g_nn_params *P)
{
    for (int i = 0; i < P->count; i++)
        if (P->e[i]->t.g)
            memset(P->e[i]->t.g, 0, (size_t)e3g_nn_numel(&P->e[i]->t) * sizeof(float));
}

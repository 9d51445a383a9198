/* perceptual.c — the perceptual loss of perceptual.h: loading and checking the VGG16 weights
 * file, and the LPIPS-mode distance of two image batches built from train/nn ops (input
 * normalisation, 13 conv + ReLU, four 2x2 max pools, five normalised and weighted taps), so the
 * tape gives its backward. What this does not do: resize the images (the reference runs with
 * resizing off), crop them (the caller picks the crop), or ship or convert the weights. */
#include "perceptual.h"

#include "array_checks.h"
#include "npy.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define VGG_CONVS 13
#define VGG_TAPS 5
#define VGG_KEYS (2 * VGG_CONVS + VGG_TAPS + 2)

/* The layer structure, fixed: pooling after these convs, features tapped after these ReLUs. */
static const int pool_after[] = {1, 3, 6, 9};
static const int tap_after[VGG_TAPS] = {1, 3, 6, 9, 12};

struct e3g_vgg {
    e3g_nn_params *P;                          /* owns the weight tensors (buffers) */
    e3g_nn_tensor *w[VGG_CONVS], *b[VGG_CONVS]; /* (Co,Ci,3,3), (Co,1,1,1) */
    float *lin_sqrt[VGG_TAPS];                 /* sqrt(lin_k), C_k each */
    int tap_c[VGG_TAPS];
    float in_scale[3], in_shift[3];            /* x' = in_scale x + in_shift */
};

void e3g_vgg_free(e3g_vgg *v)
{
    if (!v)
        return;
    e3g_nn_params_free(v->P);
    for (int k = 0; k < VGG_TAPS; k++)
        free(v->lin_sqrt[k]);
    free(v);
}

static int is_pool(int i)
{
    for (size_t k = 0; k < sizeof pool_after / sizeof pool_after[0]; k++)
        if (pool_after[k] == i)
            return 1;
    return 0;
}

static int tap_index(int i)
{
    for (int k = 0; k < VGG_TAPS; k++)
        if (tap_after[k] == i)
            return k;
    return -1;
}

/* Fetches key as float32 of the given shape (-1: any extent, written back) into a new buffer
 * (*out, the caller frees it) and checks it non-empty with every value finite and >= lo. */
static int fetch(const e3g_npz *z, const char *path, const char *key, int ndim, int64_t *shape,
                 double lo, float **out, e3g_err *err)
{
    float *a = NULL;
    if (e3g_npz_get_f32(z, key, ndim, shape, &a, err))
        return -1;
    int64_t n = 1;
    for (int d = 0; d < ndim; d++)
        n *= shape[d];
    if (n == 0) {
        free(a);
        return e3g_fail(err, "%s: array '%s': empty, expected at least one channel", path, key);
    }
    if (e3g_check_f32(path, key, a, n, lo, INFINITY, err)) {
        free(a);
        return -1;
    }
    *out = a;
    return 0;
}

/* A buffer of P named key holding the n floats of a. */
static e3g_nn_tensor *to_buffer(e3g_nn_params *P, const char *key, int n, int c, int h, int w,
                                const float *a, e3g_err *err)
{
    e3g_nn_tensor *t = e3g_nn_buffer(P, key, n, c, h, w, 0.0f, err);
    if (t)
        memcpy(t->v, a, (size_t)e3g_nn_numel(t) * sizeof(float));
    return t;
}

static int load_convs(e3g_vgg *v, const e3g_npz *z, const char *path, e3g_err *err)
{
    int cin = 3;
    for (int i = 0; i < VGG_CONVS; i++) {
        char wk[32], bk[32];
        snprintf(wk, sizeof wk, "conv%d.weight", i);
        snprintf(bk, sizeof bk, "conv%d.bias", i);
        /* The chain first, in its own words; the typed fetch checks the rest of the shape. */
        const e3g_array *wa = e3g_npz_get(z, wk);
        if (wa->ndim == 4 && wa->shape[1] != cin) {
            if (i == 0)
                return e3g_fail(err, "%s: array '%s': %lld input channels, expected 3 (RGB)",
                                path, wk, (long long)wa->shape[1]);
            return e3g_fail(err, "%s: array '%s': %lld input channels, expected %d (the output "
                            "channels of conv%d)", path, wk, (long long)wa->shape[1], cin, i - 1);
        }
        int64_t ws[4] = {-1, cin, 3, 3};
        float *w = NULL, *b = NULL;
        if (fetch(z, path, wk, 4, ws, -INFINITY, &w, err))
            return -1;
        int co = (int)ws[0];
        int64_t bs[1] = {co};
        int rc = fetch(z, path, bk, 1, bs, -INFINITY, &b, err);
        if (!rc) {
            v->w[i] = to_buffer(v->P, wk, co, cin, 3, 3, w, err);
            v->b[i] = v->w[i] ? to_buffer(v->P, bk, co, 1, 1, 1, b, err) : NULL;
            rc = v->b[i] ? 0 : -1;
        }
        free(w);
        free(b);
        if (rc)
            return -1;
        int k = tap_index(i);
        if (k >= 0)
            v->tap_c[k] = co;
        cin = co;
    }
    return 0;
}

static int load_lins(e3g_vgg *v, const e3g_npz *z, const char *path, e3g_err *err)
{
    for (int k = 0; k < VGG_TAPS; k++) {
        char key[16];
        snprintf(key, sizeof key, "lin%d", k);
        const e3g_array *la = e3g_npz_get(z, key);
        if (la->ndim == 1 && la->shape[0] != v->tap_c[k])
            return e3g_fail(err, "%s: array '%s': %lld channel weights, expected %d (the output "
                            "channels of conv%d)", path, key, (long long)la->shape[0],
                            v->tap_c[k], tap_after[k]);
        int64_t s[1] = {v->tap_c[k]};
        float *lin = NULL;
        if (fetch(z, path, key, 1, s, 0.0, &lin, err))
            return -1;
        for (int c = 0; c < v->tap_c[k]; c++)
            lin[c] = sqrtf(lin[c]);
        v->lin_sqrt[k] = lin;
    }
    return 0;
}

static int load_input_norm(e3g_vgg *v, const e3g_npz *z, const char *path, e3g_err *err)
{
    int64_t s[1] = {3};
    float *mean = NULL, *std = NULL;
    if (fetch(z, path, "mean", 1, s, -INFINITY, &mean, err))
        return -1;
    int rc = fetch(z, path, "std", 1, s, -INFINITY, &std, err);
    for (int c = 0; !rc && c < 3; c++) {
        if (!(std[c] > 0.0f)) {
            rc = e3g_fail(err, "%s: array 'std': entry %d = %g: expected > 0", path, c,
                          (double)std[c]);
            break;
        }
        v->in_scale[c] = 1.0f / (255.0f * std[c]);
        v->in_shift[c] = -mean[c] / std[c];
    }
    free(mean);
    free(std);
    return rc;
}

e3g_vgg *e3g_vgg_load(const char *path, e3g_err *err)
{
    e3g_npz_key keys[VGG_KEYS];
    char names[VGG_KEYS][32];
    int n = 0;
    for (int i = 0; i < VGG_CONVS; i++) {
        snprintf(names[n++], sizeof names[0], "conv%d.weight", i);
        snprintf(names[n++], sizeof names[0], "conv%d.bias", i);
    }
    for (int k = 0; k < VGG_TAPS; k++)
        snprintf(names[n++], sizeof names[0], "lin%d", k);
    snprintf(names[n++], sizeof names[0], "mean");
    snprintf(names[n++], sizeof names[0], "std");
    for (int k = 0; k < n; k++)
        keys[k] = (e3g_npz_key){names[k], E3G_F4, 0};

    e3g_npz *z = NULL;
    if (e3g_npz_load(path, &z, err))
        return NULL;
    e3g_vgg *v = e3g_calloc(1, sizeof *v);
    v->P = e3g_nn_params_create(0);
    int rc = e3g_npz_check_layout(z, path, keys, n, err);
    if (!rc)
        rc = load_convs(v, z, path, err);
    if (!rc)
        rc = load_lins(v, z, path, err);
    if (!rc)
        rc = load_input_norm(v, z, path, err);
    e3g_npz_free(z);
    if (rc) {
        e3g_vgg_free(v);
        return NULL;
    }
    return v;
}

/* ------------------------------------------------------------------ the distance */

/* The five tap features of x (N,3,H,W) in 0..255: normalised per pixel over channels, times
 * sqrt(lin_c) / sqrt(h w) of the tap's own size. Returns 0, or -1 (error in the graph). */
static int vgg_features(e3g_nn_graph *g, const e3g_vgg *v, e3g_nn_tensor *x,
                        e3g_nn_tensor *taps[VGG_TAPS])
{
    e3g_nn_tensor *h = e3g_nn_channel_affine(g, x, v->in_scale, v->in_shift);
    for (int i = 0; i < VGG_CONVS && h; i++) {
        h = e3g_nn_relu(g, e3g_nn_conv2d(g, h, v->w[i], v->b[i], 1, 1));
        int k = tap_index(i);
        if (h && k >= 0) {
            float *s = e3g_nn_scratch(g, v->tap_c[k]);
            float inv = 1.0f / sqrtf((float)h->h * (float)h->w);
            for (int c = 0; c < v->tap_c[k]; c++)
                s[c] = v->lin_sqrt[k][c] * inv;
            taps[k] = e3g_nn_channel_affine(g, e3g_nn_channel_normalize(g, h, 1e-10f), s, NULL);
            if (!taps[k])
                return -1;
        }
        if (h && is_pool(i))
            h = e3g_nn_maxpool2(g, h);
    }
    return h ? 0 : -1;
}

e3g_nn_tensor *e3g_vgg_distance(e3g_nn_graph *g, const e3g_vgg *v, e3g_nn_tensor *a,
                                e3g_nn_tensor *b)
{
    if (!v || !a || !b)
        return e3g_nn_graph_fail(g, "vgg distance: missing network or image");
    if (a->n != b->n || a->c != 3 || b->c != 3 || a->h != b->h || a->w != b->w || a->h % 16 ||
        a->w % 16)
        return e3g_nn_graph_fail(g, "vgg distance: images (%d,%d,%d,%d) and (%d,%d,%d,%d): "
                                 "expected equal shapes (N,3,H,W) with H, W divisible by 16",
                                 a->n, a->c, a->h, a->w, b->n, b->c, b->h, b->w);
    e3g_nn_tensor *fa[VGG_TAPS], *fb[VGG_TAPS];
    if (vgg_features(g, v, a, fa) || vgg_features(g, v, b, fb))
        return NULL;
    /* sum |fa - fb|^2 per tap = mse * count; the taps' sums added in tap order. */
    e3g_nn_tensor *d = NULL;
    for (int k = 0; k < VGG_TAPS; k++) {
        e3g_nn_tensor *t = e3g_nn_affine(g, e3g_nn_mse(g, fa[k], fb[k]),
                                         (float)e3g_nn_numel(fa[k]), 0.0f);
        d = d ? e3g_nn_add(g, d, t) : t;
    }
    return d;
}

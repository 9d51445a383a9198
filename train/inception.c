/* inception.c — the FID Inception-v3 of inception.h: the layer table (stem convolutions and the
 * Mixed blocks, each conv with its kernel, stride, padding and input), the loader that walks it
 * checking the weights and folding BatchNorm into the convolutions, and the forward pass of one
 * image (bilinear resize to 299x299, convolutions through im2col + OpenBLAS sgemm in bands of
 * output rows, the pools, the channel concatenations written in place, the global average).
 * Images run one per work item on the thread pool with single-threaded BLAS, so features do not
 * depend on the thread count. What this does not do: batch images into one sgemm, use the
 * train/nn tape (no gradients are needed), or run the classifier (fc). */
#include "inception.h"

#include "array_checks.h"
#include "npy.h"
#include "threads.h"

#include <cblas.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define IN_SIZE 299     /* the network's input: pytorch-fid resizes every image to it */
#define BN_EPS 0.001    /* torchvision's BasicConv2d */
#define BAND_COLS 2048  /* target output pixels per sgemm of a kxk convolution */

/* ------------------------------------------------------------------ the layer table */

/* Where a conv reads from inside its block. */
enum { FROM_INPUT = -1,  /* the block's input */
       FROM_POOLED = -2  /* the block's input after its stride-1 3x3 pool */ };

typedef struct {
    const char *name;           /* after the block prefix, before ".conv.weight" */
    int kh, kw, stride, ph, pw;
    int from;                   /* FROM_INPUT, FROM_POOLED, or the index of a conv of the block */
    int out;                    /* 1: its output is a slice of the block's concatenation */
} conv_spec;

typedef enum {
    POOL_NONE,
    POOL_AVG,       /* 3x3 stride 1 pad 1 average, padding not counted, feeds FROM_POOLED */
    POOL_MAX,       /* 3x3 stride 1 pad 1 max, feeds FROM_POOLED (FIDInceptionE_2) */
    POOL_MAX_S2     /* 3x3 stride 2 max of the input, the block's last slice (InceptionB, D) */
} pool_kind;

typedef struct {
    const char *name;           /* key prefix ("Mixed_5b"); NULL for a stem conv */
    const conv_spec *convs;
    int nconv;
    pool_kind pool;
    int maxpool_after;          /* 3x3 stride 2 max pool of the output (the stem's maxpool1, 2) */
} block_spec;

#define K1 1, 1, 1, 0, 0
#define K3P1 3, 3, 1, 1, 1
#define K3S2 3, 3, 2, 0, 0
#define K17 1, 7, 1, 0, 3
#define K71 7, 1, 1, 3, 0
#define K13 1, 3, 1, 0, 1
#define K31 3, 1, 1, 1, 0

static const conv_spec conv_1a[] = {{"Conv2d_1a_3x3", K3S2, FROM_INPUT, 1}};
static const conv_spec conv_2a[] = {{"Conv2d_2a_3x3", 3, 3, 1, 0, 0, FROM_INPUT, 1}};
static const conv_spec conv_2b[] = {{"Conv2d_2b_3x3", K3P1, FROM_INPUT, 1}};
static const conv_spec conv_3b[] = {{"Conv2d_3b_1x1", K1, FROM_INPUT, 1}};
static const conv_spec conv_4a[] = {{"Conv2d_4a_3x3", 3, 3, 1, 0, 0, FROM_INPUT, 1}};

static const conv_spec block_a[] = {   /* FIDInceptionA */
    {"branch1x1", K1, FROM_INPUT, 1},
    {"branch5x5_1", K1, FROM_INPUT, 0},
    {"branch5x5_2", 5, 5, 1, 2, 2, 1, 1},
    {"branch3x3dbl_1", K1, FROM_INPUT, 0},
    {"branch3x3dbl_2", K3P1, 3, 0},
    {"branch3x3dbl_3", K3P1, 4, 1},
    {"branch_pool", K1, FROM_POOLED, 1},
};

static const conv_spec block_b[] = {   /* InceptionB (Mixed_6a) */
    {"branch3x3", K3S2, FROM_INPUT, 1},
    {"branch3x3dbl_1", K1, FROM_INPUT, 0},
    {"branch3x3dbl_2", K3P1, 1, 0},
    {"branch3x3dbl_3", K3S2, 2, 1},
};

static const conv_spec block_c[] = {   /* FIDInceptionC */
    {"branch1x1", K1, FROM_INPUT, 1},
    {"branch7x7_1", K1, FROM_INPUT, 0},
    {"branch7x7_2", K17, 1, 0},
    {"branch7x7_3", K71, 2, 1},
    {"branch7x7dbl_1", K1, FROM_INPUT, 0},
    {"branch7x7dbl_2", K71, 4, 0},
    {"branch7x7dbl_3", K17, 5, 0},
    {"branch7x7dbl_4", K71, 6, 0},
    {"branch7x7dbl_5", K17, 7, 1},
    {"branch_pool", K1, FROM_POOLED, 1},
};

static const conv_spec block_d[] = {   /* InceptionD (Mixed_7a) */
    {"branch3x3_1", K1, FROM_INPUT, 0},
    {"branch3x3_2", K3S2, 0, 1},
    {"branch7x7x3_1", K1, FROM_INPUT, 0},
    {"branch7x7x3_2", K17, 2, 0},
    {"branch7x7x3_3", K71, 3, 0},
    {"branch7x7x3_4", K3S2, 4, 1},
};

static const conv_spec block_e[] = {   /* FIDInceptionE_1 / _2 */
    {"branch1x1", K1, FROM_INPUT, 1},
    {"branch3x3_1", K1, FROM_INPUT, 0},
    {"branch3x3_2a", K13, 1, 1},
    {"branch3x3_2b", K31, 1, 1},
    {"branch3x3dbl_1", K1, FROM_INPUT, 0},
    {"branch3x3dbl_2", K3P1, 4, 0},
    {"branch3x3dbl_3a", K13, 5, 1},
    {"branch3x3dbl_3b", K31, 5, 1},
    {"branch_pool", K1, FROM_POOLED, 1},
};

#define BLOCK(name, convs, pool, mp) {name, convs, (int)E3G_ARRAY_LEN(convs), pool, mp}
static const block_spec net_spec[] = {
    BLOCK(NULL, conv_1a, POOL_NONE, 0),
    BLOCK(NULL, conv_2a, POOL_NONE, 0),
    BLOCK(NULL, conv_2b, POOL_NONE, 1),
    BLOCK(NULL, conv_3b, POOL_NONE, 0),
    BLOCK(NULL, conv_4a, POOL_NONE, 1),
    BLOCK("Mixed_5b", block_a, POOL_AVG, 0),
    BLOCK("Mixed_5c", block_a, POOL_AVG, 0),
    BLOCK("Mixed_5d", block_a, POOL_AVG, 0),
    BLOCK("Mixed_6a", block_b, POOL_MAX_S2, 0),
    BLOCK("Mixed_6b", block_c, POOL_AVG, 0),
    BLOCK("Mixed_6c", block_c, POOL_AVG, 0),
    BLOCK("Mixed_6d", block_c, POOL_AVG, 0),
    BLOCK("Mixed_6e", block_c, POOL_AVG, 0),
    BLOCK("Mixed_7a", block_d, POOL_MAX_S2, 0),
    BLOCK("Mixed_7b", block_e, POOL_AVG, 0),
    BLOCK("Mixed_7c", block_e, POOL_MAX, 0),
};
#define NBLOCKS ((int)E3G_ARRAY_LEN(net_spec))
#define MAX_BLOCK_CONVS 10

/* One convolution with its BatchNorm folded in: y = relu(w * x + b). */
typedef struct {
    const conv_spec *spec;
    int cin, cout, K;           /* K = cin kh kw */
    float *w;                   /* cout x K, row-major (PyTorch's (Co,Ci,kh,kw) order) */
    float *b;                   /* cout */
} conv;

struct e3g_inception {
    conv *convs[NBLOCKS];       /* per block, net_spec[i].nconv each */
    int cout[NBLOCKS];          /* output channels per block */
    int dim;
};

static void key_of(char *buf, size_t n, const block_spec *b, const conv_spec *c,
                   const char *suffix)
{
    if (b->name)
        snprintf(buf, n, "%s.%s.%s", b->name, c->name, suffix);
    else
        snprintf(buf, n, "%s.%s", c->name, suffix);
}

/* ------------------------------------------------------------------ loading */

void e3g_inception_free(e3g_inception *net)
{
    if (!net)
        return;
    for (int i = 0; i < NBLOCKS; i++) {
        if (!net->convs[i])
            continue;
        for (int k = 0; k < net_spec[i].nconv; k++) {
            free(net->convs[i][k].w);
            free(net->convs[i][k].b);
        }
        free(net->convs[i]);
    }
    free(net);
}

/* A float array's presence and dtype, in words naming the expected shape. */
static int check_present(const e3g_npz *z, const char *path, const char *key, const char *shape,
                         e3g_err *err)
{
    const e3g_array *a = e3g_npz_get(z, key);
    if (!a)
        return e3g_fail(err, "%s: missing array '%s' (expected shape %s; the FID Inception-v3 "
                        "weights with PyTorch state_dict names, train/inception.h)", path, key,
                        shape);
    if (a->dtype != E3G_F4 && a->dtype != E3G_F8 && a->dtype != E3G_F2)
        return e3g_fail(err, "%s: array '%s': dtype %s, expected a float dtype (<f4)", path, key,
                        e3g_dtype_name(a->dtype));
    return 0;
}

/* One BatchNorm vector (cout,) as float, finite and >= lo. */
static int fetch_bn(const e3g_npz *z, const char *path, const block_spec *b, const conv_spec *c,
                    const char *what, int cout, double lo, float **out, e3g_err *err)
{
    char key[160], shape[32];
    key_of(key, sizeof key, b, c, what);
    snprintf(shape, sizeof shape, "(%d,)", cout);
    int64_t s[1] = {cout};
    if (check_present(z, path, key, shape, err) || e3g_npz_get_f32(z, key, 1, s, out, err))
        return -1;
    return e3g_check_f32(path, key, *out, cout, lo, INFINITY, err);
}

/* Loads conv c of block b reading cin channels (`feeds` says from what, for the message), folding
 * its BatchNorm: w' = w g / sqrt(var + eps), b' = beta - mean g / sqrt(var + eps), in double. */
static int load_conv(const e3g_npz *z, const char *path, const block_spec *b, const conv_spec *c,
                     int cin, const char *feeds, conv *out, e3g_err *err)
{
    char key[160], shape[64];
    key_of(key, sizeof key, b, c, "conv.weight");
    snprintf(shape, sizeof shape, "(any,%d,%d,%d)", cin, c->kh, c->kw);
    if (check_present(z, path, key, shape, err))
        return -1;
    const e3g_array *a = e3g_npz_get(z, key);
    if (a->ndim != 4 || a->shape[1] != cin || a->shape[2] != c->kh || a->shape[3] != c->kw ||
        a->shape[0] < 1) {
        char got[96] = "(";
        for (int d = 0; d < a->ndim; d++)
            snprintf(got + strlen(got), sizeof got - strlen(got), "%s%lld", d ? "," : "",
                     (long long)a->shape[d]);
        strncat(got, ")", sizeof got - strlen(got) - 1);
        return e3g_fail(err, "%s: array '%s': expected shape %s (%d input channels: %s), got %s",
                        path, key, shape, cin, feeds, got);
    }
    int cout = (int)a->shape[0];
    int64_t ws[4] = {cout, cin, c->kh, c->kw};
    float *w = NULL, *g = NULL, *beta = NULL, *mean = NULL, *var = NULL;
    int rc = e3g_npz_get_f32(z, key, 4, ws, &w, err);
    if (!rc)
        rc = e3g_check_f32(path, key, w, (int64_t)cout * cin * c->kh * c->kw, -INFINITY,
                           INFINITY, err);
    if (!rc)
        rc = fetch_bn(z, path, b, c, "bn.weight", cout, -INFINITY, &g, err);
    if (!rc)
        rc = fetch_bn(z, path, b, c, "bn.bias", cout, -INFINITY, &beta, err);
    if (!rc)
        rc = fetch_bn(z, path, b, c, "bn.running_mean", cout, -INFINITY, &mean, err);
    if (!rc)
        rc = fetch_bn(z, path, b, c, "bn.running_var", cout, 0.0, &var, err);
    if (!rc) {
        out->spec = c;
        out->cin = cin;
        out->cout = cout;
        out->K = cin * c->kh * c->kw;
        out->w = w;
        out->b = e3g_malloc((size_t)cout * sizeof(float));
        for (int o = 0; o < cout; o++) {
            double s = (double)g[o] / sqrt((double)var[o] + BN_EPS);
            for (int k = 0; k < out->K; k++)
                w[(size_t)o * out->K + k] = (float)(w[(size_t)o * out->K + k] * s);
            out->b[o] = (float)(beta[o] - mean[o] * s);
        }
        w = NULL;
    }
    free(w);
    free(g);
    free(beta);
    free(mean);
    free(var);
    return rc;
}

/* Block i reading cin channels: its convs, chained inside the block; net->cout[i] gets its
 * output channels (the concatenated slices, plus the input's for a stride-2 max pool branch). */
static int load_block(e3g_inception *net, const e3g_npz *z, const char *path, int i, int cin,
                      const char *prev, e3g_err *err)
{
    const block_spec *b = &net_spec[i];
    net->convs[i] = e3g_calloc((size_t)b->nconv, sizeof(conv));
    int cout = b->pool == POOL_MAX_S2 ? cin : 0;
    for (int k = 0; k < b->nconv; k++) {
        const conv_spec *c = &b->convs[k];
        char feeds[200];
        int ci = cin;
        if (c->from >= 0) {
            ci = net->convs[i][c->from].cout;
            snprintf(feeds, sizeof feeds, "the output channels of '");
            key_of(feeds + strlen(feeds), sizeof feeds - strlen(feeds), b, &b->convs[c->from],
                   "conv.weight");
            strncat(feeds, "'", sizeof feeds - strlen(feeds) - 1);
        } else if (prev) {
            snprintf(feeds, sizeof feeds, "the output channels of %s", prev);
        } else {
            snprintf(feeds, sizeof feeds, "RGB");
        }
        if (load_conv(z, path, b, c, ci, feeds, &net->convs[i][k], err))
            return -1;
        if (c->out)
            cout += net->convs[i][k].cout;
    }
    net->cout[i] = cout;
    return 0;
}

/* Whether key is a conv's BatchNorm counter or the classifier: state_dict entries we ignore. */
static int ignored_key(const char *key)
{
    if (!strcmp(key, "fc.weight") || !strcmp(key, "fc.bias"))
        return 1;
    const char *suffix = ".bn.num_batches_tracked";
    size_t n = strlen(key), s = strlen(suffix);
    if (n <= s || strcmp(key + n - s, suffix))
        return 0;
    for (int i = 0; i < NBLOCKS; i++)
        for (int k = 0; k < net_spec[i].nconv; k++) {
            char want[160];
            key_of(want, sizeof want, &net_spec[i], &net_spec[i].convs[k], "bn.num_batches_tracked");
            if (!strcmp(want, key))
                return 1;
        }
    return 0;
}

/* The number of keys the layer table reads (5 per conv). */
static int weight_keys(void)
{
    int n = 0;
    for (int i = 0; i < NBLOCKS; i++)
        n += 5 * net_spec[i].nconv;
    return n;
}

static int check_no_extra(const e3g_npz *z, const char *path, e3g_err *err)
{
    /* Every key of the table has been fetched by now, so there is an extra entry exactly when
     * the entries not ignored outnumber the table's keys: then find which one. */
    int used = 0;
    for (int j = 0; j < z->count; j++)
        used += !ignored_key(z->arrays[j].name);
    if (used == weight_keys() && z->skipped_count == 0)
        return 0;
    if (z->skipped_count)
        return e3g_fail(err, "%s: unexpected object array '%s' (expected the float weights of "
                        "the FID Inception-v3)", path, z->skipped[0]);
    for (int j = 0; j < z->count; j++) {
        const char *key = z->arrays[j].name;
        if (ignored_key(key))
            continue;
        int known = 0;
        for (int i = 0; i < NBLOCKS && !known; i++)
            for (int k = 0; k < net_spec[i].nconv && !known; k++) {
                static const char *const parts[] = {"conv.weight", "bn.weight", "bn.bias",
                                                    "bn.running_mean", "bn.running_var"};
                for (size_t p = 0; p < E3G_ARRAY_LEN(parts) && !known; p++) {
                    char want[160];
                    key_of(want, sizeof want, &net_spec[i], &net_spec[i].convs[k], parts[p]);
                    known = !strcmp(want, key);
                }
            }
        if (!known)
            return e3g_fail(err, "%s: unexpected array '%s': not a weight of the FID Inception-v3"
                            "%s", path, key, strncmp(key, "AuxLogits.", 10) ? "" :
                            " (AuxLogits: this looks like torchvision's ImageNet Inception, not "
                            "pytorch-fid's pt_inception-2015-12-05)");
    }
    return 0;
}

e3g_inception *e3g_inception_load(const char *npz_path, e3g_err *err)
{
    e3g_npz *z = NULL;
    if (e3g_npz_load(npz_path, &z, err))
        return NULL;
    e3g_inception *net = e3g_calloc(1, sizeof *net);
    int cin = 3, rc = 0;
    char prev[160] = "";
    for (int i = 0; i < NBLOCKS && !rc; i++) {
        rc = load_block(net, z, npz_path, i, cin, i ? prev : NULL, err);
        cin = net->cout[i];
        if (net_spec[i].name)
            snprintf(prev, sizeof prev, "%s", net_spec[i].name);
        else
            snprintf(prev, sizeof prev, "'%s.conv.weight'", net_spec[i].convs[0].name);
    }
    if (!rc)
        rc = check_no_extra(z, npz_path, err);
    e3g_npz_free(z);
    if (rc) {
        e3g_inception_free(net);
        return NULL;
    }
    net->dim = net->cout[NBLOCKS - 1];
    return net;
}

int e3g_inception_dim(const e3g_inception *net) { return net ? net->dim : 0; }

/* ------------------------------------------------------------------ the forward pass */

/* A C x H x W activation, planar. */
typedef struct {
    float *v;
    int c, h, w;
} act;

static act act_new(int c, int h, int w)
{
    return (act){e3g_malloc((size_t)c * h * w * sizeof(float)), c, h, w};
}

/* Output columns [lo, hi) whose input column ox s - p + kx lies inside [0, W): the others read
 * zero padding. */
static void valid_cols(int W, int wo, int s, int p, int kx, int *lo, int *hi)
{
    int a = p - kx, b = W - 1 + p - kx;
    *lo = a <= 0 ? 0 : (a + s - 1) / s;
    *hi = b < 0 ? 0 : b / s + 1;
    if (*hi > wo)
        *hi = wo;
    if (*lo > *hi)
        *lo = *hi;
}

/* Rows [oy0, oy1) of the column matrix of a kh x kw convolution: row (ci, ky, kx), column the
 * output pixel. */
static void im2col(const conv *cv, const act *x, int wo, int oy0, int oy1, float *col)
{
    const conv_spec *s = cv->spec;
    int pc = (oy1 - oy0) * wo;
    for (int ci = 0; ci < cv->cin; ci++)
        for (int ky = 0; ky < s->kh; ky++)
            for (int kx = 0; kx < s->kw; kx++) {
                float *row = col + (size_t)((ci * s->kh + ky) * s->kw + kx) * pc;
                const float *xc = x->v + (size_t)ci * x->h * x->w;
                int lo, hi, off = kx - s->pw;
                valid_cols(x->w, wo, s->stride, s->pw, kx, &lo, &hi);
                for (int oy = oy0; oy < oy1; oy++) {
                    int iy = oy * s->stride - s->ph + ky;
                    float *r = row + (size_t)(oy - oy0) * wo;
                    if (iy < 0 || iy >= x->h) {
                        memset(r, 0, (size_t)wo * sizeof(float));
                        continue;
                    }
                    const float *xr = xc + (size_t)iy * x->w;
                    for (int ox = 0; ox < lo; ox++)
                        r[ox] = 0.0f;
                    if (s->stride == 1) {
                        if (hi > lo)
                            memcpy(r + lo, xr + lo + off, (size_t)(hi - lo) * sizeof(float));
                    } else {
                        for (int ox = lo; ox < hi; ox++)
                            r[ox] = xr[ox * s->stride + off];
                    }
                    for (int ox = hi; ox < wo; ox++)
                        r[ox] = 0.0f;
                }
            }
}

static int out_size(int n, int k, int s, int p) { return (n + 2 * p - k) / s + 1; }

/* y[c0 .. c0 + cout) = relu(conv(x) + b): the slice of a concatenation starting at channel c0. */
static void conv_forward(const conv *cv, const act *x, act *y, int c0)
{
    const conv_spec *s = cv->spec;
    int ho = y->h, wo = y->w, hw = ho * wo;
    float *out = y->v + (size_t)c0 * hw;
    if (s->kh == 1 && s->kw == 1 && s->stride == 1 && s->ph == 0 && s->pw == 0) {
        cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, cv->cout, hw, cv->K, 1.0f, cv->w,
                    cv->K, x->v, hw, 0.0f, out, hw);
    } else {
        int hb = BAND_COLS / wo > 0 ? BAND_COLS / wo : 1;
        if (hb > ho)
            hb = ho;
        float *col = e3g_malloc((size_t)cv->K * hb * wo * sizeof(float));
        for (int oy0 = 0; oy0 < ho; oy0 += hb) {
            int oy1 = oy0 + hb < ho ? oy0 + hb : ho, pc = (oy1 - oy0) * wo;
            im2col(cv, x, wo, oy0, oy1, col);
            cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, cv->cout, pc, cv->K, 1.0f,
                        cv->w, cv->K, col, pc, 0.0f, out + (size_t)oy0 * wo, hw);
        }
        free(col);
    }
    for (int o = 0; o < cv->cout; o++) {
        float b = cv->b[o], *r = out + (size_t)o * hw;
        for (int j = 0; j < hw; j++)
            r[j] = r[j] + b > 0.0f ? r[j] + b : 0.0f;
    }
}

/* 3x3 pooling of x into channels [c0, c0 + x.c) of y (whose h, w give the output size). Stride 2
 * without padding (max), or stride 1 with padding 1 (max over the valid taps, or their average
 * with the padding not counted: count_include_pad=False). */
static void pool3(const act *x, act *y, int c0, int stride, int average)
{
    int pad = stride == 1 ? 1 : 0;
    for (int c = 0; c < x->c; c++) {
        const float *xc = x->v + (size_t)c * x->h * x->w;
        float *yc = y->v + (size_t)(c0 + c) * y->h * y->w;
        for (int oy = 0; oy < y->h; oy++) {
            int y0 = oy * stride - pad, y1 = y0 + 3;
            y0 = y0 < 0 ? 0 : y0;
            y1 = y1 > x->h ? x->h : y1;
            for (int ox = 0; ox < y->w; ox++) {
                int x0 = ox * stride - pad, x1 = x0 + 3;
                x0 = x0 < 0 ? 0 : x0;
                x1 = x1 > x->w ? x->w : x1;
                float acc = average ? 0.0f : -INFINITY;
                for (int iy = y0; iy < y1; iy++)
                    for (int ix = x0; ix < x1; ix++) {
                        float v = xc[(size_t)iy * x->w + ix];
                        acc = average ? acc + v : (v > acc ? v : acc);
                    }
                yc[(size_t)oy * y->w + ox] = average ? acc / (float)((y1 - y0) * (x1 - x0)) : acc;
            }
        }
    }
}

static act pool3_new(const act *x, int stride, int average)
{
    int pad = stride == 1 ? 1 : 0;
    act y = act_new(x->c, out_size(x->h, 3, stride, pad), out_size(x->w, 3, stride, pad));
    pool3(x, &y, 0, stride, average);
    return y;
}

/* One block: its convs in table order (intermediates kept until the block ends), the output
 * slices written in place into the concatenation. Consumes x. */
static act block_forward(const e3g_inception *net, int i, act x)
{
    const block_spec *b = &net_spec[i];
    const conv *cv = net->convs[i];
    /* The output size: that of any conv writing a slice (they agree by construction). */
    const conv_spec *o = NULL;
    for (int k = 0; k < b->nconv && !o; k++)
        if (b->convs[k].out)
            o = &b->convs[k];
    act y = act_new(net->cout[i], out_size(x.h, o->kh, o->stride, o->ph),
                    out_size(x.w, o->kw, o->stride, o->pw));
    act pooled = {0}, mid[MAX_BLOCK_CONVS] = {{0}};
    if (b->pool == POOL_AVG || b->pool == POOL_MAX)
        pooled = pool3_new(&x, 1, b->pool == POOL_AVG);
    int c0 = 0;
    for (int k = 0; k < b->nconv; k++) {
        const conv_spec *s = &b->convs[k];
        const act *in = s->from == FROM_INPUT ? &x : s->from == FROM_POOLED ? &pooled
                                                                            : &mid[s->from];
        if (s->out) {
            conv_forward(&cv[k], in, &y, c0);
            c0 += cv[k].cout;
        } else {
            mid[k] = act_new(cv[k].cout, out_size(in->h, s->kh, s->stride, s->ph),
                             out_size(in->w, s->kw, s->stride, s->pw));
            conv_forward(&cv[k], in, &mid[k], 0);
        }
    }
    if (b->pool == POOL_MAX_S2)
        pool3(&x, &y, c0, 2, 0);
    for (int k = 0; k < b->nconv; k++)
        free(mid[k].v);
    free(pooled.v);
    free(x.v);
    if (b->maxpool_after) {
        act p = pool3_new(&y, 2, 0);
        free(y.v);
        y = p;
    }
    return y;
}

/* PyTorch's bilinear source index (align_corners=False), in float as its CPU kernel: the lower
 * tap, the offset to the upper one (0 at the last pixel) and the upper tap's weight. */
static void bilinear_tap(int out_i, int in_n, int out_n, int *i0, int *di, float *lambda)
{
    float scale = (float)in_n / (float)out_n;
    float src = scale * ((float)out_i + 0.5f) - 0.5f;
    if (src < 0.0f)
        src = 0.0f;
    int i = (int)src;
    if (i > in_n - 1)
        i = in_n - 1;
    *i0 = i;
    *di = i < in_n - 1 ? 1 : 0;
    float l = src - (float)i;
    *lambda = l < 0.0f ? 0.0f : l > 1.0f ? 1.0f : l;
}

/* The h x w x 3 image in [0,1] resized to 3 x 299 x 299 and mapped to [-1, 1]. */
static act resize_input(const float *img, int h, int w)
{
    act x = act_new(3, IN_SIZE, IN_SIZE);
    int ix0[IN_SIZE], idx[IN_SIZE];
    float lx[IN_SIZE];
    for (int ox = 0; ox < IN_SIZE; ox++)
        bilinear_tap(ox, w, IN_SIZE, &ix0[ox], &idx[ox], &lx[ox]);
    for (int oy = 0; oy < IN_SIZE; oy++) {
        int iy, dy;
        float ly;
        bilinear_tap(oy, h, IN_SIZE, &iy, &dy, &ly);
        const float *r0 = img + (size_t)iy * w * 3, *r1 = r0 + (size_t)dy * w * 3;
        for (int ox = 0; ox < IN_SIZE; ox++) {
            const float *a = r0 + (size_t)ix0[ox] * 3, *b = r1 + (size_t)ix0[ox] * 3;
            int d = idx[ox] * 3;
            float l = lx[ox];
            for (int c = 0; c < 3; c++) {
                float top = (1.0f - l) * a[c] + l * a[c + d];
                float bot = (1.0f - l) * b[c] + l * b[c + d];
                float v = (1.0f - ly) * top + ly * bot;
                x.v[((size_t)c * IN_SIZE + oy) * IN_SIZE + ox] = 2.0f * v - 1.0f;
            }
        }
    }
    return x;
}

typedef struct {
    const e3g_inception *net;
    const float *images;
    int h, w;
    double *feat;
} features_ctx;

static void features_item(void *vc, int64_t i0, int64_t i1, int64_t chunk)
{
    (void)chunk;
    const features_ctx *c = vc;
    for (int64_t i = i0; i < i1; i++) {
        act x = resize_input(c->images + (size_t)i * c->h * c->w * 3, c->h, c->w);
        for (int b = 0; b < NBLOCKS; b++)
            x = block_forward(c->net, b, x);
        double *f = c->feat + (size_t)i * c->net->dim;
        int hw = x.h * x.w;
        for (int ch = 0; ch < x.c; ch++) {
            double s = 0.0;
            for (int j = 0; j < hw; j++)
                s += x.v[(size_t)ch * hw + j];
            f[ch] = s / hw;
        }
        free(x.v);
    }
}

int e3g_inception_features(const e3g_inception *net, const float *images, int n, int h, int w,
                           double *feat, e3g_err *err)
{
    if (!net || !images || !feat)
        return e3g_fail(err, "inception features: missing network, images or output");
    if (n < 1 || h < 1 || w < 1)
        return e3g_fail(err, "inception features: %d images of %d x %d: expected at least one "
                        "image of at least 1 x 1 pixels", n, h, w);
    /* One BLAS thread: sgemm's blocking (and so its rounding) may depend on its thread count;
     * parallelism comes from the images instead. */
    openblas_set_num_threads(1);
    features_ctx c = {net, images, h, w, feat};
    e3g_parallel_for(n, 1, features_item, &c);
    return 0;
}

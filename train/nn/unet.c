/* unet.c — the diffusion UNet (guided-diffusion layout) and the two UV decoders, as parameter
 * sets plus forward functions over nn.h ops; backward comes from the tape. Names:
 *   <p>.time.0 / <p>.time.2             timestep MLP (linear, SiLU, linear)
 *   <p>.in                              first conv
 *   <p>.down.<l>.res.<i>.{norm1,conv1,emb,norm2,conv2,skip}, <p>.down.<l>.attn.<i>.{norm,qkv,proj}
 *   <p>.down.<l>.downsample             strided conv (all levels but the last)
 *   <p>.mid.res.{0,1}, <p>.mid.attn.0
 *   <p>.up.<l>.res.<i>, <p>.up.<l>.attn.<i>, <p>.up.<l>.upsample   (i = 0..blocks)
 *   <p>.out.norm, <p>.out.conv          each with .weight and .bias */
#include "nn_unet.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define GN_EPS 1e-5f

typedef struct {
    e3g_nn_tensor *w, *b;
} lin;

typedef struct {
    int cin, cout;
    lin norm1, conv1, emb, norm2, conv2, skip;   /* skip.w NULL when cin == cout */
} res_block;

typedef struct {
    lin norm, qkv, proj;
} attn_block;

typedef struct {
    res_block res;
    int has_attn;
    attn_block attn;
    lin resample;         /* down: strided conv; up: conv after nearest upsampling; w NULL: none */
} unet_block;

struct e3g_unet {
    e3g_unet_config c;
    int ch0, temb;
    lin time0, time2, in, out_norm, out_conv;
    unet_block *down, *up;  /* down: nlevels * nres; up: nlevels * (nres + 1) */
    res_block mid0, mid1;
    attn_block mid_attn;
};

void e3g_unet_config_small(e3g_unet_config *c)
{
    *c = (e3g_unet_config){.in_channels = 32, .out_channels = 32, .base_channels = 64,
                           .nlevels = 3, .mult = {1, 2, 2}, .num_res_blocks = 2, .nattn = 2,
                           .attn_res = {16, 8}, .image_size = 64, .heads = 4, .groups = 32,
                           .scale_shift = 1, .mid_attention = 1, .group = 0};
}

void e3g_unet_config_paper(e3g_unet_config *c)
{
    *c = (e3g_unet_config){.in_channels = 32, .out_channels = 32, .base_channels = 128,
                           .nlevels = 6, .mult = {0.5f, 1, 2, 2, 4, 4}, .num_res_blocks = 2,
                           .nattn = 3, .attn_res = {32, 16, 8}, .image_size = 256, .heads = 4,
                           .groups = 32, .scale_shift = 1, .mid_attention = 1, .group = 0};
}

/* ------------------------------------------------------------------ building */

typedef struct {
    e3g_nn_params *P;
    int group;
    e3g_err *err;
    int failed;
} builder;

static e3g_nn_tensor *mk(builder *B, const char *base, const char *leaf, int n, int c, int h,
                         int w, e3g_nn_init init, float scale)
{
    if (B->failed)
        return NULL;
    char name[512]; /* over-long names are refused by e3g_nn_param */
    snprintf(name, sizeof name, "%s.%s", base, leaf);
    e3g_nn_tensor *t = e3g_nn_param(B->P, name, n, c, h, w, B->group, init, scale, B->err);
    if (!t)
        B->failed = 1;
    return t;
}

/* A conv (k > 0) or linear (k == 0) layer; zero: weights and bias start at 0. */
static lin mk_layer(builder *B, const char *name, int cout, int cin, int k, int zero)
{
    int kk = k ? k : 1;
    e3g_nn_init wi = zero ? E3G_NN_INIT_ZERO : E3G_NN_INIT_FAN_IN;
    lin l;
    l.w = mk(B, name, "weight", cout, cin, kk, kk, wi, 1.0f);
    /* PyTorch's default bias: U(+-1/sqrt(fan_in)), drawn with the weight's fan-in. */
    l.b = mk(B, name, "bias", cout, 1, 1, 1, zero ? E3G_NN_INIT_ZERO : E3G_NN_INIT_UNIFORM,
             1.0f / sqrtf((float)(cin * kk * kk)));
    return l;
}

static lin mk_norm(builder *B, const char *name, int ch)
{
    lin l;
    l.w = mk(B, name, "weight", ch, 1, 1, 1, E3G_NN_INIT_ONE, 0);
    l.b = mk(B, name, "bias", ch, 1, 1, 1, E3G_NN_INIT_ZERO, 0);
    return l;
}

static void sub(char *out, size_t cap, const char *base, const char *leaf)
{
    snprintf(out, cap, "%s.%s", base, leaf);
}

static res_block mk_res(builder *B, const char *name, int cin, int cout, int temb, int scale_shift)
{
    char n[256];
    res_block r = {.cin = cin, .cout = cout};
    sub(n, sizeof n, name, "norm1"), r.norm1 = mk_norm(B, n, cin);
    sub(n, sizeof n, name, "conv1"), r.conv1 = mk_layer(B, n, cout, cin, 3, 0);
    sub(n, sizeof n, name, "emb"), r.emb = mk_layer(B, n, scale_shift ? 2 * cout : cout, temb, 0, 0);
    sub(n, sizeof n, name, "norm2"), r.norm2 = mk_norm(B, n, cout);
    sub(n, sizeof n, name, "conv2"), r.conv2 = mk_layer(B, n, cout, cout, 3, 1);
    if (cin != cout)
        sub(n, sizeof n, name, "skip"), r.skip = mk_layer(B, n, cout, cin, 1, 0);
    return r;
}

static attn_block mk_attn(builder *B, const char *name, int ch)
{
    char n[256];
    attn_block a;
    sub(n, sizeof n, name, "norm"), a.norm = mk_norm(B, n, ch);
    sub(n, sizeof n, name, "qkv"), a.qkv = mk_layer(B, n, 3 * ch, ch, 1, 0);
    sub(n, sizeof n, name, "proj"), a.proj = mk_layer(B, n, ch, ch, 1, 1);
    return a;
}

static int has_attn(const e3g_unet_config *c, int level)
{
    int res = c->image_size >> level;
    for (int i = 0; i < c->nattn; i++)
        if (c->attn_res[i] == res)
            return 1;
    return 0;
}

static int check_config(const e3g_unet_config *c, e3g_err *err)
{
    if (c->in_channels < 1 || c->out_channels < 1 || c->base_channels < 1 || c->nlevels < 1 ||
        c->nlevels > 8 || c->num_res_blocks < 1 || c->num_res_blocks > 6 || c->heads < 1 || c->groups < 1 ||
        c->nattn < 0 || c->nattn > 8 || c->group < 0 || c->group > 7)
        return e3g_fail(err, "unet: config: expected positive channels, 1..8 levels, 1..6 blocks, "
                        ">= 1 head and group, 0..8 attention resolutions, optimiser group 0..7");
    if (c->image_size < 1 || c->image_size % (1 << (c->nlevels - 1)))
        return e3g_fail(err, "unet: image size %d: expected a multiple of 2^(levels-1) = %d",
                        c->image_size, 1 << (c->nlevels - 1));
    for (int l = 0; l < c->nlevels; l++) {
        int ch = (int)(c->mult[l] * c->base_channels);
        if (ch < 1 || ch % c->groups || ch % c->heads)
            return e3g_fail(err, "unet: level %d has %d channels (multiplier %g x base %d): "
                            "expected a positive multiple of the %d groups and %d heads", l, ch,
                            c->mult[l], c->base_channels, c->groups, c->heads);
    }
    return 0;
}

static void build(builder *B, e3g_unet *u, const char *p)
{
    const e3g_unet_config *c = &u->c;
    char n[256];
    int nres = c->num_res_blocks, temb = u->temb;
    sub(n, sizeof n, p, "time.0"), u->time0 = mk_layer(B, n, temb, c->base_channels, 0, 0);
    sub(n, sizeof n, p, "time.2"), u->time2 = mk_layer(B, n, temb, temb, 0, 0);
    sub(n, sizeof n, p, "in"), u->in = mk_layer(B, n, u->ch0, c->in_channels, 3, 0);
    int chans[64], nch = 0, ch = u->ch0;
    chans[nch++] = ch;
    for (int l = 0; l < c->nlevels; l++) {
        int out = (int)(c->mult[l] * c->base_channels);
        for (int i = 0; i < nres; i++) {
            unet_block *b = &u->down[l * nres + i];
            snprintf(n, sizeof n, "%s.down.%d.res.%d", p, l, i);
            b->res = mk_res(B, n, ch, out, temb, c->scale_shift);
            ch = out;
            if ((b->has_attn = has_attn(c, l)))
                snprintf(n, sizeof n, "%s.down.%d.attn.%d", p, l, i), b->attn = mk_attn(B, n, ch);
            chans[nch++] = ch;
        }
        if (l + 1 < c->nlevels) {
            snprintf(n, sizeof n, "%s.down.%d.downsample", p, l);
            u->down[l * nres + nres - 1].resample = mk_layer(B, n, ch, ch, 3, 0);
            chans[nch++] = ch;
        }
    }
    sub(n, sizeof n, p, "mid.res.0"), u->mid0 = mk_res(B, n, ch, ch, temb, c->scale_shift);
    if (c->mid_attention)
        sub(n, sizeof n, p, "mid.attn.0"), u->mid_attn = mk_attn(B, n, ch);
    sub(n, sizeof n, p, "mid.res.1"), u->mid1 = mk_res(B, n, ch, ch, temb, c->scale_shift);
    for (int l = c->nlevels - 1; l >= 0; l--) {
        int out = (int)(c->mult[l] * c->base_channels);
        for (int i = 0; i <= nres; i++) {
            unet_block *b = &u->up[l * (nres + 1) + i];
            int skip = chans[--nch];
            snprintf(n, sizeof n, "%s.up.%d.res.%d", p, l, i);
            b->res = mk_res(B, n, ch + skip, out, temb, c->scale_shift);
            ch = out;
            if ((b->has_attn = has_attn(c, l)))
                snprintf(n, sizeof n, "%s.up.%d.attn.%d", p, l, i), b->attn = mk_attn(B, n, ch);
            if (l > 0 && i == nres)
                snprintf(n, sizeof n, "%s.up.%d.upsample", p, l),
                    b->resample = mk_layer(B, n, ch, ch, 3, 0);
        }
    }
    sub(n, sizeof n, p, "out.norm"), u->out_norm = mk_norm(B, n, ch);
    sub(n, sizeof n, p, "out.conv"), u->out_conv = mk_layer(B, n, c->out_channels, ch, 3, 1);
}

e3g_unet *e3g_unet_create(e3g_nn_params *P, const char *prefix, const e3g_unet_config *c,
                          e3g_err *err)
{
    if (check_config(c, err) != 0)
        return NULL;
    e3g_unet *u = e3g_calloc(1, sizeof *u);
    u->c = *c;
    u->ch0 = (int)(c->mult[0] * c->base_channels);
    u->temb = 4 * c->base_channels;
    u->down = e3g_calloc((size_t)(c->nlevels * c->num_res_blocks), sizeof *u->down);
    u->up = e3g_calloc((size_t)(c->nlevels * (c->num_res_blocks + 1)), sizeof *u->up);
    builder B = {.P = P, .group = c->group, .err = err};
    build(&B, u, prefix);
    if (B.failed) {
        e3g_unet_free(u);
        return NULL;
    }
    return u;
}

void e3g_unet_free(e3g_unet *u)
{
    if (!u)
        return;
    free(u->down);
    free(u->up);
    free(u);
}

const e3g_unet_config *e3g_unet_get_config(const e3g_unet *u) { return &u->c; }

/* ------------------------------------------------------------------ forward */

static e3g_nn_tensor *res_forward(e3g_nn_graph *g, const e3g_unet *u, const res_block *r,
                                  e3g_nn_tensor *x, e3g_nn_tensor *emb_act)
{
    int G = u->c.groups;
    e3g_nn_tensor *h = e3g_nn_group_norm_act(g, x, G, r->norm1.w, r->norm1.b, GN_EPS, NULL, 1);
    h = e3g_nn_conv2d(g, h, r->conv1.w, r->conv1.b, 1, 1);
    e3g_nn_tensor *e = e3g_nn_linear(g, emb_act, r->emb.w, r->emb.b);
    if (u->c.scale_shift)   /* e = [scale | shift]: GN(h) * (1 + scale) + shift, then SiLU */
        h = e3g_nn_group_norm_act(g, h, G, r->norm2.w, r->norm2.b, GN_EPS, e, 1);
    else
        h = e3g_nn_group_norm_act(g, e3g_nn_add(g, h, e), G, r->norm2.w, r->norm2.b, GN_EPS,
                                  NULL, 1);
    h = e3g_nn_conv2d(g, h, r->conv2.w, r->conv2.b, 1, 1); /* dropout 0 */
    e3g_nn_tensor *skip = r->skip.w ? e3g_nn_conv2d(g, x, r->skip.w, r->skip.b, 1, 0) : x;
    return e3g_nn_add(g, skip, h);
}

static e3g_nn_tensor *attn_forward(e3g_nn_graph *g, const e3g_unet *u, const attn_block *a,
                                   e3g_nn_tensor *x)
{
    e3g_nn_tensor *h = e3g_nn_group_norm(g, x, u->c.groups, a->norm.w, a->norm.b, GN_EPS);
    h = e3g_nn_conv2d(g, h, a->qkv.w, a->qkv.b, 1, 0);
    h = e3g_nn_attention(g, h, u->c.heads);
    h = e3g_nn_conv2d(g, h, a->proj.w, a->proj.b, 1, 0);
    return e3g_nn_add(g, x, h);
}

e3g_nn_tensor *e3g_unet_forward(e3g_nn_graph *g, const e3g_unet *u, e3g_nn_tensor *x,
                                e3g_nn_tensor *t)
{
    const e3g_unet_config *c = &u->c;
    if (!x || !t)
        return e3g_nn_graph_fail(g, "unet: missing input");
    if (x->c != c->in_channels || x->h != c->image_size || x->w != c->image_size ||
        t->n != x->n)
        return e3g_nn_graph_fail(g, "unet: input (%d,%d,%d,%d) with %d timesteps: expected "
                                  "(N,%d,%d,%d) and N timesteps", x->n, x->c, x->h, x->w, t->n,
                              c->in_channels, c->image_size, c->image_size);
    int nres = c->num_res_blocks;
    e3g_nn_tensor *emb = e3g_nn_timestep_embedding(g, t, c->base_channels);
    emb = e3g_nn_linear(g, e3g_nn_silu(g, e3g_nn_linear(g, emb, u->time0.w, u->time0.b)),
                        u->time2.w, u->time2.b);
    e3g_nn_tensor *emb_act = e3g_nn_silu(g, emb);   /* each block's emb layer starts with SiLU */
    e3g_nn_tensor *hs[64];
    int nh = 0;
    e3g_nn_tensor *h = e3g_nn_conv2d(g, x, u->in.w, u->in.b, 1, 1);
    hs[nh++] = h;
    for (int l = 0; l < c->nlevels; l++)
        for (int i = 0; i < nres; i++) {
            const unet_block *b = &u->down[l * nres + i];
            h = res_forward(g, u, &b->res, h, emb_act);
            if (b->has_attn)
                h = attn_forward(g, u, &b->attn, h);
            hs[nh++] = h;
            if (b->resample.w) {
                h = e3g_nn_conv2d(g, h, b->resample.w, b->resample.b, 2, 1);
                hs[nh++] = h;
            }
        }
    h = res_forward(g, u, &u->mid0, h, emb_act);
    if (c->mid_attention)
        h = attn_forward(g, u, &u->mid_attn, h);
    h = res_forward(g, u, &u->mid1, h, emb_act);
    for (int l = c->nlevels - 1; l >= 0; l--)
        for (int i = 0; i <= nres; i++) {
            const unet_block *b = &u->up[l * (nres + 1) + i];
            h = res_forward(g, u, &b->res, e3g_nn_concat(g, h, hs[--nh]), emb_act);
            if (b->has_attn)
                h = attn_forward(g, u, &b->attn, h);
            if (b->resample.w)
                h = e3g_nn_conv2d(g, e3g_nn_upsample2(g, h), b->resample.w, b->resample.b, 1, 1);
        }
    h = e3g_nn_group_norm_act(g, h, c->groups, u->out_norm.w, u->out_norm.b, GN_EPS, NULL, 1);
    return e3g_nn_conv2d(g, h, u->out_conv.w, u->out_conv.b, 1, 1);
}

/* ------------------------------------------------------------------ decoders */

struct e3g_decoder {
    e3g_decoder_kind kind;
    e3g_decoder_norm norm;
    int groups, hidden;
    lin conv, normp, head0, head1;
    e3g_nn_tensor *rm, *rv;
};

e3g_decoder *e3g_decoder_create(e3g_nn_params *P, const char *prefix, e3g_decoder_kind kind,
                                int in_channels, e3g_decoder_norm norm, int groups, int group,
                                e3g_err *err)
{
    int hidden = kind == E3G_DECODER_GEOMETRY ? 64 : 128;
    if (in_channels < 1 || (norm == E3G_DECODER_GROUPNORM && (groups < 1 || hidden % groups))) {
        e3g_fail(err, "%s: decoder with %d input channels, %d groups: expected >= 1 channel and "
                 "groups dividing %d", prefix, in_channels, groups, hidden);
        return NULL;
    }
    e3g_decoder *d = e3g_calloc(1, sizeof *d);
    d->kind = kind, d->norm = norm, d->groups = groups, d->hidden = hidden;
    builder B = {.P = P, .group = group, .err = err};
    char n[256];
    sub(n, sizeof n, prefix, "conv"), d->conv = mk_layer(&B, n, hidden, in_channels, 3, 0);
    sub(n, sizeof n, prefix, "norm"), d->normp = mk_norm(&B, n, hidden);
    if (kind == E3G_DECODER_GEOMETRY) {
        sub(n, sizeof n, prefix, "opacity"), d->head0 = mk_layer(&B, n, 1, hidden, 1, 0);
        sub(n, sizeof n, prefix, "offset");
        d->head1.w = mk(&B, n, "weight", 3, hidden, 1, 1, E3G_NN_INIT_UNIFORM, 1e-5f);
        d->head1.b = mk(&B, n, "bias", 3, 1, 1, 1, E3G_NN_INIT_ZERO, 0);
    } else {
        sub(n, sizeof n, prefix, "attrs"), d->head0 = mk_layer(&B, n, 9, hidden, 1, 0);
    }
    if (!B.failed && norm == E3G_DECODER_BATCHNORM) {
        char nm[256];
        snprintf(nm, sizeof nm, "%s.norm.running_mean", prefix);
        d->rm = e3g_nn_buffer(P, nm, hidden, 1, 1, 1, 0.0f, err);
        snprintf(nm, sizeof nm, "%s.norm.running_var", prefix);
        d->rv = d->rm ? e3g_nn_buffer(P, nm, hidden, 1, 1, 1, 1.0f, err) : NULL;
        B.failed = !d->rv;
    }
    if (B.failed) {
        free(d);
        return NULL;
    }
    return d;
}

void e3g_decoder_free(e3g_decoder *d) { free(d); }

int e3g_decoder_forward(e3g_nn_graph *g, const e3g_decoder *d, e3g_nn_tensor *x, int training,
                        e3g_nn_tensor *out[2])
{
    e3g_nn_tensor *h = e3g_nn_conv2d(g, x, d->conv.w, d->conv.b, 1, 1);
    if (d->norm == E3G_DECODER_BATCHNORM)
        h = e3g_nn_batch_norm(g, h, d->normp.w, d->normp.b, d->rm, d->rv, training, 0.1f, 1e-5f);
    else
        h = e3g_nn_group_norm(g, h, d->groups, d->normp.w, d->normp.b, GN_EPS);
    h = e3g_nn_silu(g, h);
    out[0] = e3g_nn_sigmoid(g, e3g_nn_conv2d(g, h, d->head0.w, d->head0.b, 1, 0));
    out[1] = d->kind == E3G_DECODER_GEOMETRY ? e3g_nn_conv2d(g, h, d->head1.w, d->head1.b, 1, 0)
                                             : NULL;
    return out[0] && (d->kind != E3G_DECODER_GEOMETRY || out[1]) ? 0 : -1;
}

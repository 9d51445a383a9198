/* avatar_model.c — the avatar model (avatar_model.h): decoding codes into per-Gaussian
 * attributes, posing them for the rasterizer, and the chain rule back from the rasterizer's
 * gradients to the sampled decoder maps. Not here: losses, batching, optimisers (fit.c). */
#include "avatar_model.h"

#include "scales.h"
#include "threads.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define PI_F 3.14159265358979323846f
#define AM_CHUNK 4096

e3g_am *e3g_am_new(const e3g_body *body, const e3g_dense *dense, const e3g_skin_volume *vol,
                   int c, int h, int w, uint64_t seed, e3g_err *err)
{
    if (c < 2 || c % 2 || h < 1 || w < 1) {
        e3g_fail(err, "avatar model: code %dx%dx%d: expected an even channel count >= 2 and a "
                 "positive size", c, h, w);
        return NULL;
    }
    e3g_am *m = e3g_calloc(1, sizeof *m);
    m->c = c, m->h = h, m->w = w, m->n = dense->nf, m->dense = dense;
    m->P = e3g_nn_params_create(seed);
    m->geo = e3g_decoder_create(m->P, "decoder.geometry", E3G_DECODER_GEOMETRY, c / 2,
                                E3G_DECODER_BATCHNORM, 0, E3G_AM_DECODER_GROUP, err);
    m->app = m->geo ? e3g_decoder_create(m->P, "decoder.appearance", E3G_DECODER_APPEARANCE,
                                         c / 2, E3G_DECODER_BATCHNORM, 0, E3G_AM_DECODER_GROUP,
                                         err)
                    : NULL;
    /* NormalizedTanhCode of the reference: mean 0, std 0.5, clip 2, momentum 0.001, eps 1e-5,
     * running variance starting at 0.25. */
    m->nt = (e3g_nn_ntanh){.mean = 0.0f, .std = 0.5f, .clip = 2.0f, .eps = 1e-5f,
                           .momentum = 0.001f};
    m->nt.running = m->app ? e3g_nn_buffer(m->P, "code.running", 2, 1, 1, 1, 0.0f, err) : NULL;
    if (m->nt.running)
        m->nt.running->v[1] = 0.25f;
    m->def = m->nt.running ? e3g_deformer_new(body, dense, vol, NULL, err) : NULL;
    if (!m->def) {
        e3g_am_free(m);
        return NULL;
    }
    m->grid = e3g_malloc((size_t)m->n * 2 * sizeof *m->grid);
    for (int64_t i = 0; i < m->n; i++)
        for (int k = 0; k < 2; k++)
            m->grid[2 * i + k] = (float)(2.0 * dense->anchor_uv[2 * i + k] - 1.0);
    return m;
}

void e3g_am_free(e3g_am *m)
{
    if (!m)
        return;
    e3g_decoder_free(m->geo);
    e3g_decoder_free(m->app);
    e3g_deformer_free(m->def);
    e3g_nn_params_free(m->P);
    free(m->grid);
    free(m);
}

e3g_nn_tensor *e3g_am_decode_code(e3g_nn_graph *g, const e3g_am *m, e3g_nn_tensor *code,
                                  int training)
{
    if (!code)
        return NULL;
    if (code->c != m->c || code->h != m->h || code->w != m->w)
        return e3g_nn_graph_fail(g, "avatar model: code (%d,%d,%d,%d), expected (B,%d,%d,%d)",
                                 code->n, code->c, code->h, code->w, m->c, m->h, m->w);
    e3g_nn_tensor *go[2], *ao[2];
    if (e3g_decoder_forward(g, m->geo, e3g_nn_split(g, code, 0, m->c / 2), training, go) != 0 ||
        e3g_decoder_forward(g, m->app, e3g_nn_split(g, code, m->c / 2, m->c), training, ao) != 0)
        return NULL;
    e3g_nn_tensor *maps = e3g_nn_concat(g, e3g_nn_concat(g, go[0], go[1]), ao[0]);
    e3g_nn_tensor *grid = e3g_nn_tensor_new(g, code->n, 1, (int)m->n, 2);
    if (!maps || !grid)
        return NULL;
    for (int b = 0; b < code->n; b++)
        memcpy(grid->v + (int64_t)b * m->n * 2, m->grid, (size_t)m->n * 2 * sizeof *m->grid);
    return e3g_nn_grid_sample(g, maps, grid);
}

e3g_nn_tensor *e3g_am_decode(e3g_nn_graph *g, const e3g_am *m, e3g_nn_tensor *raw, int training,
                             int update_stats, e3g_nn_tensor **code_out)
{
    if (!raw)
        return NULL;
    if (raw->c != m->c || raw->h != m->h || raw->w != m->w)
        return e3g_nn_graph_fail(g, "avatar model: code (%d,%d,%d,%d), expected (B,%d,%d,%d)",
                                 raw->n, raw->c, raw->h, raw->w, m->c, m->h, m->w);
    e3g_nn_tensor *code = e3g_nn_norm_tanh(g, raw, &m->nt, update_stats);
    if (code_out)
        *code_out = code;
    return e3g_am_decode_code(g, m, code, training);
}

void e3g_am_attrs_alloc(e3g_am_attrs *a, int64_t n)
{
    a->n = n;
    a->xc = e3g_malloc((size_t)n * 3 * sizeof(float));
    a->offset = e3g_malloc((size_t)n * 3 * sizeof(float));
    a->opacity = e3g_malloc((size_t)n * sizeof(float));
    a->rgb = e3g_malloc((size_t)n * 3 * sizeof(float));
    a->rho = e3g_malloc((size_t)n * 3 * sizeof(float));
    a->rot = e3g_malloc((size_t)n * 3 * sizeof(float));
}

void e3g_am_attrs_release(e3g_am_attrs *a)
{
    free(a->xc), free(a->offset), free(a->opacity), free(a->rgb), free(a->rho), free(a->rot);
    memset(a, 0, sizeof *a);
}

void e3g_am_attrs_from_sampled(const e3g_am *m, const e3g_nn_tensor *sampled, int b,
                               e3g_am_attrs *a)
{
    int64_t n = m->n;
    const float *s = sampled->v + (int64_t)b * E3G_AM_CHANNELS * n;
    const double *mu = m->dense->anchor_position;
    for (int64_t i = 0; i < n; i++) {
        a->opacity[i] = s[i];
        for (int k = 0; k < 3; k++) {
            float off = s[(1 + k) * n + i];
            a->offset[3 * i + k] = off;
            a->xc[3 * i + k] = (float)mu[3 * i + k] + off;
            a->rgb[3 * i + k] = s[(4 + k) * n + i] * (1.0f + 2.0f * 0.001f) - 0.001f;
            a->rho[3 * i + k] = 2.0f * (s[(7 + k) * n + i] - 0.5f);
            a->rot[3 * i + k] = PI_F * (s[(10 + k) * n + i] - 0.5f);
        }
    }
}

void e3g_am_posed_alloc(e3g_am_posed *p, int64_t n)
{
    p->g = e3g_gaussians_alloc(n);
    e3g_gaussians_alloc_cov3(p->g);
    free(p->g->scale), p->g->scale = NULL;
    free(p->g->rot), p->g->rot = NULL;
    p->R = e3g_malloc((size_t)n * 9 * sizeof(float));
    p->s = e3g_malloc((size_t)n * 3 * sizeof(float));
    p->base = e3g_malloc((size_t)n * sizeof(float));
}

void e3g_am_posed_release(e3g_am_posed *p)
{
    e3g_gaussians_free(p->g);
    free(p->R), free(p->s), free(p->base);
    memset(p, 0, sizeof *p);
}

int e3g_am_pose(const e3g_am *m, const e3g_am_attrs *a, const e3g_deform_pose *dp,
                e3g_am_posed *out, e3g_err *err)
{
    int64_t n = m->n;
    if (e3g_deform_forward(m->def, dp, a->xc, a->rot, out->g->pos, out->R, err) != 0 ||
        e3g_posed_scales(out->g->pos, n, out->base, err) != 0)
        return e3g_failwrap(err, "avatar model: posing");
    for (int64_t i = 0; i < n; i++) {
        for (int k = 0; k < 3; k++)
            out->s[3 * i + k] = (a->rho[3 * i + k] + 1.0f) * out->base[i];
        out->g->opacity[i] = a->opacity[i];
    }
    memcpy(out->g->rgb, a->rgb, (size_t)n * 3 * sizeof(float));
    e3g_deform_cov(n, out->R, out->s, out->g->cov3);
    return 0;
}

int e3g_am_pose_backward(const e3g_am *m, const e3g_am_attrs *a, const e3g_deform_pose *dp,
                         const e3g_am_posed *p, const float *dpos, const float *dcov,
                         const float *dopacity, const float *drgb, const float *extra_doffset,
                         float *seed_row, e3g_err *err)
{
    int64_t n = m->n;
    float *dR = e3g_malloc((size_t)n * 9 * sizeof(float));
    float *ds = e3g_malloc((size_t)n * 3 * sizeof(float));
    float *dxc = e3g_malloc((size_t)n * 3 * sizeof(float));
    float *dr = e3g_malloc((size_t)n * 3 * sizeof(float));
    e3g_deform_cov_backward(n, p->R, p->s, dcov, dR, ds);
    int rc = e3g_deform_backward(m->def, dp, a->xc, a->rot, dpos, dR, dxc, dr, err);
    if (rc == 0) {
        float *s = seed_row;
        for (int64_t i = 0; i < n; i++) {
            s[i] = dopacity[i];
            for (int k = 0; k < 3; k++) {
                float doff = dxc[3 * i + k] + (extra_doffset ? extra_doffset[3 * i + k] : 0.0f);
                s[(1 + k) * n + i] = doff;
                s[(4 + k) * n + i] = drgb[3 * i + k] * (1.0f + 2.0f * 0.001f);
                s[(7 + k) * n + i] = 2.0f * ds[3 * i + k] * p->base[i];
                s[(10 + k) * n + i] = PI_F * dr[3 * i + k];
            }
        }
    }
    free(dR), free(ds), free(dxc), free(dr);
    return rc == 0 ? 0 : e3g_failwrap(err, "avatar model: backward");
}

void e3g_am_attrs_to_avatar(const e3g_am_attrs *a, e3g_avatar *out)
{
    int64_t n = a->n;
    memcpy(out->position, a->xc, (size_t)n * 3 * sizeof(float));
    memcpy(out->opacity, a->opacity, (size_t)n * sizeof(float));
    memcpy(out->rgb, a->rgb, (size_t)n * 3 * sizeof(float));
    memcpy(out->scale_factor, a->rho, (size_t)n * 3 * sizeof(float));
    memcpy(out->rotation, a->rot, (size_t)n * 3 * sizeof(float));
}

/* texture.c — the texture optimisation of local editing (texture.h): visibility, the texel
 * gradient mask, the loss and its gradient through the renderer, the pose and the decoders
 * (train/nn backward, as train/fit.c), and Adam on the appearance code. */
#include "texture.h"

#include "knn.h"
#include "log.h"
#include "nn_optim.h"
#include "parts.h"
#include "splat.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

static const float WHITE[3] = {1.0f, 1.0f, 1.0f};
static const float BLACK[3] = {0.0f, 0.0f, 0.0f};

/* ------------------------------------------------------------------ visibility */

int64_t e3g_edit_visible(const e3g_gaussians *g, const e3g_camera *cam, double radius,
                         int stride, uint8_t *vis, e3g_err *err)
{
    int64_t n = g->n, np = (int64_t)cam->width * cam->height, count = -1;
    e3g_gaussians v = *g;   /* the posed covariances and centres, opacity 1, colour = centre */
    v.opacity = e3g_malloc((size_t)n * sizeof(float));
    v.rgb = e3g_malloc((size_t)n * 3 * sizeof(float));
    for (int64_t i = 0; i < n; i++)
        v.opacity[i] = 1.0f;
    memcpy(v.rgb, g->pos, (size_t)n * 3 * sizeof(float));
    v.sh_rest = NULL, v.sh_rest_count = 0;
    float *img = e3g_malloc((size_t)np * 3 * sizeof(float)), *alpha = e3g_malloc((size_t)np * sizeof(float));
    double *pts = e3g_malloc((size_t)(np / (stride > 0 ? stride : 1) + 1) * 3 * sizeof(double));
    double *q = e3g_malloc((size_t)n * 3 * sizeof(double)), *d2 = e3g_malloc((size_t)n * sizeof(double));
    int32_t *idx = e3g_malloc((size_t)n * sizeof(int32_t));
    e3g_splat_ws *ws = e3g_splat_ws_new();
    e3g_knn *kn = NULL;
    if (e3g_splat_forward(ws, cam, &v, BLACK, img, alpha, NULL, err) != 0)
        goto done;
    int64_t m = 0;
    for (int64_t p = 0; p < np; p += stride)
        if (alpha[p] > 0.5f) {
            for (int k = 0; k < 3; k++)
                pts[3 * m + k] = (double)img[3 * p + k] / alpha[p];
            m++;
        }
    if (m == 0) {
        e3g_fail(err, "visibility: the camera sees no part of the avatar (no covered pixel)");
        goto done;
    }
    if (!(kn = e3g_knn_new(NULL, pts, m, err)))
        goto done;
    for (int64_t i = 0; i < 3 * n; i++)
        q[i] = g->pos[i];
    if (e3g_knn_query_many(kn, q, n, 1, idx, d2, err) != 0)
        goto done;
    count = 0;
    for (int64_t i = 0; i < n; i++) {
        vis[i] = d2[i] <= radius * radius;
        count += vis[i];
    }
done:
    e3g_knn_free(kn);
    e3g_splat_ws_free(ws);
    free(v.opacity), free(v.rgb), free(img), free(alpha), free(pts), free(q), free(d2), free(idx);
    return count;
}

/* Texels (h x w) whose canonical surface point is within radius of a visible Gaussian's anchor,
 * and in mask when given, into out. Returns the count, or -1. */
static int64_t texel_gradient_mask(const e3g_dense *dense, const e3g_uvmap *um, const uint8_t *vis,
                                   int64_t nvis, const uint8_t *mask, double radius, int h, int w,
                                   uint8_t *out, e3g_err *err)
{
    double *anchors = e3g_malloc((size_t)nvis * 3 * sizeof(double));
    int64_t hw = (int64_t)h * w, m = 0;
    for (int64_t i = 0; i < dense->nf; i++)
        if (vis[i])
            memcpy(anchors + 3 * m++, dense->anchor_position + 3 * i, 3 * sizeof(double));
    double *q = e3g_malloc((size_t)hw * 3 * sizeof(double));
    double *d2 = e3g_malloc((size_t)hw * sizeof(double));
    int32_t *idx = e3g_malloc((size_t)hw * sizeof(int32_t));
    for (int j = 0; j < h; j++)
        for (int i = 0; i < w; i++)
            e3g_edit_texel_point(um, h, w, j, i, q + 3 * ((int64_t)j * w + i));
    e3g_knn *kn = e3g_knn_new(NULL, anchors, m, err);
    int64_t count = -1;
    if (kn && e3g_knn_query_many(kn, q, hw, 1, idx, d2, err) == 0) {
        count = 0;
        for (int64_t k = 0; k < hw; k++) {
            out[k] = d2[k] <= radius * radius && (!mask || mask[k]);
            count += out[k];
        }
    }
    e3g_knn_free(kn);
    free(anchors), free(q), free(d2), free(idx);
    return count;
}

/* ------------------------------------------------------------------ the loss terms */

double e3g_edit_tv(const float *x, int c, int h, int w, double weight, float *grad)
{
    double sum = 0;
    int64_t hw = (int64_t)h * w, numel = (int64_t)c * hw;
    for (int ch = 0; ch < c; ch++)
        for (int j = 0; j < h; j++)
            for (int i = 0; i < w; i++) {
                int64_t k = ch * hw + (int64_t)j * w + i;
                double dh = j + 1 < h ? (double)x[k + w] - x[k] : 0.0;
                double dw = i + 1 < w ? (double)x[k + 1] - x[k] : 0.0;
                double s = dh * dh + dw * dw;
                if (s == 0.0)
                    continue;   /* value 0, and the gradient of s^0.75 vanishes there */
                sum += pow(s, 0.75);
                if (!grad)
                    continue;
                double f = weight / (double)numel * 0.75 * pow(s, -0.25) * 2.0;
                if (j + 1 < h)
                    grad[k + w] += (float)(f * dh);
                if (i + 1 < w)
                    grad[k + 1] += (float)(f * dw);
                grad[k] -= (float)(f * (dh + dw));
            }
    return sum / (double)numel;
}

/* mean(x^2) over n values; weight x its gradient added into grad. */
static double reg_term(const float *x, int64_t n, double weight, float *grad)
{
    double sum = 0;
    for (int64_t k = 0; k < n; k++) {
        sum += (double)x[k] * x[k];
        grad[k] += (float)(weight * 2.0 * x[k] / (double)n);
    }
    return sum / (double)n;
}

/* The image term on img vs target (H x W x 3): D-SSIM or LPIPS; weight x its gradient added into
 * dimg. NaN on error. */
static double image_term(e3g_nn_graph *g, const e3g_edit_texture_config *c, const float *img,
                         const float *target, int W, int H, float *dimg, e3g_err *err)
{
    int vgg = c->vgg != NULL;
    double weight = vgg ? c->perceptual_weight : c->dssim_weight;
    if (weight == 0)
        return 0.0;
    int cw = vgg ? W - W % 16 : W, chh = vgg ? H - H % 16 : H;
    if (cw < 16 || chh < 16) {
        if (vgg)
            return e3g_fail(err, "perceptual loss: the view is %d x %d, expected at least 16 x 16",
                            W, H), NAN;
    }
    int x0 = (W - cw) / 2, y0 = (H - chh) / 2;
    float scale = vgg ? 255.0f : 1.0f;
    e3g_nn_graph_reset(g);
    e3g_nn_tensor *a = e3g_nn_tensor_new(g, 1, 3, chh, cw), *b = e3g_nn_tensor_new(g, 1, 3, chh, cw);
    if (!a || !b)
        return e3g_fail(err, "image loss: %s", e3g_nn_graph_error(g)), NAN;
    a->needs_grad = 1;
    for (int k = 0; k < 3; k++)
        for (int y = 0; y < chh; y++)
            for (int x = 0; x < cw; x++) {
                int64_t p = ((int64_t)(y + y0) * W + x + x0) * 3 + k;
                float v = img[p];
                if (vgg)
                    v = v < 0 ? 0 : v > 1 ? 1 : v;
                a->v[((int64_t)k * chh + y) * cw + x] = v * scale;
                b->v[((int64_t)k * chh + y) * cw + x] = target[p] * scale;
            }
    e3g_nn_tensor *l = vgg ? e3g_nn_affine(g, e3g_vgg_distance(g, c->vgg, a, b), (float)weight, 0.0f)
                           : e3g_nn_affine(g, e3g_nn_ssim(g, a, b), (float)(-0.5 * weight),
                                           (float)(0.5 * weight));
    if (!l || e3g_nn_backward(g, l, err) != 0)
        return e3g_fail(err, "image loss: %s", e3g_nn_graph_error(g)), NAN;
    for (int k = 0; k < 3; k++)
        for (int y = 0; y < chh; y++)
            for (int x = 0; x < cw; x++) {
                int64_t p = ((int64_t)(y + y0) * W + x + x0) * 3 + k;
                float gr = a->g[((int64_t)k * chh + y) * cw + x] * scale;
                if (vgg && (img[p] < 0 || img[p] > 1))
                    gr = 0; /* the clamp */
                dimg[p] += gr;
            }
    return l->v[0];
}

/* ------------------------------------------------------------------ the optimisation */

typedef struct topt {
    e3g_edit_decoder *dec;
    const e3g_deform_pose *dp;
    const e3g_camera *cam;
    const float *target;
    const uint8_t *vis;
    const e3g_edit_texture_config *c;
    e3g_nn_graph *g, *g2;
    e3g_splat_ws *ws;
    e3g_am_attrs attrs;
    e3g_am_posed posed;
    e3g_splat_grads sg;
    float *img, *dimg, *seed;
} topt;

/* The loss of code (c x h x w) and, when grad is non-NULL, its gradient with respect to the
 * appearance half (grad: (c/2) x h x w, overwritten). mse: the unweighted pixel MSE. */
static double loss_at(topt *t, const float *code, float *grad, double *mse, e3g_err *err)
{
    const e3g_am *am = t->dec->am;
    const e3g_edit_texture_config *c = t->c;
    int64_t n = am->n, half = (int64_t)(am->c / 2) * am->h * am->w;
    int W = t->cam->width, H = t->cam->height;
    int64_t np3 = (int64_t)W * H * 3;
    e3g_nn_graph_reset(t->g);
    e3g_nn_graph_set_record(t->g, grad != NULL);
    e3g_nn_tensor *x = e3g_nn_tensor_new(t->g, 1, am->c, am->h, am->w);
    if (x) {
        memcpy(x->v, code, (size_t)(2 * half) * sizeof(float));
        x->needs_grad = grad != NULL;
    }
    e3g_nn_tensor *sampled = e3g_am_decode_code(t->g, am, x, 0);
    if (!sampled)
        return e3g_fail(err, "decode: %s", e3g_nn_graph_error(t->g)), NAN;
    e3g_am_attrs_from_sampled(am, sampled, 0, &t->attrs);
    if (e3g_am_pose(am, &t->attrs, t->dp, &t->posed, err) != 0)
        return NAN;
    for (int64_t i = 0; i < n; i++)
        if (!t->vis[i])
            t->posed.g->opacity[i] = 0.0f;   /* only the visible Gaussians are drawn */
    if (e3g_splat_forward(t->ws, t->cam, t->posed.g, WHITE, t->img, NULL, NULL, err) != 0)
        return NAN;
    double se = 0;
    for (int64_t p = 0; p < np3; p++) {
        double d = (double)t->img[p] - t->target[p];
        se += d * d;
        t->dimg[p] = (float)(2.0 * c->pixel_weight * d / (double)np3);
    }
    *mse = se / (double)np3;
    double im = image_term(t->g2, c, t->img, t->target, W, H, t->dimg, err);
    if (isnan(im))
        return NAN;
    const float *tex = code + half;
    float *gtex = grad ? grad : e3g_calloc((size_t)half, sizeof(float));
    if (grad)
        memset(grad, 0, (size_t)half * sizeof(float));
    double tv = e3g_edit_tv(tex, am->c / 2, am->h, am->w, c->tv_weight, grad);
    double reg = reg_term(tex, half, c->reg_weight, gtex);
    if (!grad)
        free(gtex);
    double loss = c->pixel_weight * *mse + im + c->tv_weight * tv + c->reg_weight * reg;
    if (!grad)
        return loss;
    if (e3g_splat_backward(t->ws, t->cam, t->posed.g, WHITE, t->dimg, NULL, &t->sg, err) != 0)
        return NAN;
    for (int64_t i = 0; i < n; i++)
        if (!t->vis[i])   /* drawn at opacity 0: no gradient reaches them in the reference */
            t->sg.opacity[i] = 0.0f;
    if (e3g_am_pose_backward(am, &t->attrs, t->dp, &t->posed, t->sg.pos, t->sg.cov3,
                             t->sg.opacity, t->sg.rgb, NULL, t->seed, err) != 0 ||
        e3g_nn_backward_seed(t->g, sampled, t->seed, err) != 0)
        return NAN;
    for (int64_t k = 0; k < half; k++)
        grad[k] += x->g[half + k];
    return loss;
}

int e3g_edit_texture_optimise(e3g_edit_decoder *dec, const e3g_dense *dense,
                              const e3g_uvmap *um, const e3g_deform_pose *dp,
                              const e3g_camera *cam, const float *target, const uint8_t *mask,
                              const e3g_edit_texture_config *c, e3g_avatar *a,
                              e3g_edit_texture_result *res, e3g_err *err)
{
    const e3g_am *am = dec->am;
    int64_t n = am->n, hw = (int64_t)am->h * am->w, half = (int64_t)(am->c / 2) * hw;
    int64_t np = (int64_t)cam->width * cam->height;
    memset(res, 0, sizeof *res);
    topt t = {.dec = dec, .dp = dp, .cam = cam, .target = target, .c = c};
    t.g = e3g_nn_graph_create(0), t.g2 = e3g_nn_graph_create(0);
    t.ws = e3g_splat_ws_new();
    e3g_am_attrs_alloc(&t.attrs, n);
    e3g_am_posed_alloc(&t.posed, n);
    t.sg = (e3g_splat_grads){
        .pos = e3g_malloc((size_t)n * 3 * sizeof(float)),
        .opacity = e3g_malloc((size_t)n * sizeof(float)),
        .rgb = e3g_malloc((size_t)n * 3 * sizeof(float)),
        .cov3 = e3g_malloc((size_t)n * 6 * sizeof(float)),
    };
    t.img = e3g_malloc((size_t)np * 3 * sizeof(float));
    t.dimg = e3g_malloc((size_t)np * 3 * sizeof(float));
    t.seed = e3g_malloc((size_t)E3G_AM_CHANNELS * n * sizeof(float));
    uint8_t *vis = e3g_malloc((size_t)n), *gmask = e3g_malloc((size_t)hw);
    t.vis = vis;
    float *code = e3g_malloc((size_t)(2 * half) * sizeof(float));
    float *old = e3g_malloc((size_t)(2 * half) * sizeof(float));
    float *grad = e3g_malloc((size_t)half * sizeof(float));
    float *m = e3g_calloc((size_t)half, sizeof(float)), *v = e3g_calloc((size_t)half, sizeof(float));
    memcpy(code, a->code, (size_t)(2 * half) * sizeof(float));
    memcpy(old, a->code, (size_t)(2 * half) * sizeof(float));
    int rc = -1;
    /* visibility of the avatar as dec decodes it, in pose dp, from cam */
    if (e3g_render_eval_decode(dec->r, code, err) != 0 ||
        e3g_am_pose(am, &dec->r->attrs, dp, &t.posed, err) != 0)
        goto done;
    if ((res->visible = e3g_edit_visible(t.posed.g, cam, c->radius, c->stride, vis, err)) < 0)
        goto done;
    if (res->visible == 0) {
        e3g_fail(err, "visibility: no Gaussian within %g of the surface the camera sees",
                 c->radius);
        goto done;
    }
    res->texels = texel_gradient_mask(dense, um, vis, res->visible, mask, c->radius, am->h,
                                      am->w, gmask, err);
    if (res->texels < 0)
        goto done;
    if (res->texels == 0) {
        e3g_fail(err, "no code texel is both seen by the camera and inside the mask: nothing "
                 "to optimise");
        goto done;
    }
    float clip = am->nt.clip;
    for (int it = 0; it < c->iterations; it++) {
        double mse, loss = loss_at(&t, code, grad, &mse, err);
        if (isnan(loss))
            goto fail_it;
        if (it == 0)
            res->loss_first = loss, res->mse_first = mse;
        for (int ch = 0; ch < am->c / 2; ch++)
            for (int64_t k = 0; k < hw; k++)
                if (!gmask[k])
                    grad[ch * hw + k] = 0.0f;
        float *tex = code + half;
        e3g_nn_adam_update(tex, grad, m, v, half, it, (float)c->lr, 0.9f, 0.999f, 1e-8f);
        for (int64_t k = 0; k < half; k++)
            tex[k] = tex[k] < -clip ? -clip : tex[k] > clip ? clip : tex[k];
        if (it % 10 == 0)
            e3g_debug("texture step %d: loss %.6f (pixel MSE %.6f)", it, loss, mse);
        continue;
    fail_it:
        e3g_failwrap(err, "texture optimisation, step %d", it);
        goto done;
    }
    res->loss_last = loss_at(&t, code, NULL, &res->mse_last, err);
    if (isnan(res->loss_last))
        goto done;
    if (c->iterations == 0)
        res->loss_first = res->loss_last, res->mse_first = res->mse_last;
    memcpy(a->code + half, code + half, (size_t)half * sizeof(float));
    rc = e3g_edit_redecode(dec, dense, old, a, &res->st, err);
done:
    e3g_nn_graph_free(t.g), e3g_nn_graph_free(t.g2);
    e3g_splat_ws_free(t.ws);
    e3g_am_attrs_release(&t.attrs);
    e3g_am_posed_release(&t.posed);
    free(t.sg.pos), free(t.sg.opacity), free(t.sg.rgb), free(t.sg.cov3);
    free(t.img), free(t.dimg), free(t.seed), free(vis), free(gmask);
    free(code), free(old), free(grad), free(m), free(v);
    return rc;
}

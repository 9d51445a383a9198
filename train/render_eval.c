/* render_eval.c — decode, pose and draw an avatar for evaluation, and PSNR / SSIM of the
 * renders (render_eval.h). No training, no gradients. */
#include "render_eval.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

static const float WHITE[3] = {1.0f, 1.0f, 1.0f};

e3g_render_eval *e3g_render_eval_new(const e3g_am *am)
{
    e3g_render_eval *r = e3g_calloc(1, sizeof *r);
    r->am = am;
    r->g = e3g_nn_graph_create(0);
    r->ws = e3g_splat_ws_new();
    e3g_am_attrs_alloc(&r->attrs, am->n);
    e3g_am_posed_alloc(&r->posed, am->n);
    return r;
}

void e3g_render_eval_free(e3g_render_eval *r)
{
    if (!r)
        return;
    e3g_nn_graph_free(r->g);
    e3g_splat_ws_free(r->ws);
    e3g_am_attrs_release(&r->attrs);
    e3g_am_posed_release(&r->posed);
    free(r);
}

int e3g_render_eval_decode(e3g_render_eval *r, const float *code, e3g_err *err)
{
    const e3g_am *m = r->am;
    e3g_nn_graph_reset(r->g);
    e3g_nn_graph_set_record(r->g, 0);
    e3g_nn_tensor *x = e3g_nn_tensor_new(r->g, 1, m->c, m->h, m->w);
    if (x)
        memcpy(x->v, code, (size_t)m->c * m->h * m->w * sizeof(float));
    e3g_nn_tensor *sampled = e3g_am_decode_code(r->g, m, x, 0);
    e3g_nn_graph_set_record(r->g, 1);
    if (!sampled)
        return e3g_fail(err, "decode: %s", e3g_nn_graph_error(r->g));
    e3g_am_attrs_from_sampled(m, sampled, 0, &r->attrs);
    return 0;
}

void e3g_render_eval_set_attrs(e3g_render_eval *r, const e3g_am_attrs *a)
{
    size_t n3 = (size_t)r->am->n * 3 * sizeof(float);
    memcpy(r->attrs.xc, a->xc, n3);
    memcpy(r->attrs.offset, a->offset, n3);
    memcpy(r->attrs.opacity, a->opacity, (size_t)r->am->n * sizeof(float));
    memcpy(r->attrs.rgb, a->rgb, n3);
    memcpy(r->attrs.rho, a->rho, n3);
    memcpy(r->attrs.rot, a->rot, n3);
}

int e3g_render_eval_pose(e3g_render_eval *r, const e3g_deform_pose *dp, e3g_err *err)
{
    return e3g_am_pose(r->am, &r->attrs, dp, &r->posed, err);
}

int e3g_render_eval_view(e3g_render_eval *r, const e3g_camera *cam, float *rgb, float *alpha,
                         e3g_err *err)
{
    if (e3g_splat_forward(r->ws, cam, r->posed.g, WHITE, rgb, alpha, NULL, err) != 0)
        return -1;
    int64_t n = (int64_t)cam->width * cam->height * 3;
    for (int64_t i = 0; i < n; i++)
        rgb[i] = rgb[i] < 0 ? 0 : rgb[i] > 1 ? 1 : rgb[i];
    return 0;
}

double e3g_image_psnr(const float *a, const float *b, int64_t n)
{
    double se = 0;
    for (int64_t i = 0; i < n; i++)
        se += ((double)a[i] - b[i]) * ((double)a[i] - b[i]);
    double mse = se / (double)n;
    return mse > 0 ? 10.0 * log10(1.0 / mse) : 100.0;
}

double e3g_render_eval_ssim(e3g_render_eval *r, const float *a, const float *b, int w, int h)
{
    int64_t np = (int64_t)w * h;
    e3g_nn_graph_reset(r->g);
    e3g_nn_graph_set_record(r->g, 0);
    e3g_nn_tensor *ta = e3g_nn_tensor_new(r->g, 1, 3, h, w), *tb = e3g_nn_tensor_new(r->g, 1, 3, h, w);
    e3g_nn_tensor *s = NULL;
    if (ta && tb) {
        for (int k = 0; k < 3; k++)
            for (int64_t p = 0; p < np; p++) {
                ta->v[k * np + p] = a[p * 3 + k];
                tb->v[k * np + p] = b[p * 3 + k];
            }
        s = e3g_nn_ssim(r->g, ta, tb);
    }
    e3g_nn_graph_set_record(r->g, 1);
    return s ? s->v[0] : NAN;
}

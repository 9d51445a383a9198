/* edit.c — the decoders of a training run, local re-decoding, code transfer and direct attribute
 * edits (edit.h). Not here: masks (parts.c), the texture optimisation (texture.c), options and
 * files (edit_main.c). */
#include "edit.h"

#include "fsutil.h"
#include "log.h"
#include "nn_optim.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ------------------------------------------------------------------ decoders */

/* The EMA file's template hash must be the caller's anchors'. */
static int check_template(const e3g_npz *z, const char *path, e3g_hash128 want, e3g_err *err)
{
    int64_t sixteen = 16;
    int32_t *th = NULL;
    if (e3g_npz_get_i32(z, "model.template_hash", 1, &sixteen, &th, err) != 0)
        return -1;
    e3g_hash128 got;
    int bad = e3g_hash_from_i32(th, &got) != 0;
    free(th);
    if (bad)
        return e3g_fail(err, "%s: key 'model.template_hash': expected 16 byte values (0..255)",
                        path);
    if (!e3g_hash_eq(got, want))
        return e3g_fail(err, "%s: key 'model.template_hash': the model was trained over other "
                        "anchors than the ones given (pass the bake/anchors.npz of its run)",
                        path);
    return 0;
}

static int load_one(e3g_edit_decoder *d, const char *name, const char *path,
                    const e3g_body *body, const e3g_dense *dense, const e3g_skin_volume *vol,
                    const e3g_hash128 *template_hash, int c, int h, int w, e3g_err *err)
{
    e3g_npz *z = NULL;
    d->name = name;
    snprintf(d->path, sizeof d->path, "%s", path);
    if (e3g_npz_load(path, &z, err) != 0)
        return -1;
    int rc = -1;
    if (template_hash && check_template(z, path, *template_hash, err) != 0)
        goto done;
    /* the seed only initialises parameters that the file then replaces */
    if (!(d->am = e3g_am_new(body, dense, vol, c, h, w, 0, err)))
        goto done;
    if (e3g_nn_checkpoint_from_npz(z, d->am->P, NULL, NULL, err) != 0) {
        e3g_failwrap(err, "%s (decoders for %d x %d x %d codes, the avatars' shape)", path, c, h,
                     w);
        goto done;
    }
    d->r = e3g_render_eval_new(d->am);
    rc = 0;
done:
    e3g_npz_free(z);
    return rc;
}

int e3g_edit_decoders_load(const char *train_dir, const e3g_body *body, const e3g_dense *dense,
                           const e3g_skin_volume *vol, e3g_hash128 template_hash, int c, int h,
                           int w, e3g_edit_decoders *out, e3g_err *err)
{
    memset(out, 0, sizeof *out);
    char path[4200];
    snprintf(path, sizeof path, "%s/model.npz", train_dir);
    if (!e3g_file_exists(path))
        return e3g_fail(err, "%s: not found (the train stage writes it next to its checkpoint: "
                        "give the --train folder of a finished run)", path);
    if (load_one(&out->d[0], "ema", path, body, dense, vol, &template_hash, c, h, w, err) != 0) {
        e3g_edit_decoders_release(out);
        return -1;
    }
    out->n = 1;
    snprintf(path, sizeof path, "%s/checkpoint.npz", train_dir);
    if (e3g_file_exists(path)) {
        if (load_one(&out->d[1], "trained", path, body, dense, vol, NULL, c, h, w, err) != 0) {
            e3g_edit_decoders_release(out);
            return -1;
        }
        out->n = 2;
    }
    return 0;
}

void e3g_edit_decoders_release(e3g_edit_decoders *D)
{
    for (int k = 0; k < 2; k++) {
        e3g_render_eval_free(D->d[k].r);
        e3g_am_free(D->d[k].am);
    }
    memset(D, 0, sizeof *D);
}

static double maxdiff(const float *a, const float *b, int64_t n, double m)
{
    for (int64_t i = 0; i < n; i++) {
        double d = fabs((double)a[i] - b[i]);
        m = d > m ? d : m;
    }
    return m;
}

double e3g_edit_decoder_mismatch(e3g_edit_decoder *dec, const e3g_avatar *a, e3g_err *err)
{
    if (e3g_render_eval_decode(dec->r, a->code, err) != 0)
        return NAN;
    const e3g_am_attrs *t = &dec->r->attrs;
    int64_t n = a->n;
    double f[5] = {maxdiff(t->xc, a->position, 3 * n, 0), maxdiff(t->opacity, a->opacity, n, 0),
                   maxdiff(t->rgb, a->rgb, 3 * n, 0), maxdiff(t->rho, a->scale_factor, 3 * n, 0),
                   maxdiff(t->rot, a->rotation, 3 * n, 0)};
    e3g_debug("%s decoder: max differences position %.3g, opacity %.3g, rgb %.3g, scale factor "
              "%.3g, rotation %.3g", dec->name, f[0], f[1], f[2], f[3], f[4]);
    double m = 0;
    for (int k = 0; k < 5; k++)
        m = f[k] > m ? f[k] : m;
    return m;
}

int e3g_edit_decoder_pick(e3g_edit_decoders *D, const char *kind, const e3g_avatar *a,
                          const char *what, e3g_edit_decoder **out, double *mismatch,
                          e3g_err *err)
{
    int only = strcmp(kind, "ema") == 0 ? 0 : strcmp(kind, "trained") == 0 ? 1 : -1;
    if (only < 0 && strcmp(kind, "auto") != 0)
        return e3g_fail(err, "decoder '%s': expected auto, ema or trained", kind);
    if (only == 1 && D->n < 2)
        return e3g_fail(err, "decoder 'trained': no checkpoint.npz beside %s", D->d[0].path);
    int best = -1;
    double bm = INFINITY;
    for (int k = 0; k < D->n; k++) {
        if (only >= 0 && k != only)
            continue;
        double m = e3g_edit_decoder_mismatch(&D->d[k], a, err);
        if (isnan(m))
            return e3g_failwrap(err, "%s", what);
        e3g_debug("%s decoder (%s): %s reproduced within %.3g", D->d[k].name, D->d[k].path,
                  what, m);
        if (m < bm)
            bm = m, best = k;
    }
    *out = &D->d[best];
    *mismatch = bm;
    return 0;
}

/* ------------------------------------------------------------------ re-decoding */

/* Texels of the h x w plane whose channels [c0, c1) differ between a and b, dilated by one
 * texel (the decoders' 3 x 3 receptive field), into dirty; returns the changed count. */
static int64_t dirty_texels(const float *a, const float *b, int c0, int c1, int h, int w,
                            uint8_t *dirty)
{
    int64_t hw = (int64_t)h * w, n = 0;
    uint8_t *ch = e3g_calloc((size_t)hw, 1);
    for (int c = c0; c < c1; c++)
        for (int64_t k = 0; k < hw; k++)
            ch[k] |= a[c * hw + k] != b[c * hw + k];
    memset(dirty, 0, (size_t)hw);
    for (int j = 0; j < h; j++)
        for (int i = 0; i < w; i++) {
            if (!ch[(int64_t)j * w + i])
                continue;
            n++;
            for (int y = j - 1; y <= j + 1; y++)
                for (int x = i - 1; x <= i + 1; x++)
                    if (y >= 0 && y < h && x >= 0 && x < w)
                        dirty[(int64_t)y * w + x] = 1;
        }
    free(ch);
    return n;
}

/* The two taps along one axis of grid_sample (align_corners=False, border padding) at u. */
static void taps(double u, int n, int *t0, int *t1)
{
    double x = u * n - 0.5;
    x = x < 0 ? 0 : x > n - 1 ? n - 1 : x;
    *t0 = (int)floor(x);
    *t1 = *t0 + 1 < n ? *t0 + 1 : n - 1;
}

/* Whether Gaussian t reads a dirty texel. */
static int reads_dirty(const e3g_dense *d, int64_t t, const uint8_t *dirty, int h, int w)
{
    int x0, x1, y0, y1;
    taps(d->anchor_uv[2 * t], w, &x0, &x1);
    taps(d->anchor_uv[2 * t + 1], h, &y0, &y1);
    return dirty[(int64_t)y0 * w + x0] || dirty[(int64_t)y0 * w + x1] ||
           dirty[(int64_t)y1 * w + x0] || dirty[(int64_t)y1 * w + x1];
}

int e3g_edit_redecode(e3g_edit_decoder *dec, const e3g_dense *dense, const float *old_code,
                      e3g_avatar *a, e3g_edit_stats *st, e3g_err *err)
{
    int C = a->c, h = a->h, w = a->w;
    int64_t hw = (int64_t)h * w;
    uint8_t *dg = e3g_malloc((size_t)hw), *da = e3g_malloc((size_t)hw);
    memset(st, 0, sizeof *st);
    st->texels_geo = dirty_texels(a->code, old_code, 0, C / 2, h, w, dg);
    st->texels_app = dirty_texels(a->code, old_code, C / 2, C, h, w, da);
    int rc = 0;
    if (st->texels_geo + st->texels_app > 0) {
        rc = e3g_render_eval_decode(dec->r, a->code, err);
        const e3g_am_attrs *t = &dec->r->attrs;
        for (int64_t i = 0; rc == 0 && i < a->n; i++) {
            if (st->texels_geo && reads_dirty(dense, i, dg, h, w)) {
                a->opacity[i] = t->opacity[i];
                memcpy(a->position + 3 * i, t->xc + 3 * i, 3 * sizeof(float));
                st->gaussians_geo++;
            }
            if (st->texels_app && reads_dirty(dense, i, da, h, w)) {
                memcpy(a->rgb + 3 * i, t->rgb + 3 * i, 3 * sizeof(float));
                memcpy(a->scale_factor + 3 * i, t->rho + 3 * i, 3 * sizeof(float));
                memcpy(a->rotation + 3 * i, t->rot + 3 * i, 3 * sizeof(float));
                st->gaussians_app++;
            }
        }
    }
    free(dg), free(da);
    return rc;
}

/* ------------------------------------------------------------------ transfer */

int e3g_edit_what_find(const char *s, const char *what, e3g_err *err)
{
    if (strcmp(s, "geometry") == 0)
        return E3G_EDIT_GEOMETRY;
    if (strcmp(s, "appearance") == 0)
        return E3G_EDIT_APPEARANCE;
    if (strcmp(s, "both") == 0)
        return E3G_EDIT_BOTH;
    e3g_fail(err, "%s: '%s': expected geometry, appearance or both", what, s);
    return -1;
}

int e3g_edit_check_shapes(const e3g_avatar *from, const char *from_path, const e3g_avatar *to,
                          const char *to_path, e3g_err *err)
{
    if (from->c != to->c || from->h != to->h || from->w != to->w)
        return e3g_fail(err, "%s: array 'code' is %d x %d x %d, but %s's is %d x %d x %d: "
                        "expected avatars of one training run", from_path, from->c, from->h,
                        from->w, to_path, to->c, to->h, to->w);
    return 0;
}

int64_t e3g_edit_copy_code(const e3g_avatar *from, const char *from_path, e3g_avatar *to,
                           const char *to_path, const uint8_t *mask, int what, e3g_err *err)
{
    if (e3g_edit_check_shapes(from, from_path, to, to_path, err) != 0)
        return -1;
    int64_t hw = (int64_t)to->h * to->w, n = 0;
    int c0 = what & E3G_EDIT_GEOMETRY ? 0 : to->c / 2;
    int c1 = what & E3G_EDIT_APPEARANCE ? to->c : to->c / 2;
    for (int64_t k = 0; k < hw; k++) {
        if (!mask[k])
            continue;
        n++;
        for (int c = c0; c < c1; c++)
            to->code[c * hw + k] = from->code[c * hw + k];
    }
    return n;
}

/* ------------------------------------------------------------------ direct attribute edits */

void e3g_edit_attr_ops_default(e3g_edit_attr_ops *o)
{
    memset(o, 0, sizeof *o);
    o->offset_scale = 1.0, o->size = 1.0, o->opacity = 1.0, o->mix = 1.0;
}

static float clampf(double x, double lo, double hi, int64_t *clamped)
{
    if (x < lo || x > hi)
        (*clamped)++;
    return (float)(x < lo ? lo : x > hi ? hi : x);
}

int64_t e3g_edit_apply_attrs(const e3g_dense *dense, const uint8_t *sel,
                             const e3g_edit_attr_ops *o, e3g_avatar *a, int64_t *clamped)
{
    int64_t n = 0, cl = 0;
    for (int64_t i = 0; i < a->n; i++) {
        if (!sel[i])
            continue;
        n++;
        for (int k = 0; k < 3; k++) {
            if (o->offset_scale != 1.0) {
                double mu = dense->anchor_position[3 * i + k];
                a->position[3 * i + k] = (float)(mu + o->offset_scale * (a->position[3 * i + k] - mu));
            }
            if (o->size != 1.0)
                a->scale_factor[3 * i + k] =
                    clampf((a->scale_factor[3 * i + k] + 1.0) * o->size - 1.0, -1, 1, &cl);
            if (o->set_color)
                a->rgb[3 * i + k] = clampf((1.0 - o->mix) * a->rgb[3 * i + k] + o->mix * o->color[k],
                                           -0.001, 1.001, &cl);
        }
        if (o->opacity != 1.0)
            a->opacity[i] = clampf(a->opacity[i] * o->opacity, 0, 1, &cl);
    }
    if (clamped)
        *clamped = cl;
    return n;
}

/* sample.c — drawing avatars from the prior and measuring them (sample.h): DDIM per sample, the
 * decoded avatars, the contact sheet, nearest training / held-out subjects, the spread and the
 * silhouettes, and the outputs of e3g-sample. Not here: option parsing (sample_main.c), the
 * sampler's arithmetic (diffusion.c), rendering (render_eval.c). */
#include "sample.h"

#include "avatar.h"
#include "e3g_math.h"
#include "fid.h"
#include "fsutil.h"
#include "inception.h"
#include "image.h"
#include "json_util.h"
#include "log.h"
#include "meshrender.h"

#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ------------------------------------------------------------------ config */

/* Up to 10 finite numbers separated by spaces or commas. */
static int parse_betas(const char *s, double *out, int *n, e3g_err *err)
{
    const char *all = s;
    *n = 0;
    for (;;) {
        while (*s == ' ' || *s == '\t' || *s == ',')
            s++;
        if (!*s)
            return 0;
        char *end;
        double v = strtod(s, &end);
        if (end == s || !isfinite(v) || *n == 10)
            return e3g_fail(err, "[sample] betas = '%s': expected up to 10 numbers separated by "
                            "spaces", all);
        out[(*n)++] = v;
        s = end;
    }
}

int e3g_sample_config_from(const e3g_config *cfg, e3g_sample_config *c, e3g_err *err)
{
    memset(c, 0, sizeof *c);
    c->count = (int)e3g_config_int(cfg, "sample", "count");
    c->steps = (int)e3g_config_int(cfg, "sample", "steps");
    c->seed = (uint64_t)e3g_config_int(cfg, "sample", "seed");
    c->pipeline_seed = (uint64_t)e3g_config_int(cfg, "pipeline", "seed");
    c->measure_views = (int)e3g_config_int(cfg, "sample", "measure_views");
    c->sheet_views = (int)e3g_config_int(cfg, "sample", "sheet_views");
    c->max_subjects = (int)e3g_config_int(cfg, "train", "max_subjects");
    snprintf(c->pose, sizeof c->pose, "%s", e3g_config_str(cfg, "sample", "pose"));
    if (parse_betas(e3g_config_str(cfg, "sample", "betas"), c->betas, &c->nbetas, err) != 0)
        return -1;
    snprintf(c->inception, sizeof c->inception, "%s", e3g_config_str(cfg, "sample", "inception"));
    return 0;
}

uint64_t e3g_sample_seed(const e3g_sample_config *c, int k)
{
    uint64_t s = c->pipeline_seed * 0x9E3779B97F4A7C15ull ^ 0x73616d70; /* "samp" */
    e3g_splitmix64(&s);
    s ^= c->seed * 0xBF58476D1CE4E5B9ull;
    e3g_splitmix64(&s);
    s ^= (uint64_t)k;
    return e3g_splitmix64(&s);
}

/* ------------------------------------------------------------------ sampling */

/* A model without a prior cannot be sampled. */
static int check_prior(const e3g_model *m, e3g_err *err)
{
    if (!m->unet)
        return e3g_fail(err, "the model has no diffusion UNet (the run trained no prior: [train] "
                        "prior = false): nothing to sample from");
    return 0;
}

int e3g_sample_code(const e3g_model *m, int steps, uint64_t seed, float *code, e3g_err *err)
{
    if (check_prior(m, err) != 0)
        return -1;
    const e3g_unet_config *u = e3g_unet_get_config(m->unet);
    if (u->in_channels != m->am->c || u->image_size != m->am->h || m->am->h != m->am->w)
        return e3g_fail(err, "the UNet models %d x %d^2 codes, the decoders read %d x %d x %d",
                        u->in_channels, u->image_size, m->am->c, m->am->h, m->am->w);
    e3g_diffusion_unet_ctx ctx = {e3g_nn_graph_create(0), m->unet, 1};
    int64_t numel = (int64_t)m->am->c * m->am->h * m->am->w;
    int rc = e3g_diffusion_ddim(&m->sched, steps, 1, numel, seed, e3g_diffusion_unet_vpred, &ctx,
                                code, err);
    e3g_nn_graph_free(ctx.g);
    if (rc == 0 && m->code_mean) /* [train] prior_center: back to the codes, in the tanh range */
        for (int64_t j = 0; j < numel; j++) {
            float v = code[j] + m->code_mean[j], k = m->am->nt.clip;
            code[j] = v < -k ? -k : v > k ? k : v;
        }
    return rc;
}

/* ------------------------------------------------------------------ views and silhouettes */

void e3g_sample_pick_views(const e3g_camera *cams, int ncams, int n, int *out)
{
    double mid[3] = {0, 0, 0};
    double *c = e3g_malloc((size_t)ncams * 3 * sizeof *c);
    for (int v = 0; v < ncams; v++) {
        e3g_camera_center(&cams[v], c + 3 * v);
        for (int k = 0; k < 3; k++)
            mid[k] += c[3 * v + k] / ncams;
    }
    char *used = e3g_calloc((size_t)ncams, 1);
    for (int k = 0; k < n; k++) {
        double want = 2.0 * M_PI * k / n, best_d = INFINITY, best_h = INFINITY;
        int best = -1;
        for (int v = 0; v < ncams; v++) {
            if (used[v])
                continue;
            double az = atan2(c[3 * v] - mid[0], c[3 * v + 2] - mid[2]);
            double d = fabs(remainder(az - want, 2.0 * M_PI));
            double h = fabs(c[3 * v + 1] - mid[1]);
            /* azimuths within 1e-6 rad are one azimuth (rings of one rig) */
            if (d < best_d - 1e-6 || (d < best_d + 1e-6 && h < best_h)) {
                best = v, best_h = h;
                best_d = d < best_d ? d : best_d;
            }
        }
        used[best] = 1;
        out[k] = best;
    }
    free(used);
    free(c);
}

int e3g_sample_body_masks(const e3g_body *b, const e3g_pose_params *p, const e3g_camera *cams,
                          int n, uint8_t **masks, e3g_err *err)
{
    double *verts = e3g_malloc((size_t)b->nv * 3 * sizeof *verts);
    e3g_meshrender *mr = NULL;
    e3g_hitbuf hb = {0};
    int rc = -1;
    if (e3g_body_lbs(b, p, verts, NULL, NULL, err) != 0 || !(mr = e3g_meshrender_new(err)) ||
        e3g_meshrender_set_mesh(mr, verts, b->nv, b->faces, b->nf, err) != 0)
        goto done;
    for (int v = 0; v < n; v++) {
        if (e3g_meshrender_trace(mr, &cams[v], &hb, err) != 0)
            goto done;
        int64_t np = (int64_t)cams[v].width * cams[v].height;
        for (int64_t i = 0; i < np; i++)
            masks[v][i] = hb.prim[i] >= 0;
    }
    rc = 0;
done:
    if (rc != 0)
        e3g_failwrap(err, "the body's silhouette");
    e3g_hitbuf_free(&hb);
    e3g_meshrender_free(mr);
    free(verts);
    return rc;
}

double e3g_silhouette_iou(const float *alpha, const uint8_t *mask, int64_t npix)
{
    int64_t inter = 0, uni = 0;
    for (int64_t i = 0; i < npix; i++) {
        int a = alpha[i] > 0.5f, m = mask[i] != 0;
        inter += a && m;
        uni += a || m;
    }
    return uni ? (double)inter / (double)uni : 1.0;
}

/* ------------------------------------------------------------------ measures */

int e3g_sample_compare(e3g_render_eval *r, const e3g_subjects *set, const e3g_deform_pose *dps,
                       int nviews, double *psnr, double *ssim, e3g_err *err)
{
    int W = set->width, H = set->height;
    int64_t n = (int64_t)W * H * 3;
    float *img = e3g_malloc((size_t)n * sizeof *img), *gt = e3g_malloc((size_t)n * sizeof *gt);
    int *views = e3g_malloc((size_t)nviews * sizeof *views);
    int rc = 0;
    for (int j = 0; j < set->count && rc == 0; j++) {
        const e3g_subject *s = &set->s[j];
        int nv = nviews < s->nviews ? nviews : s->nviews;
        e3g_sample_pick_views(s->cams, s->nviews, nv, views);
        psnr[j] = ssim[j] = 0;
        if (e3g_render_eval_pose(r, &dps[j], err) != 0) {
            rc = e3g_failwrap(err, "subject %s", s->id);
            break;
        }
        for (int k = 0; k < nv; k++) {
            if (e3g_render_eval_view(r, &s->cams[views[k]], img, NULL, err) != 0) {
                rc = e3g_failwrap(err, "subject %s, view %d", s->id, views[k]);
                break;
            }
            e3g_subject_image(set, s, views[k], gt);
            psnr[j] += e3g_image_psnr(img, gt, n) / nv;
            ssim[j] += e3g_render_eval_ssim(r, img, gt, W, H) / nv;
        }
    }
    free(img), free(gt), free(views);
    return rc;
}

int e3g_sample_nearest(const double *psnr, int n)
{
    int best = n > 0 ? 0 : -1;
    for (int j = 1; j < n; j++)
        if (psnr[j] > psnr[best])
            best = j;
    return best;
}

double e3g_sample_pairwise_psnr(const float *const *imgs, int count, int nviews, int64_t n)
{
    if (count < 2)
        return NAN;
    double sum = 0;
    int64_t pairs = 0;
    for (int k = 0; k < count; k++)
        for (int l = k + 1; l < count; l++, pairs++)
            for (int v = 0; v < nviews; v++)
                sum += e3g_image_psnr(imgs[k * nviews + v], imgs[l * nviews + v], n) / nviews;
    return sum / (double)pairs;
}

/* ------------------------------------------------------------------ the run */

typedef struct sample_row {
    uint64_t seed;
    int tr_best, ho_best;        /* nearest subject indices (-1: no set) */
    double tr_psnr, tr_ssim, ho_psnr, ho_ssim;
    double iou;                  /* mean over the sheet views */
} sample_row;

static int prepare_poses(const e3g_am *am, const e3g_subjects *set, e3g_deform_pose **out,
                         e3g_err *err)
{
    *out = NULL;
    if (!set)
        return 0;
    e3g_deform_pose *dps = e3g_calloc((size_t)set->count, sizeof *dps);
    *out = dps;
    for (int j = 0; j < set->count; j++)
        if (e3g_deform_pose_prepare(am->def, &set->s[j].pose, &dps[j], err) != 0)
            return e3g_failwrap(err, "subject %s", set->s[j].id);
    return 0;
}

static void release_poses(e3g_deform_pose *dps, const e3g_subjects *set)
{
    for (int j = 0; dps && j < set->count; j++)
        e3g_deform_pose_release(&dps[j]);
    free(dps);
}

/* The contact sheet's body: the pose file (or the first training subject), betas over it. */
static int sheet_pose(const e3g_sample_config *c, const e3g_subjects *train, e3g_pose_params *p,
                      e3g_err *err)
{
    *p = train->s[0].pose;
    if (c->pose[0]) {
        e3g_pose_params_zero(p);
        if (e3g_pose_params_load_json(c->pose, p, err) != 0)
            return e3g_failwrap(err, "[sample] pose");
    }
    if (c->nbetas > 0) {
        memset(p->betas, 0, sizeof p->betas);
        memcpy(p->betas, c->betas, (size_t)c->nbetas * sizeof *c->betas);
        p->n_betas = p->n_betas > c->nbetas ? p->n_betas : c->nbetas;
    }
    return 0;
}

static json_t *num(double v)
{
    return isfinite(v) ? json_real(v) : json_null();
}

static json_t *match_json(const e3g_subjects *set, int best, double psnr, double ssim)
{
    if (best < 0)
        return json_null();
    json_t *o = json_object();
    json_object_set_new(o, "id", json_string(set->s[best].id));
    json_object_set_new(o, "psnr", num(psnr));
    json_object_set_new(o, "ssim", num(ssim));
    return o;
}

static json_t *means_json(const sample_row *rows, int n, int heldout)
{
    double p = 0, s = 0;
    for (int k = 0; k < n; k++) {
        p += (heldout ? rows[k].ho_psnr : rows[k].tr_psnr) / n;
        s += (heldout ? rows[k].ho_ssim : rows[k].tr_ssim) / n;
    }
    json_t *o = json_object();
    json_object_set_new(o, "psnr_mean", num(p));
    json_object_set_new(o, "ssim_mean", num(s));
    return o;
}

/* FID and KID of the samples (without [sample] inception: NaN, reported as null). */
typedef struct fid_result {
    double fid, kid, kid_std;
    int ngen, nreal;
} fid_result;

static int write_metrics(const e3g_sample_config *c, const e3g_sample_inputs *in,
                         const sample_row *rows, double pairwise, int nsheet, int nmeasure,
                         const fid_result *fr, const char *path, e3g_err *err)
{
    const e3g_subjects *tr = in->train, *ho = in->heldout;
    int n = c->count, persons = 0;
    double iou = 0, trp = 0, hop = 0;
    for (int k = 0; k < n; k++) {
        iou += rows[k].iou / n;
        persons += rows[k].iou >= E3G_SAMPLE_IOU_PERSON;
        trp += rows[k].tr_psnr / n;
        hop += ho ? rows[k].ho_psnr / n : NAN;
    }
    json_t *root = json_object();
    json_object_set_new(root, "program", json_string(in->version));
    json_object_set_new(root, "model_iteration", json_integer((json_int_t)in->model->iteration));
    json_object_set_new(root, "count", json_integer(n));
    json_object_set_new(root, "seed", json_integer((json_int_t)c->seed));
    json_object_set_new(root, "ddim_steps", json_integer(c->steps));
    json_object_set_new(root, "training_subjects", json_integer(tr->count));
    json_object_set_new(root, "heldout_subjects", json_integer(ho ? ho->count : 0));
    json_object_set_new(root, "measure_views", json_integer(nmeasure));
    json_object_set_new(root, "sheet_views", json_integer(nsheet));
    json_object_set_new(root, "nearest_training", means_json(rows, n, 0));
    json_object_set_new(root, "nearest_heldout", ho ? means_json(rows, n, 1) : json_null());
    json_object_set_new(root, "copy_gap_psnr", num(trp - hop));
    json_object_set_new(root, "pairwise_psnr_mean", num(pairwise));
    json_object_set_new(root, "silhouette_iou_mean", num(iou));
    json_object_set_new(root, "person_iou_threshold", json_real(E3G_SAMPLE_IOU_PERSON));
    json_object_set_new(root, "person_fraction", json_real((double)persons / n));
    json_object_set_new(root, "fid", num(fr->fid));
    json_object_set_new(root, "kid", num(fr->kid));
    json_object_set_new(root, "kid_std", num(fr->kid_std));
    json_object_set_new(root, "fid_generated_images", json_integer(fr->ngen));
    json_object_set_new(root, "fid_real_images", json_integer(fr->nreal));
    json_t *arr = json_array();
    for (int k = 0; k < n; k++) {
        const sample_row *r = &rows[k];
        json_t *o = json_object();
        char name[32];
        snprintf(name, sizeof name, "%04d.npz", k);
        json_object_set_new(o, "file", json_string(name));
        char seed[32];
        snprintf(seed, sizeof seed, "%016llx", (unsigned long long)r->seed);
        json_object_set_new(o, "seed", json_string(seed));
        json_object_set_new(o, "nearest_training", match_json(tr, r->tr_best, r->tr_psnr,
                                                             r->tr_ssim));
        json_object_set_new(o, "nearest_heldout", ho ? match_json(ho, r->ho_best, r->ho_psnr,
                                                                 r->ho_ssim) : json_null());
        json_object_set_new(o, "silhouette_iou", num(r->iou));
        json_array_append_new(arr, o);
    }
    json_object_set_new(root, "samples", arr);
    int rc = e3g_json_write_atomic(path, root, JSON_INDENT(2) | JSON_PRESERVE_ORDER |
                                   JSON_REAL_PRECISION(9), err);
    json_decref(root);
    return rc;
}

static void log_figures(const e3g_sample_config *c, const e3g_sample_inputs *in,
                        const sample_row *rows, double pairwise)
{
    int n = c->count, persons = 0;
    double m[5] = {0, 0, 0, 0, 0};
    for (int k = 0; k < n; k++) {
        m[0] += rows[k].tr_psnr / n, m[1] += rows[k].tr_ssim / n;
        m[2] += rows[k].ho_psnr / n, m[3] += rows[k].ho_ssim / n;
        m[4] += rows[k].iou / n;
        persons += rows[k].iou >= E3G_SAMPLE_IOU_PERSON;
    }
    e3g_info("nearest training subject: mean PSNR %.2f dB, SSIM %.4f (%d samples, %d subjects)",
             m[0], m[1], n, in->train->count);
    if (in->heldout)
        e3g_info("nearest held-out subject: mean PSNR %.2f dB, SSIM %.4f (%d subjects); "
                 "training minus held-out: %.2f dB", m[2], m[3], in->heldout->count, m[0] - m[2]);
    else
        e3g_info("nearest held-out subject: not measured (no --heldout-views)");
    if (isfinite(pairwise))
        e3g_info("spread: mean pairwise PSNR %.2f dB over %d pairs", pairwise, n * (n - 1) / 2);
    else
        e3g_info("spread: not measured (one sample)");
    e3g_info("silhouettes: %d of %d samples cover the body with IoU >= %.1f (mean IoU %.3f)",
             persons, n, E3G_SAMPLE_IOU_PERSON, m[4]);
}

/* The outputs, in memory until the end. */
typedef struct sample_state {
    e3g_deform_pose sheet_dp, *tr_dps, *ho_dps;
    int have_sheet_dp;
    int *sheet_idx, nsheet;
    uint8_t **masks;
    float **imgs, *alpha;
    e3g_avatar **av;
    sample_row *rows;
    double *psnr, *ssim;
    e3g_render_eval *r;
} sample_state;

static void state_free(sample_state *st, const e3g_sample_config *c, const e3g_sample_inputs *in)
{
    if (st->have_sheet_dp)
        e3g_deform_pose_release(&st->sheet_dp);
    release_poses(st->tr_dps, in->train);
    release_poses(st->ho_dps, in->heldout);
    for (int v = 0; st->masks && v < st->nsheet; v++)
        free(st->masks[v]);
    for (int k = 0; st->imgs && k < c->count * st->nsheet; k++)
        free(st->imgs[k]);
    for (int k = 0; st->av && k < c->count; k++)
        e3g_avatar_free(st->av[k]);
    free(st->masks), free(st->imgs), free(st->alpha), free(st->av), free(st->rows);
    free(st->psnr), free(st->ssim), free(st->sheet_idx);
    e3g_render_eval_free(st->r);
}

/* Sample k: its code, its avatar, its sheet renders and silhouettes, its nearest subjects. */
static int draw_one(const e3g_sample_config *c, const e3g_sample_inputs *in, sample_state *st,
                    int k, int nmeasure, e3g_err *err)
{
    const e3g_am *am = in->model->am;
    const e3g_subjects *tr = in->train, *ho = in->heldout;
    const e3g_subject *s0 = &tr->s[0];
    sample_row *row = &st->rows[k];
    int64_t npix = (int64_t)tr->width * tr->height;
    row->seed = e3g_sample_seed(c, k);
    e3g_avatar *av = st->av[k] = e3g_avatar_alloc(am->c, am->h, am->w, am->n);
    av->template_hash = in->template_hash;
    if (e3g_sample_code(in->model, c->steps, row->seed, av->code, err) != 0 ||
        e3g_render_eval_decode(st->r, av->code, err) != 0)
        return -1;
    e3g_am_attrs_to_avatar(&st->r->attrs, av);
    if (e3g_render_eval_pose(st->r, &st->sheet_dp, err) != 0)
        return -1;
    row->iou = 0;
    for (int v = 0; v < st->nsheet; v++) {
        float *img = st->imgs[k * st->nsheet + v] = e3g_malloc((size_t)npix * 3 * sizeof(float));
        if (e3g_render_eval_view(st->r, &s0->cams[st->sheet_idx[v]], img, st->alpha, err) != 0)
            return -1;
        row->iou += e3g_silhouette_iou(st->alpha, st->masks[v], npix) / st->nsheet;
    }
    if (e3g_sample_compare(st->r, tr, st->tr_dps, nmeasure, st->psnr, st->ssim, err) != 0)
        return -1;
    row->tr_best = e3g_sample_nearest(st->psnr, tr->count);
    row->tr_psnr = st->psnr[row->tr_best], row->tr_ssim = st->ssim[row->tr_best];
    row->ho_best = -1, row->ho_psnr = row->ho_ssim = NAN;
    if (ho) {
        if (e3g_sample_compare(st->r, ho, st->ho_dps, nmeasure, st->psnr, st->ssim, err) != 0)
            return e3g_failwrap(err, "held-out");
        row->ho_best = e3g_sample_nearest(st->psnr, ho->count);
        row->ho_psnr = st->psnr[row->ho_best], row->ho_ssim = st->ssim[row->ho_best];
    }
    return 0;
}

/* FID and KID (paper §4: Inception features of rendered images against the data's): the samples'
 * contact-sheet renders against every training subject's images from the same camera indices,
 * through the FID Inception-v3 of [sample] inception. KID: 100 subsets of up to 1000. */
static int fid_kid(const e3g_sample_config *c, const e3g_sample_inputs *in, const sample_state *st,
                   fid_result *fr, e3g_err *err)
{
    fr->fid = fr->kid = fr->kid_std = NAN;
    fr->ngen = fr->nreal = 0;
    if (!c->inception[0])
        return 0;
    e3g_inception *net = e3g_inception_load(c->inception, err);
    if (!net)
        return e3g_failwrap(err, "[sample] inception");
    const e3g_subjects *tr = in->train;
    int d = e3g_inception_dim(net), W = tr->width, H = tr->height, rc = -1;
    int ng = c->count * st->nsheet, nr = tr->count * st->nsheet;
    double *fg = e3g_malloc((size_t)ng * d * sizeof *fg), *fq = e3g_malloc((size_t)nr * d * sizeof *fq);
    float *img = e3g_malloc((size_t)W * H * 3 * sizeof *img);
    e3g_progress *pr = e3g_progress_begin("inception images", ng + nr);
    for (int k = 0; k < ng; k++) {
        for (int64_t p = 0; p < (int64_t)W * H * 3; p++) {
            float x = st->imgs[k][p];
            img[p] = x < 0 ? 0 : x > 1 ? 1 : x;
        }
        if (e3g_inception_features(net, img, 1, H, W, fg + (int64_t)k * d, err) != 0)
            goto done;
        e3g_progress_add(pr, 1);
    }
    for (int j = 0; j < tr->count; j++)
        for (int v = 0; v < st->nsheet; v++) {
            e3g_subject_image(tr, &tr->s[j], st->sheet_idx[v], img);
            if (e3g_inception_features(net, img, 1, H, W,
                                       fq + ((int64_t)j * st->nsheet + v) * d, err) != 0)
                goto done;
            e3g_progress_add(pr, 1);
        }
    fr->fid = e3g_fid(fg, ng, fq, nr, d, err);
    if (isnan(fr->fid) ||
        e3g_kid(fg, ng, fq, nr, d, 100, 1000, c->pipeline_seed ^ c->seed, &fr->kid, &fr->kid_std,
                err) != 0)
        goto done;
    fr->ngen = ng, fr->nreal = nr;
    rc = 0;
done:
    e3g_progress_end(pr);
    e3g_inception_free(net);
    free(fg), free(fq), free(img);
    return rc ? e3g_failwrap(err, "FID / KID") : 0;
}

static int write_outputs(const e3g_sample_config *c, const e3g_sample_inputs *in,
                         const sample_state *st, double pairwise, int nmeasure,
                         const fid_result *fr, const char *out_dir, e3g_err *err)
{
    const e3g_subjects *tr = in->train;
    int W = tr->width, H = tr->height, nsv = st->nsheet;
    char path[4200];
    if (e3g_mkdirs(out_dir, err) != 0)
        return -1;
    for (int k = 0; k < c->count; k++) {
        snprintf(path, sizeof path, "%s/%04d.npz", out_dir, k);
        if (e3g_avatar_save(st->av[k], path, err) != 0)
            return -1;
    }
    int64_t sw = (int64_t)W * nsv;
    float *sheet = e3g_malloc((size_t)sw * H * c->count * 3 * sizeof(float));
    for (int k = 0; k < c->count; k++)
        for (int v = 0; v < nsv; v++)
            for (int y = 0; y < H; y++)
                memcpy(sheet + (((int64_t)k * H + y) * sw + (int64_t)v * W) * 3,
                       st->imgs[k * nsv + v] + (int64_t)y * W * 3, (size_t)W * 3 * sizeof(float));
    snprintf(path, sizeof path, "%s/contact_sheet.png", out_dir);
    int rc = e3g_image_write(path, sheet, (int)sw, H * c->count, 3, err);
    free(sheet);
    snprintf(path, sizeof path, "%s/metrics.json", out_dir);
    if (rc == 0)
        rc = write_metrics(c, in, st->rows, pairwise, nsv, nmeasure, fr, path, err);
    return rc;
}

int e3g_sample_run(const e3g_sample_config *c, const e3g_sample_inputs *in, const char *out_dir,
                   e3g_err *err)
{
    const e3g_am *am = in->model->am;
    const e3g_subjects *tr = in->train, *ho = in->heldout;
    if (ho && (ho->width != tr->width || ho->height != tr->height))
        return e3g_fail(err, "held-out views are %d x %d, training views %d x %d: expected one "
                        "size", ho->width, ho->height, tr->width, tr->height);
    if (check_prior(in->model, err) != 0)
        return -1;
    sample_state st = {0};
    const e3g_subject *s0 = &tr->s[0];
    int64_t npix = (int64_t)tr->width * tr->height;
    int nmeasure = c->measure_views, rc = -1;
    st.nsheet = c->sheet_views < s0->nviews ? c->sheet_views : s0->nviews;
    st.sheet_idx = e3g_malloc((size_t)st.nsheet * sizeof *st.sheet_idx);
    e3g_sample_pick_views(s0->cams, s0->nviews, st.nsheet, st.sheet_idx);
    e3g_pose_params sp;
    st.masks = e3g_calloc((size_t)st.nsheet, sizeof *st.masks);
    for (int v = 0; v < st.nsheet; v++)
        st.masks[v] = e3g_malloc((size_t)npix);
    int nmax = tr->count > (ho ? ho->count : 0) ? tr->count : ho->count;
    st.psnr = e3g_malloc((size_t)nmax * sizeof *st.psnr);
    st.ssim = e3g_malloc((size_t)nmax * sizeof *st.ssim);
    st.imgs = e3g_calloc((size_t)c->count * st.nsheet, sizeof *st.imgs);
    st.alpha = e3g_malloc((size_t)npix * sizeof *st.alpha);
    st.av = e3g_calloc((size_t)c->count, sizeof *st.av);
    st.rows = e3g_calloc((size_t)c->count, sizeof *st.rows);
    st.r = e3g_render_eval_new(am);
    e3g_camera *cams = e3g_malloc((size_t)st.nsheet * sizeof *cams);
    for (int v = 0; v < st.nsheet; v++)
        cams[v] = s0->cams[st.sheet_idx[v]];
    int ok = sheet_pose(c, tr, &sp, err) == 0 &&
             e3g_sample_body_masks(in->body, &sp, cams, st.nsheet, st.masks, err) == 0;
    free(cams);
    if (!ok)
        goto done;
    if (e3g_deform_pose_prepare(am->def, &sp, &st.sheet_dp, err) != 0) {
        e3g_failwrap(err, "the contact sheet's pose");
        goto done;
    }
    st.have_sheet_dp = 1;
    if (prepare_poses(am, tr, &st.tr_dps, err) != 0 || prepare_poses(am, ho, &st.ho_dps, err) != 0)
        goto done;
    e3g_progress *pr = e3g_progress_begin("samples", c->count);
    for (int k = 0; k < c->count; k++) {
        if (draw_one(c, in, &st, k, nmeasure, err) != 0) {
            e3g_progress_end(pr);
            e3g_failwrap(err, "sample %d", k);
            goto done;
        }
        e3g_progress_note(pr, "sample %d: nearest training subject %s at %.2f dB", k,
                          tr->s[st.rows[k].tr_best].id, st.rows[k].tr_psnr);
        e3g_progress_add(pr, 1);
    }
    e3g_progress_end(pr);
    double pairwise = e3g_sample_pairwise_psnr((const float *const *)st.imgs, c->count,
                                               st.nsheet, npix * 3);
    fid_result fr;
    if (fid_kid(c, in, &st, &fr, err) != 0 ||
        write_outputs(c, in, &st, pairwise, nmeasure, &fr, out_dir, err) != 0)
        goto done;
    log_figures(c, in, st.rows, pairwise);
    if (c->inception[0])
        e3g_info("FID %.3f, KID %.5f +- %.5f (%d generated images, %d real)", fr.fid, fr.kid,
                 fr.kid_std, fr.ngen, fr.nreal);
    else
        e3g_info("FID / KID: not computed (no [sample] inception weights)");
    rc = 0;
done:
    state_free(&st, c, in);
    return rc;
}

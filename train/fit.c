/* fit.c — the fitting loop of e3g-train (fit.h): batches of subjects, inner code steps and the
 * final decoder + code step (reference §6), the rendering losses (§5), held-out evaluation,
 * checkpoints and resume, metrics, and the avatar files. Not here: the model itself
 * (avatar_model.c), the optimiser arithmetic (train/nn), option parsing (train_main.c). */
#include "fit.h"

#include "comm.h"
#include "fsutil.h"
#include "hash.h"
#include "image.h"
#include "log.h"
#include "nn_optim.h"
#include "e3g_math.h"
#include "model.h"
#include "perceptual.h"
#include "plot.h"
#include "splat.h"
#include "threads.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ------------------------------------------------------------------ config */

static void get_int(const e3g_config *cfg, const char *key, int *out)
{
    *out = (int)e3g_config_int(cfg, "train", key);
}

static float get_float(const e3g_config *cfg, const char *key)
{
    return (float)e3g_config_float(cfg, "train", key);
}

/* A space-separated list of up to 8 numbers of [train] key. */
static int number_list(const e3g_config *cfg, const char *key, float *out, int *n, e3g_err *err)
{
    const char *s = e3g_config_str(cfg, "train", key);
    *n = 0;
    for (;;) {
        while (*s == ' ' || *s == '\t' || *s == ',')
            s++;
        if (!*s)
            break;
        char *end;
        double v = strtod(s, &end);
        if (end == s || !(v > 0) || v > 4096 || *n == 8)
            return e3g_fail(err, "[train] %s = '%s': expected 1 to 8 positive numbers separated "
                            "by spaces", key, e3g_config_str(cfg, "train", key));
        out[(*n)++] = (float)v;
        s = end;
    }
    return 0;
}

/* The UNet of the prior from the [train] unet_* keys: on the codes (code_channels in and out,
 * code_size^2), scale-shift norm and middle attention as the reference. */
static int unet_config_from(const e3g_config *cfg, e3g_fit_config *c, e3g_err *err)
{
    e3g_unet_config *u = &c->unet;
    memset(u, 0, sizeof *u);
    float att[8];
    int na;
    if (number_list(cfg, "unet_mult", u->mult, &u->nlevels, err) != 0 ||
        number_list(cfg, "unet_attention", att, &na, err) != 0)
        return -1;
    if (u->nlevels == 0)
        return e3g_fail(err, "[train] unet_mult: expected at least one level");
    for (int k = 0; k < na; k++) {
        u->attn_res[k] = (int)att[k];
        if ((float)u->attn_res[k] != att[k])
            return e3g_fail(err, "[train] unet_attention = '%s': expected whole numbers of "
                            "pixels", e3g_config_str(cfg, "train", "unet_attention"));
    }
    u->nattn = na;
    u->in_channels = u->out_channels = c->code_channels;
    u->base_channels = (int)e3g_config_int(cfg, "train", "unet_base");
    u->num_res_blocks = (int)e3g_config_int(cfg, "train", "unet_blocks");
    u->image_size = c->code_size;
    u->heads = (int)e3g_config_int(cfg, "train", "unet_heads");
    u->groups = (int)e3g_config_int(cfg, "train", "unet_groups");
    u->scale_shift = 1, u->mid_attention = 1, u->group = 0;
    return 0;
}

int e3g_fit_config_from(const e3g_config *cfg, e3g_fit_config *c, e3g_err *err)
{
    memset(c, 0, sizeof *c);
    get_int(cfg, "code_channels", &c->code_channels);
    get_int(cfg, "code_size", &c->code_size);
    get_int(cfg, "iterations", &c->iterations);
    get_int(cfg, "batch", &c->batch);
    get_int(cfg, "views_per_iter", &c->views_per_iter);
    get_int(cfg, "view_groups", &c->view_groups);
    get_int(cfg, "inner_steps", &c->inner_steps);
    get_int(cfg, "inner_steps_late", &c->inner_steps_late);
    get_int(cfg, "inner_switch", &c->inner_switch);
    c->code_lr = get_float(cfg, "code_lr");
    c->code_lr_late = get_float(cfg, "code_lr_late");
    get_int(cfg, "code_lr_switch", &c->code_lr_switch);
    c->decoder_lr = get_float(cfg, "decoder_lr");
    get_int(cfg, "warmup", &c->warmup);
    c->warmup_ratio = get_float(cfg, "warmup_ratio");
    get_int(cfg, "decoder_decay_at", &c->decoder_decay_at);
    c->decoder_decay = get_float(cfg, "decoder_decay");
    c->pixel_weight = get_float(cfg, "pixel_weight");
    c->offset_weight = get_float(cfg, "offset_weight");
    c->perceptual_weight = get_float(cfg, "perceptual_weight");
    c->dssim_weight = get_float(cfg, "dssim_weight");
    get_int(cfg, "loss_halve_at", &c->loss_halve_at);
    snprintf(c->vgg_path, sizeof c->vgg_path, "%s", e3g_config_str(cfg, "train", "vgg"));
    get_int(cfg, "holdout_views", &c->holdout_views);
    get_int(cfg, "eval_every", &c->eval_every);
    get_int(cfg, "checkpoint_every", &c->checkpoint_every);
    get_int(cfg, "fit_image_views", &c->fit_image_views);
    c->seed = (uint64_t)e3g_config_int(cfg, "pipeline", "seed");
    c->prior = e3g_config_bool(cfg, "train", "prior");
    c->prior_center = e3g_config_bool(cfg, "train", "prior_center");
    c->unet_lr = get_float(cfg, "unet_lr");
    get_int(cfg, "unet_warmup", &c->unet_warmup);
    get_int(cfg, "diffusion_T", &c->diffusion_T);
    c->beta_start = get_float(cfg, "beta_start");
    c->beta_end = get_float(cfg, "beta_end");
    c->diffusion_weight = get_float(cfg, "diffusion_weight");
    c->prior_code_weight = get_float(cfg, "prior_code_weight");
    c->code_stats_momentum = get_float(cfg, "code_stats_momentum");
    c->ema_kimg = get_float(cfg, "ema_kimg");
    c->ema_rampup = get_float(cfg, "ema_rampup");
    get_int(cfg, "prior_iterations", &c->prior_iterations);
    if (unet_config_from(cfg, c, err) != 0)
        return -1;
    if (c->code_channels % 2)
        return e3g_fail(err, "[train] code_channels = %d: expected an even number (half "
                        "geometry, half appearance)", c->code_channels);
    if (c->views_per_iter % c->view_groups)
        return e3g_fail(err, "[train] views_per_iter = %d: expected a multiple of view_groups "
                        "= %d", c->views_per_iter, c->view_groups);
    if (c->inner_steps >= c->view_groups || c->inner_steps_late >= c->view_groups)
        return e3g_fail(err, "[train] inner_steps = %d, inner_steps_late = %d: expected fewer "
                        "than view_groups = %d (each step renders its own group of views)",
                        c->inner_steps, c->inner_steps_late, c->view_groups);
    return 0;
}

/* The fields that decide the result of a run (not its length or how often it reports). The
 * struct is hashed whole: memcpy keeps the zero padding of e3g_fit_config_from's memset. */
e3g_hash128 e3g_fit_fingerprint(const e3g_fit_config *c, e3g_hash128 template_hash,
                                const e3g_subjects *subjects)
{
    e3g_fit_config k;
    memcpy(&k, c, sizeof k);
    k.iterations = 0, k.eval_every = 0, k.checkpoint_every = 0, k.fit_image_views = 0;
    k.prior_iterations = 0;
    e3g_hasher *h = e3g_hasher_new();
    e3g_hasher_update(h, &k, sizeof k);
    e3g_hasher_update(h, &template_hash, sizeof template_hash);
    for (int i = 0; i < subjects->count; i++)
        e3g_hasher_update(h, subjects->s[i].id, sizeof subjects->s[i].id);
    return e3g_hasher_final(h);
}

/* ------------------------------------------------------------------ state */

enum { M_ITER, M_LOSS, M_PIXEL, M_OFFSET, M_IMAGE, M_PSNR, M_SSIM, M_NPSNR, M_NSSIM, M_DIFF,
       M_COLS };
static const char *const metric_names[M_COLS] = {
    "iteration", "loss", "pixel_mse", "offset", "image_term", "heldout_psnr", "heldout_ssim",
    "novel_psnr", "novel_ssim", "diffusion_loss",
};

struct e3g_fit {
    e3g_fit_config c;
    e3g_fit_inputs in;
    char dir[3000];                /* short enough for every path built inside it */
    e3g_am *am;
    e3g_nn_adam *adam;
    e3g_codecache *cc;
    e3g_vgg *vgg;
    e3g_nn_graph *g, *g2;
    e3g_splat_ws *ws;
    int64_t iter;                  /* iterations done */
    e3g_hash128 fingerprint;
    /* metrics history: one row per iteration (NaN where not evaluated), seconds per iteration */
    int64_t nrows, caprows;
    double *rows;                  /* nrows x M_COLS */
    double *seconds;               /* nrows (not in the checkpoint: timings differ per run) */
    /* per-iteration scratch */
    int S, npix;
    float *img, *gt, *dimg, *alpha;
    e3g_am_attrs attrs;
    e3g_am_posed posed;
    e3g_splat_grads vg;            /* one view's gradients */
    float *acc_pos, *acc_cov, *acc_op, *acc_rgb, *doff, *seed;
    float *codes, *m, *v;          /* batch x numel, fp32 during the iteration */
    int64_t *steps;
    int *batch;                    /* subject indices of the current batch */
    int nbatch;
    int (*views)[64];              /* views drawn per batch item */
    e3g_deform_pose *dps;          /* per training subject, prepared once (its pose is fixed) */
    const e3g_subject **novel;     /* per training subject: itself in the novel pose, or NULL */
    e3g_deform_pose *ndps;         /* per training subject: the novel pose, prepared once */
    int64_t n_hands, n_face;       /* Gaussians of the hands and of the face (offset means) */
    e3g_fit_times t;
    double loss_sum[4];            /* this iteration: pixel mse, offset, image term, total */
    /* mpi: ranks (comm.h). This rank processes batch items [b0, b1) (contiguous blocks, see
     * split_batch); counts[r] items of rank r for the gathers; gbuf: batch x numel floats. */
    int rank, nranks, b0, b1;
    int *counts, *gcounts;
    float *gbuf;
    /* the prior (c.prior; reference §6-§7): the UNet, its Adam, the EMA copies of UNet and
     * decoders, the schedule; gd: the codes' activation, gu: one item's diffusion loss;
     * prior: the diffusion gradient on the raw codes (batch x numel, rows of this rank's items);
     * urow: per-item UNet gradients (batch x unumel) combined in item order. */
    e3g_nn_params *up;
    e3g_unet *unet;
    e3g_nn_tensor *cmean;      /* prior_center: (1, C, H, W) buffer unet.code_mean, else NULL */
    int cmean_frozen;          /* cmean was computed on the frozen codes of prior-only steps */
    e3g_nn_adam *uadam;
    e3g_nn_ema *ema_unet, *ema_dec;
    e3g_diffusion sched;
    e3g_nn_graph *gd, *gu;
    float *prior, *urow, *urow_all, *eps;
    int64_t unumel;
    double dloss;                  /* this iteration's diffusion loss (NaN without a prior) */
};

static void path_in(const e3g_fit *f, const char *name, char *out, size_t n)
{
    snprintf(out, n, "%s/%s", f->dir, name);
}

/* ------------------------------------------------------------------ checkpoints */

static const char *const CKPT = "checkpoint.npz", *const CODES = "codes.npz";

static int save_checkpoint(e3g_fit *f, e3g_err *err)
{
    char cpath[3100], next[3200], kpath[3100];
    path_in(f, CODES, cpath, sizeof cpath);
    snprintf(next, sizeof next, "%s.next", cpath);
    path_in(f, CKPT, kpath, sizeof kpath);
    /* codes.npz.next, then the checkpoint naming its hash, then the rename: a kill at any point
     * leaves a checkpoint whose codes are either codes.npz or codes.npz.next (load takes it). */
    e3g_hash128 ch;
    if (e3g_codecache_save(f->cc, next, err) != 0 || e3g_hash_file(next, &ch, err) != 0)
        return -1;
    e3g_npz *z = e3g_npz_new();
    e3g_nn_checkpoint_to_npz(z, f->am->P, f->adam, f->ema_dec);
    if (f->unet)
        e3g_nn_checkpoint_to_npz_ns(z, "prior.", f->up, f->uadam, f->ema_unet);
    int64_t one = 1, sixteen = 16, shape[2] = {f->nrows, M_COLS};
    double it = (double)f->iter;
    e3g_npz_add_f64(z, "train.iteration", E3G_I8, &it, 1, &one);
    uint8_t fp[16], chb[16];
    e3g_hash_pack(f->fingerprint, fp);
    e3g_hash_pack(ch, chb);
    e3g_npz_add_u8(z, "train.fingerprint", fp, 1, &sixteen);
    e3g_npz_add_u8(z, "train.codes_hash", chb, 1, &sixteen);
    if (f->nrows > 0)
        e3g_npz_add_f64(z, "train.metrics", E3G_F8, f->rows, 2, shape);
    int rc = e3g_npz_save(z, kpath, 0, err);
    e3g_npz_free(z);
    if (rc == 0 && rename(next, cpath) != 0)
        rc = e3g_fail(err, "%s: cannot rename to %s", next, cpath);
    /* model.npz: the EMA decoders and UNet, what e3g-sample reads (model.h) */
    if (rc == 0) {
        char mpath[3100];
        path_in(f, "model.npz", mpath, sizeof mpath);
        if (f->ema_dec)
            e3g_nn_ema_swap(f->ema_dec), e3g_nn_ema_swap(f->ema_unet);
        rc = e3g_model_save(mpath, f->am->P, f->unet ? f->up : NULL, f->iter,
                            f->in.template_hash, f->fingerprint, err);
        if (f->ema_dec)
            e3g_nn_ema_swap(f->ema_dec), e3g_nn_ema_swap(f->ema_unet);
    }
    return rc;
}

/* Reads the previous run's timing column (iterations per second) from metrics.csv, for its
 * rows. */
static void read_old_seconds(e3g_fit *f)
{
    char path[4096];
    path_in(f, "metrics.csv", path, sizeof path);
    FILE *fp = fopen(path, "r");
    if (!fp)
        return;
    char line[1024];
    int64_t r = -1;
    while (fgets(line, sizeof line, fp)) {
        if (r >= 0 && r < f->nrows) {
            char *last = strrchr(line, ',');
            double rate = last ? strtod(last + 1, NULL) : 0.0; /* iterations per second */
            f->seconds[r] = rate > 0 ? 1.0 / rate : NAN;
        }
        r++;
    }
    fclose(fp);
}

static void grow_rows(e3g_fit *f, int64_t need)
{
    if (need <= f->caprows)
        return;
    f->caprows = need > 2 * f->caprows ? need : 2 * f->caprows;
    f->rows = e3g_realloc(f->rows, (size_t)f->caprows * M_COLS * sizeof *f->rows);
    f->seconds = e3g_realloc(f->seconds, (size_t)f->caprows * sizeof *f->seconds);
}

static int load_checkpoint(e3g_fit *f, const char **ids, e3g_err *err)
{
    char kpath[3100], cpath[3100], next[3200];
    path_in(f, CKPT, kpath, sizeof kpath);
    path_in(f, CODES, cpath, sizeof cpath);
    snprintf(next, sizeof next, "%s.next", cpath);
    e3g_npz *z = NULL;
    if (e3g_npz_load(kpath, &z, err) != 0)
        return e3g_failwrap(err, "cannot resume (remove %s, or run with --restart)", f->dir);
    int rc = -1;
    int64_t one = 1, sixteen = 16, *it = NULL;
    int32_t *fp = NULL, *chb = NULL;
    double *rows = NULL;
    if (e3g_npz_get_i64(z, "train.iteration", 1, &one, &it, err) != 0 ||
        e3g_npz_get_i32(z, "train.fingerprint", 1, &sixteen, &fp, err) != 0 ||
        e3g_npz_get_i32(z, "train.codes_hash", 1, &sixteen, &chb, err) != 0)
        goto done;
    e3g_hash128 stored, want, have;
    const char *bad = e3g_hash_from_i32(fp, &stored) != 0  ? "train.fingerprint"
                      : e3g_hash_from_i32(chb, &want) != 0 ? "train.codes_hash"
                                                          : NULL;
    if (bad) {
        e3g_fail(err, "%s: key '%s': expected 16 byte values (0..255)", kpath, bad);
        goto done;
    }
    if (!e3g_hash_eq(stored, f->fingerprint)) {
        e3g_fail(err, "%s: key 'train.fingerprint': made with another [train] configuration, "
                 "seed, template or subject list; it is left as it is (remove it, or run with "
                 "--restart to start over)", kpath);
        rc = -2;
        goto done;
    }
    if (it[0] < 0) {
        e3g_fail(err, "%s: key 'train.iteration': %lld, expected >= 0", kpath, (long long)it[0]);
        goto done;
    }
    /* The codes that belong to this checkpoint: codes.npz, or codes.npz.next after a kill
     * between the checkpoint's write and the rename. */
    const char *use = NULL;
    if (e3g_file_exists(cpath) && e3g_hash_file(cpath, &have, err) == 0 && e3g_hash_eq(have, want))
        use = cpath;
    else if (e3g_file_exists(next) && e3g_hash_file(next, &have, err) == 0 &&
             e3g_hash_eq(have, want))
        use = next;
    if (!use) {
        e3g_fail(err, "%s: the code cache %s does not belong to %s (content hash differs); both "
                 "are left as they are (remove them, or run with --restart)", f->dir, cpath, kpath);
        goto done;
    }
    e3g_codecache *cc = NULL;
    if (e3g_codecache_load(use, f->in.subjects->count, ids, f->c.code_channels, f->c.code_size,
                           f->c.code_size, &cc, err) != 0)
        goto done;
    if (e3g_nn_checkpoint_from_npz(z, f->am->P, f->adam, f->ema_dec, err) != 0 ||
        (f->unet &&
         e3g_nn_checkpoint_from_npz_ns(z, "prior.", f->up, f->uadam, f->ema_unet, err) != 0)) {
        e3g_codecache_free(cc);
        e3g_failwrap(err, "%s", kpath);
        goto done;
    }
    int64_t shape[2] = {it[0], M_COLS};
    if (it[0] > 0 && e3g_npz_get_f64(z, "train.metrics", 2, shape, &rows, err) != 0) {
        e3g_codecache_free(cc);
        goto done;
    }
    if (use == next && rename(next, cpath) != 0) {
        e3g_codecache_free(cc);
        e3g_fail(err, "%s: cannot rename to %s", next, cpath);
        goto done;
    }
    e3g_codecache_free(f->cc);
    f->cc = cc;
    f->iter = it[0];
    grow_rows(f, it[0] + 1);
    f->nrows = it[0];
    if (it[0] > 0)
        memcpy(f->rows, rows, (size_t)it[0] * M_COLS * sizeof *rows);
    for (int64_t r = 0; r < f->nrows; r++)
        f->seconds[r] = NAN;
    read_old_seconds(f);
    rc = 0;
done:
    free(it), free(fp), free(chb), free(rows);
    e3g_npz_free(z);
    return rc;
}

/* ------------------------------------------------------------------ setup */

/* The prior's state: UNet (parameters from the run's seed), its Adam (lr set per iteration),
 * the EMA copies of UNet and decoders (decay set per iteration: the ramp-up), the schedule. */
static int prior_new(e3g_fit *f, e3g_err *err)
{
    const e3g_fit_config *c = &f->c;
    if (e3g_diffusion_schedule_init(&f->sched, c->diffusion_T, c->beta_start, c->beta_end) != 0)
        return e3g_fail(err, "[train] diffusion_T = %d, beta_start = %g, beta_end = %g: expected "
                        "betas in (0, 1)", c->diffusion_T, c->beta_start, c->beta_end);
    f->up = e3g_nn_params_create(c->seed ^ 0x756e6574ull);   /* "unet" */
    if (!(f->unet = e3g_unet_create(f->up, "unet", &c->unet, err)))
        return e3g_failwrap(err, "[train] unet_*");
    if (c->prior_center && !(f->cmean = e3g_nn_buffer(f->up, E3G_MODEL_CODE_MEAN, 1,
                                                      c->code_channels, c->code_size,
                                                      c->code_size, 0.0f, err)))
        return e3g_failwrap(err, "[train] prior_center");
    e3g_nn_adam_config ac;
    e3g_nn_adam_config_default(&ac);
    f->uadam = e3g_nn_adam_create(f->up, &ac);
    f->ema_unet = e3g_nn_ema_create(f->up, 1u << c->unet.group, 0.0f);
    f->ema_dec = e3g_nn_ema_create(f->am->P, 1u << E3G_AM_DECODER_GROUP, 0.0f);
    f->unumel = e3g_nn_params_numel(f->up, c->unet.group);
    f->gd = e3g_nn_graph_create(0);
    f->gu = e3g_nn_graph_create(0);
    return 0;
}

e3g_fit *e3g_fit_new(const e3g_fit_config *c, const e3g_fit_inputs *in, const char *out_dir,
                     int restart, e3g_err *err)
{
    const e3g_subjects *subs = in->subjects;
    if (c->views_per_iter > 64)
        return e3g_fail(err, "[train] views_per_iter = %d: at most 64", c->views_per_iter),
               NULL;
    e3g_fit *f = e3g_calloc(1, sizeof *f);
    f->c = *c, f->in = *in;
    snprintf(f->dir, sizeof f->dir, "%s", out_dir);
    f->fingerprint = e3g_fit_fingerprint(c, in->template_hash, in->subjects);
    f->am = e3g_am_new(in->body, in->dense, in->vol, c->code_channels, c->code_size,
                       c->code_size, c->seed, err);
    if (!f->am)
        goto fail;
    f->am->nt.momentum = c->code_stats_momentum;
    e3g_nn_adam_config ac;
    e3g_nn_adam_config_default(&ac);
    f->adam = e3g_nn_adam_create(f->am->P, &ac);
    if (c->prior && prior_new(f, err) != 0)
        goto fail;
    const char **ids = e3g_malloc((size_t)subs->count * sizeof *ids);
    for (int i = 0; i < subs->count; i++)
        ids[i] = subs->s[i].id;
    f->cc = e3g_codecache_new(subs->count, ids, c->code_channels, c->code_size, c->code_size,
                              1e-4f, c->seed, err);
    int ok = f->cc != NULL;
    char kpath[4096];
    path_in(f, CKPT, kpath, sizeof kpath);
    if (ok && restart != 1 && e3g_file_exists(kpath)) {
        int lr = load_checkpoint(f, ids, err);
        if (lr == -2 && restart == 2) {
            e3g_log(E3G_LOG_WARN, "%s: made with another [train] configuration, seed, template "
                    "or subject list; starting over (--restart-stale)", kpath);
            lr = 1;
        }
        ok = lr >= 0;
        if (lr == 0)
            e3g_log(E3G_LOG_INFO, "resuming from %s at iteration %lld", kpath,
                    (long long)f->iter);
    }
    free(ids);
    if (!ok)
        goto fail;
    if (c->vgg_path[0] && !(f->vgg = e3g_vgg_load(c->vgg_path, err)))
        goto fail;
    f->dps = e3g_calloc((size_t)subs->count, sizeof *f->dps);
    f->ndps = e3g_calloc((size_t)subs->count, sizeof *f->ndps);
    f->novel = e3g_calloc((size_t)subs->count, sizeof *f->novel);
    for (int i = 0; i < subs->count; i++) {
        for (int j = 0; in->novel && j < in->novel->count && !f->novel[i]; j++)
            if (!strcmp(in->novel->s[j].id, subs->s[i].id))
                f->novel[i] = &in->novel->s[j];
        if (e3g_deform_pose_prepare(f->am->def, &subs->s[i].pose, &f->dps[i], err) != 0 ||
            (f->novel[i] &&
             e3g_deform_pose_prepare(f->am->def, &f->novel[i]->pose, &f->ndps[i], err) != 0)) {
            e3g_failwrap(err, "subject %s", subs->s[i].id);
            goto fail;
        }
    }
    for (int64_t i = 0; i < f->am->n; i++) {
        int p = in->dense->anchor_part[i];
        f->n_hands += p == E3G_PART_LHAND || p == E3G_PART_RHAND;
        f->n_face += p == E3G_PART_FACE;
    }
    f->g = e3g_nn_graph_create(0);
    f->g2 = e3g_nn_graph_create(0);
    f->ws = e3g_splat_ws_new();
    int64_t n = f->am->n;
    f->S = subs->width;
    f->npix = subs->width * subs->height;
    f->img = e3g_malloc((size_t)f->npix * 3 * sizeof(float));
    f->gt = e3g_malloc((size_t)f->npix * 3 * sizeof(float));
    f->dimg = e3g_malloc((size_t)f->npix * 3 * sizeof(float));
    f->alpha = e3g_malloc((size_t)f->npix * sizeof(float));
    e3g_am_attrs_alloc(&f->attrs, n);
    e3g_am_posed_alloc(&f->posed, n);
    f->vg.pos = e3g_malloc((size_t)n * 3 * sizeof(float));
    f->vg.cov3 = e3g_malloc((size_t)n * 6 * sizeof(float));
    f->vg.opacity = e3g_malloc((size_t)n * sizeof(float));
    f->vg.rgb = e3g_malloc((size_t)n * 3 * sizeof(float));
    f->acc_pos = e3g_malloc((size_t)n * 3 * sizeof(float));
    f->acc_cov = e3g_malloc((size_t)n * 6 * sizeof(float));
    f->acc_op = e3g_malloc((size_t)n * sizeof(float));
    f->acc_rgb = e3g_malloc((size_t)n * 3 * sizeof(float));
    f->doff = e3g_malloc((size_t)n * 3 * sizeof(float));
    f->seed = e3g_malloc((size_t)c->batch * E3G_AM_CHANNELS * n * sizeof(float));
    int64_t numel = e3g_codecache_numel(f->cc);
    f->codes = e3g_malloc((size_t)c->batch * numel * sizeof(float));
    f->m = e3g_malloc((size_t)c->batch * numel * sizeof(float));
    f->v = e3g_malloc((size_t)c->batch * numel * sizeof(float));
    f->steps = e3g_malloc((size_t)c->batch * sizeof *f->steps);
    f->batch = e3g_malloc((size_t)c->batch * sizeof *f->batch);
    f->views = e3g_malloc((size_t)c->batch * sizeof *f->views);
    f->rank = e3g_comm_rank(), f->nranks = e3g_comm_size();      /* mpi */
    f->counts = e3g_malloc((size_t)f->nranks * sizeof *f->counts);
    f->gcounts = e3g_malloc((size_t)f->nranks * sizeof *f->gcounts);
    f->gbuf = e3g_malloc((size_t)c->batch * numel * sizeof(float));
    if (f->unet) {
        f->prior = e3g_calloc((size_t)c->batch * numel, sizeof(float));
        f->urow = e3g_malloc((size_t)c->batch * f->unumel * sizeof(float));
        f->urow_all = f->nranks > 1 ? e3g_malloc((size_t)c->batch * f->unumel * sizeof(float))
                                    : NULL;
        f->eps = e3g_malloc((size_t)numel * sizeof(float));
    }
    return f;
fail:
    e3g_fit_free(f);
    return NULL;
}

void e3g_fit_free(e3g_fit *f)
{
    if (!f)
        return;
    for (int i = 0; f->dps && i < f->in.subjects->count; i++) {
        e3g_deform_pose_release(&f->dps[i]);
        e3g_deform_pose_release(&f->ndps[i]);
    }
    free(f->dps), free(f->ndps), free(f->novel);
    e3g_am_free(f->am);
    e3g_nn_adam_free(f->adam);
    e3g_codecache_free(f->cc);
    e3g_vgg_free(f->vgg);
    e3g_nn_graph_free(f->g);
    e3g_nn_graph_free(f->g2);
    e3g_splat_ws_free(f->ws);
    free(f->rows), free(f->seconds);
    free(f->img), free(f->gt), free(f->dimg), free(f->alpha);
    if (f->attrs.xc)
        e3g_am_attrs_release(&f->attrs);
    if (f->posed.g)
        e3g_am_posed_release(&f->posed);
    free(f->vg.pos), free(f->vg.cov3), free(f->vg.opacity), free(f->vg.rgb);
    free(f->acc_pos), free(f->acc_cov), free(f->acc_op), free(f->acc_rgb), free(f->doff);
    free(f->seed), free(f->codes), free(f->m), free(f->v), free(f->steps), free(f->batch);
    free(f->views);
    free(f->counts), free(f->gcounts), free(f->gbuf);
    e3g_unet_free(f->unet);
    e3g_nn_adam_free(f->uadam);
    e3g_nn_ema_free(f->ema_unet);
    e3g_nn_ema_free(f->ema_dec);
    e3g_nn_params_free(f->up);
    e3g_nn_graph_free(f->gd);
    e3g_nn_graph_free(f->gu);
    free(f->prior), free(f->urow), free(f->urow_all), free(f->eps);
    free(f);
}

/* ------------------------------------------------------------------ random choices */

/* A stream for (seed, iteration, purpose, item). */
static uint64_t stream(const e3g_fit *f, int64_t iter, uint64_t purpose, uint64_t item)
{
    uint64_t s = f->c.seed * 0x9E3779B97F4A7C15ull ^ 0x7261696e; /* "rain" */
    e3g_splitmix64(&s);
    s ^= (uint64_t)iter * 0xBF58476D1CE4E5B9ull;
    e3g_splitmix64(&s);
    s ^= purpose << 32 ^ item;
    e3g_splitmix64(&s);
    return s;
}


static void shuffle(int *a, int n, uint64_t *s)
{
    for (int i = n - 1; i > 0; i--) {
        int j = (int)(e3g_splitmix64(s) % (uint64_t)(i + 1));
        int t = a[i];
        a[i] = a[j], a[j] = t;
    }
}

/* Iteration i's batch: subjects in an order shuffled per epoch (seed, epoch), consecutive
 * batches of it; the last batch of an epoch may be smaller. */
static void choose_batch(e3g_fit *f, int64_t iter)
{
    int S = f->in.subjects->count, B = f->c.batch < S ? f->c.batch : S;
    int64_t per_epoch = (S + B - 1) / B, epoch = iter / per_epoch, k = iter % per_epoch;
    int *order = e3g_malloc((size_t)S * sizeof *order);
    for (int i = 0; i < S; i++)
        order[i] = i;
    uint64_t s = stream(f, epoch, 1, 0);
    shuffle(order, S, &s);
    f->nbatch = 0;
    for (int64_t j = k * B; j < (k + 1) * B && j < S; j++)
        f->batch[f->nbatch++] = order[j];
    free(order);
    for (int b = 0; b < f->nbatch; b++) {
        const e3g_subject *sub = &f->in.subjects->s[f->batch[b]];
        int idx[4096], n = sub->ntrain < 4096 ? sub->ntrain : 4096;
        memcpy(idx, sub->train_idx, (size_t)n * sizeof *idx);
        uint64_t vs = stream(f, iter, 2, (uint64_t)f->batch[b]);
        shuffle(idx, n, &vs);
        for (int j = 0; j < f->c.views_per_iter; j++)
            f->views[b][j] = idx[j % n];
    }
}

/* ------------------------------------------------------------------ ranks (mpi, comm.h)
 * Data parallelism: every rank holds the whole code cache (small at this stage's size; the
 * paper's scale would need true sharding) and runs the same batch schedule; rank r processes the
 * contiguous block [r B / R, (r + 1) B / R) of the batch's B items (decode, renders, code Adam).
 * The graph's gather (train/nn) makes BatchNorm statistics and decoder gradients those of the whole
 * batch, so the decoder steps are the same on every rank; the updated codes are gathered at the
 * end of the iteration so every cache stays identical. Every sum over items is a per-item partial
 * combined in item order, with one rank too: R ranks give the bits of one. */

static int block_lo(int n, int r, int R) { return (int)((int64_t)n * r / R); }

/* counts[r] = rank r's share of n items (contiguous blocks); this rank's block in [*lo, *hi). */
static void split_items(const e3g_fit *f, int n, int *counts, int *lo, int *hi)
{
    for (int r = 0; r < f->nranks; r++)
        counts[r] = block_lo(n, r + 1, f->nranks) - block_lo(n, r, f->nranks);
    *lo = block_lo(n, f->rank, f->nranks), *hi = block_lo(n, f->rank + 1, f->nranks);
}

/* Every rank's rows (in: this rank's counts[rank] rows of len) in item order into out. */
static void gather_rows_f64(e3g_fit *f, const int *counts, const double *in, int64_t len,
                            double *out)
{
    for (int r = 0; r < f->nranks; r++)
        f->gcounts[r] = (int)(counts[r] * len);
    e3g_comm_allgather_f64(in, f->gcounts, out);
}

static void gather_rows_f32(e3g_fit *f, const int *counts, const float *in, int64_t len,
                            float *out)
{
    for (int r = 0; r < f->nranks; r++)
        f->gcounts[r] = (int)(counts[r] * len);
    e3g_comm_allgather_f32(in, f->gcounts, out);
}

/* The decoder graph's gather (e3g_nn_gather_fn): the batch split of f->counts. */
static void graph_gather(void *ctx, const double *in, int local, int64_t len, double *out)
{
    e3g_fit *f = ctx;
    (void)local;
    gather_rows_f64(f, f->counts, in, len, out);
}

/* ------------------------------------------------------------------ losses of one render */

/* Image-space terms beyond the pixel MSE on one view (img, gt H x W x 3): D-SSIM (no VGG
 * weights) or the perceptual loss on a random crop (with them). Adds weight x its gradient to
 * dimg; returns the term's value. */
static double image_term(e3g_fit *f, double weight, uint64_t *rs, e3g_err *err)
{
    int S = f->S;
    e3g_nn_graph *g = f->g2;
    e3g_nn_graph_reset(g);
    int y0 = 0, x0 = 0, cs = S;
    if (f->vgg) {
        /* The reference's crop at 1024^2 (rows r + 20 .. +512, r ~ U{0..255}; columns
         * c = 256 + 256/3 N(0,1) clipped to [0, 512]), scaled to this resolution. */
        cs = S / 2;
        y0 = (int)(e3g_splitmix_unit(rs) * (S / 4 + 1)) + S * 20 / 1024;
        double u1 = e3g_splitmix_unit(rs), u2 = e3g_splitmix_unit(rs);
        double nrm = sqrt(-2.0 * log(u1 > 0 ? u1 : 1e-300)) * cos(2 * M_PI * u2);
        x0 = (int)(S / 4.0 + S / 12.0 * nrm);
        x0 = x0 < 0 ? 0 : x0 > S - cs ? S - cs : x0;
        y0 = y0 > S - cs ? S - cs : y0;
        cs -= cs % 16;
    }
    e3g_nn_tensor *a = e3g_nn_tensor_new(g, 1, 3, cs, cs), *b = e3g_nn_tensor_new(g, 1, 3, cs, cs);
    if (!a || !b)
        return e3g_fail(err, "image loss: %s", e3g_nn_graph_error(g)), NAN;
    a->needs_grad = 1;
    float scale = f->vgg ? 255.0f : 1.0f;
    for (int k = 0; k < 3; k++)
        for (int y = 0; y < cs; y++)
            for (int x = 0; x < cs; x++) {
                int64_t p = ((int64_t)(y + y0) * S + x + x0) * 3 + k;
                float v = f->img[p];
                if (f->vgg)
                    v = v < 0 ? 0 : v > 1 ? 1 : v;
                a->v[((int64_t)k * cs + y) * cs + x] = v * scale;
                b->v[((int64_t)k * cs + y) * cs + x] = f->gt[p] * scale;
            }
    e3g_nn_tensor *l;
    if (f->vgg)
        l = e3g_nn_affine(g, e3g_vgg_distance(g, f->vgg, a, b), (float)weight, 0.0f);
    else
        l = e3g_nn_affine(g, e3g_nn_ssim(g, a, b), (float)(-0.5 * weight), (float)(0.5 * weight));
    if (!l || e3g_nn_backward(g, l, err) != 0)
        return e3g_fail(err, "image loss: %s", e3g_nn_graph_error(g)), NAN;
    for (int k = 0; k < 3; k++)
        for (int y = 0; y < cs; y++)
            for (int x = 0; x < cs; x++) {
                int64_t p = ((int64_t)(y + y0) * S + x + x0) * 3 + k;
                float gr = a->g[((int64_t)k * cs + y) * cs + x] * scale;
                if (f->vgg && (f->img[p] < 0 || f->img[p] > 1))
                    gr = 0; /* the clamp */
                f->dimg[p] += gr;
            }
    return l->v[0];
}

static void add_into(float *acc, const float *x, int64_t n)
{
    for (int64_t i = 0; i < n; i++)
        acc[i] += x[i];
}

static const float WHITE[3] = {1.0f, 1.0f, 1.0f};

/* The loss weights of iteration iter (reference ModelUpdaterHook: halved at loss_halve_at). */
static void weights_at(const e3g_fit *f, int64_t iter, double *pix, double *off, double *per)
{
    double h = f->c.loss_halve_at > 0 && iter >= f->c.loss_halve_at ? 0.5 : 1.0;
    *pix = f->c.pixel_weight * h, *off = f->c.offset_weight * h;
    *per = f->vgg ? f->c.perceptual_weight * h : f->c.dssim_weight;
}

/* The learning-rate factor of iteration it for decoder and UNet: mmcv's linear warm-up over
 * warmup iterations from warmup_ratio, then x decoder_decay from decoder_decay_at. */
static double lr_factor(const e3g_fit *f, int64_t it, int warmup)
{
    const e3g_fit_config *c = &f->c;
    double k = 1.0;
    if (warmup > 0 && it < warmup)
        k *= 1.0 - (1.0 - (double)it / warmup) * (1.0 - c->warmup_ratio);
    if (c->decoder_decay_at > 0 && it >= c->decoder_decay_at)
        k *= c->decoder_decay;
    return k;
}

typedef struct {
    float a, b, clip;          /* the activation clip tanh(a x + b), as nn's norm_tanh */
    const float *raw;
    double *acc;
} cmean_ctx;

static void cmean_range(void *vctx, int64_t begin, int64_t end, int64_t chunk)
{
    (void)chunk;
    const cmean_ctx *x = vctx;
    for (int64_t i = begin; i < end; i++)
        x->acc[i] += x->clip * tanhf(x->a * x->raw[i] + x->b);
}

/* prior_center: the per-texel mean of every subject's activated code under the current running
 * statistics, into f->cmean. Each texel's sum runs over the subjects in order (every rank holds
 * the whole cache: the same bits on every rank and for any thread count). */
static void code_mean(e3g_fit *f)
{
    const e3g_nn_ntanh *nt = &f->am->nt;
    int64_t numel = e3g_codecache_numel(f->cc);
    int S = f->in.subjects->count;
    float s = nt->std / (sqrtf(nt->running->v[1]) + nt->eps);
    float off = nt->mean - nt->running->v[0] * s;
    float *raw = e3g_malloc((size_t)numel * sizeof *raw);
    double *acc = e3g_calloc((size_t)numel, sizeof *acc);
    cmean_ctx x = {s / nt->clip, off / nt->clip, nt->clip, raw, acc};
    for (int i = 0; i < S; i++) {
        e3g_codecache_get(f->cc, i, raw, NULL, NULL);
        e3g_parallel_for(numel, 1 << 14, cmean_range, &x);
    }
    for (int64_t j = 0; j < numel; j++)
        f->cmean->v[j] = (float)(acc[j] / S);
    free(raw), free(acc);
}

/* Step 2 of the reference iteration (§6): the diffusion loss (§7) on the batch's activated codes,
 * the UNet's Adam step, and the gradient on the raw codes kept in f->prior (every code step of
 * the iteration adds it). The activation runs on the batch (its running statistics are updated
 * when update_stats); the UNet runs one item at a time so its gradient is a per-item partial:
 * the rows of every rank are combined in item order, and N ranks give the bits of one. Each
 * item's t and noise come from a stream of (seed, iteration, subject). */
static int diffusion_step(e3g_fit *f, int update_stats, e3g_err *err)
{
    e3g_am *am = f->am;
    int64_t numel = e3g_codecache_numel(f->cc), un = f->unumel;
    int B = f->nbatch, b0 = f->b0, nloc = f->b1 - f->b0, nt = nloc > 0 ? nloc : 1;
    double t0 = e3g_now();
    e3g_nn_graph *gd = f->gd, *gu = f->gu;
    e3g_nn_graph_reset(gd);
    e3g_nn_graph_set_gather(gd, f->nranks > 1 ? graph_gather : NULL, f, nt, nloc, B);
    e3g_nn_tensor *raw = e3g_nn_tensor_zeros(gd, nt, am->c, am->h, am->w), *code = NULL;
    if (raw) {
        raw->needs_grad = 1;
        memcpy(raw->v, f->codes + (int64_t)b0 * numel, (size_t)nloc * numel * sizeof(float));
        code = e3g_nn_norm_tanh(gd, raw, &am->nt, update_stats);
    }
    float *dcode = e3g_calloc((size_t)nt * numel, sizeof *dcode);
    double *lp = e3g_calloc((size_t)B * 2, sizeof *lp), *lall = lp + B;
    int rc = -1;
    if (!code) {
        e3g_fail(err, "diffusion: %s", e3g_nn_graph_error(gd));
        goto done;
    }
    /* fitting iterations change the codes: a new mean each time; prior-only ones do not (codes
     * and statistics frozen): the first one of this process computes it, the rest reuse it */
    if (f->cmean && (update_stats || !f->cmean_frozen)) {
        code_mean(f);
        f->cmean_frozen = !update_stats;
    }
    /* the loss is a mean over the batch; diffusion_loss carries the reference's scale 20 */
    float scale = (float)(f->c.diffusion_weight / 20.0) / (float)B;
    for (int b = b0; b < b0 + nloc; b++) {
        e3g_nn_graph_reset(gu);
        e3g_nn_tensor *x0 = e3g_nn_tensor_new(gu, 1, am->c, am->h, am->w);
        if (!x0) {
            e3g_fail(err, "diffusion: %s", e3g_nn_graph_error(gu));
            goto done;
        }
        x0->needs_grad = 1;
        memcpy(x0->v, code->v + (int64_t)(b - b0) * numel, (size_t)numel * sizeof(float));
        if (f->cmean) /* a constant: the gradient on the code is the gradient on x0 */
            for (int64_t j = 0; j < numel; j++)
                x0->v[j] -= f->cmean->v[j];
        int t;
        e3g_diffusion_rng r;
        e3g_diffusion_rng_seed(&r, stream(f, f->iter, 20, (uint64_t)f->batch[b]));
        e3g_diffusion_draw(&r, &f->sched, 1, numel, &t, f->eps);
        e3g_nn_tensor *loss = e3g_nn_affine(gu, e3g_diffusion_loss(gu, &f->sched, f->unet, x0,
                                                                   &t, f->eps), scale, 0.0f);
        e3g_nn_params_zero_grad(f->up);
        if (!loss || e3g_nn_backward(gu, loss, err) != 0) {
            e3g_fail(err, "diffusion: %s", e3g_nn_graph_error(gu));
            goto done;
        }
        memcpy(dcode + (int64_t)(b - b0) * numel, x0->g, (size_t)numel * sizeof(float));
        float *row = f->urow + (int64_t)(b - b0) * un;
        for (int i = 0, o = 0; i < e3g_nn_params_count(f->up); i++) {
            const e3g_nn_tensor *p = e3g_nn_params_tensor(f->up, i);
            if (e3g_nn_params_group(f->up, i) != f->c.unet.group)
                continue;
            memcpy(row + o, p->g, (size_t)e3g_nn_numel(p) * sizeof(float));
            o += (int)e3g_nn_numel(p);
        }
        lp[b] = loss->v[0];
    }
    /* mpi: every rank's per-item rows, then the sum in item order on every rank */
    const float *rows = f->urow;
    if (f->nranks > 1) {
        gather_rows_f32(f, f->counts, f->urow, un, f->urow_all);
        rows = f->urow_all;
    }
    for (int i = 0, o = 0; i < e3g_nn_params_count(f->up); i++) {
        e3g_nn_tensor *p = e3g_nn_params_tensor(f->up, i);
        if (e3g_nn_params_group(f->up, i) != f->c.unet.group)
            continue;
        int64_t k = e3g_nn_numel(p);
        memcpy(p->g, rows + o, (size_t)k * sizeof(float));
        for (int b = 1; b < B; b++) {
            const float *src = rows + (int64_t)b * un + o;
            for (int64_t j = 0; j < k; j++)
                p->g[j] += src[j];
        }
        o += (int)k;
    }
    e3g_nn_adam_set_lr(f->uadam, f->c.unet.group,
                       (float)(f->c.unet_lr * lr_factor(f, f->iter, f->c.unet_warmup)));
    e3g_nn_adam_step(f->uadam);
    /* the gradient on the raw codes through the activation */
    if (e3g_nn_backward_seed(gd, code, dcode, err) != 0 || e3g_nn_graph_error(gd)[0]) {
        e3g_fail(err, "diffusion: %s", e3g_nn_graph_error(gd));
        goto done;
    }
    memcpy(f->prior + (int64_t)b0 * numel, raw->g, (size_t)nloc * numel * sizeof(float));
    gather_rows_f64(f, f->counts, lp + b0, 1, lall);
    f->dloss = 0;
    for (int b = 0; b < B; b++)
        f->dloss += lall[b];
    rc = 0;
done:
    free(dcode), free(lp);
    e3g_nn_graph_set_gather(gd, NULL, NULL, 0, 0, 0);
    f->t.prior += e3g_now() - t0;
    return rc;
}

/* The EMA of UNet and decoders after iteration f->iter (mmgen's ramp-up: items seen
 * n = (iter + 1) x batch, half-life n_h = min(1000 ema_kimg, ema_rampup x n) items,
 * decay 0.5^(batch / n_h)). Buffers (BatchNorm and code statistics) are not averaged: the EMA
 * model uses the live ones. */
static void ema_step(e3g_fit *f)
{
    const e3g_fit_config *c = &f->c;
    double n = (double)(f->iter + 1) * c->batch, nh = 1000.0 * c->ema_kimg;
    if (c->ema_rampup > 0 && c->ema_rampup * n < nh)
        nh = c->ema_rampup * n;
    float beta = (float)pow(0.5, c->batch / (nh > 1e-8 ? nh : 1e-8));
    e3g_nn_ema_set_decay(f->ema_unet, beta);
    e3g_nn_ema_set_decay(f->ema_dec, beta);
    e3g_nn_ema_update(f->ema_unet);
    e3g_nn_ema_update(f->ema_dec);
}

/* One code step (final: also the decoder): decode the batch, render views group, k, k + G, ...
 * of every subject, backpropagate, step the optimisers. */
static int code_step(e3g_fit *f, int group, int final, int update_stats, e3g_err *err)
{
    const e3g_fit_config *c = &f->c;
    e3g_am *am = f->am;
    int64_t n = am->n, numel = e3g_codecache_numel(f->cc);
    int B = f->nbatch, G = c->view_groups, per = c->views_per_iter / G;
    /* mpi: this rank decodes its items [b0, b1) (one zero padding item when it has none: the
     * collective ops still run), the gather joining the other ranks' items */
    int b0 = f->b0, nloc = f->b1 - f->b0, nt = nloc > 0 ? nloc : 1;
    double t0 = e3g_now();
    e3g_nn_graph_reset(f->g);
    e3g_nn_graph_set_gather(f->g, f->nranks > 1 ? graph_gather : NULL, f, nt, nloc, B);
    e3g_nn_tensor *raw = e3g_nn_tensor_zeros(f->g, nt, am->c, am->h, am->w);
    if (!raw)
        return e3g_fail(err, "decode: %s", e3g_nn_graph_error(f->g));
    raw->needs_grad = 1;
    memcpy(raw->v, f->codes + (int64_t)b0 * numel, (size_t)nloc * numel * sizeof(float));
    if (nloc == 0)
        memset(f->seed, 0, (size_t)E3G_AM_CHANNELS * n * sizeof(float));
    e3g_nn_tensor *sampled = e3g_am_decode(f->g, am, raw, 1, update_stats, NULL);
    if (!sampled)
        return e3g_fail(err, "decode: %s", e3g_nn_graph_error(f->g));
    f->t.decode += e3g_now() - t0;
    double wpix, woff, wimg;
    weights_at(f, f->iter, &wpix, &woff, &wimg);
    /* BASE.loss: k = 1 - exp(-loss_coef x views x pixels), loss_coef = 0.1 / pixels */
    double kk = 1.0 - exp(-0.1 * c->views_per_iter);
    double count = (double)B * per * f->npix * 3;
    double cpix = 3.0 * kk * wpix / count;
    /* offset regulariser: mean over all, plus over hands, plus over face (B x N_sel x 3) */
    int64_t nh = f->n_hands, nf = f->n_face;
    /* mpi: per-item loss partials (pixel, offset, image), combined in item order below */
    double *lp = e3g_calloc((size_t)B * 3, sizeof *lp), *lall = e3g_calloc((size_t)B * 3,
                                                                           sizeof *lall);
    int rc = -1;
    for (int b = b0; b < b0 + nloc; b++) {
        const e3g_subject *sub = &f->in.subjects->s[f->batch[b]];
        double off_sum = 0, img_sum = 0, pix_sum = 0;
        double t1 = e3g_now();
        e3g_am_attrs_from_sampled(am, sampled, b - b0, &f->attrs);
        const e3g_deform_pose *dp = &f->dps[f->batch[b]];
        if (e3g_am_pose(am, &f->attrs, dp, &f->posed, err) != 0) {
            e3g_failwrap(err, "subject %s", sub->id);
            goto done;
        }
        f->t.deform += e3g_now() - t1;
        memset(f->acc_pos, 0, (size_t)n * 3 * sizeof(float));
        memset(f->acc_cov, 0, (size_t)n * 6 * sizeof(float));
        memset(f->acc_op, 0, (size_t)n * sizeof(float));
        memset(f->acc_rgb, 0, (size_t)n * 3 * sizeof(float));
        uint64_t rs = stream(f, f->iter, 3 + (uint64_t)group, (uint64_t)f->batch[b]);
        for (int j = 0; j < per; j++) {
            int v = f->views[b][group + j * G];
            const e3g_camera *cam = &sub->cams[v];
            double t2 = e3g_now();
            if (e3g_splat_forward(f->ws, cam, f->posed.g, WHITE, f->img, NULL, NULL, err) != 0) {
                e3g_failwrap(err, "subject %s view %d", sub->id, v);
                goto done;
            }
            f->t.render_fwd += e3g_now() - t2;
            e3g_subject_image(f->in.subjects, sub, v, f->gt);
            for (int64_t p = 0; p < (int64_t)f->npix * 3; p++) {
                double d = (double)f->img[p] - f->gt[p];
                pix_sum += d * d;
                f->dimg[p] = (float)(2.0 * cpix * d);
            }
            if (j == 0 && wimg > 0) {
                double w = f->vgg ? wimg : wimg / B; /* perceptual: sum over the batch */
                double tv = image_term(f, w, &rs, err);
                if (isnan(tv))
                    goto done;
                img_sum += tv;
            }
            double t3 = e3g_now();
            if (e3g_splat_backward(f->ws, cam, f->posed.g, WHITE, f->dimg, NULL, &f->vg, err) !=
                0) {
                e3g_failwrap(err, "subject %s view %d", sub->id, v);
                goto done;
            }
            add_into(f->acc_pos, f->vg.pos, n * 3);
            add_into(f->acc_cov, f->vg.cov3, n * 6);
            add_into(f->acc_op, f->vg.opacity, n);
            add_into(f->acc_rgb, f->vg.rgb, n * 3);
            f->t.render_bwd += e3g_now() - t3;
        }
        double t4 = e3g_now();
        for (int64_t i = 0; i < n; i++) {
            int p = am->dense->anchor_part[i];
            double w = 1.0 / ((double)B * n * 3);
            if ((p == E3G_PART_LHAND || p == E3G_PART_RHAND) && nh)
                w += 1.0 / ((double)B * nh * 3);
            if (p == E3G_PART_FACE && nf)
                w += 1.0 / ((double)B * nf * 3);
            for (int k = 0; k < 3; k++) {
                double o = f->attrs.offset[3 * i + k];
                off_sum += w * o * o;
                f->doff[3 * i + k] = (float)(woff * 2.0 * w * o);
            }
        }
        if (e3g_am_pose_backward(am, &f->attrs, dp, &f->posed, f->acc_pos, f->acc_cov,
                                 f->acc_op, f->acc_rgb, f->doff,
                                 f->seed + (int64_t)(b - b0) * E3G_AM_CHANNELS * n, err) != 0) {
            e3g_failwrap(err, "subject %s", sub->id);
            goto done;
        }
        f->t.deform += e3g_now() - t4;
        lp[3 * b] = pix_sum, lp[3 * b + 1] = off_sum, lp[3 * b + 2] = img_sum;
    }
    double t5 = e3g_now();
    e3g_nn_params_zero_grad(am->P);
    if (e3g_nn_backward_seed(f->g, sampled, f->seed, err) != 0) {
        e3g_failwrap(err, "decoder backward");
        goto done;
    }
    if (e3g_nn_graph_error(f->g)[0]) { /* a gather inside backward failed */
        e3g_fail(err, "decoder backward: %s", e3g_nn_graph_error(f->g));
        goto done;
    }
    f->t.decoder_bwd += e3g_now() - t5;
    double t6 = e3g_now();
    int64_t it = f->iter;
    float clr = c->code_lr_switch > 0 && it >= c->code_lr_switch ? c->code_lr_late : c->code_lr;
    for (int b = b0; b < b0 + nloc; b++) {
        int64_t o = (int64_t)b * numel;
        float *gr = raw->g + (o - (int64_t)b0 * numel);
        /* the stale diffusion gradient joins every code step (reference §6), weighted by
         * prior_code_weight (1 in the reference, where w * g == g exactly; 0 adds nothing) */
        if (f->unet && c->prior_code_weight != 0.0f) {
            float w = c->prior_code_weight;
            for (int64_t j = 0; j < numel; j++)
                gr[j] += w * f->prior[o + j];
        }
        e3g_nn_adam_update(f->codes + o, gr, f->m + o, f->v + o, numel, f->steps[b], clr, 0.9f,
                           0.999f, 1e-8f);
        f->steps[b]++;
    }
    if (final) {
        double lr = c->decoder_lr * lr_factor(f, it, c->warmup);
        e3g_nn_adam_set_lr(f->adam, E3G_AM_DECODER_GROUP, (float)lr);
        e3g_nn_adam_step(f->adam);
    }
    f->t.optim += e3g_now() - t6;
    /* mpi: the batch's losses, per-item partials of every rank in item order */
    gather_rows_f64(f, f->counts, lp + 3 * b0, 3, lall);
    double pix_sum = 0, off_sum = 0, img_sum = 0;
    for (int b = 0; b < B; b++)
        pix_sum += lall[3 * b], off_sum += lall[3 * b + 1], img_sum += lall[3 * b + 2];
    double pix = pix_sum / count;
    f->loss_sum[0] = pix, f->loss_sum[1] = off_sum, f->loss_sum[2] = img_sum;
    f->loss_sum[3] = 3.0 * kk * wpix * pix + woff * off_sum + img_sum;
    rc = 0;
done:
    free(lp), free(lall);
    e3g_nn_graph_set_gather(f->g, NULL, NULL, 0, 0, 0);
    return rc;
}

int e3g_fit_iteration(e3g_fit *f, e3g_fit_times *t, e3g_err *err)
{
    double t0 = e3g_now();
    memset(&f->t, 0, sizeof f->t);
    choose_batch(f, f->iter);
    split_items(f, f->nbatch, f->counts, &f->b0, &f->b1);   /* mpi */
    int64_t numel = e3g_codecache_numel(f->cc);
    for (int b = 0; b < f->nbatch; b++) {
        int64_t o = (int64_t)b * numel;
        e3g_codecache_get(f->cc, f->batch[b], f->codes + o, f->m + o, f->v + o);
        f->steps[b] = f->cc->step[f->batch[b]];
    }
    /* Past [train] iterations: the prior alone on the fitted codes (prior_iterations), which
     * leaves codes, decoders and the code statistics as they are. */
    int prior_only = f->iter >= f->c.iterations;
    f->dloss = NAN;
    if (f->unet && diffusion_step(f, !prior_only, err) != 0)
        return -1;
    if (prior_only) {
        ema_step(f);
        f->t.total = e3g_now() - t0;
        if (t)
            *t = f->t;
        return 0;
    }
    int inner = f->c.inner_switch > 0 && f->iter >= f->c.inner_switch ? f->c.inner_steps_late
                                                                       : f->c.inner_steps;
    /* The code statistics are updated once per iteration: by the diffusion step with a prior,
     * else by the first code step. */
    int upd = !f->unet;
    for (int k = 0; k < inner; k++)
        if (code_step(f, k, 0, upd && k == 0, err) != 0)
            return -1;
    if (code_step(f, f->c.view_groups - 1, 1, upd && inner == 0, err) != 0)
        return -1;
    if (f->nranks > 1) { /* mpi: every rank's updated items, so every cache stays identical */
        float *arr[3] = {f->codes, f->m, f->v};
        for (int k = 0; k < 3; k++) {
            gather_rows_f32(f, f->counts, arr[k] + (int64_t)f->b0 * numel, numel, f->gbuf);
            memcpy(arr[k], f->gbuf, (size_t)f->nbatch * numel * sizeof(float));
        }
        double *st = e3g_malloc((size_t)f->nbatch * 2 * sizeof *st), *all = st + f->nbatch;
        for (int b = f->b0; b < f->b1; b++)
            st[b - f->b0] = (double)f->steps[b];
        gather_rows_f64(f, f->counts, st, 1, all);
        for (int b = 0; b < f->nbatch; b++)
            f->steps[b] = (int64_t)all[b];
        free(st);
    }
    for (int b = 0; b < f->nbatch; b++) {
        int64_t o = (int64_t)b * numel;
        e3g_codecache_put(f->cc, f->batch[b], f->codes + o, f->m + o, f->v + o);
        f->cc->step[f->batch[b]] = f->steps[b];
    }
    if (f->unet)
        ema_step(f);
    f->t.total = e3g_now() - t0;
    if (t)
        *t = f->t;
    return 0;
}

/* ------------------------------------------------------------------ evaluation */

/* Decodes subject i in eval mode into f->attrs; code (numel) receives the activated code when
 * non-NULL. */
static int decode_eval(e3g_fit *f, int i, float *code, e3g_err *err)
{
    e3g_nn_graph_reset(f->g);
    e3g_nn_graph_set_record(f->g, 0);
    e3g_nn_tensor *raw = e3g_nn_tensor_new(f->g, 1, f->am->c, f->am->h, f->am->w), *act = NULL;
    if (raw)
        e3g_codecache_get(f->cc, i, raw->v, NULL, NULL);
    e3g_nn_tensor *sampled = raw ? e3g_am_decode(f->g, f->am, raw, 0, 0, &act) : NULL;
    e3g_nn_graph_set_record(f->g, 1);
    if (!sampled)
        return e3g_fail(err, "decode: %s", e3g_nn_graph_error(f->g));
    e3g_am_attrs_from_sampled(f->am, sampled, 0, &f->attrs);
    if (code)
        memcpy(code, act->v, (size_t)e3g_codecache_numel(f->cc) * sizeof(float));
    return 0;
}

static double image_ssim(e3g_fit *f)
{
    int S = f->S;
    e3g_nn_graph *g = f->g2;
    e3g_nn_graph_reset(g);
    e3g_nn_graph_set_record(g, 0);
    e3g_nn_tensor *a = e3g_nn_tensor_new(g, 1, 3, S, S), *b = e3g_nn_tensor_new(g, 1, 3, S, S);
    for (int k = 0; k < 3; k++)
        for (int64_t p = 0; p < f->npix; p++) {
            float v = f->img[p * 3 + k];
            a->v[k * f->npix + p] = v < 0 ? 0 : v > 1 ? 1 : v;
            b->v[k * f->npix + p] = f->gt[p * 3 + k];
        }
    e3g_nn_tensor *s = e3g_nn_ssim(g, a, b);
    e3g_nn_graph_set_record(g, 1);
    return s ? s->v[0] : NAN;
}

static double image_psnr(const e3g_fit *f)
{
    double se = 0;
    for (int64_t p = 0; p < (int64_t)f->npix * 3; p++) {
        double v = f->img[p];
        v = v < 0 ? 0 : v > 1 ? 1 : v;
        se += (v - f->gt[p]) * (v - f->gt[p]);
    }
    double mse = se / ((double)f->npix * 3);
    return mse > 0 ? 10.0 * log10(1.0 / mse) : 100.0;
}

/* Renders the posed avatar in f->posed from view v of `set`'s subject `sub` into f->img and
 * its ground truth into f->gt. */
static int render_view(e3g_fit *f, const e3g_subjects *set, const e3g_subject *sub, int v,
                       e3g_err *err)
{
    if (e3g_splat_forward(f->ws, &sub->cams[v], f->posed.g, WHITE, f->img, NULL, NULL, err) != 0)
        return -1;
    e3g_subject_image(set, sub, v, f->gt);
    return 0;
}

/* Metrics of subject i (decoded into f->attrs): held-out views of its own pose, and of its novel
 * pose from the same held-out cameras. */
static int eval_subject(e3g_fit *f, int i, double *psnr, double *ssim, double *npsnr,
                        double *nssim, e3g_err *err)
{
    const e3g_subject *sub = &f->in.subjects->s[i], *nov = f->novel[i];
    int nv = 0;
    *psnr = *ssim = 0;
    if (e3g_am_pose(f->am, &f->attrs, &f->dps[i], &f->posed, err) != 0)
        goto fail;
    for (int v = 0; v < sub->nviews; v++) {
        if (!sub->heldout[v])
            continue;
        if (render_view(f, f->in.subjects, sub, v, err) != 0)
            goto fail;
        *psnr += image_psnr(f), *ssim += image_ssim(f), nv++;
    }
    *psnr /= nv, *ssim /= nv;
    *npsnr = *nssim = NAN;
    if (nov) {
        if (e3g_am_pose(f->am, &f->attrs, &f->ndps[i], &f->posed, err) != 0)
            goto fail;
        *npsnr = *nssim = 0;
        int nn = 0;
        for (int v = 0; v < nov->nviews; v++) {
            if (!nov->heldout[v])
                continue;
            if (render_view(f, f->in.novel, nov, v, err) != 0)
                goto fail;
            *npsnr += image_psnr(f), *nssim += image_ssim(f), nn++;
        }
        *npsnr /= nn, *nssim /= nn;
    }
    return 0;
fail:
    return e3g_failwrap(err, "evaluating %s", sub->id);
}

int e3g_fit_final_eval(e3g_fit *f, e3g_fit_eval *ev, e3g_err *err)
{
    if (f->nrows > 0 && f->rows[(f->nrows - 1) * M_COLS + M_ITER] == (double)f->iter &&
        !isnan(f->rows[(f->nrows - 1) * M_COLS + M_PSNR])) {
        const double *row = f->rows + (f->nrows - 1) * M_COLS;
        ev->psnr = row[M_PSNR], ev->ssim = row[M_SSIM];
        ev->novel_psnr = row[M_NPSNR], ev->novel_ssim = row[M_NSSIM];
        return 0;
    }
    return e3g_fit_evaluate(f, ev, err);
}

int e3g_fit_evaluate(e3g_fit *f, e3g_fit_eval *ev, e3g_err *err)
{
    /* mpi: each rank evaluates its block of subjects; the per-subject rows are gathered and
     * summed in subject order */
    int S = f->in.subjects->count, lo, hi;
    int *counts = e3g_malloc((size_t)f->nranks * sizeof *counts);
    split_items(f, S, counts, &lo, &hi);
    double *mine = e3g_malloc((size_t)(hi - lo + 1) * 4 * sizeof *mine);
    double *rows = e3g_malloc((size_t)S * 4 * sizeof *rows);
    for (int i = lo; i < hi; i++) {
        double *r = mine + (int64_t)(i - lo) * 4;
        if (decode_eval(f, i, NULL, err) != 0 ||
            eval_subject(f, i, &r[0], &r[1], &r[2], &r[3], err) != 0) {
            free(counts), free(mine), free(rows);
            return -1;
        }
    }
    gather_rows_f64(f, counts, mine, 4, rows);
    double s[4] = {0, 0, 0, 0};
    int nn = 0;
    for (int i = 0; i < S; i++) {
        const double *r = rows + (int64_t)i * 4;
        s[0] += r[0], s[1] += r[1];
        if (!isnan(r[2]))
            s[2] += r[2], s[3] += r[3], nn++;
    }
    free(counts), free(mine), free(rows);
    ev->psnr = s[0] / S, ev->ssim = s[1] / S;
    ev->novel_psnr = nn ? s[2] / nn : NAN, ev->novel_ssim = nn ? s[3] / nn : NAN;
    return 0;
}

/* ------------------------------------------------------------------ outputs */

static int write_metrics(e3g_fit *f, e3g_err *err)
{
    size_t cap = 256 + (size_t)f->nrows * 200, len = 0;
    char *buf = e3g_malloc(cap);
    for (int k = 0; k < M_COLS; k++)
        len += (size_t)snprintf(buf + len, cap - len, "%s,", metric_names[k]);
    len += (size_t)snprintf(buf + len, cap - len, "iterations_per_s\n");
    for (int64_t r = 0; r < f->nrows; r++) {
        const double *row = f->rows + r * M_COLS;
        len += (size_t)snprintf(buf + len, cap - len, "%lld", (long long)row[M_ITER]);
        for (int k = 1; k < M_COLS; k++)
            len += (size_t)(isnan(row[k]) ? snprintf(buf + len, cap - len, ",")
                                          : snprintf(buf + len, cap - len, ",%.9g", row[k]));
        len += (size_t)(isnan(f->seconds[r]) || f->seconds[r] <= 0
                            ? snprintf(buf + len, cap - len, ",\n")
                            : snprintf(buf + len, cap - len, ",%.4f\n", 1.0 / f->seconds[r]));
    }
    char path[4096];
    path_in(f, "metrics.csv", path, sizeof path);
    int rc = e3g_write_file_atomic(path, buf, len, err);
    free(buf);
    return rc;
}

static int write_plot(e3g_fit *f, e3g_err *err)
{
    int64_t n = f->nrows;
    if (n < 1)
        return 0;
    double *x = e3g_malloc((size_t)n * sizeof *x), *ys[5];
    for (int k = 0; k < 5; k++)
        ys[k] = e3g_malloc((size_t)n * sizeof *ys[k]);
    for (int64_t r = 0; r < n; r++) {
        const double *row = f->rows + r * M_COLS;
        x[r] = row[M_ITER];
        ys[0][r] = row[M_LOSS], ys[1][r] = row[M_PIXEL], ys[2][r] = row[M_PSNR];
        ys[3][r] = row[M_NPSNR], ys[4][r] = row[M_DIFF];
    }
    /* PSNR is evaluated every eval_every iterations: straight lines between the evaluations. */
    for (int k = 2; k < 4; k++) {
        int64_t prev = -1;
        for (int64_t r = 0; r < n; r++) {
            if (isnan(ys[k][r]))
                continue;
            for (int64_t q = prev + 1; prev >= 0 && q < r; q++)
                ys[k][q] = ys[k][prev] + (ys[k][r] - ys[k][prev]) * (double)(q - prev) / (r - prev);
            prev = r;
        }
    }
    e3g_plot_series se[5] = {
        {"loss", ys[0], 0},
        {"pixel mse", ys[1], 0},
        {"held-out psnr (dB)", ys[2], 1},
    };
    int ns = 3;
    if (f->in.novel)
        se[ns++] = (e3g_plot_series){"novel-pose psnr (dB)", ys[3], 1};
    if (f->unet)
        se[ns++] = (e3g_plot_series){"diffusion loss", ys[4], 0};
    char path[4096];
    path_in(f, "loss.png", path, sizeof path);
    int rc = e3g_plot_write(path, 960, 540, "e3g-train", x, (int)n, se, ns, 1, err);
    free(x);
    for (int k = 0; k < 5; k++)
        free(ys[k]);
    return rc;
}

/* fit/<id>.png: rows of held-out ground truth | render (and one of the novel pose). */
static int write_fit_image(e3g_fit *f, int i, e3g_err *err)
{
    const e3g_subject *sub = &f->in.subjects->s[i], *nov = f->novel[i];
    int S = f->S, rows = 0, maxr = f->c.fit_image_views + (nov ? 1 : 0);
    float *sheet = e3g_malloc((size_t)maxr * S * 2 * S * 3 * sizeof(float));
    int rc = -1;
    for (int pass = 0; pass < 2; pass++) {
        const e3g_subject *s = pass ? nov : sub;
        if (!s)
            break;
        if (e3g_am_pose(f->am, &f->attrs, pass ? &f->ndps[i] : &f->dps[i], &f->posed, err) != 0)
            goto done;
        /* The novel pose from its second held-out camera (a side view shows a bent knee). */
        int skip = pass ? 1 : 0;
        for (int v = 0; v < s->nviews && rows < maxr; v++) {
            if (!s->heldout[v] || (pass && skip-- > 0))
                continue;
            if (!pass && rows >= f->c.fit_image_views)
                break;
            if (render_view(f, pass ? f->in.novel : f->in.subjects, s, v, err) != 0)
                goto done;
            for (int y = 0; y < S; y++)
                for (int x = 0; x < S; x++)
                    for (int k = 0; k < 3; k++) {
                        float r = f->img[((int64_t)y * S + x) * 3 + k];
                        r = r < 0 ? 0 : r > 1 ? 1 : r;
                        int64_t o = (((int64_t)rows * S + y) * 2 * S + x) * 3 + k;
                        sheet[o] = f->gt[((int64_t)y * S + x) * 3 + k];
                        sheet[o + (int64_t)S * 3] = r;
                    }
            rows++;
            if (pass)
                break;
        }
    }
    char path[4096];
    snprintf(path, sizeof path, "%s/fit/%s.png", f->dir, sub->id);
    rc = rows > 0 ? e3g_image_write(path, sheet, 2 * S, rows * S, 3, err) : 0;
done:
    free(sheet);
    return rc;
}

static int write_avatars(e3g_fit *f, e3g_err *err)
{
    char dir[3100];
    snprintf(dir, sizeof dir, "%s/fit", f->dir);
    if (e3g_mkdirs(dir, err) != 0)
        return -1;
    e3g_avatar *av = e3g_avatar_alloc(f->am->c, f->am->h, f->am->w, f->am->n);
    av->template_hash = f->in.template_hash;
    int rc = 0;
    for (int i = 0; i < f->in.subjects->count && rc == 0; i++) {
        char path[4096];
        snprintf(path, sizeof path, "%s/%s.npz", dir, f->in.subjects->s[i].id);
        rc = decode_eval(f, i, av->code, err);
        if (rc == 0) {
            e3g_am_attrs_to_avatar(&f->attrs, av);
            rc = e3g_avatar_save(av, path, err);
        }
        if (rc == 0)
            rc = write_fit_image(f, i, err);
    }
    e3g_avatar_free(av);
    return rc;
}

/* ------------------------------------------------------------------ the run */

int e3g_fit_run(e3g_fit *f, volatile int *stop, e3g_err *err)
{
    const e3g_fit_config *c = &f->c;
    int main_rank = f->rank == 0;   /* mpi: only rank 0 writes files */
    if (main_rank && e3g_mkdirs(f->dir, err) != 0)
        return -1;
    /* the fitting iterations, then (with a prior) the prior-only ones */
    int64_t total = c->iterations + (f->unet ? c->prior_iterations : 0);
    e3g_progress *pr = e3g_progress_begin("iterations", total);
    double last_psnr = NAN;   /* for the progress line */
    for (int64_t r = 0; r < f->nrows; r++)
        if (!isnan(f->rows[r * M_COLS + M_PSNR]))
            last_psnr = f->rows[r * M_COLS + M_PSNR];
    e3g_progress_resume(pr, f->iter < total ? f->iter : total);
    while (f->iter < total) {
        int stopping = stop && *stop;
        e3g_comm_bcast(&stopping, sizeof stopping, 0);   /* mpi: rank 0's flag decides */
        if (stopping) {
            e3g_progress_end(pr);
            e3g_log(E3G_LOG_INFO, "stopping at iteration %lld: writing the checkpoint",
                    (long long)f->iter);
            if (main_rank && (save_checkpoint(f, err) != 0 || write_metrics(f, err) != 0))
                return -1;
            return 1;
        }
        double t0 = e3g_now();
        if (e3g_fit_iteration(f, NULL, err) != 0) {
            e3g_progress_end(pr);
            return e3g_failwrap(err, "iteration %lld", (long long)f->iter);
        }
        f->iter++;
        grow_rows(f, f->nrows + 1);
        double *row = f->rows + f->nrows * M_COLS;
        row[M_ITER] = (double)f->iter;
        int fitting = f->iter <= c->iterations;
        for (int k = M_LOSS; k < M_COLS; k++)
            row[k] = NAN;
        if (fitting) {
            row[M_LOSS] = f->loss_sum[3], row[M_PIXEL] = f->loss_sum[0];
            row[M_OFFSET] = f->loss_sum[1], row[M_IMAGE] = f->loss_sum[2];
        }
        row[M_DIFF] = f->dloss;
        int last = f->iter == total;
        /* Rows hold evaluations at multiples of eval_every only (or at the end of the fitting
         * when eval_every is 0), so a run stopped early and resumed has the same history; the
         * prior-only iterations change no avatar and are not evaluated. */
        if (fitting &&
            (c->eval_every > 0 ? f->iter % c->eval_every == 0 : f->iter == c->iterations)) {
            e3g_fit_eval ev;
            if (e3g_fit_evaluate(f, &ev, err) != 0) {
                e3g_progress_end(pr);
                return -1;
            }
            row[M_PSNR] = ev.psnr, row[M_SSIM] = ev.ssim;
            row[M_NPSNR] = ev.novel_psnr, row[M_NSSIM] = ev.novel_ssim;
            e3g_log(E3G_LOG_INFO, "iteration %lld: loss %.5f, held-out PSNR %.2f dB, SSIM %.4f%s",
                    (long long)f->iter, row[M_LOSS], ev.psnr, ev.ssim,
                    isnan(ev.novel_psnr) ? "" : " (novel pose below)");
            if (!isnan(ev.novel_psnr))
                e3g_log(E3G_LOG_INFO, "iteration %lld: novel-pose PSNR %.2f dB, SSIM %.4f",
                        (long long)f->iter, ev.novel_psnr, ev.novel_ssim);
        }
        f->seconds[f->nrows] = e3g_now() - t0;
        f->nrows++;
        if (!isnan(row[M_PSNR]))
            last_psnr = row[M_PSNR];
        char dl[64] = "";
        if (f->unet)
            snprintf(dl, sizeof dl, ", diffusion %.4f", row[M_DIFF]);
        if (!fitting)
            e3g_progress_note(pr, "prior only%s", dl);
        else if (isnan(last_psnr))
            e3g_progress_note(pr, "loss %.4f%s", row[M_LOSS], dl);
        else
            e3g_progress_note(pr, "loss %.4f, held-out PSNR %.2f dB%s", row[M_LOSS], last_psnr,
                              dl);
        e3g_progress_add(pr, 1);
        if (main_rank &&
            ((c->checkpoint_every > 0 && f->iter % c->checkpoint_every == 0) || last)) {
            if (save_checkpoint(f, err) != 0 || write_metrics(f, err) != 0 ||
                write_plot(f, err) != 0) {
                e3g_progress_end(pr);
                return -1;
            }
        }
    }
    e3g_progress_end(pr);
    if (main_rank && (save_checkpoint(f, err) != 0 || write_metrics(f, err) != 0 ||
                      write_plot(f, err) != 0 || write_avatars(f, err) != 0))
        return -1;
    return 0;
}

/* edit_main.c — the `e3g-edit` program: part masks as PNG, attribute transfer between avatar
 * files, local edits (direct attribute changes, texture optimisation to a target image), and the
 * driver's edit stage (the [edit] edits list). Thin: options, loading the artifacts, the library
 * calls (parts.h, edit.h, texture.h), the outputs written atomically after all the work is done.
 * Usage errors exit 2, runtime errors 1 with "e3g-edit: <message>"; nothing is written then. */
#include "cli.h"
#include "config.h"
#include "edit.h"
#include "fsutil.h"
#include "hash.h"
#include "image.h"
#include "log.h"
#include "parts.h"
#include "camera_json.h"
#include "suggest.h"
#include "texture.h"

#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Bump the suffix whenever the output for the same inputs changes: the driver hashes this
 * string into the stage stamp. */
#define EDIT_VERSION "e3g-edit " E3G_VERSION " (edit-1)"

static void usage(FILE *fp)
{
    fputs("usage: e3g-edit masks --dense DENSE.npz --uvmap UVMAP.npz (--size N | --avatar A.npz)\n"
          "                      --out DIR\n"
          "       e3g-edit transfer COMMON --from A.npz --to B.npz (--part P | --mask M.png)\n"
          "                      [--what geometry|appearance|both] --out C.npz\n"
          "       e3g-edit local COMMON --in A.npz [--part P | --mask M.png] --out C.npz\n"
          "                      ( [--offset-scale K] [--size K] [--opacity K] [--color R,G,B]\n"
          "                        [--color-mix A]\n"
          "                      | --target IMG.png --camera CAMS.json [--view V] [--pose P.json] )\n"
          "       e3g-edit --config CFG COMMON --samples DIR --out DIR   (the [edit] edits)\n"
          "       e3g-edit --version | --help\n"
          "COMMON: [--config CFG] --model BODY.npz --dense DENSE.npz --volume SKIN.npz\n"
          "        --anchors ANCHORS.npz --uvmap UVMAP.npz [--train DIR] [--decoder auto|ema|trained]\n"
          "\n"
          "Parts: face, hair, upper_clothes, lower_clothes, shoes, hands (regions of the dense\n"
          "template, parts.h); --mask: a PNG of the code's size (one pixel per texel, >= 0.5 in).\n"
          "masks writes DIR/<part>.png and DIR/parts.png at the code's size.\n"
          "transfer copies the code channels of the mask from A into B (geometry: the first half,\n"
          "appearance: the second; both: all, as the paper) and re-decodes B's Gaussians there\n"
          "with the decoders of --train (model.npz EMA, checkpoint.npz trained: --decoder).\n"
          "local changes A's Gaussians in the region directly (offset scale, size, opacity,\n"
          "colour), or optimises A's appearance code so that A in pose P (default: the pose in\n"
          "CAMS.json's smplx, else the zero pose) seen from the camera matches IMG ([edit]\n"
          "iterations, lr, weights; only where the view sees the surface).\n"
          "Outputs are avatar files (core/body/avatar.h). E3G_THREADS sets the thread count\n"
          "(results do not depend on it).\n",
          fp);
}

static const e3g_cli_info cli = {"e3g-edit", EDIT_VERSION, usage, 0};

typedef struct edit_args {
    const char *config, *model, *dense, *volume, *anchors, *uvmap, *train, *decoder, *out;
    const char *samples, *size, *avatar;
    const char *from, *to, *part, *mask, *what, *in;
    const char *offset_scale, *scale, *opacity, *color, *color_mix;
    const char *target, *camera, *view, *pose;
} edit_args;

static int runtime_error(const e3g_err *err)
{
    fprintf(stderr, "e3g-edit: %s\n", err->msg);
    return 1;
}

/* ------------------------------------------------------------------ shared inputs */

typedef struct inputs {
    e3g_config *cfg;
    e3g_body *body;
    e3g_dense *dense;
    e3g_skin_volume *vol;
    e3g_uvmap *um;
    e3g_hash128 th;
    e3g_edit_decoders D;
    int8_t *label;          /* per Gaussian region */
} inputs;

static void inputs_free(inputs *in)
{
    e3g_edit_decoders_release(&in->D);
    e3g_uvmap_free(in->um);
    e3g_skin_volume_free(in->vol);
    e3g_dense_free(in->dense);
    e3g_body_free(in->body);
    e3g_config_free(in->cfg);
    free(in->label);
}

/* What every command but masks needs: body, template, volume, anchors' hash, UV map. */
static int load_common(const edit_args *a, inputs *in, e3g_err *err)
{
    if ((a->config && e3g_config_load(a->config, &in->cfg, err) != 0) ||
        e3g_body_load(a->model, &in->body, err) != 0 ||
        e3g_dense_load(a->dense, &in->dense, err) != 0 ||
        e3g_skin_volume_load(a->volume, &in->vol, err) != 0 ||
        e3g_hash_file(a->anchors, &in->th, err) != 0 ||
        e3g_uvmap_load(a->uvmap, in->dense->nf, &in->um, err) != 0)
        return -1;
    in->label = e3g_malloc((size_t)in->dense->nf);
    e3g_edit_part_labels(in->dense, in->label);
    return 0;
}

static int need_decoders(const edit_args *a, inputs *in, const e3g_avatar *av, e3g_err *err)
{
    if (in->D.n)
        return 0;
    if (!a->train)
        return e3g_fail(err, "re-decoding an edited code needs the decoders of a training run: "
                        "give --train DIR (train/ with model.npz)");
    return e3g_edit_decoders_load(a->train, in->body, in->dense, in->vol, in->th, av->c, av->h,
                                  av->w, &in->D, err);
}

static const char *decoder_kind(const edit_args *a, const inputs *in)
{
    return a->decoder ? a->decoder : e3g_config_str(in->cfg, "edit", "decoder");
}

/* The region of --part or --mask as a texel mask (h x w) and a Gaussian selection. */
static int region(const inputs *in, const char *part, const char *mask_png, const char *what,
                  int h, int w, uint8_t *tmask, uint8_t *gsel, e3g_err *err)
{
    if (part) {
        int p = e3g_edit_part_find(part, what, err);
        if (p < 0)
            return -1;
        for (int t = 0; t < in->dense->nf; t++)
            gsel[t] = in->label[t] == p;
        e3g_edit_texel_mask(in->um, gsel, h, w, tmask);
        return 0;
    }
    if (e3g_edit_mask_load(mask_png, h, w, tmask, err) != 0)
        return -1;
    e3g_edit_gaussians_in_mask(in->dense, tmask, h, w, gsel);
    return 0;
}

/* ------------------------------------------------------------------ the edits */

/* B (to) with the channels `what` of A (from) inside the region, re-decoded. */
static int do_transfer(const edit_args *a, inputs *in, const e3g_avatar *from, const char *fpath,
                       e3g_avatar *to, const char *tpath, const char *part, const char *mask_png,
                       int what, e3g_err *err)
{
    int64_t hw = (int64_t)to->h * to->w;
    uint8_t *tmask = e3g_malloc((size_t)hw), *gsel = e3g_malloc((size_t)in->dense->nf);
    float *old = e3g_malloc((size_t)to->c * hw * sizeof(float));
    memcpy(old, to->code, (size_t)to->c * hw * sizeof(float));
    e3g_edit_decoder *dec = NULL;
    double mis = 0;
    e3g_edit_stats st;
    int rc = -1;
    int64_t texels;
    /* the decoder is picked on B as it is, before its code changes */
    if (region(in, part, mask_png, part ? "--part" : "--mask", to->h, to->w, tmask, gsel, err) ||
        e3g_edit_check_shapes(from, fpath, to, tpath, err) ||
        need_decoders(a, in, to, err) ||
        e3g_edit_decoder_pick(&in->D, decoder_kind(a, in), to, tpath, &dec, &mis, err) ||
        (texels = e3g_edit_copy_code(from, fpath, to, tpath, tmask, what, err)) < 0 ||
        e3g_edit_redecode(dec, in->dense, old, to, &st, err))
        goto done;
    e3g_info("%s decoder (%s) reproduces %s within %.3g", dec->name, dec->path, tpath, mis);
    if (mis > 1e-4)
        e3g_warn("%s's Gaussians are not the decoding of its code by %s (max difference %.3g): "
                 "the re-decoded region may not blend with the rest", tpath, dec->path, mis);
    e3g_info("transfer %s -> %s (%s): %lld of %lld texels, %lld Gaussians re-decoded (geometry), "
             "%lld (appearance)", fpath, tpath, part ? part : mask_png, (long long)texels,
             (long long)hw, (long long)st.gaussians_geo, (long long)st.gaussians_app);
    rc = 0;
done:
    free(tmask), free(gsel), free(old);
    return rc;
}

static int parse_color(const char *s, double c[3], e3g_err *err)
{
    char *end;
    const char *p = s;
    for (int k = 0; k < 3; k++) {
        c[k] = strtod(p, &end);
        if (end == p || !(c[k] >= 0 && c[k] <= 1) || (k < 2 && *end != ','))
            return e3g_fail(err, "--color '%s': expected three numbers 0..1 separated by commas "
                            "(R,G,B)", s);
        p = end + (k < 2);
    }
    if (*end)
        return e3g_fail(err, "--color '%s': expected three numbers 0..1 separated by commas "
                        "(R,G,B)", s);
    return 0;
}

static int do_attrs(inputs *in, e3g_avatar *av, const char *path, const char *part,
                    const char *mask_png, const e3g_edit_attr_ops *ops, e3g_err *err)
{
    int64_t hw = (int64_t)av->h * av->w;
    uint8_t *tmask = e3g_malloc((size_t)hw), *gsel = e3g_malloc((size_t)in->dense->nf);
    int rc = region(in, part, mask_png, part ? "--part" : "--mask", av->h, av->w, tmask, gsel,
                    err);
    if (rc == 0) {
        int64_t clamped, n = e3g_edit_apply_attrs(in->dense, gsel, ops, av, &clamped);
        e3g_info("local edit of %s (%s): %lld Gaussians changed, %lld values held at a bound",
                 path, part ? part : mask_png, (long long)n, (long long)clamped);
        if (n == 0)
            e3g_warn("the region %s holds no Gaussian: nothing changed", part ? part : mask_png);
    }
    free(tmask), free(gsel);
    return rc;
}

/* ------------------------------------------------------------------ commands */

static int check_out_avatar(const char *out)
{
    if (!out)
        return e3g_cli_usage_error(&cli, "--out is required");
    return -1;
}

static int need(const char *name, const char *v)
{
    return v ? -1 : e3g_cli_usage_error(&cli, "%s is required", name);
}

static int need_common(const edit_args *a)
{
    int rc;
    if ((rc = need("--model", a->model)) >= 0 || (rc = need("--dense", a->dense)) >= 0 ||
        (rc = need("--volume", a->volume)) >= 0 || (rc = need("--anchors", a->anchors)) >= 0 ||
        (rc = need("--uvmap", a->uvmap)) >= 0)
        return rc;
    return -1;
}

static int cmd_masks(const edit_args *a)
{
    int rc;
    if ((rc = need("--dense", a->dense)) >= 0 || (rc = need("--uvmap", a->uvmap)) >= 0 ||
        (rc = need("--out", a->out)) >= 0)
        return rc;
    if (!a->size == !a->avatar)
        return e3g_cli_usage_error(&cli, "give one of --size and --avatar");
    int side = 0;
    if (a->size && e3g_cli_int(a->size, 1, 8192, &side) != 0)
        return e3g_cli_usage_error(&cli, "--size '%s': expected an integer 1..8192", a->size);
    e3g_err err = {{0}};
    e3g_dense *d = NULL;
    e3g_uvmap *um = NULL;
    e3g_avatar *av = NULL;
    rc = -1;
    if (e3g_dense_load(a->dense, &d, &err) == 0 && e3g_uvmap_load(a->uvmap, d->nf, &um, &err) == 0 &&
        (!a->avatar || e3g_avatar_load(a->avatar, NULL, d->nf, &av, &err) == 0)) {
        int h = av ? av->h : side, w = av ? av->w : side;
        rc = e3g_edit_masks_write(d, um, h, w, a->out, &err);
        if (rc == 0)
            e3g_info("masks of %d x %d texels in %s", w, h, a->out);
    }
    e3g_avatar_free(av);
    e3g_uvmap_free(um);
    e3g_dense_free(d);
    return rc ? runtime_error(&err) : 0;
}

static int cmd_transfer(const edit_args *a)
{
    int rc;
    if ((rc = need_common(a)) >= 0 || (rc = need("--from", a->from)) >= 0 ||
        (rc = need("--to", a->to)) >= 0 || (rc = check_out_avatar(a->out)) >= 0)
        return rc;
    if (!a->part == !a->mask)
        return e3g_cli_usage_error(&cli, "give one of --part and --mask");
    e3g_err err = {{0}};
    int what = e3g_edit_what_find(a->what ? a->what : "both", "--what", &err);
    if (what < 0)
        return e3g_cli_usage_error(&cli, "%s", err.msg);
    if (a->part && e3g_edit_part_find(a->part, "--part", &err) < 0)
        return runtime_error(&err);
    inputs in = {0};
    e3g_avatar *from = NULL, *to = NULL;
    rc = -1;
    if (load_common(a, &in, &err) == 0 &&
        e3g_avatar_load(a->from, &in.th, in.dense->nf, &from, &err) == 0 &&
        e3g_avatar_load(a->to, &in.th, in.dense->nf, &to, &err) == 0 &&
        do_transfer(a, &in, from, a->from, to, a->to, a->part, a->mask, what, &err) == 0 &&
        e3g_avatar_save(to, a->out, &err) == 0)
        rc = 0;
    e3g_avatar_free(from);
    e3g_avatar_free(to);
    inputs_free(&in);
    return rc ? runtime_error(&err) : 0;
}

/* The pose of --pose, else the smplx.params_123 of the camera file, else zeros. */
static int target_pose(const edit_args *a, e3g_pose_params *p, e3g_err *err)
{
    e3g_pose_params_zero(p);
    if (a->pose)
        return e3g_pose_params_load_json(a->pose, p, err);
    json_error_t je;
    json_t *root = json_load_file(a->camera, 0, &je);
    if (!root)
        return e3g_fail(err, "%s: %s (line %d)", a->camera, je.text, je.line);
    const json_t *v = json_object_get(json_object_get(root, "smplx"), "params_123");
    int rc = 0;
    if (v) {
        double x[E3G_POSE_NPARAMS];
        if (!json_is_array(v) || json_array_size(v) != E3G_POSE_NPARAMS)
            rc = e3g_fail(err, "%s: key 'smplx.params_123': expected %d numbers", a->camera,
                          E3G_POSE_NPARAMS);
        for (int i = 0; rc == 0 && i < E3G_POSE_NPARAMS; i++) {
            const json_t *e = json_array_get(v, (size_t)i);
            if (!json_is_number(e) || !isfinite(x[i] = json_number_value(e)))
                rc = e3g_fail(err, "%s: key 'smplx.params_123': entry %d is not a finite number",
                              a->camera, i);
        }
        if (rc == 0)
            e3g_pose_params_from_123(x, p);
    }
    json_decref(root);
    return rc;
}

/* The target image over white, exactly the camera's size. */
static float *load_target(const char *path, const e3g_camera *cam, e3g_err *err)
{
    float *px = NULL;
    int w, h, ch;
    if (e3g_image_read(path, &px, &w, &h, &ch, err) != 0)
        return NULL;
    if (w != cam->width || h != cam->height) {
        e3g_fail(err, "%s: %d x %d pixels, expected the camera's %d x %d", path, w, h,
                 cam->width, cam->height);
        free(px);
        return NULL;
    }
    float *rgb = e3g_malloc((size_t)w * h * 3 * sizeof *rgb);
    for (int64_t k = 0; k < (int64_t)w * h; k++) {
        float al = ch == 4 ? px[4 * k + 3] : ch == 2 ? px[2 * k + 1] : 1.0f;
        for (int c = 0; c < 3; c++) {
            float v = px[k * ch + (ch >= 3 ? c : 0)];
            rgb[3 * k + c] = v * al + (1.0f - al);
        }
    }
    free(px);
    return rgb;
}

static void texture_config(const e3g_config *cfg, e3g_edit_texture_config *c)
{
    c->iterations = (int)e3g_config_int(cfg, "edit", "iterations");
    c->lr = e3g_config_float(cfg, "edit", "lr");
    c->pixel_weight = e3g_config_float(cfg, "edit", "pixel_weight");
    c->perceptual_weight = e3g_config_float(cfg, "edit", "perceptual_weight");
    c->dssim_weight = e3g_config_float(cfg, "edit", "dssim_weight");
    c->tv_weight = e3g_config_float(cfg, "edit", "tv_weight");
    c->reg_weight = e3g_config_float(cfg, "edit", "reg_weight");
    c->radius = e3g_config_float(cfg, "edit", "visibility_radius");
    c->stride = (int)e3g_config_int(cfg, "edit", "visibility_stride");
    c->vgg = NULL;
}

static int do_texture(const edit_args *a, inputs *in, e3g_avatar *av, e3g_err *err)
{
    e3g_camera cam;
    e3g_pose_params pp;
    if ((a->view ? e3g_camera_load_json_view(a->camera, a->view, &cam, err)
                 : e3g_camera_load_json(a->camera, &cam, err)) != 0 ||
        target_pose(a, &pp, err) != 0)
        return -1;
    float *target = load_target(a->target, &cam, err);
    if (!target)
        return -1;
    int64_t hw = (int64_t)av->h * av->w;
    uint8_t *tmask = NULL, *gsel = NULL;
    e3g_edit_texture_config tc;
    texture_config(in->cfg, &tc);
    const char *vgg_path = e3g_config_str(in->cfg, "edit", "vgg");
    e3g_vgg *vgg = NULL;
    e3g_deform_pose dp;
    int have_dp = 0, rc = -1;
    e3g_edit_decoder *dec = NULL;
    double mis;
    e3g_edit_texture_result res;
    if (a->part || a->mask) {
        tmask = e3g_malloc((size_t)hw), gsel = e3g_malloc((size_t)in->dense->nf);
        if (region(in, a->part, a->mask, a->part ? "--part" : "--mask", av->h, av->w, tmask,
                   gsel, err) != 0)
            goto done;
    }
    if (vgg_path[0] && !(tc.vgg = vgg = e3g_vgg_load(vgg_path, err)))
        goto done;
    if (need_decoders(a, in, av, err) != 0 ||
        e3g_edit_decoder_pick(&in->D, decoder_kind(a, in), av, a->in, &dec, &mis, err) != 0)
        goto done;
    if (e3g_deform_pose_prepare(dec->am->def, &pp, &dp, err) != 0) {
        e3g_failwrap(err, "the target's pose");
        goto done;
    }
    have_dp = 1;
    if (e3g_edit_texture_optimise(dec, in->dense, in->um, &dp, &cam, target, tmask, &tc, av,
                                  &res, err) != 0)
        goto done;
    e3g_info("texture optimisation of %s (%s decoder, %d steps): %lld Gaussians seen, %lld "
             "texels free; loss %.6f -> %.6f, pixel MSE %.6f -> %.6f; %lld Gaussians re-decoded",
             a->in, dec->name, tc.iterations, (long long)res.visible, (long long)res.texels,
             res.loss_first, res.loss_last, res.mse_first, res.mse_last,
             (long long)res.st.gaussians_app);
    rc = 0;
done:
    if (have_dp)
        e3g_deform_pose_release(&dp);
    e3g_vgg_free(vgg);
    free(target), free(tmask), free(gsel);
    return rc;
}

static int cmd_local(const edit_args *a)
{
    int rc;
    if ((rc = need_common(a)) >= 0 || (rc = need("--in", a->in)) >= 0 ||
        (rc = check_out_avatar(a->out)) >= 0)
        return rc;
    if (a->part && a->mask)
        return e3g_cli_usage_error(&cli, "give at most one of --part and --mask");
    e3g_edit_attr_ops ops;
    e3g_edit_attr_ops_default(&ops);
    const char *num[4][2] = {{"--offset-scale", a->offset_scale}, {"--size", a->scale},
                             {"--opacity", a->opacity}, {"--color-mix", a->color_mix}};
    double *dst[4] = {&ops.offset_scale, &ops.size, &ops.opacity, &ops.mix};
    double hi[4] = {100, 100, 100, 1};
    int direct = 0;
    for (int k = 0; k < 4; k++)
        if (num[k][1]) {
            if (e3g_cli_float(num[k][1], 0, hi[k], dst[k]) != 0)
                return e3g_cli_usage_error(&cli, "%s '%s': expected a number 0..%g", num[k][0],
                                           num[k][1], hi[k]);
            direct += k < 3;
        }
    e3g_err err = {{0}};
    if (a->color) {
        if (parse_color(a->color, ops.color, &err) != 0)
            return e3g_cli_usage_error(&cli, "%s", err.msg);
        ops.set_color = 1, direct++;
    }
    if (direct && a->target)
        return e3g_cli_usage_error(&cli, "--target (texture optimisation) and the direct edits "
                                   "(--offset-scale, --size, --opacity, --color) are separate "
                                   "runs");
    if (!direct && !a->target)
        return e3g_cli_usage_error(&cli, "nothing to do: give a direct edit (--offset-scale, "
                                   "--size, --opacity, --color) or --target");
    if (direct && !a->part && !a->mask)
        return e3g_cli_usage_error(&cli, "a direct edit needs its region: --part or --mask");
    if (a->target && !a->camera)
        return e3g_cli_usage_error(&cli, "--target needs --camera");
    if (a->part && e3g_edit_part_find(a->part, "--part", &err) < 0)
        return runtime_error(&err);
    inputs in = {0};
    e3g_avatar *av = NULL;
    rc = -1;
    if (load_common(a, &in, &err) == 0 &&
        e3g_avatar_load(a->in, &in.th, in.dense->nf, &av, &err) == 0 &&
        (direct ? do_attrs(&in, av, a->in, a->part, a->mask, &ops, &err)
                : do_texture(a, &in, av, &err)) == 0 &&
        e3g_avatar_save(av, a->out, &err) == 0)
        rc = 0;
    e3g_avatar_free(av);
    inputs_free(&in);
    return rc ? runtime_error(&err) : 0;
}

/* ------------------------------------------------------------------ the stage: [edit] edits */

#define MAX_EDITS 64

/* One entry of [edit] edits, checked before anything is loaded. */
typedef struct stage_edit {
    char name[64];
    int transfer;              /* 1 transfer, 0 local */
    char *val[7];              /* TRANSFER_KEYS or LOCAL_KEYS values (into the entry's copy) */
    int what;                  /* transfer */
    e3g_edit_attr_ops ops;     /* local */
    char *text;                /* the entry's copy (owned) */
    e3g_avatar *av;            /* the result */
} stage_edit;

typedef struct stage {
    const edit_args *a;
    inputs *in;
    stage_edit e[MAX_EDITS];
    int n;
} stage;

static const char *const TRANSFER_KEYS[] = {"from", "to", "part", "what"};
static const char *const LOCAL_KEYS[] = {"in", "part", "offset_scale", "size", "opacity",
                                         "color", "color_mix"};

/* Parses entry `index` ("NAME: OP key=value ...") into s->e[s->n]: names, keys, parts, numbers
 * and the avatar references' form are all checked here. */
static int parse_entry(stage *s, const char *entry, int index, e3g_err *err)
{
    stage_edit *e = &s->e[s->n];
    memset(e, 0, sizeof *e);
    e->text = e3g_strdup(entry);
    char *colon = strchr(e->text, ':'), *name = e->text;
    while (*name == ' ' || *name == '\t' || *name == '\n')
        name++;
    if (!colon)
        return e3g_fail(err, "[edit] edits: entry %d '%s': expected 'NAME: transfer|local "
                        "key=value ...'", index + 1, name);
    *colon = '\0';
    for (char *t = colon - 1; t >= name && (*t == ' ' || *t == '\t'); t--)
        *t = '\0';
    size_t nl = strlen(name);
    if (nl == 0 || nl >= sizeof e->name ||
        strspn(name, "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-") != nl)
        return e3g_fail(err, "[edit] edits: entry %d: name '%s': expected 1 to 63 letters, "
                        "digits, '_' or '-'", index + 1, name);
    for (int k = 0; k < s->n; k++)
        if (strcmp(s->e[k].name, name) == 0)
            return e3g_fail(err, "[edit] edits: entry %d: name '%s' is used twice", index + 1,
                            name);
    snprintf(e->name, sizeof e->name, "%s", name);
    char what[160];
    snprintf(what, sizeof what, "[edit] edits: %s", name);
    char *save = NULL, *op = strtok_r(colon + 1, " \t\n", &save);
    e->transfer = op && strcmp(op, "transfer") == 0;
    if (!e->transfer && !(op && strcmp(op, "local") == 0))
        return e3g_fail(err, "%s: '%s': expected transfer or local", what, op ? op : "");
    const char *const *keys = e->transfer ? TRANSFER_KEYS : LOCAL_KEYS;
    size_t nk = e->transfer ? 4 : 7;
    for (char *tok; (tok = strtok_r(NULL, " \t\n", &save));) {
        char *eq = strchr(tok, '=');
        if (!eq)
            return e3g_fail(err, "%s: '%s': expected key=value", what, tok);
        *eq = '\0';
        size_t k = 0;
        while (k < nk && strcmp(keys[k], tok) != 0)
            k++;
        if (k == nk) {
            const char *near = e3g_suggest(tok, keys, nk);
            return e3g_fail(err, "%s: unknown key '%s'%s%s%s", what, tok,
                            near ? " (did you mean '" : "", near ? near : "", near ? "'?)" : "");
        }
        e->val[k] = eq + 1;
    }
    const char *part = e->transfer ? e->val[2] : e->val[1];
    if (e->transfer) {
        if (!e->val[0] || !e->val[1] || !e->val[2])
            return e3g_fail(err, "%s: transfer needs from=, to= and part=", what);
        if ((e->what = e3g_edit_what_find(e->val[3] ? e->val[3] : "both", what, err)) < 0)
            return -1;
    } else {
        e3g_edit_attr_ops_default(&e->ops);
        double *dsts[4] = {&e->ops.offset_scale, &e->ops.size, &e->ops.opacity, &e->ops.mix};
        int direct = 0;
        for (int k = 0; k < 4; k++) {
            int key = k == 3 ? 6 : 2 + k;
            const char *v = e->val[key];
            if (v && e3g_cli_float(v, 0, k == 3 ? 1 : 100, dsts[k]) != 0)
                return e3g_fail(err, "%s: %s = '%s': expected a number 0..%d", what,
                                LOCAL_KEYS[key], v, k == 3 ? 1 : 100);
            direct += v && k < 3;
        }
        if (e->val[5]) {
            if (parse_color(e->val[5], e->ops.color, err) != 0)
                return e3g_failwrap(err, "%s", what);
            e->ops.set_color = 1, direct++;
        }
        if (!e->val[0] || !e->val[1] || !direct)
            return e3g_fail(err, "%s: local needs in=, part= and at least one of offset_scale, "
                            "size, opacity, color (texture optimisation: run e3g-edit local by "
                            "hand)", what);
    }
    if (e3g_edit_part_find(part, what, err) < 0)
        return -1;
    for (int k = 0; k < 2; k++) {
        const char *ref = e->transfer ? e->val[k] : k == 0 ? e->val[0] : NULL;
        if (!ref)
            continue;
        int ok = strncmp(ref, "sample/", 7) == 0 || strncmp(ref, "fit/", 4) == 0;
        for (int j = 0; j < s->n && !ok && strncmp(ref, "edit/", 5) == 0; j++)
            ok = strcmp(s->e[j].name, ref + 5) == 0;
        if (!ok)
            return e3g_fail(err, "%s: '%s': expected sample/<k> (sample/0000), fit/<id> or "
                            "edit/<name> of an earlier edit", what, ref);
    }
    s->n++;
    return 0;
}

/* The avatar an edit names (sample/<k>, fit/<id>, edit/<name>), as a copy. */
static e3g_avatar *stage_avatar(stage *s, const char *ref, char *path, size_t cap,
                                e3g_err *err)
{
    e3g_avatar *av = NULL;
    if (strncmp(ref, "edit/", 5) == 0) {
        for (int k = 0; k < s->n; k++)
            if (s->e[k].av && strcmp(s->e[k].name, ref + 5) == 0) {
                const e3g_avatar *src = s->e[k].av;
                e3g_npz *z = NULL;
                snprintf(path, cap, "%s", ref);
                /* a deep copy through the file layout (also re-checks it) */
                if (e3g_avatar_to_npz(src, &z, err) != 0 ||
                    e3g_avatar_from_npz(z, path, &s->in->th, s->in->dense->nf, &av, err) != 0)
                    av = NULL;
                e3g_npz_free(z);
                return av;
            }
        e3g_fail(err, "'%s': no earlier edit of that name", ref);
        return NULL;
    }
    int sample = strncmp(ref, "sample/", 7) == 0;
    const char *dir = sample ? s->a->samples : s->a->train;
    if (!dir) {
        e3g_fail(err, "'%s' needs %s", ref, sample ? "--samples" : "--train");
        return NULL;
    }
    snprintf(path, cap, sample ? "%s/%s.npz" : "%s/fit/%s.npz", dir, ref + (sample ? 7 : 4));
    if (e3g_avatar_load(path, &s->in->th, s->in->dense->nf, &av, err) != 0)
        return NULL;
    return av;
}

static int run_entry(stage *s, stage_edit *e, e3g_err *err)
{
    char p1[4300], p2[4300];
    e3g_avatar *src = NULL;
    int rc = -1;
    if (e->transfer) {
        if ((src = stage_avatar(s, e->val[0], p1, sizeof p1, err)) &&
            (e->av = stage_avatar(s, e->val[1], p2, sizeof p2, err)) &&
            do_transfer(s->a, s->in, src, p1, e->av, p2, e->val[2], NULL, e->what, err) == 0)
            rc = 0;
    } else if ((e->av = stage_avatar(s, e->val[0], p2, sizeof p2, err)) &&
               do_attrs(s->in, e->av, p2, e->val[1], NULL, &e->ops, err) == 0)
        rc = 0;
    e3g_avatar_free(src);
    return rc ? e3g_failwrap(err, "[edit] edits: %s", e->name) : 0;
}

static int cmd_stage(const edit_args *a)
{
    int rc;
    if ((rc = need("--config", a->config)) >= 0 || (rc = need_common(a)) >= 0 ||
        (rc = need("--out", a->out)) >= 0)
        return rc;
    e3g_err err = {{0}};
    inputs in = {0};
    stage s = {.a = a, .in = &in};
    char *text = NULL;
    rc = -1;
    if (e3g_config_load(a->config, &in.cfg, &err) != 0)
        goto done;
    /* the whole list is checked before anything is loaded */
    text = e3g_strdup(e3g_config_str(in.cfg, "edit", "edits"));
    int index = 0;
    char *save = NULL;
    for (char *entry = strtok_r(text, ";", &save); entry; entry = strtok_r(NULL, ";", &save)) {
        if (strspn(entry, " \t\n") == strlen(entry))
            continue;
        if (s.n == MAX_EDITS) {
            e3g_fail(&err, "[edit] edits: more than %d entries", MAX_EDITS);
            goto done;
        }
        if (parse_entry(&s, entry, index++, &err) != 0) {
            free(s.e[s.n].text);   /* the entry that failed was not counted */
            goto done;
        }
    }
    if (s.n == 0) {
        e3g_fail(&err, "%s: [edit] edits is empty: nothing to do", a->config);
        goto done;
    }
    e3g_config_free(in.cfg), in.cfg = NULL;   /* load_common reads it again */
    if (load_common(a, &in, &err) != 0)
        goto done;
    for (int k = 0; k < s.n; k++)
        if (run_entry(&s, &s.e[k], &err) != 0)
            goto done;
    /* everything computed: now the files */
    char path[4300];
    snprintf(path, sizeof path, "%s/masks", a->out);
    const e3g_avatar *av0 = s.e[0].av;
    if (e3g_edit_masks_write(in.dense, in.um, av0->h, av0->w, path, &err) != 0)
        goto done;
    for (int k = 0; k < s.n; k++) {
        snprintf(path, sizeof path, "%s/%s.npz", a->out, s.e[k].name);
        if (e3g_avatar_save(s.e[k].av, path, &err) != 0)
            goto done;
    }
    e3g_info("%d edits written to %s", s.n, a->out);
    rc = 0;
done:
    for (int k = 0; k < s.n; k++) {
        e3g_avatar_free(s.e[k].av);
        free(s.e[k].text);
    }
    free(text);
    inputs_free(&in);
    return rc ? runtime_error(&err) : 0;
}

/* ------------------------------------------------------------------ main */

int main(int argc, char **argv)
{
    e3g_log_set_program("e3g-edit");
    edit_args a;
    memset(&a, 0, sizeof a);
    const char *cmd = argc > 1 && argv[1][0] != '-' ? argv[1] : NULL;
    static const char *const CMDS[] = {"masks", "transfer", "local"};
    if (cmd) {
        size_t k = 0;
        while (k < 3 && strcmp(cmd, CMDS[k]) != 0)
            k++;
        if (k == 3) {
            const char *near = e3g_suggest(cmd, CMDS, 3);
            return e3g_cli_usage_error(&cli, "unknown command '%s'%s%s%s", cmd,
                                       near ? " (did you mean '" : "", near ? near : "",
                                       near ? "'?)" : "");
        }
    }
    e3g_cli_opt opts[] = {
        {"--config", E3G_CLI_VALUE, .value = &a.config},
        {"--model", E3G_CLI_VALUE, .value = &a.model},
        {"--dense", E3G_CLI_VALUE, .value = &a.dense},
        {"--volume", E3G_CLI_VALUE, .value = &a.volume},
        {"--anchors", E3G_CLI_VALUE, .value = &a.anchors},
        {"--uvmap", E3G_CLI_VALUE, .value = &a.uvmap},
        {"--train", E3G_CLI_VALUE, .value = &a.train},
        {"--decoder", E3G_CLI_VALUE, .value = &a.decoder},
        {"--out", E3G_CLI_VALUE, .value = &a.out},
        {"--samples", E3G_CLI_VALUE, .value = &a.samples},
        {"--avatar", E3G_CLI_VALUE, .value = &a.avatar},
        {"--from", E3G_CLI_VALUE, .value = &a.from},
        {"--to", E3G_CLI_VALUE, .value = &a.to},
        {"--part", E3G_CLI_VALUE, .value = &a.part},
        {"--mask", E3G_CLI_VALUE, .value = &a.mask},
        {"--what", E3G_CLI_VALUE, .value = &a.what},
        {"--in", E3G_CLI_VALUE, .value = &a.in},
        {"--offset-scale", E3G_CLI_VALUE, .value = &a.offset_scale},
        {"--size", E3G_CLI_VALUE, .value = cmd && strcmp(cmd, "masks") == 0 ? &a.size : &a.scale},
        {"--opacity", E3G_CLI_VALUE, .value = &a.opacity},
        {"--color", E3G_CLI_VALUE, .value = &a.color},
        {"--color-mix", E3G_CLI_VALUE, .value = &a.color_mix},
        {"--target", E3G_CLI_VALUE, .value = &a.target},
        {"--camera", E3G_CLI_VALUE, .value = &a.camera},
        {"--view", E3G_CLI_VALUE, .value = &a.view},
        {"--pose", E3G_CLI_VALUE, .value = &a.pose},
        {0},
    };
    int rc = cmd ? e3g_cli_parse(argc - 1, argv + 1, opts, &cli) : e3g_cli_parse(argc, argv, opts, &cli);
    if (rc >= 0)
        return rc;
    if (a.decoder && strcmp(a.decoder, "auto") && strcmp(a.decoder, "ema") &&
        strcmp(a.decoder, "trained"))
        return e3g_cli_usage_error(&cli, "--decoder '%s': expected auto, ema or trained",
                                   a.decoder);
    if (!cmd)
        return cmd_stage(&a);
    if (strcmp(cmd, "masks") == 0)
        return cmd_masks(&a);
    return strcmp(cmd, "transfer") == 0 ? cmd_transfer(&a) : cmd_local(&a);
}

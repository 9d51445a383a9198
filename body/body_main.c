/* body_main.c — the `e3g-body` program (stage "body"): validates and re-saves an official SMPL-X
 * model, or builds the synthetic body, as OUT.npz in the SMPL-X key layout, with optional PNG
 * previews; and `e3g-body pose`, which runs LBS for one JSON parameter set and writes the posed
 * vertices and joints. Thin: arguments in, library calls, artifacts out (written atomically). */
#include "body.h"
#include "cli.h"
#include "config.h"
#include "log.h"
#include "npy.h"
#include "preview.h"
#include "synth_body.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Bump the suffix whenever the stage's output for the same inputs changes: the driver hashes
 * this string into the stage stamp. */
#define BODY_VERSION "e3g-body " E3G_VERSION " (body-1)"

typedef struct body_args {
    int pose;               /* the `pose` subcommand */
    const char *config, *model, *out, *preview, *params;
    const char *height, *preview_size; /* as given; parsed later */
} body_args;

static void usage(FILE *fp)
{
    fputs("usage: e3g-body [--config CFG] [--model SMPLX.npz] [--height H] --out OUT.npz\n"
          "                [--preview DIR] [--preview-size N]\n"
          "       e3g-body --preview DIR [--model SMPLX.npz] [--height H]\n"
          "       e3g-body pose --model M.npz --params P.json --out O.npz\n"
          "       e3g-body --version | --help\n"
          "\n"
          "Stage 'body': with a model (--model, or [body] model in CFG) validates the official\n"
          "SMPL-X .npz and re-saves it in the project's layout; otherwise builds the synthetic\n"
          "body (stature H metres, --height or [body] height). --preview DIR renders T-pose and\n"
          "posed PNGs (height N pixels); [body] preview = true renders into OUT's folder/preview.\n"
          "'pose' writes vertices (V,3) and joints (55,3) as <f8 for the SMPL-X parameters in\n"
          "P.json (betas, expression, global_orient, body_pose, jaw_pose, leye_pose, reye_pose,\n"
          "left_hand_pose, right_hand_pose, hand_pca, flat_hand_mean, transl).\n",
          fp);
}

static const e3g_cli_info cli = {"e3g-body", BODY_VERSION, usage, 0};

static int runtime_error(const e3g_err *err)
{
    fprintf(stderr, "e3g-body: %s\n", err->msg);
    return 1;
}

/* Returns -1 to continue, else an exit code (0 for --help / --version). */
static int parse_args(int argc, char **argv, body_args *a)
{
    memset(a, 0, sizeof *a);
    const e3g_cli_opt opts[] = {
        {"--config", E3G_CLI_VALUE, .value = &a->config},
        {"--model", E3G_CLI_VALUE, .value = &a->model},
        {"--out", E3G_CLI_VALUE, .value = &a->out},
        {"--preview", E3G_CLI_VALUE, .value = &a->preview},
        {"--params", E3G_CLI_VALUE, .value = &a->params},
        {"--height", E3G_CLI_VALUE, .value = &a->height},
        {"--preview-size", E3G_CLI_VALUE, .value = &a->preview_size},
        {0},
    };
    /* `e3g-body pose ...`: the subcommand's options follow its name. */
    if (argc > 1 && strcmp(argv[1], "pose") == 0) {
        a->pose = 1;
        return e3g_cli_parse(argc - 1, argv + 1, opts, &cli);
    }
    return e3g_cli_parse(argc, argv, opts, &cli);
}

/* Writes f4 when every float of the body survives a round trip through float (the official
 * files are float32, so nothing is lost), else f8 (the synthetic body is built in doubles). */
static int fits_f32(const double *x, size_t n)
{
    for (size_t i = 0; i < n; i++)
        if ((double)(float)x[i] != x[i])
            return 0;
    return 1;
}

static int body_is_f32(const e3g_body *b)
{
    size_t v3 = (size_t)b->nv * 3, vj = (size_t)b->nv * E3G_NJOINTS;
    return fits_f32(b->v_template, v3) && fits_f32(b->vt, (size_t)b->nvt * 2) &&
           fits_f32(b->shapedirs, v3 * (size_t)b->n_shapedirs) &&
           fits_f32(b->posedirs, v3 * E3G_NPOSE_FEAT) && fits_f32(b->J_regressor, vj) &&
           fits_f32(b->weights, vj) && fits_f32(b->hands_components_l, 45 * 45) &&
           fits_f32(b->hands_components_r, 45 * 45) && fits_f32(b->hands_mean_l, 45) &&
           fits_f32(b->hands_mean_r, 45);
}

static int run_pose(const body_args *a)
{
    if (!a->model || !a->params || !a->out)
        return e3g_cli_usage_error(&cli, "pose needs --model, --params and --out");
    if (a->config || a->height || a->preview || a->preview_size)
        return e3g_cli_usage_error(&cli, "pose takes only --model, --params and --out");
    e3g_err err = {{0}};
    e3g_body *b = NULL;
    e3g_pose_params p;
    if (e3g_body_load(a->model, &b, &err) != 0 ||
        e3g_pose_params_load_json(a->params, &p, &err) != 0) {
        e3g_body_free(b);
        return runtime_error(&err);
    }
    double *verts = e3g_malloc((size_t)b->nv * 3 * sizeof(double));
    double joints[E3G_NJOINTS * 3];
    int rc = e3g_body_lbs(b, &p, verts, joints, NULL, &err);
    if (rc == 0) {
        e3g_npz *z = e3g_npz_new();
        e3g_npz_add_f64(z, "vertices", E3G_F8, verts, 2, (int64_t[]){b->nv, 3});
        e3g_npz_add_f64(z, "joints", E3G_F8, joints, 2, (int64_t[]){E3G_NJOINTS, 3});
        rc = e3g_npz_save(z, a->out, 1, &err);
        e3g_npz_free(z);
    }
    free(verts);
    e3g_body_free(b);
    return rc == 0 ? 0 : runtime_error(&err);
}

/* The stage's settings: command line first, then the config's [body] section, then defaults. */
typedef struct body_plan {
    const char *model;      /* NULL: synthetic */
    double height;
    char preview[4096];     /* "" : none */
    int preview_size;
} body_plan;

/* Returns 0, or the exit code of a usage error (printed). cfg == NULL: the schema's defaults. */
static int make_plan(const body_args *a, const e3g_config *cfg, body_plan *plan)
{
    memset(plan, 0, sizeof *plan);
    plan->model = a->model;
    if (!plan->model && cfg && e3g_config_str(cfg, "body", "model")[0])
        plan->model = e3g_config_str(cfg, "body", "model");
    plan->height = e3g_config_float(cfg, "body", "height");
    plan->preview_size = (int)e3g_config_int(cfg, "body", "preview_size");
    int rc;
    if (a->height &&
        (rc = e3g_cli_key_float(&cli, "--height", a->height, "body", "height", &plan->height)))
        return rc;
    if (a->preview_size && (rc = e3g_cli_key_int(&cli, "--preview-size", a->preview_size, "body",
                                                 "preview_size", &plan->preview_size)))
        return rc;
    if (a->preview) {
        snprintf(plan->preview, sizeof plan->preview, "%s", a->preview);
    } else if (cfg && e3g_config_bool(cfg, "body", "preview") && a->out) {
        /* No folder given: the previews go beside the artifact, in OUT's folder/preview. */
        const char *slash = strrchr(a->out, '/');
        int dn = slash ? (int)(slash - a->out) : 1;
        snprintf(plan->preview, sizeof plan->preview, "%.*s/preview", dn,
                 slash ? a->out : ".");
    }
    return 0;
}

static int build_body(const body_plan *plan, e3g_body **b, e3g_err *err)
{
    if (plan->model) {
        e3g_info("loading and validating %s", plan->model);
        return e3g_body_load(plan->model, b, err);
    }
    e3g_synth_opts so;
    e3g_synth_opts_default(&so);
    so.height = plan->height;
    e3g_info("building the synthetic body (stature %.3f m)", so.height);
    return e3g_synth_body_build(&so, b, err);
}

static int run_stage(const body_args *a)
{
    if (a->params)
        return e3g_cli_usage_error(&cli, "--params belongs to 'e3g-body pose'");
    if (!a->out && !a->preview)
        return e3g_cli_usage_error(&cli, "nothing to do: give --out OUT.npz and/or --preview DIR");
    e3g_err err = {{0}};
    e3g_config *cfg = NULL;
    if (a->config && e3g_config_load(a->config, &cfg, &err) != 0)
        return runtime_error(&err);
    body_plan plan;
    e3g_body *b = NULL;
    int rc = make_plan(a, cfg, &plan);
    if (rc != 0) {
        if (cfg)
            e3g_config_free(cfg);
        return rc;
    }
    rc = build_body(&plan, &b, &err);
    if (rc == 0)
        e3g_info("body: %d vertices, %d faces, %d UVs, shapedirs %d (%d shape + %d expression)",
                 b->nv, b->nf, b->nvt, b->n_shapedirs, b->shape_space,
                 b->n_shapedirs - b->shape_space);
    if (rc == 0 && a->out) {
        int f64 = !body_is_f32(b);
        e3g_info("writing %s (%s)", a->out, f64 ? "<f8" : "<f4");
        rc = e3g_body_save(b, a->out, f64, &err);
    }
    if (rc == 0 && plan.preview[0]) {
        e3g_info("rendering previews into %s", plan.preview);
        rc = e3g_body_preview(b, plan.preview, plan.preview_size, &err);
    }
    e3g_body_free(b);
    if (cfg)
        e3g_config_free(cfg);
    return rc == 0 ? 0 : runtime_error(&err);
}

int main(int argc, char **argv)
{
    e3g_log_set_program("e3g-body");
    body_args a;
    int rc = parse_args(argc, argv, &a);
    if (rc >= 0)
        return rc;
    return a.pose ? run_pose(&a) : run_stage(&a);
}

/* scans_main.c — the `e3g-scans` program (stage "scans"): synthetic clothed subjects from the body
 * model (optionally all in one novel pose, --pose), or a THuman2.0-layout folder normalised,
 * written as OUT/<id>/{mesh.obj, mesh.mtl, texture.png, smplx.json}. Subjects run in parallel
 * (one per job, results identical for any thread count); a scan that fails is reported by name
 * and skipped, and the run then ends non-zero listing the failures unless [scans] allow_failures
 * is set. Thin: plan, library, report. */
#include "body.h"
#include "cli.h"
#include "config.h"
#include "fsutil.h"
#include "log.h"
#include "scans.h"
#include "threads.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Bump the suffix whenever the stage's output for the same inputs changes. */
#define SCANS_VERSION "e3g-scans " E3G_VERSION " (scans-1)"

typedef struct scans_args {
    const char *config, *model, *out_dir, *subjects, *source, *thuman_dir, *smplx_dir;
    const char *texture_size, *seed, *pose;
    int allow_failures;
} scans_args;

static void usage(FILE *fp)
{
    fputs("usage: e3g-scans [--config CFG] [--model body/model.npz] --out-dir scans/\n"
          "                 [--subjects N] [--source synthetic|thuman2] [--thuman-dir DIR]\n"
          "                 [--smplx-dir DIR] [--texture-size N] [--seed S] [--pose P.json]\n"
          "                 [--allow-failures]\n"
          "       e3g-scans --version | --help\n"
          "\n"
          "Stage 'scans': writes OUT/<id>/{mesh.obj, mesh.mtl, texture.png, smplx.json} per subject.\n"
          "synthetic (default): N clothed subjects s0000, s0001, ... made from the body model\n"
          "  (--model, required), random shape, mild pose, clothing, hair and textures from seed S\n"
          "  ([pipeline] seed); texture atlas N x N texels ([scans] texture_size).\n"
          "  --pose P.json: the same subjects (shape, clothing, texture) in the pose of P (pose JSON\n"
          "  as e3g-body pose reads it, without betas): global_orient, body_pose, jaw, eyes and\n"
          "  transl from P (missing keys: zeros), hands (12 PCA, \"hand_pca\": 12) and expression\n"
          "  from P when given, else the subject's own; smplx.json holds what was used.\n"
          "thuman2: every DIR/<id>/<id>.obj with its texture and SMPL-X fit (SMPLX_DIR/<id>/\n"
          "  smplx_param.pkl, default DIR/<id>/smplx_param.pkl), normalised (v - transl) / scale +\n"
          "  (0, 0.35, 0). A scan that fails is reported and skipped; the run exits 1 listing the\n"
          "  failures unless --allow-failures ([scans] allow_failures = true).\n"
          "Command-line options override the config file. Threads: E3G_THREADS.\n",
          fp);
}

static const e3g_cli_info cli = {"e3g-scans", SCANS_VERSION, usage, 0};

/* Returns -1 to continue, else an exit code. */
static int parse_args(int argc, char **argv, scans_args *a)
{
    memset(a, 0, sizeof *a);
    const e3g_cli_opt opts[] = {
        {"--config", E3G_CLI_VALUE, .value = &a->config},
        {"--model", E3G_CLI_VALUE, .value = &a->model},
        {"--out-dir", E3G_CLI_VALUE, .value = &a->out_dir},
        {"--subjects", E3G_CLI_VALUE, .value = &a->subjects},
        {"--source", E3G_CLI_VALUE, .value = &a->source},
        {"--thuman-dir", E3G_CLI_VALUE, .value = &a->thuman_dir},
        {"--smplx-dir", E3G_CLI_VALUE, .value = &a->smplx_dir},
        {"--texture-size", E3G_CLI_VALUE, .value = &a->texture_size},
        {"--seed", E3G_CLI_VALUE, .value = &a->seed},
        {"--pose", E3G_CLI_VALUE, .value = &a->pose},
        {"--allow-failures", E3G_CLI_FLAG, .flag = &a->allow_failures, .set = 1},
        {0},
    };
    return e3g_cli_parse(argc, argv, opts, &cli);
}

/* ---- the plan: command line over config over defaults ---- */

typedef struct scans_plan {
    int thuman;
    int subjects, texture_size, max_scans, allow_failures;
    uint64_t seed;
    const char *thuman_dir, *smplx_dir, *model, *out_dir;
    int has_pose;
    e3g_scan_pose pose; /* --pose, when has_pose */
} scans_plan;

static int make_plan(const scans_args *a, const e3g_config *cfg, scans_plan *p)
{
    memset(p, 0, sizeof *p);
    const char *source = a->source ? a->source : e3g_config_str(cfg, "scans", "source");
    if (strcmp(source, "synthetic") != 0 && strcmp(source, "thuman2") != 0) {
        fprintf(stderr, "e3g-scans: option '--source': expected synthetic or thuman2, got '%s'\n",
                source);
        return -1;
    }
    p->thuman = strcmp(source, "thuman2") == 0;
    /* cfg == NULL: the schema's defaults. */
    p->subjects = (int)e3g_config_int(cfg, "scans", "subjects");
    p->texture_size = (int)e3g_config_int(cfg, "scans", "texture_size");
    p->max_scans = (int)e3g_config_int(cfg, "scans", "max_scans");
    p->allow_failures = a->allow_failures || e3g_config_bool(cfg, "scans", "allow_failures");
    p->seed = (uint64_t)e3g_config_int(cfg, "pipeline", "seed");
    p->thuman_dir = a->thuman_dir ? a->thuman_dir : e3g_config_str(cfg, "scans", "thuman_dir");
    p->smplx_dir = a->smplx_dir ? a->smplx_dir : e3g_config_str(cfg, "scans", "smplx_dir");
    p->model = a->model;
    p->out_dir = a->out_dir;
    int seed;
    if (a->subjects &&
        e3g_cli_key_int(&cli, "--subjects", a->subjects, "scans", "subjects", &p->subjects))
        return -1;
    if (a->texture_size && e3g_cli_key_int(&cli, "--texture-size", a->texture_size, "scans",
                                           "texture_size", &p->texture_size))
        return -1;
    if (a->seed) {
        if (e3g_cli_key_int(&cli, "--seed", a->seed, "pipeline", "seed", &seed))
            return -1;
        p->seed = (uint64_t)seed;
    }
    if (!p->out_dir) {
        fprintf(stderr, "e3g-scans: --out-dir is required\n");
        return -1;
    }
    if (p->thuman && !p->thuman_dir[0]) {
        fprintf(stderr, "e3g-scans: source thuman2 needs --thuman-dir or [scans] thuman_dir\n");
        return -1;
    }
    if (!p->thuman && !p->model) {
        fprintf(stderr, "e3g-scans: synthetic subjects need --model body/model.npz\n");
        return -1;
    }
    if (a->pose && p->thuman) {
        fprintf(stderr, "e3g-scans: option '--pose': only synthetic subjects can be posed anew; a "
                "THuman2.0 scan is captured in its own pose (drop --pose or use --source "
                "synthetic)\n");
        return -1;
    }
    return 0;
}

/* ---- the batch ---- */

typedef struct batch {
    const scans_plan *plan;
    const e3g_body *body;
    char **ids;
    int n;
    char **errors;         /* per subject: NULL, or the failure message */
    e3g_progress *progress;
} batch;

static void run_one(batch *b, int i)
{
    e3g_err err = {{0}};
    e3g_scan s;
    int rc;
    if (b->plan->thuman) {
        rc = e3g_thuman_load(b->plan->thuman_dir, b->plan->smplx_dir, b->ids[i], &s, &err);
    } else {
        e3g_synth_subject_opts o = {b->plan->seed, b->plan->texture_size,
                                    b->plan->has_pose ? &b->plan->pose : NULL};
        rc = e3g_synth_subject(b->body, &o, i, &s, &err);
    }
    if (rc == 0) {
        rc = e3g_scan_write(b->plan->out_dir, b->ids[i], b->plan->thuman ? "thuman2" : "synthetic",
                            &s, &err);
        e3g_scan_clear(&s);
    }
    if (rc != 0)
        b->errors[i] = e3g_strdup(err.msg);
    e3g_progress_add(b->progress, 1);
}

static void run_chunk(void *ctx, int64_t begin, int64_t end, int64_t chunk)
{
    (void)chunk;
    for (int64_t i = begin; i < end; i++)
        run_one(ctx, (int)i);
}

static int make_ids(const scans_plan *p, char ***ids, int *n, e3g_err *err)
{
    if (p->thuman) {
        if (e3g_thuman_list(p->thuman_dir, ids, n, err) != 0)
            return -1;
        if (p->max_scans > 0 && *n > p->max_scans) {
            for (int i = p->max_scans; i < *n; i++)
                free((*ids)[i]);
            *n = p->max_scans;
        }
        if (*n == 0)
            return e3g_fail(err, "%s: no scan folders in the THuman2.0 folder", p->thuman_dir);
        return 0;
    }
    *n = p->subjects;
    *ids = e3g_malloc((size_t)*n * sizeof **ids);
    for (int i = 0; i < *n; i++) {
        char id[16];
        snprintf(id, sizeof id, "s%04d", i);
        (*ids)[i] = e3g_strdup(id);
    }
    return 0;
}

/* Lists the failures; returns the exit code. */
static int report(const batch *b)
{
    int failed = 0;
    for (int i = 0; i < b->n; i++)
        if (b->errors[i]) {
            e3g_error("scan %s failed: %s", b->ids[i], b->errors[i]);
            failed++;
        }
    int written = b->n - failed;
    e3g_info("%d of %d subjects written to %s", written, b->n, b->plan->out_dir);
    if (!failed)
        return 0;
    e3g_error("%d scan(s) failed and were skipped:", failed);
    for (int i = 0; i < b->n; i++)
        if (b->errors[i])
            e3g_error("  %s", b->ids[i]);
    if (written > 0 && b->plan->allow_failures) {
        e3g_warn("allow_failures is set: exiting 0 with %d scan(s) missing", failed);
        return 0;
    }
    e3g_error("fix or remove the failed scans (or set [scans] allow_failures = true)");
    return 1;
}

static int run_batch(const scans_plan *p, const e3g_body *body)
{
    e3g_err err = {{0}};
    batch b = {.plan = p, .body = body};
    if (make_ids(p, &b.ids, &b.n, &err) != 0 || e3g_mkdirs(p->out_dir, &err) != 0) {
        e3g_free_names(b.ids, b.n);
        fprintf(stderr, "e3g-scans: %s\n", err.msg);
        return 1;
    }
    b.errors = e3g_calloc((size_t)b.n, sizeof *b.errors);
    e3g_info("%s: %d subject(s) into %s%s", p->thuman ? "THuman2.0" : "synthetic", b.n, p->out_dir,
             p->has_pose ? " in the pose of --pose" : "");
    b.progress = e3g_progress_begin("subjects", b.n);
    e3g_parallel_for(b.n, 1, run_chunk, &b);
    e3g_progress_end(b.progress);
    int rc = report(&b);
    for (int i = 0; i < b.n; i++)
        free(b.errors[i]);
    free(b.errors);
    e3g_free_names(b.ids, b.n);
    return rc;
}

int main(int argc, char **argv)
{
    e3g_log_set_program("e3g-scans");
    scans_args a;
    int rc = parse_args(argc, argv, &a);
    if (rc >= 0)
        return rc;
    e3g_err err = {{0}};
    e3g_config *cfg = NULL;
    if (a.config && e3g_config_load(a.config, &cfg, &err) != 0) {
        fprintf(stderr, "e3g-scans: %s\n", err.msg);
        return 1;
    }
    scans_plan plan;
    if (make_plan(&a, cfg, &plan) != 0) {
        e3g_config_free(cfg);
        return E3G_CLI_EXIT_USAGE;
    }
    if (a.pose) {
        if (e3g_scan_pose_load(a.pose, &plan.pose, &err) != 0) {
            fprintf(stderr, "e3g-scans: option '--pose': %s\n", err.msg);
            e3g_config_free(cfg);
            return 1;
        }
        plan.has_pose = 1;
    }
    e3g_body *body = NULL;
    if (!plan.thuman && e3g_body_load(plan.model, &body, &err) != 0) {
        fprintf(stderr, "e3g-scans: %s\n", err.msg);
        e3g_config_free(cfg);
        return 1;
    }
    rc = run_batch(&plan, body);
    e3g_body_free(body);
    e3g_config_free(cfg);
    return rc;
}

/* sample_main.c — the `e3g-sample` program (stage "sample"): new avatars from the prior of a
 * training run (train/model.npz), their contact sheet and the memorisation measures against the
 * training subjects and held-out subjects (train/sample.h). Thin: options over the [sample]
 * section of --config, loading the artifacts, the library call. Usage errors exit 2, runtime
 * errors 1 with "e3g-sample: <message>"; nothing is written then. */
#include "cli.h"
#include "config.h"
#include "fsutil.h"
#include "hash.h"
#include "log.h"
#include "model.h"
#include "sample.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Bump the suffix whenever the output for the same inputs changes: the driver hashes this
 * string into the stage stamp. */
#define SAMPLE_VERSION "e3g-sample " E3G_VERSION " (sample-2)"

typedef struct sample_args {
    const char *config, *model, *dense, *volume, *anchors, *train, *views, *heldout, *out;
    const char *seed, *count;
} sample_args;

static void usage(FILE *fp)
{
    fputs("usage: e3g-sample [--config CFG] --model BODY.npz --dense DENSE.npz --volume SKIN.npz\n"
          "                  --anchors ANCHORS.npz --train DIR --views DIR [--heldout-views DIR]\n"
          "                  --out DIR [--seed S] [--count N]\n"
          "       e3g-sample --version | --help\n"
          "\n"
          "Draws N new avatars from the diffusion prior of a training run (--train: train/ with\n"
          "model.npz; DDIM with the EMA UNet, decoded by the EMA decoders) and writes into --out:\n"
          "<k>.npz (k = 0000, ...: avatar files as train/fit/<id>.npz), contact_sheet.png (a row\n"
          "per sample, [sample] sheet_views views around it in the pose of [sample] pose) and\n"
          "metrics.json: each sample's nearest training subject (--views) and nearest held-out\n"
          "subject (--heldout-views: subjects never trained on) by the PSNR of its renders in\n"
          "that subject's pose and shape against its images, the spread (mean pairwise PSNR) and\n"
          "the silhouette IoU against the bare body. Settings: the [sample] section of --config\n"
          "(the [train] section must be the one the model was trained with); --seed and --count\n"
          "override [sample] seed and count. Sample k is the same for any --count. E3G_THREADS\n"
          "sets the thread count (results do not depend on it).\n",
          fp);
}

static const e3g_cli_info cli = {"e3g-sample", SAMPLE_VERSION, usage, 0};

static int parse_args(int argc, char **argv, sample_args *a)
{
    memset(a, 0, sizeof *a);
    e3g_cli_opt opts[] = {
        {"--config", E3G_CLI_VALUE, .value = &a->config},
        {"--model", E3G_CLI_VALUE, .value = &a->model},
        {"--dense", E3G_CLI_VALUE, .value = &a->dense},
        {"--volume", E3G_CLI_VALUE, .value = &a->volume},
        {"--anchors", E3G_CLI_VALUE, .value = &a->anchors},
        {"--train", E3G_CLI_VALUE, .value = &a->train},
        {"--views", E3G_CLI_VALUE, .value = &a->views},
        {"--heldout-views", E3G_CLI_VALUE, .value = &a->heldout},
        {"--out", E3G_CLI_VALUE, .value = &a->out},
        {"--seed", E3G_CLI_VALUE, .value = &a->seed},
        {"--count", E3G_CLI_VALUE, .value = &a->count},
        {0},
    };
    int rc = e3g_cli_parse(argc, argv, opts, &cli);
    if (rc >= 0)
        return rc;
    const char *need[][2] = {{"--model", a->model},   {"--dense", a->dense},
                             {"--volume", a->volume}, {"--anchors", a->anchors},
                             {"--train", a->train},   {"--views", a->views},
                             {"--out", a->out}};
    for (size_t i = 0; i < sizeof need / sizeof need[0]; i++)
        if (!need[i][1])
            return e3g_cli_usage_error(&cli, "%s is required", need[i][0]);
    return -1;
}

static int runtime_error(const e3g_err *err)
{
    fprintf(stderr, "e3g-sample: %s\n", err->msg);
    return 1;
}

int main(int argc, char **argv)
{
    e3g_log_set_program("e3g-sample");
    sample_args a;
    int rc = parse_args(argc, argv, &a);
    if (rc >= 0)
        return rc;
    e3g_err err = {{0}};
    e3g_config *cfg = NULL;
    if (a.config && e3g_config_load(a.config, &cfg, &err))
        return runtime_error(&err);
    e3g_fit_config fc;
    e3g_sample_config sc;
    rc = e3g_fit_config_from(cfg, &fc, &err);
    if (rc == 0)
        rc = e3g_sample_config_from(cfg, &sc, &err);
    e3g_config_free(cfg);
    if (rc)
        return runtime_error(&err);
    int seed;
    if (a.seed) {
        if ((rc = e3g_cli_key_int(&cli, "--seed", a.seed, "sample", "seed", &seed)))
            return rc;
        sc.seed = (uint64_t)seed;
    }
    if (a.count && (rc = e3g_cli_key_int(&cli, "--count", a.count, "sample", "count", &sc.count)))
        return rc;

    e3g_body *body = NULL;
    e3g_dense *dense = NULL;
    e3g_skin_volume *vol = NULL;
    e3g_subjects *train = NULL, *heldout = NULL;
    e3g_model *model = NULL;
    e3g_sample_inputs in = {.version = SAMPLE_VERSION};
    char mpath[4200];
    snprintf(mpath, sizeof mpath, "%s/model.npz", a.train);
    double t0 = e3g_now();
    rc = -1;
    if (!e3g_file_exists(mpath)) {
        e3g_fail(&err, "%s: not found (the train stage writes it: train first, or give the "
                 "--train folder of a run that did)", mpath);
        goto done;
    }
    if (e3g_body_load(a.model, &body, &err) || e3g_dense_load(a.dense, &dense, &err) ||
        e3g_skin_volume_load(a.volume, &vol, &err) ||
        e3g_hash_file(a.anchors, &in.template_hash, &err) ||
        e3g_subjects_load(a.views, 0, sc.max_subjects, &train, &err) ||
        (a.heldout && e3g_subjects_load(a.heldout, 0, 0, &heldout, &err)))
        goto done;
    if (!(model = e3g_model_load(mpath, &fc, body, dense, vol, in.template_hash,
                                 e3g_fit_fingerprint(&fc, in.template_hash, train), &err)))
        goto done;
    e3g_info("%s: iteration %lld; %d samples, %d DDIM steps; %d training and %d held-out "
             "subjects", mpath, (long long)model->iteration, sc.count, sc.steps, train->count,
             heldout ? heldout->count : 0);
    in.model = model, in.body = body, in.train = train, in.heldout = heldout;
    rc = e3g_sample_run(&sc, &in, a.out, &err);
    if (rc == 0)
        e3g_info("done in %.1f s: %d avatars, contact sheet and metrics in %s", e3g_now() - t0,
                 sc.count, a.out);
done:
    e3g_model_free(model);
    e3g_subjects_free(train);
    e3g_subjects_free(heldout);
    e3g_skin_volume_free(vol);
    e3g_dense_free(dense);
    e3g_body_free(body);
    return rc ? runtime_error(&err) : 0;
}

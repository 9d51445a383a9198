/* train_main.c — the `e3g-train` program (stage "train"): fits every subject under views/ as a
 * UV features plane with the shared decoders (train/fit.h), and writes train/ (checkpoint.npz,
 * codes.npz, metrics.csv, loss.png, fit/<id>.npz avatar files, fit/<id>.png). Thin: options
 * (command line over the [train] section of --config), loading the artifacts, the loop. A rerun
 * resumes from the checkpoint; SIGINT / SIGTERM write one and exit 130. Usage errors exit 2,
 * runtime errors 1 with "e3g-train: <message>". Under `mpirun -n N` the batch is split over the
 * N processes (fit.c, comm.h) with the same results as one; rank 0 logs and writes, and a runtime
 * error on any rank ends them all (MPI_Abort). */
#include "cli.h"
#include "comm.h"
#include "config.h"
#include "fit.h"
#include "fsutil.h"
#include "log.h"

#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Bump the suffix whenever the output for the same inputs changes: the driver hashes this
 * string into the stage stamp. */
#define TRAIN_VERSION "e3g-train " E3G_VERSION " (train-4)"

typedef struct train_args {
    const char *config, *model, *dense, *volume, *anchors, *views, *novel, *out;
    const char *iterations;
    int restart, restart_stale;
} train_args;

static void usage(FILE *fp)
{
    fputs("usage: e3g-train [--config CFG] --model BODY.npz --dense DENSE.npz --volume SKIN.npz\n"
          "                 --anchors ANCHORS.npz --views DIR [--novel-views DIR] --out DIR\n"
          "                 [--iterations N] [--restart | --restart-stale]\n"
          "       e3g-train --version | --help\n"
          "\n"
          "Fits a UV features plane per identity of --views (views/<id>/cameras.json + images)\n"
          "and the shared decoders, E3Gen's avatar model, and writes into --out: checkpoint.npz,\n"
          "codes.npz, metrics.csv, loss.png and, at the end, fit/<id>.npz (avatar files) and\n"
          "fit/<id>.png (held-out views: ground truth | render). Settings come from the [train]\n"
          "section of --config (or its defaults); --iterations overrides [train] iterations.\n"
          "--novel-views: the same identities rendered in another pose (e3g-scans --pose); the\n"
          "fitted avatars are posed to it and compared. A rerun with a checkpoint in --out resumes\n"
          "(it must match the configuration); --restart ignores and replaces it; --restart-stale\n"
          "replaces it only when it was made with another configuration (the driver's mode).\n"
          "SIGINT/SIGTERM write a checkpoint and exit 130. E3G_THREADS sets the thread count (results do not\n"
          "depend on it). Under `mpirun -n N e3g-train ...` the N processes split each batch and\n"
          "give the same outputs as one process (rank 0 writes them); SIGUSR1 to mpirun stops\n"
          "them gracefully (mpirun ends the job on SIGTERM: it resumes from the last checkpoint).\n",
          fp);
}

static const e3g_cli_info cli = {"e3g-train", TRAIN_VERSION, usage, 0};

static int runtime_error(const e3g_err *err)
{
    if (e3g_comm_size() > 1) {
        fprintf(stderr, "e3g-train: rank %d: %s\n", e3g_comm_rank(), err->msg);
        e3g_comm_abort(1); /* the other ranks would wait in a collective forever */
    }
    fprintf(stderr, "e3g-train: %s\n", err->msg);
    return 1;
}

static volatile int stop_flag;

static void on_signal(int sig)
{
    (void)sig;
    stop_flag = 1;
}

static int parse_args(int argc, char **argv, train_args *a)
{
    memset(a, 0, sizeof *a);
    e3g_cli_opt opts[] = {
        {"--config", E3G_CLI_VALUE, .value = &a->config},
        {"--model", E3G_CLI_VALUE, .value = &a->model},
        {"--dense", E3G_CLI_VALUE, .value = &a->dense},
        {"--volume", E3G_CLI_VALUE, .value = &a->volume},
        {"--anchors", E3G_CLI_VALUE, .value = &a->anchors},
        {"--views", E3G_CLI_VALUE, .value = &a->views},
        {"--novel-views", E3G_CLI_VALUE, .value = &a->novel},
        {"--out", E3G_CLI_VALUE, .value = &a->out},
        {"--iterations", E3G_CLI_VALUE, .value = &a->iterations},
        {"--restart", E3G_CLI_FLAG, .flag = &a->restart, .set = 1},
        {"--restart-stale", E3G_CLI_FLAG, .flag = &a->restart_stale, .set = 1},
        {0},
    };
    int rc = e3g_cli_parse(argc, argv, opts, &cli);
    if (rc >= 0)
        return rc;
    const char *need[][2] = {{"--model", a->model},     {"--dense", a->dense},
                             {"--volume", a->volume},   {"--anchors", a->anchors},
                             {"--views", a->views},     {"--out", a->out}};
    for (size_t i = 0; i < sizeof need / sizeof need[0]; i++)
        if (!need[i][1])
            return e3g_cli_usage_error(&cli, "%s is required", need[i][0]);
    return -1;
}

static int run(int argc, char **argv);

int main(int argc, char **argv)
{
    e3g_comm_init(&argc, &argv);
    int rc = run(argc, argv);
    e3g_comm_finalize();
    return rc;
}

static int run(int argc, char **argv)
{
    e3g_log_set_program("e3g-train");
    if (e3g_comm_rank() > 0)
        e3g_log_set_level(E3G_LOG_WARN);   /* rank 0 speaks for the run */
    train_args a;
    int rc = parse_args(argc, argv, &a);
    if (rc >= 0)
        return rc;
    e3g_err err = {{0}};
    e3g_config *cfg = NULL;
    if (a.config && e3g_config_load(a.config, &cfg, &err))
        return runtime_error(&err);
    e3g_fit_config fc;
    rc = e3g_fit_config_from(cfg, &fc, &err);
    int max_subjects = (int)e3g_config_int(cfg, "train", "max_subjects");
    e3g_config_free(cfg);
    if (rc)
        return runtime_error(&err);
    if (a.iterations && (rc = e3g_cli_key_int(&cli, "--iterations", a.iterations, "train",
                                              "iterations", &fc.iterations)))
        return rc;

    e3g_body *body = NULL;
    e3g_dense *dense = NULL;
    e3g_skin_volume *vol = NULL;
    e3g_subjects *subs = NULL, *novel = NULL;
    e3g_fit *fit = NULL;
    e3g_fit_inputs in = {0};
    double t0 = e3g_now();
    rc = -1;
    if (e3g_body_load(a.model, &body, &err) || e3g_dense_load(a.dense, &dense, &err) ||
        e3g_skin_volume_load(a.volume, &vol, &err) ||
        e3g_hash_file(a.anchors, &in.template_hash, &err) ||
        e3g_subjects_load(a.views, fc.holdout_views, max_subjects, &subs, &err) ||
        (a.novel && e3g_subjects_load(a.novel, fc.holdout_views, max_subjects, &novel, &err)))
        goto done;
    e3g_info("%d subjects, %d x %d views, %d anchors; %d iterations", subs->count, subs->width,
             subs->height, dense->nf, fc.iterations);
    if (e3g_comm_size() > 1)
        e3g_info("%d processes: each takes a block of every batch", e3g_comm_size());
    in.body = body, in.dense = dense, in.vol = vol, in.subjects = subs, in.novel = novel;
    if (!(fit = e3g_fit_new(&fc, &in, a.out, a.restart ? 1 : a.restart_stale ? 2 : 0, &err)))
        goto done;
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    signal(SIGUSR1, on_signal);   /* mpirun forwards SIGUSR1 to the ranks (SIGTERM ends the job) */
    rc = e3g_fit_run(fit, &stop_flag, &err);
    if (rc == 0) {
        e3g_fit_eval ev;
        if (e3g_fit_final_eval(fit, &ev, &err) != 0)
            rc = -1;
        else
            e3g_info("done in %.1f s: held-out PSNR %.2f dB, SSIM %.4f; novel-pose PSNR %.2f dB, "
                     "SSIM %.4f", e3g_now() - t0, ev.psnr, ev.ssim, ev.novel_psnr,
                     ev.novel_ssim);
    }
done:
    e3g_fit_free(fit);
    e3g_subjects_free(subs);
    e3g_subjects_free(novel);
    e3g_skin_volume_free(vol);
    e3g_dense_free(dense);
    e3g_body_free(body);
    if (rc == 1)
        return 130;
    return rc ? runtime_error(&err) : 0;
}

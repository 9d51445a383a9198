/* bench_train.c — the iteration time of e3g-train at the embedded default configuration and its
 * split (decode, deform, render forward, render backward, decoder backward, optimiser), on the
 * artifacts of a default run (`./e3gen run` first: reads work/ in the current directory, or the
 * folder given as the first argument). Prints `name: value unit` lines; not part of the suite. */
#include "config.h"
#include "fit.h"
#include "fsutil.h"
#include "log.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

int main(int argc, char **argv)
{
    const char *w = argc > 1 ? argv[1] : "work";
    char p[5][4096];
    const char *names[5] = {"body/model.npz", "subdiv/dense.npz", "bake/skin_volume.npz",
                            "bake/anchors.npz", "views"};
    for (int i = 0; i < 5; i++) {
        snprintf(p[i], sizeof p[i], "%s/%s", w, names[i]);
        if (!e3g_file_exists(p[i])) {
            fprintf(stderr, "bench_train: %s missing: run `./e3gen run` first (or pass the work "
                    "folder)\n", p[i]);
            return 1;
        }
    }
    e3g_log_set_level(E3G_LOG_WARN);
    e3g_err err = {{0}};
    e3g_fit_config fc;
    e3g_body *body = NULL;
    e3g_dense *dense = NULL;
    e3g_skin_volume *vol = NULL;
    e3g_subjects *subs = NULL;
    e3g_fit_inputs in = {0};
    if (e3g_fit_config_from(NULL, &fc, &err) || e3g_body_load(p[0], &body, &err) ||
        e3g_dense_load(p[1], &dense, &err) || e3g_skin_volume_load(p[2], &vol, &err) ||
        e3g_hash_file(p[3], &in.template_hash, &err) ||
        e3g_subjects_load(p[4], fc.holdout_views, 0, &subs, &err)) {
        fprintf(stderr, "bench_train: %s\n", err.msg);
        return 1;
    }
    in.body = body, in.dense = dense, in.vol = vol, in.subjects = subs;
    char tmp[] = "/tmp/bench_train.XXXXXX";
    if (!mkdtemp(tmp))
        return 1;
    e3g_fit *f = e3g_fit_new(&fc, &in, tmp, 1, &err);
    if (!f) {
        fprintf(stderr, "bench_train: %s\n", err.msg);
        return 1;
    }
    enum { WARM = 1, RUNS = 3 };
    e3g_fit_times sum = {0}, t;
    for (int r = 0; r < WARM + RUNS; r++) {
        if (e3g_fit_iteration(f, &t, &err) != 0) {
            fprintf(stderr, "bench_train: %s\n", err.msg);
            return 1;
        }
        if (r < WARM)
            continue;
        sum.decode += t.decode, sum.deform += t.deform, sum.render_fwd += t.render_fwd;
        sum.render_bwd += t.render_bwd, sum.decoder_bwd += t.decoder_bwd;
        sum.optim += t.optim, sum.total += t.total;
    }
    printf("train_subjects: %d count\n", subs->count);
    printf("train_gaussians: %d count\n", dense->nf);
    printf("train_batch: %d count\n", fc.batch);
    printf("train_iteration: %.1f ms\n", 1e3 * sum.total / RUNS);
    printf("train_decode: %.1f ms\n", 1e3 * sum.decode / RUNS);
    printf("train_deform: %.1f ms\n", 1e3 * sum.deform / RUNS);
    printf("train_render_forward: %.1f ms\n", 1e3 * sum.render_fwd / RUNS);
    printf("train_render_backward: %.1f ms\n", 1e3 * sum.render_bwd / RUNS);
    printf("train_decoder_backward: %.1f ms\n", 1e3 * sum.decoder_bwd / RUNS);
    printf("train_optimiser: %.1f ms\n", 1e3 * sum.optim / RUNS);
    double other = sum.total - sum.decode - sum.deform - sum.render_fwd - sum.render_bwd -
                   sum.decoder_bwd - sum.optim;
    printf("train_other: %.1f ms\n", 1e3 * other / RUNS);
    e3g_fit_free(f);
    e3g_rmtree(tmp, &err);
    e3g_subjects_free(subs);
    e3g_skin_volume_free(vol);
    e3g_dense_free(dense);
    e3g_body_free(body);
    return 0;
}

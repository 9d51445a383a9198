/* bench_deform.c — speed of the Gaussian deformation (core/body/deform.h) on the default synthetic
 * template at dense level 1 (one Gaussian per dense triangle, no posedirs, as bench_bake builds it)
 * with its baked skinning volume: pose preparation (joint LBS + per-triangle offsets), forward
 * (x_d, R), backward (dL/dx_c, dL/dr) and the covariance with its backward, for a random pose.
 * Best of E3G_BENCH_REPS (default 3) repetitions. Prints one `name: value unit` line per figure. */
#include "deform.h"
#include "dense_build.h"
#include "log.h"
#include "synth_body.h"
#include "threads.h"
#include "volume_bake.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

static uint64_t rng = 0x2545F4914F6CDD1Dull;

static double urange(double a, double b)
{
    rng ^= rng << 13;
    rng ^= rng >> 7;
    rng ^= rng << 17;
    return a + (b - a) * ((double)(rng >> 11) / 9007199254740992.0);
}

int main(void)
{
    e3g_log_set_level(E3G_LOG_WARN);
    int reps = 3;
    const char *env = getenv("E3G_BENCH_REPS");
    if (env && atoi(env) > 0) reps = atoi(env);
    e3g_err err = {{0}};
    e3g_synth_opts so;
    e3g_synth_opts_default(&so);
    e3g_dense_opts o;
    e3g_dense_opts_default(&o);
    o.level = 1;
    o.posedirs = 0;
    e3g_volume_opts vo;
    e3g_volume_opts_default(&vo);
    e3g_body *b = NULL;
    e3g_dense *d = NULL;
    e3g_skin_volume *v = NULL;
    if (e3g_synth_body_build(&so, &b, &err) || e3g_dense_build(b, &o, &d, &err) ||
        e3g_volume_bake(NULL, d->vertices, d->weights, d->nv, &vo, &v, &err)) {
        fprintf(stderr, "bench_deform: synthetic template: %s\n", err.msg);
        return 1;
    }
    e3g_pose_params canon, p;
    e3g_pose_params_zero(&canon);
    canon.transl[1] = 0.35;
    e3g_pose_params_zero(&p);
    for (int i = 0; i < 63; i++) p.body_pose[i] = urange(-0.5, 0.5);
    for (int i = 0; i < 3; i++) p.global_orient[i] = urange(-1, 1);
    p.n_betas = 10;
    for (int i = 0; i < 10; i++) p.betas[i] = urange(-1, 1);
    e3g_deformer *df = e3g_deformer_new(b, d, v, &canon, &err);
    if (!df) {
        fprintf(stderr, "bench_deform: %s\n", err.msg);
        return 1;
    }
    int64_t n = e3g_deformer_count(df);
    float *xc = malloc(sizeof(float) * 3 * n), *r = malloc(sizeof(float) * 3 * n);
    float *xd = malloc(sizeof(float) * 3 * n), *R = malloc(sizeof(float) * 9 * n);
    float *gxd = malloc(sizeof(float) * 3 * n), *gR = malloc(sizeof(float) * 9 * n);
    float *gxc = malloc(sizeof(float) * 3 * n), *gr = malloc(sizeof(float) * 3 * n);
    float *s = malloc(sizeof(float) * 3 * n), *cov = malloc(sizeof(float) * 6 * n);
    float *dcov = malloc(sizeof(float) * 6 * n), *ds = malloc(sizeof(float) * 3 * n);
    for (int64_t i = 0; i < 3 * n; i++) {
        xc[i] = (float)(d->anchor_position[i] + urange(-0.005, 0.005));
        r[i] = (float)urange(-1.5, 1.5);
        gxd[i] = (float)urange(-1, 1);
        s[i] = (float)urange(0.001, 0.01);
    }
    for (int64_t i = 0; i < 9 * n; i++) gR[i] = (float)urange(-1, 1);
    for (int64_t i = 0; i < 6 * n; i++) dcov[i] = (float)urange(-1, 1);
    int body = 0;
    for (int64_t g = 0; g < n; g++) body += d->anchor_part[g] == E3G_PART_BODY;

    double t_prep = INFINITY, t_fwd = INFINITY, t_bwd = INFINITY, t_cov = INFINITY,
           t_covb = INFINITY;
    for (int k = 0; k < reps; k++) {
        e3g_deform_pose dp;
        double t0 = e3g_now();
        if (e3g_deform_pose_prepare(df, &p, &dp, &err)) {
            fprintf(stderr, "bench_deform: %s\n", err.msg);
            return 1;
        }
        double t1 = e3g_now();
        e3g_deform_forward(df, &dp, xc, r, xd, R, &err);
        double t2 = e3g_now();
        e3g_deform_backward(df, &dp, xc, r, gxd, gR, gxc, gr, &err);
        double t3 = e3g_now();
        e3g_deform_cov(n, R, s, cov);
        double t4 = e3g_now();
        e3g_deform_cov_backward(n, R, s, dcov, gR, ds);
        double t5 = e3g_now();
        t_prep = fmin(t_prep, t1 - t0);
        t_fwd = fmin(t_fwd, t2 - t1);
        t_bwd = fmin(t_bwd, t3 - t2);
        t_cov = fmin(t_cov, t4 - t3);
        t_covb = fmin(t_covb, t5 - t4);
        e3g_deform_pose_release(&dp);
    }
    printf("threads: %d threads\n", e3g_threads_get());
    printf("deform_gaussians: %lld Gaussians\n", (long long)n);
    printf("deform_body_gaussians: %d Gaussians\n", body);
    printf("deform_pose_prepare: %.2f ms\n", 1e3 * t_prep);
    printf("deform_forward: %.2f ms\n", 1e3 * t_fwd);
    printf("deform_backward: %.2f ms\n", 1e3 * t_bwd);
    printf("deform_cov: %.2f ms\n", 1e3 * t_cov);
    printf("deform_cov_backward: %.2f ms\n", 1e3 * t_covb);
    free(xc); free(r); free(xd); free(R); free(gxd); free(gR); free(gxc); free(gr);
    free(s); free(cov); free(dcov); free(ds);
    e3g_deformer_free(df);
    e3g_skin_volume_free(v);
    e3g_dense_free(d);
    e3g_body_free(b);
    return 0;
}

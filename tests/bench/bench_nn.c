/* bench_nn.c — train/nn speed: conv2d forward+backward GFLOP/s at the training shapes next to
 * OpenBLAS's own multi-threaded sgemm of the same (M, N, K) in the same process (the ratio is the
 * figure), and one UNet training step (forward + MSE + backward + Adam) with peak memory for the
 * `small`, `paper` and default configurations. The default UNet is taken to be `small` (the
 * train stage's config does not exist yet). Prints `name: value unit` lines.
 * E3G_BENCH_REPS overrides the repetitions; E3G_BENCH_PARTS picks parts (a comma list of conv,
 * small, default, paper; all by default). The paper step is timed once after one untimed step. */
#include "log.h"
#include "nn.h"
#include "nn_optim.h"
#include "nn_unet.h"
#include "threads.h"

#include <cblas.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>

static int reps(int dflt)
{
    const char *s = getenv("E3G_BENCH_REPS");
    return s && atoi(s) > 0 ? atoi(s) : dflt;
}

static void fill(float *v, int64_t n, uint64_t seed)
{
    for (int64_t i = 0; i < n; i++) {
        seed = seed * 6364136223846793005ull + 1442695040888963407ull;
        v[i] = (float)((double)(seed >> 40) / (double)(1ull << 24) - 0.5);
    }
}

static double maxrss_mib(void)
{
    struct rusage ru;
    getrusage(RUSAGE_SELF, &ru);
    return (double)ru.ru_maxrss / 1024.0;
}

/* OpenBLAS's own sgemm of one (M, N, K) with its threads = ours, best of r. */
static double sgemm_gflops(int M, int N, int K, int r)
{
    float *A = malloc((size_t)M * K * 4), *B = malloc((size_t)K * N * 4), *C = malloc((size_t)M * N * 4);
    fill(A, (int64_t)M * K, 1), fill(B, (int64_t)K * N, 2);
    openblas_set_num_threads(e3g_threads_get());
    double best = 1e30;
    for (int i = 0; i <= r; i++) {
        double t = e3g_now();
        cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, M, N, K, 1.0f, A, K, B, N, 0.0f, C, N);
        t = e3g_now() - t;
        if (i > 0 && t < best)
            best = t;
    }
    openblas_set_num_threads(1);
    free(A), free(B), free(C);
    return 2.0 * M * N * K / best * 1e-9;
}

static void bench_conv(const char *name, int N, int cin, int cout, int k, int S, int r)
{
    e3g_err err;
    e3g_nn_params *P = e3g_nn_params_create(1);
    e3g_nn_tensor *w = e3g_nn_param(P, "w", cout, cin, k, k, 0, E3G_NN_INIT_FAN_IN, 1, &err);
    e3g_nn_tensor *b = e3g_nn_param(P, "b", cout, 1, 1, 1, 0, E3G_NN_INIT_ZERO, 0, &err);
    e3g_nn_graph *g = e3g_nn_graph_create(0);
    double best = 1e30;
    for (int i = 0; i <= r; i++) {
        e3g_nn_graph_reset(g);
        e3g_nn_tensor *x = e3g_nn_tensor_new(g, N, cin, S, S);
        x->needs_grad = 1;
        fill(x->v, e3g_nn_numel(x), 3);
        double t0 = e3g_now();
        e3g_nn_tensor *y = e3g_nn_conv2d(g, x, w, b, 1, k / 2);
        double t = e3g_now() - t0;   /* forward; the seed's fill is not timed */
        float *seed = e3g_nn_scratch(g, e3g_nn_numel(y));
        fill(seed, e3g_nn_numel(y), 4);
        t0 = e3g_now();
        e3g_nn_backward_seed(g, y, seed, &err);
        t += e3g_now() - t0;
        if (i > 0 && t < best)
            best = t;
    }
    int M = cout, K = cin * k * k, Ncol = N * S * S;
    double conv = 6.0 * M * Ncol * K / best * 1e-9, ref = sgemm_gflops(M, Ncol, K, r);
    printf("conv_%s_fwd_bwd: %.1f GFLOP/s\n", name, conv);
    printf("conv_%s_sgemm: %.1f GFLOP/s\n", name, ref);
    printf("conv_%s_ratio: %.2f x\n", name, conv / ref);
    e3g_nn_graph_free(g);
    e3g_nn_params_free(P);
}

static void bench_unet(const char *name, const e3g_unet_config *c, int batch, int steps)
{
    e3g_err err;
    e3g_nn_params *P = e3g_nn_params_create(1);
    e3g_unet *u = e3g_unet_create(P, "unet", c, &err);
    if (!u) {
        fprintf(stderr, "bench_nn: %s\n", err.msg);
        exit(1);
    }
    e3g_nn_adam_config ac;
    e3g_nn_adam_config_default(&ac);
    ac.lr[0] = 1e-4f;
    e3g_nn_adam *opt = e3g_nn_adam_create(P, &ac);
    e3g_nn_graph *g = e3g_nn_graph_create(0);
    int S = c->image_size;
    double best = 1e30;
    size_t peak = 0;
    int regrow = 0;
    for (int i = 0; i <= steps; i++) {   /* step 0 plans the arena and is not timed */
        double t = e3g_now();
        e3g_nn_graph_reset(g);
        regrow += i > 1 && e3g_nn_graph_grew(g);
        e3g_nn_tensor *x = e3g_nn_tensor_new(g, batch, c->in_channels, S, S);
        e3g_nn_tensor *tt = e3g_nn_tensor_new(g, batch, 1, 1, 1);
        e3g_nn_tensor *tgt = e3g_nn_tensor_new(g, batch, c->out_channels, S, S);
        fill(x->v, e3g_nn_numel(x), 5), fill(tgt->v, e3g_nn_numel(tgt), 6);
        for (int n = 0; n < batch; n++)
            tt->v[n] = (float)(100 + 200 * n);
        e3g_nn_tensor *loss = e3g_nn_mse(g, e3g_unet_forward(g, u, x, tt), tgt);
        e3g_nn_params_zero_grad(P);
        if (e3g_nn_backward(g, loss, &err) != 0) {
            fprintf(stderr, "bench_nn: %s\n", err.msg);
            exit(1);
        }
        e3g_nn_adam_step(opt);
        t = e3g_now() - t;
        if (i > 0 && t < best)
            best = t;
        if (e3g_nn_graph_peak(g) > peak)
            peak = e3g_nn_graph_peak(g);
    }
    e3g_nn_graph_reset(g);                 /* did the last timed step fit the planned arena? */
    regrow += steps > 0 && e3g_nn_graph_grew(g);
    double params = (double)e3g_nn_params_numel(P, -1);
    printf("unet_%s_params: %.2f M\n", name, params * 1e-6);
    printf("unet_%s_step: %.0f ms\n", name, best * 1e3);
    printf("unet_%s_peak_mem: %.0f MiB\n", name, (double)peak / (1 << 20));
    printf("unet_%s_maxrss: %.0f MiB\n", name, maxrss_mib());
    printf("unet_%s_arena_regrowths: %d count\n", name, regrow);
    fflush(stdout);
    e3g_nn_graph_free(g);
    e3g_nn_adam_free(opt);
    e3g_unet_free(u);
    e3g_nn_params_free(P);
}

static int want(const char *part)
{
    const char *s = getenv("E3G_BENCH_PARTS");
    return !s || !*s || strstr(s, part) != NULL;
}

int main(void)
{
    int r = reps(3);
    printf("threads: %d count\n", e3g_threads_get());
    /* Decoders on a 128^2 UV plane, batch 4; UNet convs at 64^2 (small config), batch 4. */
    if (want("conv")) {
        bench_conv("dec_g_16to64_128", 4, 16, 64, 3, 128, r);
        bench_conv("dec_a_16to128_128", 4, 16, 128, 3, 128, r);
        bench_conv("unet_64to64_64", 4, 64, 64, 3, 64, r);
        bench_conv("unet_128to128_64", 4, 128, 128, 3, 64, r);
        bench_conv("unet_1x1_128to128_64", 4, 128, 128, 1, 64, r);
        fflush(stdout);
    }
    e3g_unet_config c;
    e3g_unet_config_small(&c);
    if (want("small"))
        bench_unet("small", &c, 4, r);
    if (want("default"))
        bench_unet("default", &c, 4, r);   /* default = small until the train config exists */
    e3g_unet_config_paper(&c);
    if (want("paper"))
        bench_unet("paper", &c, 1, 1);
    return 0;
}

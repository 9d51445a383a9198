/* bench_nn.c — train/nn speed: conv2d forward+backward GFLOP/s at the training shapes next to
 * OpenBLAS's own multi-threaded sgemm of the same (M, N, K) in the same process (the ratio is the
 * figure), and one UNet training step (forward + MSE + backward + Adam) with peak memory for the
 * `small`, `paper` and default configurations (default: the prior of configs/default.ini).
 * Prints `name: value unit` lines.
 * The `gemm` part times the Winograd products' own kernels (nn_gemm.h, one thread) against a
 * one-thread cblas_sgemm of the same shape on plain row-major operands.
 * E3G_BENCH_REPS overrides the repetitions; E3G_BENCH_PARTS picks parts (a comma list of gemm,
 * conv, small, default, paper; all by default). The paper step is timed twice after one untimed step
 * (the first timed step also pays for touching the arena it planned).
 * Right after our small and paper steps, the PyTorch twin of the same UNet and step
 * (tests/bench/torch_unet.py, found through $E3G_TORCH_UNET, $E3G_SOURCE_ROOT or this file's
 * path) runs in a child with the same thread count: its step time and peak memory are printed
 * beside ours with the speed-up, or one `skipped` line where python3 or torch is absent. */
#include "log.h"
#include "nn.h"
#include "nn_gemm.h"
#include "nn_optim.h"
#include "nn_unet.h"
#include "threads.h"

#include <cblas.h>
#include <ctype.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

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

/* CPU seconds of all threads so far: on a shared machine the step's CPU time varies less than
 * its wall time. */
static double cpu_s(void)
{
    struct rusage ru;
    getrusage(RUSAGE_SELF, &ru);
    return (double)(ru.ru_utime.tv_sec + ru.ru_stime.tv_sec) +
           1e-6 * (double)(ru.ru_utime.tv_usec + ru.ru_stime.tv_usec);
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

/* One Winograd product shape, ours against OpenBLAS on one thread, best of r (x 20 calls):
 * M x (tiles) x K as the forward (panels) and as the weight gradient (dot, M x K over tiles). */
static void bench_gemm(int M, int tiles, int K, int r)
{
    int nblk = (tiles + NN_GEMM_NR - 1) / NN_GEMM_NR, T = nblk * NN_GEMM_NR;
    size_t na = nn_gemm_packed_floats(M, K), nb = nblk * nn_gemm_panel_floats(K);
    size_t nc = nblk * nn_gemm_panel_floats(M);
    float *A = calloc(na, 4), *B = malloc(nb * 4), *C = malloc(nc * 4);
    float *D = malloc(nc * 4), *W = malloc((size_t)M * K * 4);
    float *S = malloc(nn_gemm_dot_scratch_floats(K) * 4);
    fill(A, (int64_t)na, 1), fill(B, (int64_t)nb, 2), fill(D, (int64_t)nc, 3);
    double best[4] = {1e30, 1e30, 1e30, 1e30};
    for (int i = 0; i <= r; i++)
        for (int which = 0; which < 4; which++) {
            double t = e3g_now();
            for (int rep = 0; rep < 20; rep++)
                switch (which) {
                case 0: nn_gemm_panels(M, K, nblk, A, B, C); break;
                case 1:
                    cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, M, T, K, 1.0f, A, K, B,
                                T, 0.0f, C, T);
                    break;
                case 2: nn_gemm_dot(M, K, nblk, D, B, W, K, NN_GEMM_NR, S); break;
                default:
                    cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, M, K, T, 1.0f, D, T, B,
                                T, 0.0f, W, K);
                }
            t = (e3g_now() - t) / 20;
            if (i > 0 && t < best[which])
                best[which] = t;
        }
    double f = 2.0 * M * K * T * 1e-9;
    printf("gemm_%dx%dx%d_ours: %.1f GFLOP/s\n", M, tiles, K, f / best[0]);
    printf("gemm_%dx%dx%d_sgemm: %.1f GFLOP/s\n", M, tiles, K, f / best[1]);
    printf("gemm_%dx%dx%d_dot_ours: %.1f GFLOP/s\n", M, tiles, K, f / best[2]);
    printf("gemm_%dx%dx%d_dot_sgemm: %.1f GFLOP/s\n", M, tiles, K, f / best[3]);
    free(A), free(B), free(C), free(D), free(W), free(S);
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

/* One UNet training step, best of `steps` after one untimed step; returns the best in ms. */
static double bench_unet(const char *name, const e3g_unet_config *c, int batch, int steps)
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
    double best = 1e30, best_cpu = 1e30;
    size_t peak = 0;
    int regrow = 0;
    for (int i = 0; i <= steps; i++) {   /* step 0 plans the arena and is not timed */
        double t = e3g_now(), cpu = cpu_s();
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
        t = e3g_now() - t, cpu = cpu_s() - cpu;
        if (i > 0 && t < best)
            best = t;
        if (i > 0 && cpu < best_cpu)
            best_cpu = cpu;
        if (e3g_nn_graph_peak(g) > peak)
            peak = e3g_nn_graph_peak(g);
    }
    e3g_nn_graph_reset(g);                 /* did the last timed step fit the planned arena? */
    regrow += steps > 0 && e3g_nn_graph_grew(g);
    double params = (double)e3g_nn_params_numel(P, -1);
    printf("unet_%s_params: %.2f M\n", name, params * 1e-6);
    printf("unet_%s_step: %.0f ms\n", name, best * 1e3);
    printf("unet_%s_step_cpu: %.0f ms\n", name, best_cpu * 1e3);
    printf("unet_%s_peak_mem: %.0f MiB\n", name, (double)peak / (1 << 20));
    printf("unet_%s_maxrss: %.0f MiB\n", name, maxrss_mib());
    printf("unet_%s_arena_regrowths: %d count\n", name, regrow);
    fflush(stdout);
    e3g_nn_graph_free(g);
    e3g_nn_adam_free(opt);
    e3g_unet_free(u);
    e3g_nn_params_free(P);
    return best * 1e3;
}

/* tests/bench/torch_unet.py: $E3G_TORCH_UNET, else under $E3G_SOURCE_ROOT, else next to this
 * file, whose path the compiler gives relative to the build root (two folders above the
 * executable, build/tests/bench/bench_nn) or absolute. */
static void torch_script(char *out, size_t cap)
{
    const char *env = getenv("E3G_TORCH_UNET"), *root = getenv("E3G_SOURCE_ROOT");
    if (env && *env) {
        snprintf(out, cap, "%s", env);
        return;
    }
    if (root && *root) {
        snprintf(out, cap, "%s/tests/bench/torch_unet.py", root);
        return;
    }
    char file[1024];
    snprintf(file, sizeof file, "%s", __FILE__);
    char *slash = strrchr(file, '/');
    if (slash)
        slash[1] = 0;
    else
        file[0] = 0;
    if (file[0] == '/') {
        snprintf(out, cap, "%storch_unet.py", file);
        return;
    }
    char exe[1024];
    ssize_t n = readlink("/proc/self/exe", exe, sizeof exe - 1);
    exe[n > 0 ? n : 0] = 0;
    for (int up = 0; up < 3; up++) {   /* bench_nn, bench, tests */
        char *s = strrchr(exe, '/');
        if (s)
            *s = 0;
    }
    snprintf(out, cap, "%s/%storch_unet.py", exe[0] ? exe : ".", file);
}

/* The same step in PyTorch (tests/bench/torch_unet.py run by /usr/bin/python3 in a child, right
 * after ours), its figures passed through, and our speed-up over it; one `skipped` line where
 * python or torch is absent. isa: NULL for oneDNN's own choice of instruction set, or a
 * ONEDNN_MAX_CPU_ISA value (e.g. "AVX2"), in which case the child's figures are printed with
 * the prefix torch_<isa>_ (lower case) instead of torch_. */
static void bench_torch_isa(const char *name, int batch, int steps, double ours_ms,
                            const char *isa)
{
    char script[2048], cmd[4096], line[512], prefix[64] = "torch_";
    torch_script(script, sizeof script);
    if (isa) {
        snprintf(prefix, sizeof prefix, "torch_%s_", isa);
        for (char *q = prefix; *q; q++)
            *q = (char)tolower((unsigned char)*q);
    }
    if (access(script, R_OK) != 0 || access("/usr/bin/python3", X_OK) != 0) {
        printf("%sunet_%s: skipped (no %s or no /usr/bin/python3)\n", prefix, name, script);
        return;
    }
    char envp[64] = "";
    if (isa)
        snprintf(envp, sizeof envp, "ONEDNN_MAX_CPU_ISA=%s ", isa);
    snprintf(cmd, sizeof cmd, "%s/usr/bin/python3 '%s' --config %s --batch %d --reps %d "
             "--threads %d 2>&1", envp, script, name, batch, steps, e3g_threads_get());
    fflush(stdout);
    FILE *p = popen(cmd, "r");
    if (!p) {
        printf("%sunet_%s: skipped (cannot start /usr/bin/python3)\n", prefix, name);
        return;
    }
    double torch_ms = -1.0;
    char key[128], last[512] = "";
    snprintf(key, sizeof key, "torch_unet_%s_step: ", name);
    while (fgets(line, sizeof line, p)) {
        if (strncmp(line, "torch_unet_", 11) == 0)
            printf("%s%s", prefix, line + 6);
        else
            snprintf(last, sizeof last, "%s", line);
        if (strncmp(line, key, strlen(key)) == 0)
            torch_ms = atof(line + strlen(key));
    }
    int rc = pclose(p);
    if (torch_ms <= 0.0) {
        last[strcspn(last, "\n")] = 0;
        printf("%sunet_%s: skipped (python exit %d: %s)\n", prefix, name,
               WIFEXITED(rc) ? WEXITSTATUS(rc) : -1, last);
        return;
    }
    printf("unet_%s_speedup_vs_%.*s: %.2f x\n", name, (int)strlen(prefix) - 1, prefix,
           torch_ms / ours_ms);
    fflush(stdout);
}

/* PyTorch as it runs here, and — where this CPU has AVX-512, which oneDNN then uses while our
 * kernels and OpenBLAS's stay on AVX2 — also limited to AVX2: the figure PyTorch gives on the
 * AVX2-only machines the project targets (Zen 1 class), the like-for-like comparison. */
static void bench_torch(const char *name, int batch, int steps, double ours_ms)
{
    bench_torch_isa(name, batch, steps, ours_ms, NULL);
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx512f"))
        bench_torch_isa(name, batch, steps, ours_ms, "AVX2");
    else
        printf("torch_avx2_unet_%s: skipped (no AVX-512 here: the figure above is AVX2)\n", name);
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
    if (want("gemm")) {   /* (Cout, tiles per image, Cin) of the small and paper UNets */
        openblas_set_num_threads(1);
        printf("gemm_kernels: %s\n", nn_gemm_uses_avx2() ? "avx2+fma" : "portable");
        bench_gemm(64, 256, 64, r);
        bench_gemm(64, 256, 128, r);
        bench_gemm(128, 64, 256, r);
        bench_gemm(128, 16, 256, r);
        bench_gemm(64, 4096, 64, r);
        bench_gemm(512, 16, 512, r);
        fflush(stdout);
    }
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
        bench_torch("small", 4, r, bench_unet("small", &c, 4, r));
    /* The prior of configs/default.ini ([train] unet_*): 32 x 128^2 codes, base 32, multipliers
     * 0.5 1 2 2, attention at 16 and the middle, 4 heads, 16 groups; batch 4. The trainer runs
     * it one subject at a time (fit.c), the same work as this batched step. */
    e3g_unet_config d = {.in_channels = 32, .out_channels = 32, .base_channels = 32,
                         .nlevels = 4, .mult = {0.5f, 1, 2, 2}, .num_res_blocks = 2, .nattn = 1,
                         .attn_res = {16}, .image_size = 128, .heads = 4, .groups = 16,
                         .scale_shift = 1, .mid_attention = 1, .group = 0};
    if (want("default"))
        bench_unet("default", &d, 4, r);
    e3g_unet_config_paper(&c);
    if (want("paper"))
        bench_torch("paper", 1, 2, bench_unet("paper", &c, 1, 2));
    return 0;
}

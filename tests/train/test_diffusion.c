/* test_diffusion.c — the diffusion building blocks (train/diffusion.h): the schedule against its
 * closed form, the loss against a direct double computation and its gradient in x0 against
 * central differences, and DDIM with an analytic perfect denoiser of a point mass (the sampler
 * must return the point; the clamp caps it at 2), plus determinism across seeds and threads. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "diffusion.h"
#include "threads.h"

static e3g_diffusion D;   /* reference schedule, T 1000 */

static void test_schedule(void **state)
{
    (void)state;
    assert_int_equal(e3g_diffusion_schedule_init(&D, 1000, 1e-4, 2e-2), 0);
    double prod = 1.0;
    for (int i = 0; i < 1000; i++) {
        double beta = 1e-4 + i * (2e-2 - 1e-4) / 999.0;
        assert_true(fabs(D.betas[i] - beta) < 1e-15);
        prod *= 1.0 - beta;
        if (i == 0 || i == 1 || i == 250 || i == 500 || i == 999)
            assert_true(fabs(D.alphas_cumprod[i] - prod) <= 1e-12 * prod);
    }
    assert_true(fabs(D.alphas_cumprod[999] - 4.04e-5) < 0.01e-5);
    assert_true(fabs(D.alphas_cumprod[0] - (1 - 1e-4)) < 1e-15);
    e3g_diffusion bad;
    assert_int_equal(e3g_diffusion_schedule_init(&bad, 1, 1e-4, 2e-2), -1);
    assert_int_equal(e3g_diffusion_schedule_init(&bad, 10, 0.0, 2e-2), -1);
}

/* ------------------------------------------------------------------ loss */

enum { B = 2, C = 4, S = 8, N = B * C * S * S };

static void tiny_config(e3g_unet_config *c)
{
    *c = (e3g_unet_config){.in_channels = C, .out_channels = C, .base_channels = 16,
                           .nlevels = 2, .mult = {1, 1.5f}, .num_res_blocks = 1, .nattn = 1,
                           .attn_res = {4}, .image_size = S, .heads = 2, .groups = 4,
                           .scale_shift = 1, .mid_attention = 1, .group = 0};
}

/* Moves every parameter off its initial value (the output convolution starts at zero). */
static void perturb(e3g_nn_params *P, uint64_t seed)
{
    e3g_diffusion_rng r;
    e3g_diffusion_rng_seed(&r, seed);
    for (int i = 0; i < e3g_nn_params_count(P); i++) {
        if (e3g_nn_params_group(P, i) < 0)
            continue;
        e3g_nn_tensor *p = e3g_nn_params_tensor(P, i);
        int64_t n = e3g_nn_numel(p);
        float *z = malloc((size_t)n * sizeof(float));
        e3g_diffusion_rng_normal(&r, n, z);
        for (int64_t j = 0; j < n; j++)
            p->v[j] += 0.1f * z[j];
        free(z);
    }
}

typedef struct {
    e3g_nn_params *P;
    e3g_unet *u;
    e3g_nn_graph *g;
    float x0[N], eps[N];
    int t[B];
} fixture;

static void fixture_init(fixture *F, int perturbed)
{
    e3g_err err;
    e3g_unet_config c;
    tiny_config(&c);
    F->P = e3g_nn_params_create(3);
    F->u = e3g_unet_create(F->P, "unet", &c, &err);
    assert_non_null(F->u);
    if (perturbed)
        perturb(F->P, 11);
    F->g = e3g_nn_graph_create(0);
    e3g_diffusion_rng r;
    e3g_diffusion_rng_seed(&r, 5);
    e3g_diffusion_rng_normal(&r, N, F->x0);
    e3g_diffusion_draw(&r, &D, B, C * S * S, F->t, F->eps);
    F->t[0] = 40, F->t[1] = 700;   /* away from the ends where the weight vanishes */
}

static void fixture_free(fixture *F)
{
    e3g_nn_graph_free(F->g);
    e3g_unet_free(F->u);
    e3g_nn_params_free(F->P);
}

static e3g_nn_tensor *loss_of(fixture *F, e3g_nn_tensor **x0_out)
{
    e3g_nn_graph_reset(F->g);
    e3g_nn_tensor *x0 = e3g_nn_tensor_new(F->g, B, C, S, S);
    memcpy(x0->v, F->x0, sizeof F->x0);
    x0->needs_grad = 1;
    if (x0_out)
        *x0_out = x0;
    e3g_nn_tensor *l = e3g_diffusion_loss(F->g, &D, F->u, x0, F->t, F->eps);
    if (!l)
        fail_msg("loss: %s", e3g_nn_graph_error(F->g));
    return l;
}

static void test_loss_value(void **state)
{
    (void)state;
    fixture F;
    fixture_init(&F, 1);
    float loss = loss_of(&F, NULL)->v[0];
    /* Direct: x_t and v in double, v^ from the UNet run alone on x_t. */
    static float xt[N];
    static double v[N];
    for (int i = 0; i < N; i++) {
        double a = D.alphas_cumprod[F.t[i / (C * S * S)]];
        xt[i] = (float)(sqrt(a) * F.x0[i] + sqrt(1 - a) * F.eps[i]);
        v[i] = sqrt(a) * F.eps[i] - sqrt(1 - a) * F.x0[i];
    }
    static float vh[N];
    e3g_diffusion_unet_ctx uc = {.g = F.g, .u = F.u};
    e3g_err err;
    assert_int_equal(e3g_diffusion_unet_vpred(&uc, xt, B, F.t, vh, &err), 0);
    double ref = 0.0, vhmax = 0.0;
    for (int b = 0; b < B; b++) {
        double a = D.alphas_cumprod[F.t[b]], m = 0.0;
        for (int j = 0; j < C * S * S; j++) {
            int i = b * C * S * S + j;
            m += (vh[i] - v[i]) * (vh[i] - v[i]);
            vhmax = fmax(vhmax, fabs(vh[i]));
        }
        ref += 20.0 * sqrt(a * (1 - a)) * 0.5 * m / (C * S * S) / B;
    }
    print_message("loss %.8g direct %.8g (max |v^| %.3g)\n", loss, ref, vhmax);
    assert_true(vhmax > 0.05);   /* the UNet really contributes */
    assert_true(fabs(loss - ref) <= 1e-5 * ref);
    fixture_free(&F);
}

static void test_loss_grad_zero_unet(void **state)
{
    (void)state;
    /* Freshly created UNet: the output is exactly 0, so loss = 10 mean_b w_b mean v^2 and
     * d loss / d x0 = 20 w_b v (-sqrt(1-a)) / (B C H W) exactly. */
    fixture F;
    fixture_init(&F, 0);
    e3g_nn_tensor *x0, *l = loss_of(&F, &x0);
    e3g_err err;
    e3g_nn_params_zero_grad(F.P);
    assert_int_equal(e3g_nn_backward(F.g, l, &err), 0);
    assert_non_null(x0->g);
    for (int i = 0; i < N; i++) {
        double a = D.alphas_cumprod[F.t[i / (C * S * S)]];
        double v = sqrt(a) * F.eps[i] - sqrt(1 - a) * F.x0[i];
        double want = 20.0 * sqrt(a * (1 - a)) * v * -sqrt(1 - a) / N;
        if (fabs(x0->g[i] - want) > 1e-9 + 1e-4 * fabs(want))
            fail_msg("x0.g[%d] = %.8g, expected %.8g", i, x0->g[i], want);
    }
    fixture_free(&F);
}

static void test_loss_grad_fd(void **state)
{
    (void)state;
    fixture F;
    fixture_init(&F, 1);
    e3g_nn_tensor *x0, *l = loss_of(&F, &x0);
    e3g_err err;
    e3g_nn_params_zero_grad(F.P);
    assert_int_equal(e3g_nn_backward(F.g, l, &err), 0);
    static float ana[N];
    memcpy(ana, x0->g, sizeof ana);
    const int idx[] = {0, 77, 130, 255, 256 + 3, 300, 511};
    for (size_t k = 0; k < sizeof idx / sizeof idx[0]; k++) {
        int i = idx[k];
        float keep = F.x0[i], h = 1e-2f;
        double lp, lm;
        F.x0[i] = keep + h;
        lp = loss_of(&F, NULL)->v[0];
        F.x0[i] = keep - h;
        lm = loss_of(&F, NULL)->v[0];
        F.x0[i] = keep;
        double num = (lp - lm) / (2 * h);
        print_message("x0[%d]: analytic %.6g numeric %.6g\n", i, ana[i], num);
        if (fabs(num - ana[i]) > 2e-6 + 5e-2 * fmax(fabs(num), fabs(ana[i])))
            fail_msg("x0[%d]: analytic %.6g numeric %.6g", i, ana[i], num);
    }
    /* The UNet's parameters get gradient too. */
    e3g_nn_tensor *w = e3g_nn_params_find(F.P, "unet.in.weight");
    assert_non_null(w);
    double gs = 0.0;
    for (int64_t j = 0; j < e3g_nn_numel(w); j++)
        gs += fabs(w->g[j]);
    assert_true(gs > 0.0);
    /* Bad timesteps are an error of the step. */
    F.t[1] = 1000;
    e3g_nn_graph_reset(F.g);
    e3g_nn_tensor *x = e3g_nn_tensor_new(F.g, B, C, S, S);
    memcpy(x->v, F.x0, sizeof F.x0);
    assert_null(e3g_diffusion_loss(F.g, &D, F.u, x, F.t, F.eps));
    assert_non_null(strstr(e3g_nn_graph_error(F.g), "timestep 1000"));
    fixture_free(&F);
}

/* ------------------------------------------------------------------ DDIM */

typedef struct {
    float c;
    int calls;
} point_mass;

/* The exact v-prediction when the data is the point x0 = c. */
static int point_vpred(void *ctx, const float *x_t, int n_items, const int *t, float *v_out,
                       e3g_err *err)
{
    (void)err;
    point_mass *p = ctx;
    int per = N / B;
    for (int i = 0; i < n_items * per; i++) {
        double a = D.alphas_cumprod[t[i / per]];
        double e = (x_t[i] - sqrt(a) * p->c) / sqrt(1 - a);
        v_out[i] = (float)(sqrt(a) * e - sqrt(1 - a) * p->c);
    }
    p->calls++;
    return 0;
}

static void test_ddim_point_mass(void **state)
{
    (void)state;
    static float x[N], y[N];
    e3g_err err;
    point_mass p = {.c = 0.75f};
    assert_int_equal(e3g_diffusion_ddim(&D, 50, B, N / B, 42, point_vpred, &p, x, &err), 0);
    assert_int_equal(p.calls, 50);
    double dmax = 0.0;
    for (int i = 0; i < N; i++)
        dmax = fmax(dmax, fabs(x[i] - 0.75));
    print_message("ddim point mass 0.75: max error %.3g\n", dmax);
    assert_true(dmax < 1e-5);
    p.c = -1.5f;
    assert_int_equal(e3g_diffusion_ddim(&D, 50, B, N / B, 42, point_vpred, &p, x, &err), 0);
    for (int i = 0; i < N; i++)
        assert_true(fabs(x[i] + 1.5) < 1e-5);
    /* Beyond the clamp: x0^ is capped at 2 and so is the sample. */
    p.c = 3.0f;
    assert_int_equal(e3g_diffusion_ddim(&D, 50, B, N / B, 42, point_vpred, &p, x, &err), 0);
    for (int i = 0; i < N; i++)
        assert_true(fabs(x[i] - 2.0) < 1e-5);
    /* Zero steps are refused. */
    assert_int_equal(e3g_diffusion_ddim(&D, 0, B, N / B, 42, point_vpred, &p, y, &err), -1);
}

/* The exact denoiser of a Gaussian data set x0 ~ N(mu, sigma^2) per element: with
 * z = x_t - sqrt(a) mu and s^2 = a sigma^2 + 1 - a, E[x0 | x_t] = mu + sqrt(a) sigma^2 z / s^2,
 * E[eps | x_t] = sqrt(1 - a) z / s^2, so v = sqrt(a) E[eps] - sqrt(1 - a) E[x0]. */
typedef struct {
    double mu, sigma;
} gaussian;

static int gaussian_vpred(void *ctx, const float *x_t, int n_items, const int *t, float *v_out,
                          e3g_err *err)
{
    (void)err;
    const gaussian *q = ctx;
    int per = N / n_items;
    for (int i = 0; i < N; i++) {
        double a = D.alphas_cumprod[t[i / per]], s2 = a * q->sigma * q->sigma + 1 - a;
        double z = x_t[i] - sqrt(a) * q->mu;
        double x0 = q->mu + sqrt(a) * q->sigma * q->sigma * z / s2, e = sqrt(1 - a) * z / s2;
        v_out[i] = (float)(sqrt(a) * e - sqrt(1 - a) * x0);
    }
    return 0;
}

static void test_ddim_gaussian(void **state)
{
    (void)state;
    /* Each DDIM step with the exact denoiser is affine in z: z' = z (sqrt(a a') sigma^2 +
     * sqrt((1 - a)(1 - a'))) / s^2, so the sample is mu + z_T k with k the product over the
     * 50 steps (computed here in double from the schedule alone) and z_T = x_T - sqrt(a_999) mu. The clamp never acts: the
     * data stay within mu +- 5 sigma < 2. And the product is close to sigma (DDIM approximates
     * the probability-flow ODE, which maps N(0, 1) onto N(mu, sigma^2) exactly). */
    static float x[N], xT[N];
    e3g_err err;
    gaussian q = {.mu = 0.3, .sigma = 0.3};
    assert_int_equal(e3g_diffusion_ddim(&D, 50, B, N / B, 5, gaussian_vpred, &q, x, &err), 0);
    e3g_diffusion_rng r;
    e3g_diffusion_rng_seed(&r, 5);
    e3g_diffusion_rng_normal(&r, N, xT);
    double k = 1.0, s2 = q.sigma * q.sigma;
    for (int t = 999; t >= 0; t -= 20) {
        double a = D.alphas_cumprod[t], ap = t - 20 >= 0 ? D.alphas_cumprod[t - 20] : 1.0;
        k *= (sqrt(a * ap) * s2 + sqrt((1 - a) * (1 - ap))) / (a * s2 + 1 - a);
    }
    double dmax = 0.0, m = 0.0, v = 0.0;
    for (int i = 0; i < N; i++) {
        dmax = fmax(dmax, fabs(x[i] - (q.mu + (xT[i] - sqrt(D.alphas_cumprod[999]) * q.mu) * k)));
        m += x[i];
    }
    m /= N;
    for (int i = 0; i < N; i++)
        v += (x[i] - m) * (x[i] - m);
    v /= N - 1;
    print_message("ddim gaussian: max error %.3g against the affine map (k %.6f, sigma %.2f); "
                  "sample mean %.4f, std %.4f\n", dmax, k, q.sigma, m, sqrt(v));
    assert_true(dmax < 2e-5);
    assert_true(fabs(k - q.sigma) < 0.1 * q.sigma);
    assert_true(fabs(k - 0.2732874) < 1e-6);   /* numpy, float64 */
}

static void test_ddim_determinism(void **state)
{
    (void)state;
    /* A real (perturbed tiny) UNet through the adapter, on a short schedule. */
    fixture F;
    fixture_init(&F, 1);
    e3g_diffusion d;
    assert_int_equal(e3g_diffusion_schedule_init(&d, 100, 1e-4, 2e-2), 0);
    e3g_diffusion_unet_ctx uc = {.g = F.g, .u = F.u, .max_items = 1};
    static float x1[N], x2[N], x3[N], x4[N];
    e3g_err err;
    int keep = e3g_threads_get();
    e3g_threads_set(1);
    assert_int_equal(e3g_diffusion_ddim(&d, 5, B, N / B, 7, e3g_diffusion_unet_vpred, &uc, x1,
                                        &err), 0);
    e3g_threads_set(2);
    assert_int_equal(e3g_diffusion_ddim(&d, 5, B, N / B, 7, e3g_diffusion_unet_vpred, &uc, x2,
                                        &err), 0);
    uc.max_items = 0;   /* one forward for both items: the same bits */
    assert_int_equal(e3g_diffusion_ddim(&d, 5, B, N / B, 7, e3g_diffusion_unet_vpred, &uc, x3,
                                        &err), 0);
    assert_int_equal(e3g_diffusion_ddim(&d, 5, B, N / B, 8, e3g_diffusion_unet_vpred, &uc, x4,
                                        &err), 0);
    e3g_threads_set(keep);
    assert_memory_equal(x1, x2, sizeof x1);
    assert_memory_equal(x1, x3, sizeof x1);
    assert_memory_not_equal(x1, x4, sizeof x1);
    for (int i = 0; i < N; i++)
        assert_true(isfinite(x1[i]) && fabs(x1[i]) <= 2.0f + 1e-6f);   /* last step: x = x0^ */
    fixture_free(&F);
}

static void test_draws(void **state)
{
    (void)state;
    /* Same seed, same bytes; t covers [0, T) roughly uniformly; normals have mean 0, var 1. */
    enum { M = 20000 };
    static int t1[M], t2[M];
    static float e1[M], e2[M];
    e3g_diffusion_rng r;
    e3g_diffusion_rng_seed(&r, 99);
    e3g_diffusion_draw(&r, &D, M, 1, t1, e1);
    e3g_diffusion_rng_seed(&r, 99);
    e3g_diffusion_draw(&r, &D, M, 1, t2, e2);
    assert_memory_equal(t1, t2, sizeof t1);
    assert_memory_equal(e1, e2, sizeof e1);
    double mt = 0, me = 0, ve = 0;
    int lo = 1000, hi = -1;
    for (int i = 0; i < M; i++) {
        mt += t1[i], me += e1[i], ve += (double)e1[i] * e1[i];
        lo = t1[i] < lo ? t1[i] : lo, hi = t1[i] > hi ? t1[i] : hi;
    }
    mt /= M, me /= M, ve = ve / M - me * me;
    assert_true(lo >= 0 && lo < 5 && hi <= 999 && hi > 994);
    assert_true(fabs(mt - 499.5) < 10.0);
    assert_true(fabs(me) < 0.03 && fabs(ve - 1.0) < 0.05);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_schedule),
        cmocka_unit_test(test_draws),
        cmocka_unit_test(test_loss_value),
        cmocka_unit_test(test_loss_grad_zero_unet),
        cmocka_unit_test(test_loss_grad_fd),
        cmocka_unit_test(test_ddim_point_mass),
        cmocka_unit_test(test_ddim_gaussian),
        cmocka_unit_test(test_ddim_determinism),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}

/* test_avatar_model.c — unit tests of train/avatar_model.c on the synthetic body's level-0
 * template: the chain rule from the rasterizer's gradients back to the sampled decoder maps
 * (e3g_am_pose_backward) against central differences per Gaussian and channel, and the whole
 * chain raw code -> decoders -> grid sample -> deformation -> rasterizer -> image MSE against
 * central differences of the loss in the code. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "avatar_model.h"
#include "splat.h"
#include "testsynth.h"
#include "testutil.h"
#include "volume_bake.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static e3g_body *g_body;
static e3g_dense *g_dense;
static e3g_skin_volume *g_vol;

static int group_setup(void **state)
{
    (void)state;
    if (t_synth_dense(&g_body, &g_dense) != 0)
        return -1;
    e3g_volume_opts o;
    e3g_volume_opts_default(&o);
    e3g_err err = {{0}};
    if (e3g_volume_bake(NULL, g_dense->vertices, g_dense->weights, g_dense->nv, &o, &g_vol,
                        &err) != 0) {
        fprintf(stderr, "volume: %s\n", err.msg);
        return -1;
    }
    return 0;
}

static int group_teardown(void **state)
{
    (void)state;
    e3g_skin_volume_free(g_vol);
    e3g_dense_free(g_dense);
    e3g_body_free(g_body);
    return 0;
}

/* A mildly posed subject: some body rotation, bent elbows, a shape. */
static void test_pose(e3g_pose_params *p)
{
    e3g_pose_params_zero(p);
    p->global_orient[1] = 0.3;
    p->body_pose[3 * 17 + 1] = -0.6; /* left elbow (joint 18 is body_pose index 17) */
    p->body_pose[3 * 18 + 1] = 0.5;
    p->betas[0] = 0.5, p->n_betas = 10;
    p->transl[1] = 0.1;
}

/* Sum of c . outputs of Gaussian i (position, covariance with the base scales held at base,
 * opacity, colour). */
static double local_loss(const e3g_am_posed *p, const float *base, const e3g_am_attrs *a,
                         int64_t i, const float *cp, const float *cc, const float *co,
                         const float *cr)
{
    float s[3], cov[6];
    for (int k = 0; k < 3; k++)
        s[k] = (a->rho[3 * i + k] + 1.0f) * base[i];
    e3g_deform_cov(1, p->R + 9 * i, s, cov);
    double L = co[i] * a->opacity[i];
    for (int k = 0; k < 3; k++)
        L += (double)cp[3 * i + k] * p->g->pos[3 * i + k] + (double)cr[3 * i + k] * a->rgb[3 * i + k];
    for (int k = 0; k < 6; k++)
        L += (double)cc[6 * i + k] * cov[k];
    return L;
}

static void test_pose_backward_fd(void **state)
{
    (void)state;
    e3g_err err = {{0}};
    e3g_am *m = e3g_am_new(g_body, g_dense, g_vol, 4, 8, 8, 7, &err);
    assert_non_null(m);
    int64_t n = m->n;
    t_rng r = {5};
    /* A sampled tensor (1, 13, 1, n) with sigmoid-range values and small offsets. */
    e3g_nn_tensor smp = {.n = 1, .c = E3G_AM_CHANNELS, .h = 1, .w = (int)n};
    smp.v = malloc((size_t)E3G_AM_CHANNELS * n * sizeof(float));
    for (int64_t i = 0; i < E3G_AM_CHANNELS * n; i++)
        smp.v[i] = (float)t_urange(&r, 0.1, 0.9);
    for (int64_t i = n; i < 4 * n; i++)
        smp.v[i] = (float)t_urange(&r, -0.01, 0.01);
    e3g_pose_params pp;
    test_pose(&pp);
    e3g_deform_pose dp = {0};
    assert_int_equal(e3g_deform_pose_prepare(m->def, &pp, &dp, &err), 0);
    e3g_am_attrs a;
    e3g_am_attrs_alloc(&a, n);
    e3g_am_attrs_from_sampled(m, &smp, 0, &a);
    e3g_am_posed p;
    e3g_am_posed_alloc(&p, n);
    assert_int_equal(e3g_am_pose(m, &a, &dp, &p, &err), 0);
    float *base = malloc((size_t)n * sizeof(float));
    memcpy(base, p.base, (size_t)n * sizeof(float));
    float *cp = malloc((size_t)n * 3 * 4), *cc = malloc((size_t)n * 6 * 4);
    float *co = malloc((size_t)n * 4), *cr = malloc((size_t)n * 3 * 4);
    for (int64_t i = 0; i < 3 * n; i++)
        cp[i] = (float)t_urange(&r, -1, 1), cr[i] = (float)t_urange(&r, -1, 1);
    for (int64_t i = 0; i < 6 * n; i++)
        cc[i] = (float)t_urange(&r, -100, 100); /* covariances are ~1e-4 */
    for (int64_t i = 0; i < n; i++)
        co[i] = (float)t_urange(&r, -1, 1);
    float *seed = malloc((size_t)E3G_AM_CHANNELS * n * sizeof(float));
    assert_int_equal(e3g_am_pose_backward(m, &a, &dp, &p, cp, cc, co, cr, NULL, seed, &err), 0);
    /* Gaussians of every part, every channel. */
    int checked = 0;
    double worst = 0;
    /* Three Gaussians of each part (body: volume weights; face and hands: triangle weights). */
    int64_t picks[12];
    int np = 0;
    for (int part = 0; part < 4; part++)
        for (int64_t i = 0, got = 0; i < n && got < 3; i++)
            if (g_dense->anchor_part[i] == part && t_urand(&r) < 0.01)
                picks[np++] = i, got++;
    assert_int_equal(np, 12);
    for (int t = 0; t < np; t++) {
        int64_t i = picks[t];
        for (int ch = 0; ch < E3G_AM_CHANNELS; ch++) {
            float *v = &smp.v[(int64_t)ch * n + i], v0 = *v;
            double h = 1e-3, L[2];
            for (int sgn = 0; sgn < 2; sgn++) {
                *v = v0 + (float)(sgn ? -h : h);
                e3g_am_attrs_from_sampled(m, &smp, 0, &a);
                assert_int_equal(e3g_am_pose(m, &a, &dp, &p, &err), 0);
                L[sgn] = local_loss(&p, base, &a, i, cp, cc, co, cr);
            }
            *v = v0;
            double fd = (L[0] - L[1]) / (2 * h), an = seed[(int64_t)ch * n + i];
            double e = fabs(fd - an) / (fabs(fd) + fabs(an) + 1e-3);
            if (e > worst)
                worst = e;
            checked++;
        }
    }
    printf("# pose backward vs central differences: %d values, worst relative error %.2e\n",
           checked, worst);
    assert_true(worst < 2e-2);
    free(seed), free(cp), free(cc), free(co), free(cr), free(base), free(smp.v);
    e3g_am_posed_release(&p);
    e3g_am_attrs_release(&a);
    e3g_deform_pose_release(&dp);
    e3g_am_free(m);
}

/* The whole chain: loss(raw) = mean((render - target)^2) of one view. */
typedef struct {
    e3g_am *m;
    e3g_nn_graph *g;
    e3g_deform_pose dp;
    e3g_am_attrs a;
    e3g_am_posed p;
    e3g_splat_ws *ws;
    e3g_camera cam;
    float *img, *target, *raw;
    int B;
} chain;

static const float WHITE[3] = {1, 1, 1};

static double chain_loss(chain *c, float *grad)
{
    e3g_err err = {{0}};
    e3g_am *m = c->m;
    int64_t n = m->n, numel = (int64_t)m->c * m->h * m->w, np = (int64_t)c->cam.width * c->cam.height;
    e3g_nn_graph_reset(c->g);
    e3g_nn_graph_set_record(c->g, grad != NULL);
    e3g_nn_tensor *raw = e3g_nn_tensor_new(c->g, c->B, m->c, m->h, m->w);
    raw->needs_grad = grad != NULL;
    memcpy(raw->v, c->raw, (size_t)c->B * numel * sizeof(float));
    e3g_nn_tensor *smp = e3g_am_decode(c->g, m, raw, 1, 0, NULL);
    assert_non_null(smp);
    e3g_am_attrs_from_sampled(m, smp, 0, &c->a);
    assert_int_equal(e3g_am_pose(m, &c->a, &c->dp, &c->p, &err), 0);
    assert_int_equal(e3g_splat_forward(c->ws, &c->cam, c->p.g, WHITE, c->img, NULL, NULL, &err), 0);
    double L = 0;
    float *dimg = malloc((size_t)np * 3 * sizeof(float));
    for (int64_t k = 0; k < np * 3; k++) {
        double d = (double)c->img[k] - c->target[k];
        L += d * d;
        dimg[k] = (float)(2 * d / (np * 3));
    }
    L /= np * 3;
    if (grad) {
        e3g_splat_grads sg = {.pos = malloc((size_t)n * 12), .opacity = malloc((size_t)n * 4),
                              .rgb = malloc((size_t)n * 12), .cov3 = malloc((size_t)n * 24)};
        assert_int_equal(e3g_splat_backward(c->ws, &c->cam, c->p.g, WHITE, dimg, NULL, &sg, &err),
                         0);
        float *seed = calloc((size_t)c->B * E3G_AM_CHANNELS * n, sizeof(float));
        assert_int_equal(e3g_am_pose_backward(m, &c->a, &c->dp, &c->p, sg.pos, sg.cov3,
                                              sg.opacity, sg.rgb, NULL, seed, &err), 0);
        assert_int_equal(e3g_nn_backward_seed(c->g, smp, seed, &err), 0);
        memcpy(grad, raw->g, (size_t)c->B * numel * sizeof(float));
        free(seed), free(sg.pos), free(sg.opacity), free(sg.rgb), free(sg.cov3);
    }
    free(dimg);
    e3g_nn_graph_set_record(c->g, 1);
    return L;
}

static void test_chain_fd(void **state)
{
    (void)state;
    e3g_err err = {{0}};
    chain c = {.B = 2};
    c.m = e3g_am_new(g_body, g_dense, g_vol, 4, 8, 8, 3, &err);
    assert_non_null(c.m);
    int64_t n = c.m->n, numel = (int64_t)c.m->c * c.m->h * c.m->w;
    c.g = e3g_nn_graph_create(0);
    c.ws = e3g_splat_ws_new();
    e3g_pose_params pp;
    test_pose(&pp);
    assert_int_equal(e3g_deform_pose_prepare(c.m->def, &pp, &c.dp, &err), 0);
    e3g_am_attrs_alloc(&c.a, n);
    e3g_am_posed_alloc(&c.p, n);
    /* A camera framing the body from the front. */
    double lo[3] = {1e9, 1e9, 1e9}, hi[3] = {-1e9, -1e9, -1e9};
    for (int64_t i = 0; i < n; i++)
        for (int k = 0; k < 3; k++) {
            double x = g_dense->anchor_position[3 * i + k];
            lo[k] = x < lo[k] ? x : lo[k], hi[k] = x > hi[k] ? x : hi[k];
        }
    double ctr[3] = {(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2 + 0.1, (lo[2] + hi[2]) / 2};
    double eye[3] = {ctr[0] + 0.8, ctr[1], ctr[2] + 3.5}, up[3] = {0, 1, 0};
    e3g_camera_intrinsics_fov(&c.cam, 24, 24, 0.6);
    assert_int_equal(e3g_camera_look_at(&c.cam, eye, ctr, up, &err), 0);
    int64_t np = 24 * 24;
    c.img = malloc((size_t)np * 3 * sizeof(float));
    c.target = malloc((size_t)np * 3 * sizeof(float));
    t_rng r = {9};
    for (int64_t k = 0; k < np * 3; k++)
        c.target[k] = (float)t_urand(&r);
    c.raw = malloc((size_t)c.B * numel * sizeof(float));
    for (int64_t k = 0; k < c.B * numel; k++)
        c.raw[k] = (float)t_urange(&r, -0.8, 0.8);
    float *grad = malloc((size_t)c.B * numel * sizeof(float));
    chain_loss(&c, grad);
    /* Central differences on the largest gradients of item 0, and on item 1, whose only path
     * to the loss is the BatchNorm statistics shared with item 0. */
    int idx[8] = {0};
    float best[8] = {0};
    for (int64_t k = 0; k < c.B * numel; k++) {
        int slot = k < numel ? (int)(k % 4) : 4 + (int)(k % 4);
        if (fabsf(grad[k]) > best[slot])
            best[slot] = fabsf(grad[k]), idx[slot] = (int)k;
    }
    double worst = 0;
    for (int t = 0; t < 8; t++) {
        int k = idx[t];
        float v0 = c.raw[k];
        double h = 2e-3, L[2];
        for (int s = 0; s < 2; s++) {
            c.raw[k] = v0 + (float)(s ? -h : h);
            L[s] = chain_loss(&c, NULL);
        }
        c.raw[k] = v0;
        double fd = (L[0] - L[1]) / (2 * h);
        double e = fabs(fd - grad[k]) / (fabs(fd) + fabs(grad[k]));
        printf("# code entry %d (item %d): analytic %.6e, central difference %.6e\n", k,
               (int)(k / numel), grad[k], fd);
        worst = e > worst ? e : worst;
    }
    printf("# whole chain vs central differences: worst relative error %.2e\n", worst);
    assert_true(worst < 0.05);
    free(grad), free(c.raw), free(c.img), free(c.target);
    e3g_am_posed_release(&c.p);
    e3g_am_attrs_release(&c.a);
    e3g_deform_pose_release(&c.dp);
    e3g_splat_ws_free(c.ws);
    e3g_nn_graph_free(c.g);
    e3g_am_free(c.m);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_pose_backward_fd),
        cmocka_unit_test(test_chain_fd),
    };
    return cmocka_run_group_tests(tests, group_setup, group_teardown);
}

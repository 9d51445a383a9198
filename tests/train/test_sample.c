/* test_sample.c — unit tests of e3g-sample's library (train/sample.c, train/render_eval.c) on
 * constructed cases: PSNR, IoU and the pairwise spread against hand-computed values; the choice
 * of views on a rig of known azimuths and heights; the body's silhouette against the projections
 * of its vertices; DDIM sampling (seeded, bounded, per-sample seeds); the [sample] keys; and the
 * memorisation measure: a "sample" that is exactly one subject's avatar comes out nearest to that
 * subject, at the PSNR of 8-bit quantisation, well above any other subject. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "e3g_math.h"
#include "sample.h"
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

#define S 48   /* image side */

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

/* ------------------------------------------------------------------ image measures */

static void test_psnr(void **state)
{
    (void)state;
    float a[12], b[12];
    for (int i = 0; i < 12; i++)
        a[i] = 0.25f, b[i] = 0.35f;
    assert_true(e3g_image_psnr(a, a, 12) == 100.0);
    /* MSE 0.01 -> 20 dB */
    assert_true(fabs(e3g_image_psnr(a, b, 12) - 20.0) < 1e-5);
    b[0] = 0.25f + 0.2f;   /* one of 12 values 0.2 off, the rest 0.1: MSE (0.04 + 11 0.01) / 12 */
    double want = 10.0 * log10(12.0 / (0.04 + 0.11));
    assert_true(fabs(e3g_image_psnr(a, b, 12) - want) < 1e-4);
}

static void test_iou(void **state)
{
    (void)state;
    float alpha[8] = {0.9f, 0.6f, 0.51f, 1.0f, 0.5f, 0.2f, 0.0f, 0.0f};
    uint8_t mask[8] = {1, 1, 0, 0, 1, 0, 0, 0};
    /* covered: {0,1,2,3} (0.5 is not > 0.5); mask {0,1,4}: intersection 2, union 5 */
    assert_true(fabs(e3g_silhouette_iou(alpha, mask, 8) - 0.4) < 1e-12);
    uint8_t same[8] = {1, 1, 1, 1, 0, 0, 0, 0};
    assert_true(e3g_silhouette_iou(alpha, same, 8) == 1.0);
    float none[8] = {0};
    uint8_t empty[8] = {0};
    assert_true(e3g_silhouette_iou(none, empty, 8) == 1.0);
    assert_true(e3g_silhouette_iou(none, mask, 8) == 0.0);
}

static void test_nearest_and_pairwise(void **state)
{
    (void)state;
    double p[4] = {10, 30, 30, 5};
    assert_int_equal(e3g_sample_nearest(p, 4), 1);
    assert_int_equal(e3g_sample_nearest(p, 0), -1);
    /* three one-view samples of constant value 0, 0.1, 0.2 */
    float im[3][6];
    const float *imgs[3] = {im[0], im[1], im[2]};
    for (int k = 0; k < 3; k++)
        for (int i = 0; i < 6; i++)
            im[k][i] = 0.1f * k;
    double want = (20.0 + 20.0 + 10.0 * log10(1.0 / 0.04)) / 3.0;
    assert_true(fabs(e3g_sample_pairwise_psnr(imgs, 3, 1, 6) - want) < 1e-4);
    assert_true(isnan(e3g_sample_pairwise_psnr(imgs, 1, 1, 6)));
    /* two samples of two views: the mean over the views */
    const float *two[4] = {im[0], im[0], im[1], im[2]};
    want = (20.0 + 10.0 * log10(1.0 / 0.04)) / 2.0;
    assert_true(fabs(e3g_sample_pairwise_psnr(two, 2, 2, 6) - want) < 1e-4);
}

/* ------------------------------------------------------------------ cameras */

static void make_cam(e3g_camera *c, double az, double el, const double target[3], double dist)
{
    double eye[3] = {target[0] + dist * cos(el) * sin(az), target[1] + dist * sin(el),
                     target[2] + dist * cos(el) * cos(az)};
    double up[3] = {0, 1, 0};
    e3g_err err;
    memset(c, 0, sizeof *c);
    e3g_camera_intrinsics_fov(c, S, S, 0.9);
    assert_int_equal(e3g_camera_look_at(c, eye, target, up, &err), 0);
}

/* The middle of the synthetic body's box. */
static void body_centre(double c[3])
{
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (int i = 0; i < g_body->nv; i++)
        for (int k = 0; k < 3; k++) {
            double x = g_body->v_template[3 * i + k];
            lo[k] = x < lo[k] ? x : lo[k], hi[k] = x > hi[k] ? x : hi[k];
        }
    for (int k = 0; k < 3; k++)
        c[k] = 0.5 * (lo[k] + hi[k]);
}

static void test_pick_views(void **state)
{
    (void)state;
    /* 6 azimuths x 3 rings, listed ring by ring from the top, azimuths clockwise from 60 deg */
    e3g_camera cams[18];
    double t[3] = {0, 0.2, 0}, el[3] = {0.4, 0.0, -0.4};
    for (int r = 0; r < 3; r++)
        for (int a = 0; a < 6; a++)
            make_cam(&cams[r * 6 + a], M_PI / 3 * (a + 1), el[r], t, 5.0);
    int out[6];
    e3g_sample_pick_views(cams, 18, 3, out);
    /* azimuths 0, 120, 240 deg: a = 5, 1, 3, all in the middle ring (r = 1) */
    assert_int_equal(out[0], 6 + 5);
    assert_int_equal(out[1], 6 + 1);
    assert_int_equal(out[2], 6 + 3);
    /* 6 of them: every azimuth once, in order from the front */
    e3g_sample_pick_views(cams, 18, 6, out);
    int want[6] = {11, 6, 7, 8, 9, 10};
    for (int k = 0; k < 6; k++)
        assert_int_equal(out[k], want[k]);
    /* more views than azimuths: distinct, the middle ring first */
    int many[12];
    e3g_sample_pick_views(cams, 18, 12, many);
    for (int i = 0; i < 12; i++)
        for (int j = i + 1; j < 12; j++)
            assert_int_not_equal(many[i], many[j]);
    assert_int_equal(many[0], 11);
}

/* Whether the ray o + t d (t > 0) meets triangle (a, b, c). */
static int ray_hits(const double o[3], const double d[3], const double *a, const double *b,
                    const double *c)
{
    double e1[3], e2[3], pv[3], tv[3], qv[3];
    for (int k = 0; k < 3; k++)
        e1[k] = b[k] - a[k], e2[k] = c[k] - a[k], tv[k] = o[k] - a[k];
    pv[0] = d[1] * e2[2] - d[2] * e2[1], pv[1] = d[2] * e2[0] - d[0] * e2[2];
    pv[2] = d[0] * e2[1] - d[1] * e2[0];
    double det = e1[0] * pv[0] + e1[1] * pv[1] + e1[2] * pv[2];
    if (fabs(det) < 1e-15)
        return 0;
    double u = (tv[0] * pv[0] + tv[1] * pv[1] + tv[2] * pv[2]) / det;
    if (u < 0 || u > 1)
        return 0;
    qv[0] = tv[1] * e1[2] - tv[2] * e1[1], qv[1] = tv[2] * e1[0] - tv[0] * e1[2];
    qv[2] = tv[0] * e1[1] - tv[1] * e1[0];
    double w = (d[0] * qv[0] + d[1] * qv[1] + d[2] * qv[2]) / det;
    if (w < 0 || u + w > 1)
        return 0;
    return (e2[0] * qv[0] + e2[1] * qv[1] + e2[2] * qv[2]) / det > 0;
}

static void test_body_masks(void **state)
{
    (void)state;
    e3g_pose_params p;
    e3g_pose_params_zero(&p);
    p.body_pose[3 * 17 + 1] = -0.6;
    p.global_orient[1] = 0.4;
    double c[3];
    body_centre(c);
    e3g_camera cams[2];
    make_cam(&cams[0], 0.0, 0.0, c, 2.5);
    make_cam(&cams[1], 2.0, 0.2, c, 2.5);
    uint8_t m0[S * S], m1[S * S], *masks[2] = {m0, m1};
    e3g_err err;
    assert_int_equal(e3g_sample_body_masks(g_body, &p, cams, 2, masks, &err), 0);
    /* Independent: brute-force ray casting of every pixel centre against every triangle
     * (Moller-Trumbore in double); the silhouettes agree but for pixels whose ray grazes an
     * edge. */
    double *verts = malloc((size_t)g_body->nv * 3 * sizeof *verts);
    assert_int_equal(e3g_body_lbs(g_body, &p, verts, NULL, NULL, &err), 0);
    for (int v = 0; v < 2; v++) {
        int covered = 0, differ = 0;
        for (int y = 0; y < S; y++)
            for (int x = 0; x < S; x++) {
                double o[3], d[3];
                e3g_camera_pixel_ray(&cams[v], x + 0.5, y + 0.5, o, d);
                int hit = 0;
                for (int f = 0; f < g_body->nf && !hit; f++)
                    hit = ray_hits(o, d, verts + 3 * g_body->faces[3 * f],
                                   verts + 3 * g_body->faces[3 * f + 1],
                                   verts + 3 * g_body->faces[3 * f + 2]);
                covered += hit;
                differ += hit != masks[v][y * S + x];
            }
        print_message("# view %d: %d covered pixels, %d differ from brute force\n", v, covered,
                      differ);
        assert_true(covered > 100);
        assert_true(differ <= covered / 100);
    }
    free(verts);
}

/* ------------------------------------------------------------------ sampling */

#define C 4
#define H 8

static e3g_model *small_model(int with_unet)
{
    e3g_err err = {{0}};
    e3g_model *m = calloc(1, sizeof *m);
    m->am = e3g_am_new(g_body, g_dense, g_vol, C, H, H, 3, &err);
    assert_non_null(m->am);
    assert_int_equal(e3g_diffusion_schedule_init(&m->sched, 1000, 1e-4, 2e-2), 0);
    if (!with_unet)
        return m;
    e3g_unet_config u = {0};
    u.in_channels = u.out_channels = C;
    u.base_channels = 8, u.nlevels = 1, u.mult[0] = 1, u.num_res_blocks = 1;
    u.image_size = H, u.heads = 1, u.groups = 4, u.scale_shift = 1, u.mid_attention = 1;
    m->unet_params = e3g_nn_params_create(5);
    m->unet = e3g_unet_create(m->unet_params, "unet", &u, &err);
    assert_non_null(m->unet);
    /* the zero-initialised layers random, so the prediction depends on the input */
    for (int i = 0; i < e3g_nn_params_count(m->unet_params); i++) {
        e3g_nn_tensor *t = e3g_nn_params_tensor(m->unet_params, i);
        uint64_t s = 77 + (uint64_t)i;
        for (int64_t k = 0; k < e3g_nn_numel(t); k++)
            if (t->v[k] == 0.0f && e3g_nn_params_group(m->unet_params, i) >= 0)
                t->v[k] = (float)(0.1 * (e3g_splitmix_unit(&s) - 0.5));
    }
    return m;
}

static void test_sample_code(void **state)
{
    (void)state;
    e3g_model *m = small_model(1);
    int n = C * H * H;
    float *a = malloc(n * sizeof *a), *b = malloc(n * sizeof *b), *d = malloc(n * sizeof *d);
    e3g_err err;
    assert_int_equal(e3g_sample_code(m, 50, 11, a, &err), 0);
    assert_int_equal(e3g_sample_code(m, 50, 11, b, &err), 0);
    assert_memory_equal(a, b, n * sizeof *a);
    assert_int_equal(e3g_sample_code(m, 50, 12, d, &err), 0);
    int differ = 0;
    for (int i = 0; i < n; i++) {
        assert_true(fabsf(a[i]) <= 2.0f && fabsf(d[i]) <= 2.0f);
        differ += a[i] != d[i];
    }
    assert_true(differ > n / 2);
    /* fewer steps: another sample from the same noise */
    assert_int_equal(e3g_sample_code(m, 10, 11, b, &err), 0);
    assert_true(memcmp(a, b, n * sizeof *a) != 0);
    /* [train] prior_center: the sample of the centred prior plus the mean, inside (-2, 2) */
    float *mean = malloc(n * sizeof *mean);
    for (int i = 0; i < n; i++)
        mean[i] = 1.9f * sinf(0.37f * (float)i);
    m->code_mean = mean;
    assert_int_equal(e3g_sample_code(m, 50, 11, b, &err), 0);
    int clamped = 0;
    for (int i = 0; i < n; i++) {
        float want = a[i] + mean[i];
        clamped += fabsf(want) > 2.0f;
        want = want > 2.0f ? 2.0f : want < -2.0f ? -2.0f : want;
        assert_true(b[i] == want);
    }
    assert_true(clamped > 0 && clamped < n);
    m->code_mean = NULL;
    free(mean);
    e3g_model_free(m);
    /* no UNet: an error saying so */
    m = small_model(0);
    assert_int_equal(e3g_sample_code(m, 50, 11, a, &err), -1);
    assert_non_null(strstr(err.msg, "no diffusion UNet"));
    e3g_model_free(m);
    free(a), free(b), free(d);
}

static void test_seeds(void **state)
{
    (void)state;
    e3g_sample_config c = {0};
    uint64_t s0 = e3g_sample_seed(&c, 0), s1 = e3g_sample_seed(&c, 1);
    assert_true(s0 != s1);
    c.seed = 1;
    assert_true(e3g_sample_seed(&c, 0) != s0);
    c.seed = 0, c.pipeline_seed = 1;
    assert_true(e3g_sample_seed(&c, 0) != s0);
    c.pipeline_seed = 0, c.count = 100;   /* the count plays no part */
    assert_true(e3g_sample_seed(&c, 1) == s1);
}

static void test_config(void **state)
{
    (void)state;
    e3g_config *cfg = NULL;
    e3g_sample_config c;
    e3g_err err;
    assert_int_equal(e3g_config_parse("[sample]\ncount = 3\nbetas = 1 -0.5, 2e-1\n", "a.ini",
                                      &cfg, &err), 0);
    assert_int_equal(e3g_sample_config_from(cfg, &c, &err), 0);
    assert_int_equal(c.count, 3);
    assert_int_equal(c.steps, 50);
    assert_int_equal(c.nbetas, 3);
    assert_true(c.betas[0] == 1.0 && c.betas[1] == -0.5 && c.betas[2] == 0.2);
    e3g_config_free(cfg);
    assert_int_equal(e3g_config_parse("[sample]\nbetas = 1 x\n", "b.ini", &cfg, &err), 0);
    assert_int_equal(e3g_sample_config_from(cfg, &c, &err), -1);
    assert_non_null(strstr(err.msg, "[sample] betas = '1 x'"));
    e3g_config_free(cfg);
    assert_int_equal(e3g_config_parse("[sample]\ninception = inc.npz\n", "c.ini", &cfg, &err), 0);
    assert_int_equal(e3g_sample_config_from(cfg, &c, &err), 0);
    assert_string_equal(c.inception, "inc.npz");
    e3g_config_free(cfg);
}

/* ------------------------------------------------------------------ memorisation */

/* A random activated code in (-1.5, 1.5). */
static void random_code(float *code, uint64_t seed)
{
    for (int i = 0; i < C * H * H; i++)
        code[i] = (float)(3.0 * (e3g_splitmix_unit(&seed) - 0.5));
}

/* A subject whose images are the avatar of `code` in pose p from cams (8-bit, as views are). */
static void make_subject(e3g_render_eval *r, e3g_subject *s, const char *id, const float *code,
                         const e3g_pose_params *p, const e3g_camera *cams, int nv,
                         e3g_deform_pose *dp)
{
    e3g_err err;
    snprintf(s->id, sizeof s->id, "%s", id);
    s->pose = *p;
    s->nviews = s->ntrain = nv;
    s->cams = malloc((size_t)nv * sizeof *s->cams);
    s->rgb = malloc((size_t)nv * sizeof *s->rgb);
    s->heldout = calloc((size_t)nv, sizeof *s->heldout);
    s->train_idx = malloc((size_t)nv * sizeof *s->train_idx);
    assert_int_equal(e3g_deform_pose_prepare(r->am->def, p, dp, &err), 0);
    assert_int_equal(e3g_render_eval_decode(r, code, &err), 0);
    assert_int_equal(e3g_render_eval_pose(r, dp, &err), 0);
    float img[S * S * 3];
    for (int v = 0; v < nv; v++) {
        s->cams[v] = cams[v];
        s->train_idx[v] = v;
        assert_int_equal(e3g_render_eval_view(r, &cams[v], img, NULL, &err), 0);
        s->rgb[v] = malloc(S * S * 3);
        for (int i = 0; i < S * S * 3; i++)
            s->rgb[v][i] = (uint8_t)lrintf(img[i] * 255.0f);
    }
}

static void test_nearest_subject(void **state)
{
    (void)state;
    e3g_model *m = small_model(0);
    e3g_render_eval *r = e3g_render_eval_new(m->am);
    double c[3];
    body_centre(c);
    e3g_camera cams[4];
    for (int v = 0; v < 4; v++)
        make_cam(&cams[v], M_PI / 2 * v, 0.0, c, 4.0);
    float codes[3][C * H * H];
    for (int k = 0; k < 3; k++)
        random_code(codes[k], 100 + (uint64_t)k);
    e3g_pose_params p[3];
    for (int k = 0; k < 3; k++) {
        e3g_pose_params_zero(&p[k]);
        p[k].global_orient[1] = 0.3 * k;
        p[k].body_pose[3 * 17 + 1] = -0.3 * k;
        p[k].betas[0] = 0.5 * (k - 1), p[k].n_betas = 10;
    }
    /* training set {A, B}, held-out set {C} */
    e3g_subjects *tr = calloc(1, sizeof *tr), *ho = calloc(1, sizeof *ho);
    tr->count = 2, ho->count = 1;
    tr->width = tr->height = ho->width = ho->height = S;
    tr->s = calloc(2, sizeof *tr->s);
    ho->s = calloc(1, sizeof *ho->s);
    e3g_deform_pose dps[3] = {{0}};
    make_subject(r, &tr->s[0], "A", codes[0], &p[0], cams, 4, &dps[0]);
    make_subject(r, &tr->s[1], "B", codes[1], &p[1], cams, 4, &dps[1]);
    make_subject(r, &ho->s[0], "C", codes[2], &p[2], cams, 4, &dps[2]);
    double psnr[2], ssim[2], hp, hs;
    e3g_err err;
    /* the sample is B's avatar */
    assert_int_equal(e3g_render_eval_decode(r, codes[1], &err), 0);
    assert_int_equal(e3g_sample_compare(r, tr, dps, 3, psnr, ssim, &err), 0);
    assert_int_equal(e3g_sample_compare(r, ho, dps + 2, 3, &hp, &hs, &err), 0);
    print_message("# B against A %.2f dB (SSIM %.4f), B %.2f dB (%.4f), held-out C %.2f dB\n",
                  psnr[0], ssim[0], psnr[1], ssim[1], hp);
    assert_int_equal(e3g_sample_nearest(psnr, 2), 1);
    /* 8-bit rounding alone: MSE <= (0.5 / 255)^2, i.e. >= 54 dB */
    assert_true(psnr[1] >= 54.0);
    assert_true(ssim[1] > 0.999);
    assert_true(psnr[1] > psnr[0] + 10.0 && psnr[1] > hp + 10.0);
    assert_true(ssim[0] < ssim[1] && hs < ssim[1]);
    /* the same avatar set directly (no decode) scores the same */
    int64_t n = m->am->n;
    e3g_am_attrs keep;
    e3g_am_attrs_alloc(&keep, n);
    memcpy(keep.xc, r->attrs.xc, (size_t)n * 3 * sizeof(float));
    memcpy(keep.offset, r->attrs.offset, (size_t)n * 3 * sizeof(float));
    memcpy(keep.opacity, r->attrs.opacity, (size_t)n * sizeof(float));
    memcpy(keep.rgb, r->attrs.rgb, (size_t)n * 3 * sizeof(float));
    memcpy(keep.rho, r->attrs.rho, (size_t)n * 3 * sizeof(float));
    memcpy(keep.rot, r->attrs.rot, (size_t)n * 3 * sizeof(float));
    assert_int_equal(e3g_render_eval_decode(r, codes[0], &err), 0);
    e3g_render_eval_set_attrs(r, &keep);
    double again[2], again_s[2];
    assert_int_equal(e3g_sample_compare(r, tr, dps, 3, again, again_s, &err), 0);
    assert_true(again[0] == psnr[0] && again[1] == psnr[1] && again_s[1] == ssim[1]);
    e3g_am_attrs_release(&keep);
    for (int k = 0; k < 3; k++)
        e3g_deform_pose_release(&dps[k]);
    e3g_subjects_free(tr);
    e3g_subjects_free(ho);
    e3g_render_eval_free(r);
    e3g_model_free(m);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_psnr),
        cmocka_unit_test(test_iou),
        cmocka_unit_test(test_nearest_and_pairwise),
        cmocka_unit_test(test_pick_views),
        cmocka_unit_test(test_body_masks),
        cmocka_unit_test(test_sample_code),
        cmocka_unit_test(test_seeds),
        cmocka_unit_test(test_config),
        cmocka_unit_test(test_nearest_subject),
    };
    return cmocka_run_group_tests(tests, group_setup, group_teardown);
}

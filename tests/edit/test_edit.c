/* test_edit.c — unit tests of e3g-edit's library (edit/parts.c, edit.c, texture.c) on the
 * synthetic body's level-0 template with decoders of random weights saved as a train/model.npz
 * (no training needed: every property below holds for any decoder):
 *   - the regions: disjoint, hands exactly the template's hand labels, shoes below the ankles,
 *     the face in front of the head, upper clothes above lower clothes; texel masks that hold
 *     their region's Gaussians;
 *   - mask PNGs round-trip; a mask of the wrong size is refused naming the file and size;
 *   - transfer copies exactly the masked texels of the chosen channel half, the rest
 *     bit-identical; local re-decoding equals decoding the whole edited code again (the 3 x 3
 *     receptive field), and an appearance transfer leaves every position and opacity as it was;
 *   - an edited avatar's render differs from its source only inside the projection of the
 *     Gaussians the edit changed (tolerance 0: bit-identical pixels outside), and does differ;
 *   - direct edits (offset scale 0, size, colour) change exactly the region, by the formula;
 *   - TV against finite differences; visibility from a front camera: seen Gaussians face it;
 *   - texture optimisation towards another avatar's render lowers the loss, keeps the geometry
 *     half bit-identical and changes only texels the view sees. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "edit.h"
#include "fsutil.h"
#include "model.h"
#include "parts.h"
#include "testsynth.h"
#include "testutil.h"
#include "texture.h"
#include "uvmap_bake.h"
#include "volume_bake.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define C 8
#define HW 16
#define S 48   /* image side */

static e3g_body *g_body;
static e3g_dense *g_dense;
static e3g_skin_volume *g_vol;
static e3g_uvmap *g_um;
static e3g_edit_decoders g_D;
static e3g_hash128 g_hash = {0x1234, 0x5678};
static char g_dir[4096];
static int8_t *g_label;

/* A random activated code in (-1.5, 1.5). */
static void random_code(float *code, uint64_t seed)
{
    t_rng r;
    t_rng_seed(&r, seed);
    for (int64_t k = 0; k < (int64_t)C * HW * HW; k++)
        code[k] = (float)t_urange(&r, -1.5, 1.5);
}

/* The avatar file of a code decoded by the EMA decoder of g_D. */
static e3g_avatar *make_avatar(uint64_t seed)
{
    e3g_avatar *a = e3g_avatar_alloc(C, HW, HW, g_dense->nf);
    a->template_hash = g_hash;
    random_code(a->code, seed);
    e3g_err err;
    assert_int_equal(e3g_render_eval_decode(g_D.d[0].r, a->code, &err), 0);
    e3g_am_attrs_to_avatar(&g_D.d[0].r->attrs, a);
    return a;
}

static e3g_avatar *copy_avatar(const e3g_avatar *s)
{
    e3g_avatar *a = e3g_avatar_alloc(s->c, s->h, s->w, s->n);
    a->template_hash = s->template_hash;
    memcpy(a->code, s->code, (size_t)C * HW * HW * sizeof(float));
    memcpy(a->position, s->position, (size_t)s->n * 3 * sizeof(float));
    memcpy(a->opacity, s->opacity, (size_t)s->n * sizeof(float));
    memcpy(a->rgb, s->rgb, (size_t)s->n * 3 * sizeof(float));
    memcpy(a->scale_factor, s->scale_factor, (size_t)s->n * 3 * sizeof(float));
    memcpy(a->rotation, s->rotation, (size_t)s->n * 3 * sizeof(float));
    return a;
}

static int same_floats(const float *a, const float *b, int64_t n)
{
    return memcmp(a, b, (size_t)n * sizeof(float)) == 0;
}

static int group_setup(void **state)
{
    (void)state;
    e3g_err err = {{0}};
    if (t_synth_dense(&g_body, &g_dense) != 0)
        return -1;
    e3g_volume_opts o;
    e3g_volume_opts_default(&o);
    if (e3g_volume_bake(NULL, g_dense->vertices, g_dense->weights, g_dense->nv, &o, &g_vol,
                        &err) != 0 ||
        e3g_uvmap_bake(NULL, g_dense, 32, 32, 0, &g_um, &err) != 0 ||
        t_tmpdir(g_dir, sizeof g_dir, "edit") != 0) {
        fprintf(stderr, "setup: %s\n", err.msg);
        return -1;
    }
    /* decoders of random weights, the offsets made centimetre-sized so geometry edits move
     * Gaussians, saved as a training run's model.npz */
    e3g_am *am = e3g_am_new(g_body, g_dense, g_vol, C, HW, HW, 7, &err);
    if (!am)
        return -1;
    for (int i = 0; i < e3g_nn_params_count(am->P); i++)
        if (strstr(e3g_nn_params_name(am->P, i), "offset")) {
            e3g_nn_tensor *t = e3g_nn_params_tensor(am->P, i);
            for (int64_t k = 0; k < e3g_nn_numel(t); k++)
                t->v[k] *= 2000.0f;
        }
    /* BatchNorm statistics away from their defaults, so that loading them is tested */
    t_rng r;
    t_rng_seed(&r, 3);
    for (int i = 0; i < e3g_nn_params_count(am->P); i++)
        if (strstr(e3g_nn_params_name(am->P, i), "running")) {
            e3g_nn_tensor *t = e3g_nn_params_tensor(am->P, i);
            int var = strstr(e3g_nn_params_name(am->P, i), "var") != NULL;
            for (int64_t k = 0; k < e3g_nn_numel(t); k++)
                t->v[k] = (float)(var ? t_urange(&r, 0.3, 2.0) : t_urange(&r, -0.5, 0.5));
        }
    char path[4200];
    snprintf(path, sizeof path, "%s/model.npz", g_dir);
    int rc = e3g_model_save(path, am->P, NULL, 0, g_hash, g_hash, &err);
    /* what the saved decoders decode, to compare with the loaded ones' */
    float *code = malloc((size_t)C * HW * HW * sizeof(float));
    random_code(code, 99);
    e3g_render_eval *re = e3g_render_eval_new(am);
    if (rc == 0)
        rc = e3g_render_eval_decode(re, code, &err);
    if (rc != 0 || e3g_edit_decoders_load(g_dir, g_body, g_dense, g_vol, g_hash, C, HW, HW, &g_D,
                                          &err) != 0 ||
        e3g_render_eval_decode(g_D.d[0].r, code, &err) != 0) {
        fprintf(stderr, "decoders: %s\n", err.msg);
        return -1;
    }
    int64_t n = g_dense->nf;
    if (!same_floats(re->attrs.rgb, g_D.d[0].r->attrs.rgb, 3 * n) ||
        !same_floats(re->attrs.xc, g_D.d[0].r->attrs.xc, 3 * n) ||
        !same_floats(re->attrs.rot, g_D.d[0].r->attrs.rot, 3 * n)) {
        fprintf(stderr, "decoders: the loaded decoders decode otherwise than the saved ones\n");
        return -1;
    }
    e3g_render_eval_free(re);
    free(code);
    e3g_am_free(am);
    g_label = malloc((size_t)g_dense->nf);
    e3g_edit_part_labels(g_dense, g_label);
    return 0;
}

static int group_teardown(void **state)
{
    (void)state;
    e3g_edit_decoders_release(&g_D);
    free(g_label);
    e3g_uvmap_free(g_um);
    e3g_skin_volume_free(g_vol);
    e3g_dense_free(g_dense);
    e3g_body_free(g_body);
    t_rmtree(g_dir);
    return 0;
}

/* ------------------------------------------------------------------ regions */

static void test_part_labels(void **state)
{
    (void)state;
    const double *J = g_dense->joints_template;
    int64_t n[E3G_EDIT_NPARTS] = {0};
    double ymean[E3G_EDIT_NPARTS] = {0};
    for (int t = 0; t < g_dense->nf; t++) {
        int p = g_dense->anchor_part[t], l = g_label[t];
        const double *x = g_dense->anchor_position + 3 * t;
        /* hands are exactly the template's hand anchors */
        assert_int_equal(l == E3G_EDIT_HANDS, p == E3G_PART_LHAND || p == E3G_PART_RHAND);
        if (l == E3G_EDIT_SHOES)
            assert_true(x[1] < 0.5 * (J[3 * 7 + 1] + J[3 * 8 + 1]) + 0.03);
        if (l == E3G_EDIT_FACE) /* in front of the head: z above the neck joint's */
            assert_true(x[2] > J[3 * 12 + 2]);
        if (l >= 0)
            n[l]++, ymean[l] += x[1];
    }
    for (int p = 0; p < E3G_EDIT_NPARTS; p++) {
        assert_true(n[p] > 50);
        ymean[p] /= (double)n[p];
    }
    assert_true(ymean[E3G_EDIT_HAIR] > ymean[E3G_EDIT_UPPER]);
    assert_true(ymean[E3G_EDIT_UPPER] > ymean[E3G_EDIT_LOWER]);
    assert_true(ymean[E3G_EDIT_LOWER] > ymean[E3G_EDIT_SHOES]);
    assert_true(ymean[E3G_EDIT_HAIR] > ymean[E3G_EDIT_FACE] - 0.05);
    e3g_err err;
    assert_int_equal(e3g_edit_part_find("upper_clothes", "t", &err), E3G_EDIT_UPPER);
    assert_int_equal(e3g_edit_part_find("uper_clothes", "--part", &err), -1);
    assert_non_null(strstr(err.msg, "--part: unknown part 'uper_clothes'"));
    assert_non_null(strstr(err.msg, "did you mean 'upper_clothes'"));
}

static void test_texel_masks(void **state)
{
    (void)state;
    uint8_t sel[32768], in[32768], mask[HW * HW];
    assert_true(g_dense->nf <= 32768);
    for (int p = 0; p < E3G_EDIT_NPARTS; p++) {
        for (int t = 0; t < g_dense->nf; t++)
            sel[t] = g_label[t] == p;
        e3g_edit_texel_mask(g_um, sel, HW, HW, mask);
        int64_t texels = 0;
        for (int k = 0; k < HW * HW; k++)
            texels += mask[k];
        assert_true(texels > 0);
        /* most of the Gaussians whose UV falls in the mask belong to the region */
        e3g_edit_gaussians_in_mask(g_dense, mask, HW, HW, in);
        int64_t got = 0, ok = 0;
        for (int t = 0; t < g_dense->nf; t++)
            got += in[t], ok += in[t] && sel[t];
        assert_true(got > 0 && ok >= 0.6 * (double)got);
    }
}

static void test_mask_png(void **state)
{
    (void)state;
    uint8_t m[HW * HW], back[HW * HW];
    for (int k = 0; k < HW * HW; k++)
        m[k] = (k * 7 + k / 5) % 3 == 0;
    char path[4200];
    snprintf(path, sizeof path, "%s/m.png", g_dir);
    e3g_err err;
    assert_int_equal(e3g_edit_mask_save(path, m, HW, HW, &err), 0);
    assert_int_equal(e3g_edit_mask_load(path, HW, HW, back, &err), 0);
    assert_memory_equal(m, back, sizeof m);
    uint8_t big[32 * 32];
    assert_int_equal(e3g_edit_mask_load(path, 32, 32, big, &err), -1);
    assert_non_null(strstr(err.msg, path));
    assert_non_null(strstr(err.msg, "expected 32 x 32"));
}

/* ------------------------------------------------------------------ transfer and re-decoding */

static void part_mask(int part, uint8_t *tmask, uint8_t *sel)
{
    for (int t = 0; t < g_dense->nf; t++)
        sel[t] = g_label[t] == part;
    e3g_edit_texel_mask(g_um, sel, HW, HW, tmask);
}

static void test_transfer_channels(void **state)
{
    (void)state;
    e3g_avatar *A = make_avatar(1), *B = make_avatar(2);
    uint8_t tmask[HW * HW], sel[32768];
    part_mask(E3G_EDIT_UPPER, tmask, sel);
    const int whats[3] = {E3G_EDIT_GEOMETRY, E3G_EDIT_APPEARANCE, E3G_EDIT_BOTH};
    e3g_err err;
    for (int w = 0; w < 3; w++) {
        e3g_avatar *out = copy_avatar(B);
        int64_t n = e3g_edit_copy_code(A, "A", out, "B", tmask, whats[w], &err);
        int64_t want = 0;
        for (int k = 0; k < HW * HW; k++)
            want += tmask[k];
        assert_int_equal(n, want);
        for (int c = 0; c < C; c++) {
            int moved = c < C / 2 ? whats[w] & E3G_EDIT_GEOMETRY : whats[w] & E3G_EDIT_APPEARANCE;
            for (int k = 0; k < HW * HW; k++) {
                float got = out->code[c * HW * HW + k];
                float exp = moved && tmask[k] ? A->code[c * HW * HW + k] : B->code[c * HW * HW + k];
                assert_true(memcmp(&got, &exp, sizeof got) == 0);
            }
        }
        e3g_avatar_free(out);
    }
    e3g_avatar *other = e3g_avatar_alloc(C, HW, 8, g_dense->nf);
    assert_int_equal(e3g_edit_copy_code(other, "other.npz", B, "B.npz", tmask, 3, &err), -1);
    assert_non_null(strstr(err.msg, "other.npz: array 'code' is 8 x 16 x 8, but B.npz's is "
                                    "8 x 16 x 16"));
    e3g_avatar_free(other);
    e3g_avatar_free(A);
    e3g_avatar_free(B);
}

static void test_redecode_is_local(void **state)
{
    (void)state;
    e3g_avatar *A = make_avatar(3), *B = make_avatar(4);
    uint8_t tmask[HW * HW], sel[32768];
    part_mask(E3G_EDIT_LOWER, tmask, sel);
    e3g_err err;
    for (int what = 1; what <= 3; what++) {
        e3g_avatar *out = copy_avatar(B);
        e3g_edit_copy_code(A, "A", out, "B", tmask, what, &err);
        e3g_edit_stats st;
        assert_int_equal(e3g_edit_redecode(&g_D.d[0], g_dense, B->code, out, &st, &err), 0);
        assert_true((what & 1 ? st.gaussians_geo : st.gaussians_app) > 0);
        assert_true(st.gaussians_geo + st.gaussians_app < 2 * g_dense->nf);
        /* the same values as decoding the whole edited code: the Gaussians not re-decoded
         * differ from that only by float rounding (the 3 x 3 convolution runs as Winograd
         * F(4x4, 3x3), whose tiles share rounding across a 6 x 6 input patch); a receptive
         * field wider than the 3 x 3 the rule assumes would show differences of 1e-2 or more */
        e3g_avatar *full = copy_avatar(out);
        assert_int_equal(e3g_render_eval_decode(g_D.d[0].r, full->code, &err), 0);
        e3g_am_attrs_to_avatar(&g_D.d[0].r->attrs, full);
        int64_t n = g_dense->nf;
        double d = 0;
        const float *pa[5] = {out->position, out->opacity, out->rgb, out->scale_factor,
                              out->rotation};
        const float *pb[5] = {full->position, full->opacity, full->rgb, full->scale_factor,
                              full->rotation};
        for (int f = 0; f < 5; f++)
            for (int64_t k = 0; k < (f == 1 ? n : 3 * n); k++)
                d = fmax(d, fabs((double)pa[f][k] - pb[f][k]));
        print_message("what %d: %lld + %lld Gaussians re-decoded, max difference to a full "
                      "decode %.3g\n", what, (long long)st.gaussians_geo,
                      (long long)st.gaussians_app, d);
        assert_true(d <= 1e-5);
        if (what == E3G_EDIT_APPEARANCE) { /* geometry untouched everywhere */
            assert_true(same_floats(out->position, B->position, 3 * n));
            assert_true(same_floats(out->opacity, B->opacity, n));
            assert_false(same_floats(out->rgb, B->rgb, 3 * n));
        }
        e3g_avatar_free(full);
        e3g_avatar_free(out);
    }
    /* the decoder check: B decoded by this decoder reproduces B exactly */
    e3g_edit_decoder *dec;
    double mis;
    assert_int_equal(e3g_edit_decoder_pick(&g_D, "auto", B, "B", &dec, &mis, &err), 0);
    assert_true(dec == &g_D.d[0] && mis == 0.0);
    assert_int_equal(e3g_edit_decoder_pick(&g_D, "trained", B, "B", &dec, &mis, &err), -1);
    assert_non_null(strstr(err.msg, "no checkpoint.npz"));
    e3g_avatar_free(A);
    e3g_avatar_free(B);
}

/* A camera looking at the synthetic body from azimuth az (radians, 0 = front). */
static void camera(e3g_camera *cam, double az)
{
    double eye[3] = {3.2 * sin(az), 0.0, 3.2 * cos(az)}, target[3] = {0, -0.1, 0}, up[3] = {0, 1, 0};
    e3g_err err;
    memset(cam, 0, sizeof *cam);
    e3g_camera_intrinsics_fov(cam, S, S, 0.75);
    assert_int_equal(e3g_camera_look_at(cam, eye, target, up, &err), 0);
}

/* Renders avatar a posed by dp from cam into rgb (S x S x 3), leaving the posed Gaussians in r. */
static void render(e3g_render_eval *r, const e3g_avatar *a, const e3g_deform_pose *dp,
                   const e3g_camera *cam, float *rgb)
{
    e3g_am_attrs at;
    e3g_am_attrs_alloc(&at, a->n);
    memcpy(at.xc, a->position, (size_t)a->n * 3 * sizeof(float));
    memset(at.offset, 0, (size_t)a->n * 3 * sizeof(float));
    memcpy(at.opacity, a->opacity, (size_t)a->n * sizeof(float));
    memcpy(at.rgb, a->rgb, (size_t)a->n * 3 * sizeof(float));
    memcpy(at.rho, a->scale_factor, (size_t)a->n * 3 * sizeof(float));
    memcpy(at.rot, a->rotation, (size_t)a->n * 3 * sizeof(float));
    e3g_render_eval_set_attrs(r, &at);
    e3g_am_attrs_release(&at);
    e3g_err err;
    assert_int_equal(e3g_render_eval_pose(r, dp, &err), 0);
    assert_int_equal(e3g_render_eval_view(r, cam, rgb, NULL, &err), 0);
}

static void test_render_differs_only_in_region(void **state)
{
    (void)state;
    e3g_avatar *A = make_avatar(5), *B = make_avatar(6);
    uint8_t tmask[HW * HW], sel[32768];
    part_mask(E3G_EDIT_UPPER, tmask, sel);
    e3g_err err;
    e3g_pose_params pp;
    e3g_pose_params_zero(&pp);
    pp.body_pose[3 * 15 + 2] = -0.6;   /* left elbow bent: a pose, not the canonical one */
    e3g_deform_pose dp;
    const e3g_am *am = g_D.d[0].am;
    assert_int_equal(e3g_deform_pose_prepare(am->def, &pp, &dp, &err), 0);
    e3g_render_eval *r0 = e3g_render_eval_new(am), *r1 = e3g_render_eval_new(am);
    int64_t n = g_dense->nf;
    float *i0 = malloc(S * S * 3 * sizeof(float)), *i1 = malloc(S * S * 3 * sizeof(float));
    float *alpha = malloc(S * S * sizeof(float));
    e3g_gaussians *chg = e3g_gaussians_alloc(n);
    e3g_gaussians_alloc_cov3(chg);
    for (int what = 2; what <= 3; what++) {
        e3g_avatar *out = copy_avatar(B);
        e3g_edit_copy_code(A, "A", out, "B", tmask, what, &err);
        e3g_edit_stats st;
        assert_int_equal(e3g_edit_redecode(&g_D.d[0], g_dense, B->code, out, &st, &err), 0);
        int any_diff = 0, any_in = 0;
        for (int v = 0; v < 2; v++) {
            e3g_camera cam;
            camera(&cam, v * M_PI);
            render(r0, B, &dp, &cam, i0);
            render(r1, out, &dp, &cam, i1);
            /* the Gaussians whose posed values changed, drawn alone (both versions) */
            const e3g_gaussians *g0 = r0->posed.g, *g1 = r1->posed.g;
            int64_t nchg = 0;
            for (int64_t i = 0; i < n; i++) {
                int c = memcmp(g0->pos + 3 * i, g1->pos + 3 * i, 12) ||
                        memcmp(g0->cov3 + 6 * i, g1->cov3 + 6 * i, 24) ||
                        memcmp(g0->rgb + 3 * i, g1->rgb + 3 * i, 12) ||
                        g0->opacity[i] != g1->opacity[i];
                nchg += c;
                chg->opacity[i] = 0.0f;
                if (c)
                    chg->opacity[i] = g0->opacity[i] > g1->opacity[i] ? g0->opacity[i] : g1->opacity[i];
            }
            assert_true(nchg > 0);
            if (what == 2) /* appearance only: no centre moves, so no base scale changes */
                assert_true(nchg <= st.gaussians_app);
            /* footprint: either version's changed Gaussians, each drawn with its larger cover */
            float *cover = calloc(S * S, sizeof(float));
            for (int ver = 0; ver < 2; ver++) {
                const e3g_gaussians *g = ver ? g1 : g0;
                memcpy(chg->pos, g->pos, (size_t)n * 3 * sizeof(float));
                memcpy(chg->cov3, g->cov3, (size_t)n * 6 * sizeof(float));
                memcpy(chg->rgb, g->rgb, (size_t)n * 3 * sizeof(float));
                e3g_splat_ws *ws = e3g_splat_ws_new();
                static const float bg[3] = {1, 1, 1};
                float *tmp = malloc(S * S * 3 * sizeof(float));
                assert_int_equal(e3g_splat_forward(ws, &cam, chg, bg, tmp, alpha, NULL, &err), 0);
                for (int p = 0; p < S * S; p++)
                    cover[p] = alpha[p] > cover[p] ? alpha[p] : cover[p];
                free(tmp);
                e3g_splat_ws_free(ws);
            }
            for (int p = 0; p < S * S; p++) {
                int differs = memcmp(i0 + 3 * p, i1 + 3 * p, 12) != 0;
                any_diff |= differs;
                if (cover[p] == 0.0f) /* outside the projection: bit-identical */
                    assert_false(differs);
                else
                    any_in = 1;
            }
            free(cover);
        }
        assert_true(any_diff && any_in);
        e3g_avatar_free(out);
    }
    e3g_gaussians_free(chg);
    free(i0), free(i1), free(alpha);
    e3g_render_eval_free(r0);
    e3g_render_eval_free(r1);
    e3g_deform_pose_release(&dp);
    e3g_avatar_free(A);
    e3g_avatar_free(B);
}

/* ------------------------------------------------------------------ direct edits */

static void test_direct_edits(void **state)
{
    (void)state;
    e3g_avatar *A = make_avatar(8);
    e3g_avatar *out = copy_avatar(A);
    uint8_t tmask[HW * HW], sel[32768];
    part_mask(E3G_EDIT_SHOES, tmask, sel);
    e3g_edit_attr_ops o;
    e3g_edit_attr_ops_default(&o);
    o.offset_scale = 0.0, o.size = 1.5, o.set_color = 1;
    o.color[0] = 1, o.color[1] = 0, o.color[2] = 0.25, o.mix = 1.0;
    int64_t clamped, n = e3g_edit_apply_attrs(g_dense, sel, &o, out, &clamped);
    int64_t want = 0, cl = 0;
    for (int64_t i = 0; i < A->n; i++) {
        want += sel[i];
        for (int k = 0; k < 3; k++) {
            if (!sel[i]) {
                assert_true(out->position[3 * i + k] == A->position[3 * i + k]);
                assert_true(out->rgb[3 * i + k] == A->rgb[3 * i + k]);
                assert_true(out->scale_factor[3 * i + k] == A->scale_factor[3 * i + k]);
                continue;
            }
            assert_true(out->position[3 * i + k] == (float)g_dense->anchor_position[3 * i + k]);
            assert_true(out->rgb[3 * i + k] == (float)o.color[k]);
            double rho = (A->scale_factor[3 * i + k] + 1.0) * 1.5 - 1.0;
            cl += rho > 1;
            assert_true(fabsf(out->scale_factor[3 * i + k] - (float)(rho > 1 ? 1 : rho)) < 1e-6f);
        }
        assert_true(out->opacity[i] == A->opacity[i]);
    }
    assert_int_equal(n, want);
    assert_int_equal(clamped, cl);
    assert_true(same_floats(out->code, A->code, (int64_t)C * HW * HW));
    e3g_err err;
    assert_int_equal(e3g_avatar_check(out, "out", &err), 0);
    e3g_avatar_free(out);
    e3g_avatar_free(A);
}

/* ------------------------------------------------------------------ texture optimisation */

static void test_tv_gradient(void **state)
{
    (void)state;
    enum { c = 2, h = 4, w = 5 };
    float x[c * h * w], g[c * h * w] = {0};
    t_rng r;
    t_rng_seed(&r, 11);
    for (int k = 0; k < c * h * w; k++)
        x[k] = (float)t_urange(&r, -1, 1);
    x[3] = x[4]; /* a zero difference somewhere */
    double tv = e3g_edit_tv(x, c, h, w, 2.0, g);
    /* brute force of the definition */
    double want = 0;
    for (int ch = 0; ch < c; ch++)
        for (int j = 0; j < h; j++)
            for (int i = 0; i < w; i++) {
                int k = (ch * h + j) * w + i;
                double dh = j + 1 < h ? (double)x[k + w] - x[k] : 0;
                double dw = i + 1 < w ? (double)x[k + 1] - x[k] : 0;
                want += pow(dh * dh + dw * dw, 0.75);
            }
    assert_true(fabs(tv - want / (c * h * w)) < 1e-9);
    for (int k = 0; k < c * h * w; k += 3) {
        float keep = x[k];
        double e = 1e-3;
        x[k] = keep + (float)e;
        double up = e3g_edit_tv(x, c, h, w, 0, NULL);
        x[k] = keep - (float)e;
        double dn = e3g_edit_tv(x, c, h, w, 0, NULL);
        x[k] = keep;
        double fd = 2.0 * (up - dn) / (2 * e);
        assert_true(fabs(fd - g[k]) < 2e-3 * (1 + fabs(fd)));
    }
}

static void test_visibility(void **state)
{
    (void)state;
    e3g_avatar *A = make_avatar(9);
    e3g_err err;
    e3g_pose_params pp;
    e3g_pose_params_zero(&pp);
    e3g_deform_pose dp;
    e3g_render_eval *r = e3g_render_eval_new(g_D.d[0].am);
    assert_int_equal(e3g_deform_pose_prepare(g_D.d[0].am->def, &pp, &dp, &err), 0);
    e3g_camera cam;
    camera(&cam, 0.0);
    float *img = malloc(S * S * 3 * sizeof(float));
    render(r, A, &dp, &cam, img);
    uint8_t *vis = malloc((size_t)A->n);
    int64_t nv = e3g_edit_visible(r->posed.g, &cam, 0.01, 1, vis, &err);
    assert_true(nv > 100 && nv < A->n / 2);
    int64_t facing = 0, back = 0;
    for (int64_t i = 0; i < A->n; i++) {
        const double *nrm = g_dense->anchor_frame + 9 * i + 6;
        if (vis[i])
            facing += nrm[2] > 0;
        back += vis[i] && nrm[2] < -0.9;
    }
    assert_true(facing >= 0.85 * (double)nv);
    assert_true(back <= nv / 50);
    /* a camera looking away sees nothing */
    e3g_camera away = cam;
    double eye[3] = {0, 0, 3.2}, t[3] = {0, 0, 6}, up[3] = {0, 1, 0};
    assert_int_equal(e3g_camera_look_at(&away, eye, t, up, &err), 0);
    assert_int_equal(e3g_edit_visible(r->posed.g, &away, 0.01, 1, vis, &err), -1);
    assert_non_null(strstr(err.msg, "sees no part of the avatar"));
    free(vis), free(img);
    e3g_deform_pose_release(&dp);
    e3g_render_eval_free(r);
    e3g_avatar_free(A);
}

static void test_texture_optimise(void **state)
{
    (void)state;
    e3g_avatar *A = make_avatar(10), *B = make_avatar(11);
    e3g_err err;
    e3g_pose_params pp;
    e3g_pose_params_zero(&pp);
    e3g_deform_pose dp;
    e3g_render_eval *r = e3g_render_eval_new(g_D.d[0].am);
    assert_int_equal(e3g_deform_pose_prepare(g_D.d[0].am->def, &pp, &dp, &err), 0);
    e3g_camera cam;
    camera(&cam, 0.0);
    /* the target: A's geometry in B's appearance, a look the appearance code can reach */
    e3g_avatar *T = copy_avatar(A);
    uint8_t all[HW * HW];
    memset(all, 1, sizeof all);
    e3g_edit_copy_code(B, "B", T, "T", all, E3G_EDIT_APPEARANCE, &err);
    assert_int_equal(e3g_render_eval_decode(g_D.d[0].r, T->code, &err), 0);
    e3g_am_attrs_to_avatar(&g_D.d[0].r->attrs, T);
    float *target = malloc(S * S * 3 * sizeof(float));
    render(r, T, &dp, &cam, target);
    e3g_avatar_free(T);
    e3g_edit_texture_config c = {.iterations = 20, .lr = 5e-2, .pixel_weight = 10,
                                 .perceptual_weight = 0.01, .dssim_weight = 0.2,
                                 .tv_weight = 5e-3, .reg_weight = 3e-3, .radius = 0.03,
                                 .stride = 1, .vgg = NULL};
    e3g_avatar *out = copy_avatar(A);
    e3g_edit_texture_result res;
    assert_int_equal(e3g_edit_texture_optimise(&g_D.d[0], g_dense, g_um, &dp, &cam, target, NULL,
                                               &c, out, &res, &err), 0);
    print_message("texture optimisation: loss %.5f -> %.5f, MSE %.5f -> %.5f, %lld seen, "
                  "%lld texels\n", res.loss_first, res.loss_last, res.mse_first, res.mse_last,
                  (long long)res.visible, (long long)res.texels);
    assert_true(res.loss_last < 0.8 * res.loss_first);
    assert_true(res.mse_last < res.mse_first);
    int64_t half = (int64_t)(C / 2) * HW * HW, n = A->n;
    assert_true(same_floats(out->code, A->code, half));           /* geometry half */
    assert_false(same_floats(out->code + half, A->code + half, half));
    assert_true(same_floats(out->position, A->position, 3 * n));
    assert_true(same_floats(out->opacity, A->opacity, n));
    /* the back of the body is not seen: texels there keep their values */
    int64_t changed = 0;
    for (int64_t k = 0; k < HW * HW; k++) {
        int ch = 0;
        for (int cc = C / 2; cc < C; cc++)
            ch |= out->code[cc * HW * HW + k] != A->code[cc * HW * HW + k];
        changed += ch;
    }
    assert_true(changed > 0 && changed <= res.texels);
    assert_int_equal(e3g_avatar_check(out, "out", &err), 0);
    e3g_avatar_free(out);
    free(target);
    e3g_deform_pose_release(&dp);
    e3g_render_eval_free(r);
    e3g_avatar_free(A);
    e3g_avatar_free(B);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_part_labels),
        cmocka_unit_test(test_texel_masks),
        cmocka_unit_test(test_mask_png),
        cmocka_unit_test(test_transfer_channels),
        cmocka_unit_test(test_redecode_is_local),
        cmocka_unit_test(test_render_differs_only_in_region),
        cmocka_unit_test(test_direct_edits),
        cmocka_unit_test(test_tv_gradient),
        cmocka_unit_test(test_visibility),
        cmocka_unit_test(test_texture_optimise),
    };
    return cmocka_run_group_tests(tests, group_setup, group_teardown);
}

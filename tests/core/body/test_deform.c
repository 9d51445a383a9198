/* test_deform.c — unit tests of core/body/deform.c on the synthetic body (tests/testsynth.c, level-0
 * template, random anchor posedirs added here) with its baked skinning volume: analytic LBS cases
 * (zero pose, a global rigid motion, one joint carrying all the weight, posing to the canonical pose
 * itself), the offsets c_g against a direct sum, gradients against central finite differences of
 * the double-precision kernels (deform_internal.h), the float API, thread determinism, errors, the
 * exact Rodrigues map and the covariance with its backward. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "deform.h"
#include "deform_internal.h"
#include "testsynth.h"
#include "testutil.h"
#include "threads.h"
#include "volume_bake.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static e3g_body *g_body;
static e3g_dense *g_dense;   /* our own copy: posedirs added, weights swapped by one test */
static e3g_skin_volume *g_vol;
static e3g_pose_params g_canon; /* hands posed, transl (0, 0.35, 0), as the reference's */

static int group_setup(void **state)
{
    (void)state;
    if (t_synth_dense(&g_body, &g_dense) != 0)
        return -1;
    /* Random pose correctives on the anchors: the synthetic body has none, the deformer only
     * reads the anchors'. */
    t_rng rng = {11};
    size_t np = (size_t)g_dense->nf * 3 * E3G_NPOSE_FEAT;
    g_dense->anchor_posedirs = malloc(np * sizeof(float));
    for (size_t i = 0; i < np; i++)
        g_dense->anchor_posedirs[i] = (float)t_urange(&rng, -0.01, 0.01);
    g_dense->has_posedirs = 1;
    e3g_volume_opts o;
    e3g_volume_opts_default(&o);
    e3g_err err = {{0}};
    if (e3g_volume_bake(NULL, g_dense->vertices, g_dense->weights, g_dense->nv, &o, &g_vol,
                        &err) != 0) {
        fprintf(stderr, "volume: %s\n", err.msg);
        return -1;
    }
    e3g_pose_params_zero(&g_canon);
    static const double pca[12] = {1.4624, -0.1615, 0.1361, 1.3851, -0.2597, 0.0247,
                                   -0.0683, -0.4478, -0.6652, -0.7290, 0.0084, -0.4818};
    g_canon.hand_pca = 12;
    memcpy(g_canon.left_hand_pose, pca, sizeof pca);
    memcpy(g_canon.right_hand_pose, pca, sizeof pca);
    g_canon.transl[1] = 0.35;
    return 0;
}

static int group_teardown(void **state)
{
    (void)state;
    e3g_skin_volume_free(g_vol);
    e3g_dense_free(g_dense); /* frees anchor_posedirs too */
    e3g_body_free(g_body);
    return 0;
}

/* ---------------------------------------------------------------- helpers */

static void random_pose(t_rng *rng, e3g_pose_params *p)
{
    e3g_pose_params_zero(p);
    for (int i = 0; i < 3; i++) {
        p->global_orient[i] = t_urange(rng, -1, 1);
        p->transl[i] = t_urange(rng, -0.5, 0.5);
        p->jaw_pose[i] = t_urange(rng, -0.2, 0.2);
    }
    for (int i = 0; i < 63; i++)
        p->body_pose[i] = t_urange(rng, -0.5, 0.5);
    p->hand_pca = 12;
    for (int i = 0; i < 12; i++) {
        p->left_hand_pose[i] = t_urange(rng, -1, 1);
        p->right_hand_pose[i] = t_urange(rng, -1, 1);
    }
    p->n_betas = 10;
    p->n_expression = 10;
    for (int i = 0; i < 10; i++) {
        p->betas[i] = t_urange(rng, -1.5, 1.5);
        p->expression[i] = t_urange(rng, -1.5, 1.5);
    }
}

static e3g_deformer *new_deformer(const e3g_pose_params *canon)
{
    e3g_err err = {{0}};
    e3g_deformer *d = e3g_deformer_new(g_body, g_dense, g_vol, canon, &err);
    if (!d)
        fail_msg("deformer: %s", err.msg);
    return d;
}

static void prepare(const e3g_deformer *d, const e3g_pose_params *p, e3g_deform_pose *dp)
{
    e3g_err err = {{0}};
    if (e3g_deform_pose_prepare(d, p, dp, &err) != 0)
        fail_msg("prepare: %s", err.msg);
}

/* A target's joint transforms with transl, from e3g_body_lbs (the body's own, tested code). */
static void joints_A(const e3g_pose_params *p, double A[55 * 12])
{
    e3g_err err = {{0}};
    if (e3g_body_lbs(g_body, p, NULL, NULL, A, &err) != 0)
        fail_msg("lbs: %s", err.msg);
    for (int j = 0; j < 55; j++)
        for (int r = 0; r < 3; r++)
            A[j * 12 + r * 4 + 3] += p->transl[r];
}

/* The inverse of a rigid transform: [R^T | -R^T t]. */
static void rigid_inverse(const double A[12], double out[12])
{
    for (int i = 0; i < 3; i++) {
        for (int k = 0; k < 3; k++)
            out[i * 4 + k] = A[k * 4 + i];
        out[i * 4 + 3] = -(A[i] * A[3] + A[4 + i] * A[7] + A[8 + i] * A[11]);
    }
}

static void apply(const double A[12], const double x[3], double y[3])
{
    for (int i = 0; i < 3; i++)
        y[i] = A[i * 4] * x[0] + A[i * 4 + 1] * x[1] + A[i * 4 + 2] * x[2] + A[i * 4 + 3];
}

static void mul3(const double a[9], const double b[9], double c[9])
{
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            c[i * 3 + j] = a[i * 3] * b[j] + a[i * 3 + 1] * b[3 + j] + a[i * 3 + 2] * b[6 + j];
}

static void frame_columns(int64_t g, double R0[9])
{
    const double *f = g_dense->anchor_frame + g * 9;
    for (int i = 0; i < 3; i++)
        for (int k = 0; k < 3; k++)
            R0[i * 3 + k] = f[k * 3 + i];
}

static double maxdiff(const double *a, const double *b, int n)
{
    double m = 0;
    for (int i = 0; i < n; i++)
        m = fmax(m, fabs(a[i] - b[i]));
    return m;
}

static void canonical_centre(t_rng *rng, int64_t g, double xc[3])
{
    for (int c = 0; c < 3; c++)
        xc[c] = g_dense->anchor_position[g * 3 + c] + t_urange(rng, -0.01, 0.01);
}

static void random_axis_angle(t_rng *rng, double mag, double r[3])
{
    double n = 0;
    for (int c = 0; c < 3; c++) {
        r[c] = t_urange(rng, -1, 1);
        n += r[c] * r[c];
    }
    n = sqrt(n);
    for (int c = 0; c < 3; c++)
        r[c] *= mag / n;
}

/* ---------------------------------------------------------------- analytic cases */

/* Zero pose, zero offsets: A0 = A = [I | 0], c_g = 0, so x_d = W^2 x_c and R = W^2 R0 Q with
 * W = sum_j w_j (1 up to the volume's float rounding). */
static void test_zero_pose(void **state)
{
    (void)state;
    e3g_deformer *d = new_deformer(NULL);
    e3g_pose_params p;
    e3g_pose_params_zero(&p);
    p.flat_hand_mean = 1;
    e3g_deform_pose dp;
    prepare(d, &p, &dp);
    for (int64_t i = 0; i < dp.n * 3; i++)
        assert_true(dp.offset[i] == 0.0);
    const double *Ai = e3g_deformer_canonical_inverse(d);
    for (int j = 0; j < 55; j++)
        for (int e = 0; e < 12; e++)
            assert_true(fabs(Ai[j * 12 + e] - (e % 5 == 0 ? 1.0 : 0.0)) < 1e-15);
    t_rng rng = {3};
    double worst = 0;
    for (int64_t g = 0; g < e3g_deformer_count(d); g++) {
        double xc[3], r[3], xd[3], R[9], R0[9], Q[9], E[9];
        canonical_centre(&rng, g, xc);
        random_axis_angle(&rng, t_urange(&rng, 0, 1.5), r);
        e3g_deform_one(d, &dp, g, xc, r, xd, R);
        e3g_deform_rodrigues(r, Q, NULL);
        frame_columns(g, R0);
        mul3(R0, Q, E);
        worst = fmax(worst, fmax(maxdiff(xd, xc, 3), maxdiff(R, E, 9)));
    }
    printf("# zero pose: max |x_d - x_c|, |R - R0 Q| = %.3g\n", worst);
    assert_true(worst < 1e-6);
    e3g_deform_pose_release(&dp);
    e3g_deformer_free(d);
}

/* Only a global rotation and transl: every A_j = [Rg | J0 - Rg J0 + t] (the root joint J0 of the
 * rest shape, computed here from J_regressor and v_template), so x_d = Rg (x_c - J0) + J0 + t
 * and R = Rg R0 Q (up to W = 1). */
static void test_global_rigid(void **state)
{
    (void)state;
    e3g_deformer *d = new_deformer(NULL);
    e3g_pose_params p;
    e3g_pose_params_zero(&p);
    p.flat_hand_mean = 1;
    const double rg[3] = {0.4, -1.1, 0.7}, t[3] = {0.3, -0.2, 1.5};
    memcpy(p.global_orient, rg, sizeof rg);
    memcpy(p.transl, t, sizeof t);
    e3g_deform_pose dp;
    prepare(d, &p, &dp);
    double J0[3] = {0, 0, 0}, Rg[9];
    for (int v = 0; v < g_body->nv; v++)
        for (int c = 0; c < 3; c++)
            J0[c] += g_body->J_regressor[v] * g_body->v_template[v * 3 + c];
    e3g_rodrigues(rg, Rg);
    t_rng rng = {4};
    double worst = 0;
    for (int64_t g = 0; g < e3g_deformer_count(d); g++) {
        double xc[3], r[3], xd[3], R[9], R0[9], Q[9], E[9], F[9], ex[3];
        canonical_centre(&rng, g, xc);
        random_axis_angle(&rng, 0.8, r);
        e3g_deform_one(d, &dp, g, xc, r, xd, R);
        for (int i = 0; i < 3; i++) {
            ex[i] = J0[i] + t[i];
            for (int k = 0; k < 3; k++)
                ex[i] += Rg[i * 3 + k] * (xc[k] - J0[k]);
        }
        e3g_deform_rodrigues(r, Q, NULL);
        frame_columns(g, R0);
        mul3(R0, Q, E);
        mul3(Rg, E, F);
        worst = fmax(worst, fmax(maxdiff(xd, ex, 3), maxdiff(R, F, 9)));
    }
    printf("# global rotation + transl: max error %.3g\n", worst);
    assert_true(worst < 1e-6);
    e3g_deform_pose_release(&dp);
    e3g_deformer_free(d);
}

/* All the weight on one joint J (a one-hot volume and one-hot triangle weights): the motion is
 * the rigid A_J A0_J^-1 with A, A0 from e3g_body_lbs: x_d = A_J (A0_J^-1 x_c + c_g),
 * M = A_J3 A0_J3^-1 (a rotation, to the ~1e-8 that smplx's Rodrigues with its 1e-8 on the angle is
 * orthonormal), R = M R0 Q. Posing to the canonical pose itself gives x_d = x_c and M = I. */
static void test_one_joint_rigid(void **state)
{
    (void)state;
    e3g_skin_volume *hot = e3g_skin_volume_alloc(2, 2, 2);
    memcpy(hot->bbox_min, g_vol->bbox_min, sizeof hot->bbox_min);
    memcpy(hot->bbox_max, g_vol->bbox_max, sizeof hot->bbox_max);
    double *saved = g_dense->anchor_weights;
    double *onehot = calloc((size_t)g_dense->nf * 55, sizeof(double));
    g_dense->anchor_weights = onehot;
    t_rng rng = {5};
    e3g_pose_params p;
    random_pose(&rng, &p);
    double A[55 * 12], A0[55 * 12];
    joints_A(&p, A);
    joints_A(&g_canon, A0);
    const int joints[] = {0, 5, 18, 22, 30, 47};
    for (size_t q = 0; q < E3G_ARRAY_LEN(joints); q++) {
        int J = joints[q];
        memset(hot->weights, 0, 8 * 55 * sizeof(float));
        for (int v = 0; v < 8; v++)
            hot->weights[v * 55 + J] = 1;
        memset(onehot, 0, (size_t)g_dense->nf * 55 * sizeof(double));
        for (int g = 0; g < g_dense->nf; g++)
            onehot[g * 55 + J] = 1;
        e3g_err err = {{0}};
        e3g_deformer *d = e3g_deformer_new(g_body, g_dense, hot, &g_canon, &err);
        assert_non_null(d);
        e3g_deform_pose dp, self;
        prepare(d, &p, &dp);
        prepare(d, &g_canon, &self);
        /* A0_J^-1: the deformer's, once checked to invert A0_J (the rigid [R^T | -R^T t] is
         * off by ~1e-8 for smplx's Rodrigues), then M = A_J3 A0_J3^-1. */
        double A0i[12], M[9], L[9], Li[9], A0r[12];
        memcpy(A0i, e3g_deformer_canonical_inverse(d) + J * 12, sizeof A0i);
        double x0[3] = {0.3, -0.4, 0.5}, y0[3], z0[3];
        apply(A0 + J * 12, x0, y0);
        apply(A0i, y0, z0);
        assert_true(maxdiff(x0, z0, 3) < 1e-14);
        rigid_inverse(A0 + J * 12, A0r);
        assert_true(maxdiff(A0i, A0r, 12) < 1e-7);
        for (int i = 0; i < 3; i++)
            for (int k = 0; k < 3; k++) {
                L[i * 3 + k] = A[J * 12 + i * 4 + k];
                Li[i * 3 + k] = A0i[i * 4 + k];
            }
        mul3(L, Li, M);
        double worst = 0, worst_self = 0;
        for (int64_t g = 0; g < g_dense->nf; g++) {
            double xc[3], r[3], xd[3], R[9], R0[9], Q[9], E[9], F[9], xs[3], ex[3];
            canonical_centre(&rng, g, xc);
            random_axis_angle(&rng, 1.2, r);
            e3g_deform_one(d, &dp, g, xc, r, xd, R);
            apply(A0i, xc, xs);
            for (int c = 0; c < 3; c++)
                xs[c] += dp.offset[g * 3 + c];
            apply(A + J * 12, xs, ex);
            e3g_deform_rodrigues(r, Q, NULL);
            frame_columns(g, R0);
            mul3(R0, Q, E);
            mul3(M, E, F);
            worst = fmax(worst, fmax(maxdiff(xd, ex, 3), maxdiff(R, F, 9)));
            /* The canonical pose itself: c_g = 0 (betas 0, P = P0) and the identity motion. */
            for (int c = 0; c < 3; c++)
                assert_true(self.offset[g * 3 + c] == 0.0);
            e3g_deform_one(d, &self, g, xc, r, xd, R);
            worst_self = fmax(worst_self, fmax(maxdiff(xd, xc, 3), maxdiff(R, E, 9)));
        }
        /* M is a rotation. */
        double MtM[9], Mt[9];
        for (int i = 0; i < 9; i++)
            Mt[i] = M[(i % 3) * 3 + i / 3];
        mul3(Mt, M, MtM);
        for (int i = 0; i < 9; i++)
            assert_true(fabs(MtM[i] - (i % 4 == 0)) < 1e-7);
        printf("# all weight on joint %d: max error %.3g, posed to the canonical pose %.3g\n", J,
               worst, worst_self);
        if (worst > 1e-12 || worst_self > 1e-12)
            fail_msg("joint %d: max error %.3g, canonical pose %.3g", J, worst, worst_self);
        e3g_deform_pose_release(&dp);
        e3g_deform_pose_release(&self);
        e3g_deformer_free(d);
    }
    g_dense->anchor_weights = saved;
    free(onehot);
    e3g_skin_volume_free(hot);
}

/* Posing to the canonical pose with the baked (blended) volume: for Gaussians with no weight on
 * the posed hand joints every A0_j = [I | transl], so x_d = x_c and M = I (up to W = 1). With
 * blended weights over differently posed joints (sum w A)(sum w A^-1) is not the identity: that
 * is the reference's formulation, not checked here. */
static void test_canonical_self(void **state)
{
    (void)state;
    e3g_deformer *d = new_deformer(&g_canon);
    e3g_deform_pose dp;
    prepare(d, &g_canon, &dp);
    double A0[55 * 12];
    joints_A(&g_canon, A0);
    int moved[55];
    for (int j = 0; j < 55; j++) {
        moved[j] = 0;
        for (int e = 0; e < 12; e++)
            moved[j] |= fabs(A0[j * 12 + e] - (e % 5 == 0 ? 1.0 : e == 7 ? 0.35 : 0.0)) > 1e-15;
    }
    assert_false(moved[0]);
    assert_true(moved[30]); /* a finger joint: the canonical hands are posed */
    t_rng rng = {6};
    double worst = 0;
    int count = 0;
    for (int64_t g = 0; g < g_dense->nf; g++) {
        double xc[3], w[55];
        canonical_centre(&rng, g, xc);
        if (g_dense->anchor_part[g] == E3G_PART_BODY)
            e3g_skin_volume_sample(g_vol, xc, w);
        else
            memcpy(w, g_dense->anchor_weights + g * 55, sizeof w);
        int skip = 0;
        for (int j = 0; j < 55; j++)
            skip |= moved[j] && w[j] != 0;
        if (skip)
            continue;
        double r[3] = {0.1, 0.2, -0.3}, xd[3], R[9], R0[9], Q[9], E[9];
        e3g_deform_one(d, &dp, g, xc, r, xd, R);
        e3g_deform_rodrigues(r, Q, NULL);
        frame_columns(g, R0);
        mul3(R0, Q, E);
        worst = fmax(worst, fmax(maxdiff(xd, xc, 3), maxdiff(R, E, 9)));
        count++;
    }
    printf("# canonical pose itself: %d Gaussians off the hands, max error %.3g\n", count, worst);
    assert_true(count > g_dense->nf / 2);
    assert_true(worst < 1e-6);
    e3g_deform_pose_release(&dp);
    e3g_deformer_free(d);
}

/* pose_feature of p for joints 1..54, from the body's full pose and smplx's Rodrigues. */
static void pose_feature(const e3g_pose_params *p, double pf[486])
{
    double full[165], R[9];
    e3g_err err = {{0}};
    assert_int_equal(e3g_body_full_pose(g_body, p, full, &err), 0);
    for (int j = 1; j < 55; j++) {
        e3g_rodrigues(full + 3 * j, R);
        for (int k = 0; k < 9; k++)
            pf[(j - 1) * 9 + k] = R[k] - (k % 4 == 0);
    }
}

/* c_g = S_g + P_g - P0_g by a direct sum over the anchor blendshapes. */
static void test_offsets(void **state)
{
    (void)state;
    e3g_deformer *d = new_deformer(&g_canon);
    t_rng rng = {7};
    e3g_pose_params p;
    random_pose(&rng, &p);
    p.n_betas = 7; /* fewer than the template keeps: the rest count as zero */
    p.betas[8] = 99;
    e3g_deform_pose dp;
    prepare(d, &p, &dp);
    double pf[486], pf0[486];
    pose_feature(&p, pf);
    pose_feature(&g_canon, pf0);
    int nb = g_dense->num_betas, K = nb + g_dense->num_expression;
    assert_int_equal(nb, 10);
    double worst = 0;
    for (int64_t g = 0; g < g_dense->nf; g++)
        for (int c = 0; c < 3; c++) {
            const float *sd = g_dense->anchor_shapedirs + (g * 3 + c) * K;
            const float *pd = g_dense->anchor_posedirs + (g * 3 + c) * 486;
            double e = 0;
            for (int k = 0; k < 7; k++)
                e += sd[k] * p.betas[k];
            for (int k = 0; k < g_dense->num_expression; k++)
                e += sd[nb + k] * p.expression[k];
            for (int k = 0; k < 486; k++)
                e += pd[k] * (pf[k] - pf0[k]);
            worst = fmax(worst, fabs(e - dp.offset[g * 3 + c]));
        }
    assert_true(worst < 1e-12);
    /* The target's joints follow its betas: A equals e3g_body_lbs's with transl. */
    double A[55 * 12];
    joints_A(&p, A);
    assert_memory_equal(A, dp.A, sizeof A);
    e3g_deform_pose_release(&dp);
    e3g_deformer_free(d);
}

/* ---------------------------------------------------------------- gradients */

/* Moves x off the volume's voxel planes (a central difference across one would see the kink of
 * the trilinear weights). */
static void off_voxel_planes(const e3g_skin_volume *v, double x[3])
{
    const int n[3] = {v->w, v->h, v->d};
    for (int a = 0; a < 3; a++) {
        double cell = (v->bbox_max[a] - v->bbox_min[a]) / (n[a] - 1);
        double f = (x[a] - v->bbox_min[a]) / cell, fr = f - floor(f);
        if (fr < 1e-4 || fr > 1 - 1e-4)
            x[a] += 1e-3 * cell;
    }
}

static double loss(const e3g_deformer *d, const e3g_deform_pose *dp, int64_t g, const double xc[3],
                   const double r[3], const double gxd[3], const double gR[9])
{
    double xd[3], R[9], L = 0;
    e3g_deform_one(d, dp, g, xc, r, xd, R);
    for (int c = 0; c < 3; c++)
        L += gxd[c] * xd[c];
    for (int e = 0; e < 9; e++)
        L += gR[e] * R[e];
    return L;
}

static void test_gradients(void **state)
{
    (void)state;
    e3g_deformer *d = new_deformer(&g_canon);
    t_rng rng = {8};
    e3g_pose_params p;
    random_pose(&rng, &p);
    e3g_deform_pose dp;
    prepare(d, &p, &dp);
    const double h = 1e-6;
    double worst[2] = {0, 0}, wterm = 0;
    int count[2] = {0, 0};
    for (int64_t g = 0; g < g_dense->nf; g += 5) {
        int body = g_dense->anchor_part[g] == E3G_PART_BODY;
        double xc[3], r[3], gxd[3], gR[9], gxc[3], gr[3];
        canonical_centre(&rng, g, xc);
        if (body)
            off_voxel_planes(g_vol, xc);
        /* r: zero, tiny, at the series threshold, moderate, near pi/2 per component. */
        const double mags[] = {0, 1e-4, 0.05 * (1 - 1e-9), 0.05 * (1 + 1e-9), 0.7, 1.5, 2.6};
        random_axis_angle(&rng, mags[(g / 5) % E3G_ARRAY_LEN(mags)], r);
        for (int c = 0; c < 3; c++)
            gxd[c] = t_urange(&rng, -1, 1);
        for (int e = 0; e < 9; e++)
            gR[e] = t_urange(&rng, -1, 1);
        e3g_deform_one_backward(d, &dp, g, xc, r, gxd, gR, gxc, gr);
        for (int m = 0; m < 6; m++) {
            double *x = m < 3 ? xc : r, keep = x[m % 3];
            x[m % 3] = keep + h;
            double lp = loss(d, &dp, g, xc, r, gxd, gR);
            x[m % 3] = keep - h;
            double lm = loss(d, &dp, g, xc, r, gxd, gR);
            x[m % 3] = keep;
            double fd = (lp - lm) / (2 * h), an = m < 3 ? gxc[m] : gr[m - 3];
            double e = fabs(fd - an) / (1 + fabs(an));
            worst[body] = fmax(worst[body], e);
            if (e > 1e-6)
                fail_msg("Gaussian %lld (%s) d/d%s[%d]: analytic %.12g, finite difference %.12g",
                         (long long)g, body ? "body" : "face/hands", m < 3 ? "xc" : "r", m % 3,
                         an, fd);
        }
        count[body]++;
        if (body) {
            /* The size of the weight term: the gradient with the weights held fixed. */
            double Tinv[12] = {0}, w[55], gxs[3];
            e3g_skin_volume_sample(g_vol, xc, w);
            const double *Ai = e3g_deformer_canonical_inverse(d);
            double T[12] = {0};
            for (int j = 0; j < 55; j++)
                for (int e = 0; e < 12; e++) {
                    Tinv[e] += w[j] * Ai[j * 12 + e];
                    T[e] += w[j] * dp.A[j * 12 + e];
                }
            for (int k = 0; k < 3; k++)
                gxs[k] = T[k] * gxd[0] + T[4 + k] * gxd[1] + T[8 + k] * gxd[2];
            for (int k = 0; k < 3; k++) {
                double direct = Tinv[k] * gxs[0] + Tinv[4 + k] * gxs[1] + Tinv[8 + k] * gxs[2];
                wterm = fmax(wterm, fabs(gxc[k] - direct));
            }
        }
    }
    printf("# gradients vs central differences: body %d (max rel %.2g, weight term up to %.3g), "
           "face/hands %d (max rel %.2g)\n", count[1], worst[1], wterm, count[0], worst[0]);
    assert_true(count[0] > 10 && count[1] > 10);
    assert_true(wterm > 1e-2); /* the test exercises the weight gradient */
    e3g_deform_pose_release(&dp);
    e3g_deformer_free(d);
}

/* ---------------------------------------------------------------- float API, threads, errors */

static void test_float_api_threads(void **state)
{
    (void)state;
    e3g_deformer *d = new_deformer(&g_canon);
    t_rng rng = {9};
    e3g_pose_params p;
    random_pose(&rng, &p);
    e3g_deform_pose dp;
    prepare(d, &p, &dp);
    int64_t n = e3g_deformer_count(d);
    assert_int_equal(n, g_dense->nf);
    float *xc = malloc(sizeof(float) * 3 * n), *r = malloc(sizeof(float) * 3 * n);
    float *gxd = malloc(sizeof(float) * 3 * n), *gR = malloc(sizeof(float) * 9 * n);
    float *out[2][4];
    for (int t = 0; t < 2; t++) {
        out[t][0] = malloc(sizeof(float) * 3 * n);
        out[t][1] = malloc(sizeof(float) * 9 * n);
        out[t][2] = malloc(sizeof(float) * 3 * n);
        out[t][3] = malloc(sizeof(float) * 3 * n);
    }
    for (int64_t i = 0; i < 3 * n; i++) {
        xc[i] = (float)(g_dense->anchor_position[i] + t_urange(&rng, -0.01, 0.01));
        r[i] = (float)t_urange(&rng, -1.5, 1.5);
        gxd[i] = (float)t_urange(&rng, -1, 1);
    }
    for (int64_t i = 0; i < 9 * n; i++)
        gR[i] = (float)t_urange(&rng, -1, 1);
    e3g_err err = {{0}};
    for (int t = 0; t < 2; t++) {
        e3g_threads_set(t + 1);
        assert_int_equal(e3g_deform_forward(d, &dp, xc, r, out[t][0], out[t][1], &err), 0);
        assert_int_equal(e3g_deform_backward(d, &dp, xc, r, gxd, gR, out[t][2], out[t][3], &err),
                         0);
    }
    e3g_threads_set(0);
    assert_memory_equal(out[0][0], out[1][0], sizeof(float) * 3 * n);
    assert_memory_equal(out[0][1], out[1][1], sizeof(float) * 9 * n);
    assert_memory_equal(out[0][2], out[1][2], sizeof(float) * 3 * n);
    assert_memory_equal(out[0][3], out[1][3], sizeof(float) * 3 * n);
    /* The float outputs are the double kernels rounded. */
    for (int64_t g = 0; g < n; g += 3) {
        double x[3], rr[3], xd[3], R[9], a[3], b[9], gx[3], gr[3];
        for (int c = 0; c < 3; c++) {
            x[c] = xc[g * 3 + c];
            rr[c] = r[g * 3 + c];
            a[c] = gxd[g * 3 + c];
        }
        for (int e = 0; e < 9; e++)
            b[e] = gR[g * 9 + e];
        e3g_deform_one(d, &dp, g, x, rr, xd, R);
        e3g_deform_one_backward(d, &dp, g, x, rr, a, b, gx, gr);
        for (int c = 0; c < 3; c++) {
            assert_true(out[0][0][g * 3 + c] == (float)xd[c]);
            assert_true(out[0][2][g * 3 + c] == (float)gx[c]);
            assert_true(out[0][3][g * 3 + c] == (float)gr[c]);
        }
        for (int e = 0; e < 9; e++)
            assert_true(out[0][1][g * 9 + e] == (float)R[e]);
    }
    /* NULL upstream gradients are zeros. */
    assert_int_equal(e3g_deform_backward(d, &dp, xc, r, NULL, NULL, out[0][2], out[0][3], &err), 0);
    for (int64_t i = 0; i < 3 * n; i++)
        assert_true(out[0][2][i] == 0 && out[0][3][i] == 0);

    /* Errors: non-finite inputs name the Gaussian and the field, nothing is written. */
    memset(out[1][0], 0, sizeof(float) * 3 * n);
    float keep = xc[7 * 3 + 1];
    xc[7 * 3 + 1] = NAN;
    assert_int_equal(e3g_deform_forward(d, &dp, xc, r, out[1][0], out[1][1], &err), -1);
    assert_non_null(strstr(err.msg, "Gaussian 7"));
    assert_non_null(strstr(err.msg, "xc[1]"));
    for (int64_t i = 0; i < 3 * n; i++)
        assert_true(out[1][0][i] == 0);
    xc[7 * 3 + 1] = keep;
    r[3 * 3 + 2] = INFINITY;
    assert_int_equal(e3g_deform_backward(d, &dp, xc, r, gxd, gR, out[1][2], out[1][3], &err), -1);
    assert_non_null(strstr(err.msg, "Gaussian 3"));
    assert_non_null(strstr(err.msg, "r[2]"));

    for (int t = 0; t < 2; t++)
        for (int k = 0; k < 4; k++)
            free(out[t][k]);
    free(xc);
    free(r);
    free(gxd);
    free(gR);
    e3g_deform_pose_release(&dp);
    e3g_deformer_free(d);
}

static void test_errors(void **state)
{
    (void)state;
    e3g_err err = {{0}};
    e3g_deformer *d = new_deformer(&g_canon);
    e3g_pose_params p;
    e3g_pose_params_zero(&p);
    p.body_pose[4] = NAN;
    e3g_deform_pose dp;
    assert_int_equal(e3g_deform_pose_prepare(d, &p, &dp, &err), -1);
    assert_non_null(strstr(err.msg, "body_pose[4]"));
    assert_null(dp.offset);
    e3g_pose_params_zero(&p);
    p.n_betas = 11; /* the synthetic body has 10 shape components */
    assert_int_equal(e3g_deform_pose_prepare(d, &p, &dp, &err), -1);
    assert_non_null(strstr(err.msg, "betas"));
    /* A pose of another size. */
    e3g_pose_params_zero(&p);
    prepare(d, &p, &dp);
    dp.n--;
    float x[3] = {0}, out[9];
    assert_int_equal(e3g_deform_forward(d, &dp, x, x, out, out, &err), -1);
    assert_non_null(strstr(err.msg, "Gaussians"));
    e3g_deform_pose_release(&dp);
    e3g_deformer_free(d);

    e3g_pose_params c = g_canon;
    c.transl[2] = INFINITY;
    assert_null(e3g_deformer_new(g_body, g_dense, g_vol, &c, &err));
    assert_non_null(strstr(err.msg, "transl[2]"));
    g_dense->num_betas++;
    assert_null(e3g_deformer_new(g_body, g_dense, g_vol, NULL, &err));
    assert_non_null(strstr(err.msg, "K split"));
    g_dense->num_betas--;
}

/* ---------------------------------------------------------------- Rodrigues, covariance */

static void test_rodrigues(void **state)
{
    (void)state;
    t_rng rng = {10};
    for (int i = 0; i < 200; i++) {
        double r[3], Q[9], dQ[27], S[9];
        random_axis_angle(&rng, i < 100 ? t_urange(&rng, 0.1, 3) : t_urange(&rng, 0, 0.1), r);
        e3g_deform_rodrigues(r, Q, dQ);
        if (i < 100) { /* smplx's form (angle of r + 1e-8) agrees away from 0 */
            e3g_rodrigues(r, S);
            assert_true(maxdiff(Q, S, 9) < 1e-7);
        }
        double QtQ[9], Qt[9];
        for (int e = 0; e < 9; e++)
            Qt[e] = Q[(e % 3) * 3 + e / 3];
        mul3(Qt, Q, QtQ);
        for (int e = 0; e < 9; e++)
            assert_true(fabs(QtQ[e] - (e % 4 == 0)) < 1e-14);
        for (int m = 0; m < 3; m++) {
            double rp[3] = {r[0], r[1], r[2]}, rm[3] = {r[0], r[1], r[2]}, Qp[9], Qm[9];
            rp[m] += 1e-6;
            rm[m] -= 1e-6;
            e3g_deform_rodrigues(rp, Qp, NULL);
            e3g_deform_rodrigues(rm, Qm, NULL);
            for (int e = 0; e < 9; e++)
                assert_true(fabs((Qp[e] - Qm[e]) / 2e-6 - dQ[e * 3 + m]) < 1e-8);
        }
    }
    /* Continuity across the series threshold, and r = 0. */
    double a[3] = {0.05 * (1 - 1e-12), 0, 0}, b[3] = {0.05 * (1 + 1e-12), 0, 0};
    double Qa[9], Qb[9], da[27], db[27], z[3] = {0, 0, 0};
    e3g_deform_rodrigues(a, Qa, da);
    e3g_deform_rodrigues(b, Qb, db);
    assert_true(maxdiff(Qa, Qb, 9) < 1e-13 && maxdiff(da, db, 27) < 1e-13);
    e3g_deform_rodrigues(z, Qa, da);
    for (int e = 0; e < 9; e++)
        assert_true(Qa[e] == (e % 4 == 0));
    assert_true(da[7 * 3 + 0] == 1 && da[5 * 3 + 0] == -1); /* dQ/dr_x = [e_x]x */
}

/* Sigma of one Gaussian in double from double inputs (the test's own formula). */
static void sigma(const double R[9], const double s[3], double S[6])
{
    static const int ii[6] = {0, 0, 0, 1, 1, 2}, jj[6] = {0, 1, 2, 1, 2, 2};
    for (int e = 0; e < 6; e++) {
        S[e] = 0;
        for (int k = 0; k < 3; k++)
            S[e] += R[ii[e] * 3 + k] * s[k] * s[k] * R[jj[e] * 3 + k];
    }
}

static void test_cov(void **state)
{
    (void)state;
    t_rng rng = {12};
    enum { N = 300 };
    float R[N * 9], s[N * 3], cov[N * 6], dcov[N * 6], dR[N * 9], ds[N * 3], dR2[N * 9];
    for (int g = 0; g < N; g++) {
        double r[3], Q[9];
        random_axis_angle(&rng, t_urange(&rng, 0, 3), r);
        e3g_deform_rodrigues(r, Q, NULL);
        for (int e = 0; e < 9; e++) /* not exactly a rotation, as M R0 Q is not */
            R[g * 9 + e] = (float)(Q[e] * t_urange(&rng, 0.8, 1.2));
        for (int k = 0; k < 3; k++)
            s[g * 3 + k] = (float)t_urange(&rng, 0.001, 0.1);
        for (int e = 0; e < 6; e++)
            dcov[g * 6 + e] = (float)t_urange(&rng, -1, 1);
    }
    e3g_deform_cov(N, R, s, cov);
    e3g_deform_cov_backward(N, R, s, dcov, dR, ds);
    e3g_deform_cov_backward(N, R, s, dcov, dR2, NULL);
    assert_memory_equal(dR, dR2, sizeof dR);
    e3g_deform_cov_backward(N, R, s, dcov, NULL, NULL);
    for (int g = 0; g < N; g++) {
        double Rd[9], sd[3], S[6];
        for (int e = 0; e < 9; e++)
            Rd[e] = R[g * 9 + e];
        for (int k = 0; k < 3; k++)
            sd[k] = s[g * 3 + k];
        sigma(Rd, sd, S);
        for (int e = 0; e < 6; e++)
            assert_true(cov[g * 6 + e] == (float)S[e]);
        /* L = sum_e dcov_e Sigma_e over the stored entries. */
        for (int m = 0; m < 12; m++) {
            double *x = m < 9 ? Rd + m : sd + (m - 9), keep = *x, h = 1e-7, L[2];
            for (int side = 0; side < 2; side++) {
                *x = keep + (side ? -h : h);
                sigma(Rd, sd, S);
                L[side] = 0;
                for (int e = 0; e < 6; e++)
                    L[side] += dcov[g * 6 + e] * S[e];
            }
            *x = keep;
            double fd = (L[0] - L[1]) / (2 * h), an = m < 9 ? dR[g * 9 + m] : ds[g * 3 + m - 9];
            if (fabs(fd - an) > 1e-5 * (1e-3 + fabs(fd)))
                fail_msg("Gaussian %d entry %d: analytic %.9g, finite difference %.9g", g, m, an,
                         fd);
        }
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_zero_pose),
        cmocka_unit_test(test_global_rigid),
        cmocka_unit_test(test_one_joint_rigid),
        cmocka_unit_test(test_canonical_self),
        cmocka_unit_test(test_offsets),
        cmocka_unit_test(test_gradients),
        cmocka_unit_test(test_float_api_threads),
        cmocka_unit_test(test_errors),
        cmocka_unit_test(test_rodrigues),
        cmocka_unit_test(test_cov),
    };
    return cmocka_run_group_tests(tests, group_setup, group_teardown);
}

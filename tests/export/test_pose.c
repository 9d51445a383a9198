/* test_pose.c — unit tests of export/pose.c on the synthetic body's level-0 template: a posed
 * export equals train's posing (train/avatar_model.c e3g_am_pose) for the same avatar and pose,
 * positions and covariances bit for bit, and the written rotation and scales give that
 * covariance back; the zero pose against an analytic answer (centres unchanged, Sigma =
 * R0 Rod(r) diag(s^2) (R0 Rod(r))^T with s from brute-force nearest neighbours); a rigid root
 * motion rotates the covariances; the symmetric eigendecomposition on hard cases; the PLY round
 * trip of a posed export; and the shipped poses of configs/poses/ doing what their names say. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "avatar_model.h"
#include "gaussians_ply.h"
#include "pose.h"
#include "testsynth.h"
#include "testutil.h"
#include "threads.h"
#include "volume_bake.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static e3g_body *g_body;
static e3g_dense *g_dense;
static e3g_skin_volume *g_vol;
static e3g_deformer *g_def;
static e3g_avatar *g_av;

/* A random avatar on the template: anchors plus offsets, the file's ranges. */
static e3g_avatar *random_avatar(uint64_t seed)
{
    e3g_avatar *a = e3g_avatar_alloc(2, 1, 1, g_dense->nf);
    t_rng r;
    t_rng_seed(&r, seed);
    for (int64_t i = 0; i < a->n; i++) {
        a->opacity[i] = (float)t_urand(&r);
        for (int k = 0; k < 3; k++) {
            a->position[3 * i + k] =
                (float)(g_dense->anchor_position[3 * i + k] + t_urange(&r, -0.01, 0.01));
            a->rgb[3 * i + k] = (float)t_urand(&r);
            a->scale_factor[3 * i + k] = (float)t_urange(&r, -0.9, 0.9);
            a->rotation[3 * i + k] = (float)t_urange(&r, -1.5, 1.5);
        }
    }
    return a;
}

static int group_setup(void **state)
{
    if (t_scratch_setup(state) != 0 || t_synth_dense(&g_body, &g_dense) != 0)
        return -1;
    e3g_volume_opts o;
    e3g_volume_opts_default(&o);
    e3g_err err = {{0}};
    if (e3g_volume_bake(NULL, g_dense->vertices, g_dense->weights, g_dense->nv, &o, &g_vol,
                        &err) != 0 ||
        !(g_def = e3g_deformer_new(g_body, g_dense, g_vol, NULL, &err))) {
        fprintf(stderr, "setup: %s\n", err.msg);
        return -1;
    }
    g_av = random_avatar(7);
    return 0;
}

static int group_teardown(void **state)
{
    e3g_avatar_free(g_av);
    e3g_deformer_free(g_def);
    e3g_skin_volume_free(g_vol);
    e3g_dense_free(g_dense);
    e3g_body_free(g_body);
    return t_scratch_teardown(state);
}

static void test_pose_params(e3g_pose_params *p)
{
    e3g_pose_params_zero(p);
    p->global_orient[1] = 0.4;
    p->body_pose[3 * 0 + 0] = -0.5;  /* left hip */
    p->body_pose[3 * 3 + 0] = 0.7;   /* left knee */
    p->body_pose[3 * 15 + 2] = -1.0; /* left shoulder: arm down */
    p->body_pose[3 * 17 + 1] = -0.8; /* left elbow */
    p->body_pose[3 * 18 + 1] = 0.6;  /* right elbow */
    p->body_pose[3 * 14 + 0] = 0.3;  /* head */
    p->jaw_pose[0] = 0.3;
    p->betas[0] = 0.8, p->betas[1] = -0.5, p->n_betas = 10;
    p->transl[0] = 0.1, p->transl[2] = -0.3;
}

/* Sigma of (q, s) in double, (xx, xy, xz, yy, yz, zz). */
static void cov_of(const float q[4], const float s[3], double c[6])
{
    float Rf[9];
    e3g_quat_to_matrix(q, Rf);
    static const int ii[6] = {0, 0, 0, 1, 1, 2}, jj[6] = {0, 1, 2, 1, 2, 2};
    for (int e = 0; e < 6; e++) {
        c[e] = 0;
        for (int k = 0; k < 3; k++)
            c[e] += (double)Rf[3 * ii[e] + k] * Rf[3 * jj[e] + k] * s[k] * (double)s[k];
    }
}

/* max over the entries |a - b| / max |b| of one covariance. */
static double cov_rel_err(const double a[6], const float *b)
{
    double m = 0, e = 0;
    for (int k = 0; k < 6; k++) {
        m = fmax(m, fabs((double)b[k]));
        e = fmax(e, fabs(a[k] - b[k]));
    }
    return m > 0 ? e / m : e;
}

/* The written rotation and scales of every Gaussian give its cov3 back; unit w >= 0 quaternions,
 * descending non-negative scales. Returns the largest relative error. */
static double check_scale_rot(const e3g_gaussians *g)
{
    double worst = 0;
    for (int64_t i = 0; i < g->n; i++) {
        const float *q = g->rot + 4 * i, *s = g->scale + 3 * i;
        double nq = sqrt((double)q[0] * q[0] + (double)q[1] * q[1] + (double)q[2] * q[2] +
                         (double)q[3] * q[3]);
        assert_true(fabs(nq - 1) < 1e-6);
        assert_true(q[0] >= 0);
        assert_true(s[0] >= s[1] && s[1] >= s[2] && s[2] >= 0);
        double c[6];
        cov_of(q, s, c);
        worst = fmax(worst, cov_rel_err(c, g->cov3 + 6 * i));
    }
    return worst;
}

static void test_matches_train(void **state)
{
    (void)state;
    e3g_err err = {{0}};
    e3g_pose_params p;
    test_pose_params(&p);
    /* train's side: the avatar model on the same template, its attributes from the file. */
    e3g_am *m = e3g_am_new(g_body, g_dense, g_vol, 2, 1, 1, 1, &err);
    assert_non_null(m);
    e3g_am_attrs at;
    e3g_am_attrs_alloc(&at, g_av->n);
    memcpy(at.xc, g_av->position, (size_t)g_av->n * 3 * sizeof(float));
    memcpy(at.rho, g_av->scale_factor, (size_t)g_av->n * 3 * sizeof(float));
    memcpy(at.rot, g_av->rotation, (size_t)g_av->n * 3 * sizeof(float));
    memcpy(at.rgb, g_av->rgb, (size_t)g_av->n * 3 * sizeof(float));
    memcpy(at.opacity, g_av->opacity, (size_t)g_av->n * sizeof(float));
    e3g_deform_pose dp;
    assert_int_equal(e3g_deform_pose_prepare(m->def, &p, &dp, &err), 0);
    e3g_am_posed tp;
    e3g_am_posed_alloc(&tp, g_av->n);
    assert_int_equal(e3g_am_pose(m, &at, &dp, &tp, &err), 0);

    e3g_gaussians *g = NULL;
    assert_int_equal(e3g_pose_avatar(g_def, g_av, &p, &g, &err), 0);
    assert_int_equal(g->n, g_av->n);
    size_t n = (size_t)g->n;
    assert_memory_equal(g->pos, tp.g->pos, n * 3 * sizeof(float));
    assert_memory_equal(g->cov3, tp.g->cov3, n * 6 * sizeof(float));
    assert_memory_equal(g->opacity, tp.g->opacity, n * sizeof(float));
    assert_memory_equal(g->rgb, tp.g->rgb, n * 3 * sizeof(float));
    /* The pose moved things (not a vacuous equality). */
    double moved = 0;
    for (size_t i = 0; i < n * 3; i++)
        moved = fmax(moved, fabs(g->pos[i] - g_av->position[i]));
    assert_true(moved > 0.2);
    double worst = check_scale_rot(g);
    print_message("posed vs train: positions and covariances identical; (rot, scale) -> Sigma "
                  "max relative error %.2e over %zu Gaussians\n", worst, n);
    assert_true(worst < 2e-6);

    /* The same bits for 1 and 2 threads. */
    e3g_threads_set(1);
    e3g_gaussians *g1 = NULL;
    assert_int_equal(e3g_pose_avatar(g_def, g_av, &p, &g1, &err), 0);
    e3g_threads_set(2);
    assert_memory_equal(g1->scale, g->scale, n * 3 * sizeof(float));
    assert_memory_equal(g1->rot, g->rot, n * 4 * sizeof(float));
    assert_memory_equal(g1->pos, g->pos, n * 3 * sizeof(float));
    e3g_threads_set(0);

    e3g_gaussians_free(g1);
    e3g_gaussians_free(g);
    e3g_am_posed_release(&tp);
    e3g_deform_pose_release(&dp);
    e3g_am_attrs_release(&at);
    e3g_am_free(m);
}

/* sqrt(max(mean of the 3 smallest squared distances to the other centres, 1e-7)). */
static double brute_base(const float *pos, int64_t n, int64_t i)
{
    double b[3] = {INFINITY, INFINITY, INFINITY};
    for (int64_t j = 0; j < n; j++) {
        if (j == i)
            continue;
        double d2 = 0;
        for (int k = 0; k < 3; k++) {
            double d = (double)pos[3 * j + k] - pos[3 * i + k];
            d2 += d * d;
        }
        if (d2 < b[2]) {
            b[2] = d2;
            if (b[2] < b[1]) { double t = b[1]; b[1] = b[2]; b[2] = t; }
            if (b[1] < b[0]) { double t = b[0]; b[0] = b[1]; b[1] = t; }
        }
    }
    return sqrt(fmax((b[0] + b[1] + b[2]) / 3, 1e-7));
}

static void test_zero_pose_analytic(void **state)
{
    (void)state;
    e3g_err err = {{0}};
    e3g_pose_params p;
    e3g_pose_params_zero(&p);
    p.flat_hand_mean = 1; /* the canonical pose's hands: without it, hands_mean poses them */
    e3g_gaussians *g = NULL;
    assert_int_equal(e3g_pose_avatar(g_def, g_av, &p, &g, &err), 0);
    int64_t n = g->n;
    /* Up to float rounding (and the volume weights' sum, 1 within float rounding). */
    double dx = 0;
    for (int64_t i = 0; i < n * 3; i++)
        dx = fmax(dx, fabs(g->pos[i] - g_av->position[i]));
    print_message("zero pose: centres moved by at most %.2e m\n", dx);
    assert_true(dx < 1e-6);
    t_rng r;
    t_rng_seed(&r, 3);
    double worst = 0;
    for (int t = 0; t < 300; t++) {
        int64_t i = (int64_t)(t_urand(&r) * (double)n);
        double base = brute_base(g->pos, n, i);
        /* R = R0 Rod(r): R0's columns are the anchor frame's rows. */
        float q[4], Rr[9];
        e3g_quat_from_axis_angle(g_av->rotation + 3 * i, q);
        e3g_quat_to_matrix(q, Rr);
        const double *F = g_dense->anchor_frame + 9 * i;
        double R[9], s[3], c[6];
        for (int a = 0; a < 3; a++)
            for (int b = 0; b < 3; b++)
                R[3 * a + b] = F[0 * 3 + a] * Rr[0 * 3 + b] + F[1 * 3 + a] * Rr[1 * 3 + b] +
                               F[2 * 3 + a] * Rr[2 * 3 + b];
        for (int k = 0; k < 3; k++)
            s[k] = (g_av->scale_factor[3 * i + k] + 1.0) * base;
        static const int ii[6] = {0, 0, 0, 1, 1, 2}, jj[6] = {0, 1, 2, 1, 2, 2};
        for (int e = 0; e < 6; e++) {
            c[e] = 0;
            for (int k = 0; k < 3; k++)
                c[e] += R[3 * ii[e] + k] * R[3 * jj[e] + k] * s[k] * s[k];
        }
        worst = fmax(worst, cov_rel_err(c, g->cov3 + 6 * i));
        double cw[6];
        cov_of(g->rot + 4 * i, g->scale + 3 * i, cw);
        worst = fmax(worst, cov_rel_err(c, g->cov3 + 6 * i));
        worst = fmax(worst, cov_rel_err(cw, g->cov3 + 6 * i));
    }
    print_message("zero pose: analytic covariance max relative error %.2e\n", worst);
    assert_true(worst < 2e-5);
    e3g_gaussians_free(g);
}

static void rot_y(double a, double R[9])
{
    double c = cos(a), s = sin(a);
    double M[9] = {c, 0, s, 0, 1, 0, -s, 0, c};
    memcpy(R, M, sizeof M);
}

static void test_rigid_root(void **state)
{
    (void)state;
    e3g_err err = {{0}};
    e3g_pose_params p0, p1;
    e3g_pose_params_zero(&p0);
    e3g_pose_params_zero(&p1);
    double ang = 0.9, t[3] = {0.3, -0.2, 1.5};
    p1.global_orient[1] = ang;
    memcpy(p1.transl, t, sizeof t);
    e3g_gaussians *g0 = NULL, *g1 = NULL;
    assert_int_equal(e3g_pose_avatar(g_def, g_av, &p0, &g0, &err), 0);
    assert_int_equal(e3g_pose_avatar(g_def, g_av, &p1, &g1, &err), 0);
    double J[E3G_NJOINTS * 3], Rg[9];
    assert_int_equal(e3g_body_lbs(g_body, &p0, NULL, J, NULL, &err), 0);
    rot_y(ang, Rg);
    double worst_x = 0, worst_c = 0;
    for (int64_t i = 0; i < g0->n; i++) {
        const float *x = g0->pos + 3 * i;
        for (int a = 0; a < 3; a++) {
            double y = J[a] + t[a];
            for (int b = 0; b < 3; b++)
                y += Rg[3 * a + b] * (x[b] - J[b]);
            worst_x = fmax(worst_x, fabs(y - g1->pos[3 * i + a]));
        }
        /* Rg Sigma0 Rg^T */
        const float *c0 = g0->cov3 + 6 * i;
        double S[9] = {c0[0], c0[1], c0[2], c0[1], c0[3], c0[4], c0[2], c0[4], c0[5]}, RS[9],
               c[6];
        for (int a = 0; a < 3; a++)
            for (int b = 0; b < 3; b++)
                RS[3 * a + b] = Rg[3 * a] * S[b] + Rg[3 * a + 1] * S[3 + b] +
                                Rg[3 * a + 2] * S[6 + b];
        static const int ii[6] = {0, 0, 0, 1, 1, 2}, jj[6] = {0, 1, 2, 1, 2, 2};
        for (int e = 0; e < 6; e++)
            c[e] = RS[3 * ii[e]] * Rg[3 * jj[e]] + RS[3 * ii[e] + 1] * Rg[3 * jj[e] + 1] +
                   RS[3 * ii[e] + 2] * Rg[3 * jj[e] + 2];
        worst_c = fmax(worst_c, cov_rel_err(c, g1->cov3 + 6 * i));
        /* The scales are rotation invariant, up to the base scales' change: the posed
         * centres are float32 (~6e-8 m rounding at 1 m), and neighbour distances go down to
         * millimetres, so the base scales move by up to ~1e-4 relative. */
        for (int k = 0; k < 3; k++)
            if (!(fabs(g1->scale[3 * i + k] - g0->scale[3 * i + k]) <=
                  2e-4 * g0->scale[3 * i] + 1e-9))
                fail_msg("Gaussian %lld scale %d: %.9g vs %.9g", (long long)i, k,
                         g1->scale[3 * i + k], g0->scale[3 * i + k]);
    }
    print_message("rigid root: centre error %.2e m, covariance relative error %.2e\n", worst_x,
                  worst_c);
    assert_true(worst_x < 2e-5);
    assert_true(worst_c < 5e-4);
    e3g_gaussians_free(g0);
    e3g_gaussians_free(g1);
}

/* The skin weights of a skinned export blend the target's joint transforms into the posed
 * centres deform computes (no shape, no correctives: x_d = sum_j w_j A_j x_c). */
static void test_skin_weights(void **state)
{
    (void)state;
    e3g_err err = {{0}};
    e3g_pose_params p;
    test_pose_params(&p);
    p.n_betas = 0, p.jaw_pose[0] = 0;
    e3g_gaussians *g = NULL;
    assert_int_equal(e3g_pose_avatar(g_def, g_av, &p, &g, &err), 0);
    double A[E3G_NJOINTS * 12];
    assert_int_equal(e3g_body_lbs(g_body, &p, NULL, NULL, A, &err), 0);
    int64_t n = g_av->n;
    float *w = e3g_malloc((size_t)n * E3G_NJOINTS * sizeof *w);
    e3g_pose_skin_weights(g_dense, g_vol, g_av, w);
    double worst = 0, moved = 0;
    for (int64_t i = 0; i < n; i++) {
        double T[12] = {0}, sum = 0;
        for (int j = 0; j < E3G_NJOINTS; j++) {
            sum += w[i * E3G_NJOINTS + j];
            for (int k = 0; k < 12; k++)
                T[k] += w[i * E3G_NJOINTS + j] * A[j * 12 + k];
        }
        assert_true(fabs(sum - 1) < 1e-5);
        const float *x = g_av->position + 3 * i;
        for (int r = 0; r < 3; r++) {
            double y = T[4 * r + 3] + p.transl[r];
            for (int c = 0; c < 3; c++)
                y += T[4 * r + c] * x[c];
            worst = fmax(worst, fabs(y - g->pos[3 * i + r]));
            moved = fmax(moved, fabs(y - x[r]));
        }
    }
    print_message("skin weights: blended joint transforms give deform's centres within %.2e m "
                  "(moved up to %.2f m)\n", worst, moved);
    assert_true(worst < 1e-5 && moved > 0.2);
    free(w);
    e3g_gaussians_free(g);
}

/* V diag(l) V^T against c, V orthonormal with det +1, l descending. */
static double eigen_check(const double c[6])
{
    double l[3], V[9];
    e3g_sym3_eigen(c, l, V);
    assert_true(l[0] >= l[1] && l[1] >= l[2]);
    double scale = fmax(fabs(l[0]), fabs(l[2])) + 1e-300, e = 0;
    for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++) {
            double o = V[a] * V[b] + V[3 + a] * V[3 + b] + V[6 + a] * V[6 + b];
            assert_true(fabs(o - (a == b)) < 1e-12);
        }
    double det = V[0] * (V[4] * V[8] - V[5] * V[7]) - V[1] * (V[3] * V[8] - V[5] * V[6]) +
                 V[2] * (V[3] * V[7] - V[4] * V[6]);
    assert_true(fabs(det - 1) < 1e-12);
    static const int ii[6] = {0, 0, 0, 1, 1, 2}, jj[6] = {0, 1, 2, 1, 2, 2};
    for (int k = 0; k < 6; k++) {
        double r = 0;
        for (int m = 0; m < 3; m++)
            r += V[3 * ii[k] + m] * V[3 * jj[k] + m] * l[m];
        e = fmax(e, fabs(r - c[k]) / scale);
    }
    return e;
}

static void test_sym3_eigen(void **state)
{
    (void)state;
    /* Known spectra: a random rotation Q, Sigma = Q diag(d) Q^T. */
    const double spectra[][3] = {
        {3, 2, 1}, {1, 1, 1}, {2, 2, 1e-3}, {5, 1e-6, 1e-6}, {1e-8, 1e-9, 1e-12},
        {1, 1, 0}, {4, 0, 0}, {1, 1 - 1e-12, 1 - 2e-12},
    };
    t_rng r;
    t_rng_seed(&r, 11);
    double worst = 0, worst_l = 0;
    for (size_t s = 0; s < E3G_ARRAY_LEN(spectra); s++)
        for (int rep = 0; rep < 50; rep++) {
            /* Q from a random unit quaternion, in double (orthonormal to rounding). */
            double q[4], nq = 0, c[6];
            for (int k = 0; k < 4; k++)
                q[k] = t_urange(&r, -1, 1), nq += q[k] * q[k];
            nq = sqrt(nq);
            double w = q[0] / nq, x = q[1] / nq, y = q[2] / nq, z = q[3] / nq;
            double Q[9] = {1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                           2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                           2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)};
            static const int ii[6] = {0, 0, 0, 1, 1, 2}, jj[6] = {0, 1, 2, 1, 2, 2};
            for (int e = 0; e < 6; e++) {
                c[e] = 0;
                for (int m = 0; m < 3; m++)
                    c[e] += Q[3 * ii[e] + m] * Q[3 * jj[e] + m] * spectra[s][m];
            }
            worst = fmax(worst, eigen_check(c));
            double l[3], V[9];
            e3g_sym3_eigen(c, l, V);
            for (int m = 0; m < 3; m++)
                worst_l = fmax(worst_l, fabs(l[m] - spectra[s][m]) / spectra[s][0]);
        }
    /* Diagonal and zero matrices. */
    const double diag[6] = {1, 0, 0, 3, 0, 2}, zero[6] = {0};
    worst = fmax(worst, eigen_check(diag));
    double l[3], V[9];
    e3g_sym3_eigen(diag, l, V);
    assert_true(l[0] == 3 && l[1] == 2 && l[2] == 1);
    e3g_sym3_eigen(zero, l, V);
    assert_true(l[0] == 0 && l[1] == 0 && l[2] == 0);
    print_message("eigen: reconstruction error %.2e, eigenvalue error %.2e (relative)\n", worst,
                  worst_l);
    assert_true(worst < 1e-14);
    assert_true(worst_l < 1e-12);
}

static void test_ply_round_trip(void **state)
{
    (void)state;
    e3g_err err = {{0}};
    e3g_pose_params p;
    test_pose_params(&p);
    e3g_gaussians *g = NULL, *back = NULL;
    assert_int_equal(e3g_pose_avatar(g_def, g_av, &p, &g, &err), 0);
    const char *path = t_path(t_scratch(), "posed.ply");
    assert_int_equal(e3g_gaussians_save_ply(path, g, &err), 0);
    assert_int_equal(e3g_gaussians_load_ply(path, &back, &err), 0);
    assert_int_equal(back->n, g->n);
    assert_null(back->cov3);
    double worst = 0;
    for (int64_t i = 0; i < g->n; i++) {
        for (int k = 0; k < 3; k++) {
            assert_true(back->pos[3 * i + k] == g->pos[3 * i + k]);
            assert_true(fabs(back->rgb[3 * i + k] - g->rgb[3 * i + k]) < 1e-6);
            assert_true(fabs(back->scale[3 * i + k] - g->scale[3 * i + k]) <=
                        1e-6 * g->scale[3 * i + k] + 1e-30);
        }
        assert_true(fabs(back->opacity[i] - g->opacity[i]) < 1e-6);
        double c[6];
        cov_of(back->rot + 4 * i, back->scale + 3 * i, c);
        worst = fmax(worst, cov_rel_err(c, g->cov3 + 6 * i));
    }
    print_message("PLY round trip: covariance relative error %.2e\n", worst);
    assert_true(worst < 5e-6);
    e3g_gaussians_free(back);
    e3g_gaussians_free(g);
}

/* Joints and vertices of a shipped pose on the synthetic body. */
static void shipped(const char *name, double *J, double *V)
{
    char path[4096];
    snprintf(path, sizeof path, "%s/configs/poses/%s.json", getenv("E3G_SOURCE_ROOT"), name);
    e3g_pose_params p;
    e3g_err err = {{0}};
    if (e3g_pose_params_load_json(path, &p, &err) != 0)
        fail_msg("%s", err.msg);
    assert_int_equal(e3g_body_lbs(g_body, &p, V, J, NULL, &err), 0);
}

enum { HEAD = 15, LSH = 16, RSH = 17, LWR = 20, RWR = 21, LANK = 7, RANK = 8,
       RINDEX3 = 42, RPINKY3 = 48 };

static void test_shipped_poses(void **state)
{
    (void)state;
    size_t nv = (size_t)g_body->nv * 3;
    double J0[E3G_NJOINTS * 3], J[E3G_NJOINTS * 3], *V0 = e3g_malloc(nv * sizeof(double)),
           *V = e3g_malloc(nv * sizeof(double));
    shipped("tpose", J0, V0);
    /* T-pose: arms horizontal and sideways. */
    assert_true(fabs(J0[3 * LWR + 1] - J0[3 * LSH + 1]) < 0.02);
    assert_true(J0[3 * LWR] - J0[3 * LSH] > 0.4 && J0[3 * RSH] - J0[3 * RWR] > 0.4);
    /* A-pose: wrists well below the shoulders, still out to the sides. */
    shipped("apose", J, V);
    for (int s = 0; s < 2; s++) {
        int sh = s ? RSH : LSH, wr = s ? RWR : LWR;
        assert_true(J[3 * sh + 1] - J[3 * wr + 1] > 0.3);
        assert_true(fabs(J[3 * wr] - J[3 * sh]) > 0.3);
    }
    /* Walk: one foot in front, the other behind; the right arm forward, the left back. */
    shipped("walk", J, V);
    assert_true(J[3 * LANK + 2] > 0.15 && J[3 * RANK + 2] < -0.15);
    assert_true(J[3 * RWR + 2] > J[3 * LWR + 2] + 0.2);
    assert_true(J[3 * LSH + 1] - J[3 * LWR + 1] > 0.3);
    /* Wave: the right hand above the head, the left arm down; fingers spread wider than a
     * flat hand's (index and pinky tips further apart). */
    shipped("wave", J, V);
    assert_true(J[3 * RWR + 1] > J[3 * HEAD + 1]);
    assert_true(J[3 * LSH + 1] - J[3 * LWR + 1] > 0.3);
    double spread = 0, flat = 0;
    e3g_pose_params fh;
    e3g_pose_params_zero(&fh);
    fh.flat_hand_mean = 1;
    double Jf[E3G_NJOINTS * 3];
    e3g_err err = {{0}};
    assert_int_equal(e3g_body_lbs(g_body, &fh, NULL, Jf, NULL, &err), 0);
    for (int k = 0; k < 3; k++) {
        double a = J[3 * RINDEX3 + k] - J[3 * RPINKY3 + k];
        double b = Jf[3 * RINDEX3 + k] - Jf[3 * RPINKY3 + k];
        spread += a * a, flat += b * b;
    }
    assert_true(sqrt(spread) > 1.3 * sqrt(flat));
    /* Open mouth: the body as in the T-pose but the jaw: face vertices move down by a
     * centimetre or more, nothing below the neck moves. */
    shipped("open_mouth", J, V);
    double down = 0, elsewhere = 0, neck = J0[3 * 12 + 1];
    for (int v = 0; v < g_body->nv; v++) {
        double dy = V0[3 * v + 1] - V[3 * v + 1];
        if (g_body->parts[v] == E3G_PART_FACE)
            down = fmax(down, dy);
        else if (V0[3 * v + 1] < neck - 0.05)
            elsewhere = fmax(elsewhere, fabs(dy));
    }
    if (!(down > 0.01 && (elsewhere < 1e-9 || elsewhere < 0.2 * down)))
        fail_msg("open mouth: face down %.4f, elsewhere %.4f", down, elsewhere);
    print_message("shipped poses: finger spread x%.2f, jaw drop %.3f m\n",
                  sqrt(spread) / sqrt(flat), down);
    free(V0), free(V);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_sym3_eigen),
        cmocka_unit_test(test_matches_train),
        cmocka_unit_test(test_zero_pose_analytic),
        cmocka_unit_test(test_rigid_root),
        cmocka_unit_test(test_ply_round_trip),
        cmocka_unit_test(test_skin_weights),
        cmocka_unit_test(test_shipped_poses),
    };
    return cmocka_run_group_tests(tests, group_setup, group_teardown);
}

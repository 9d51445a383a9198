/* test_skinning.c — unit tests of core/body/skinning.c: trilinear sampling of a skinning volume
 * (exact on linear data, border padding), its npz round trip and loader errors, posed Gaussians
 * staying on the posed synthetic body, and the part-label error. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "knn.h"
#include "skinning.h"
#include "testsynth.h"
#include "threads.h"
#include "volume_bake.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static void test_volume_sample_npz(void **state)
{
    (void)state;
    e3g_skin_volume *v = e3g_skin_volume_alloc(2, 3, 4);
    for (int a = 0; a < 3; a++) {
        v->bbox_min[a] = -1 - a;
        v->bbox_max[a] = 1 + a;
    }
    /* Channel 0 linear in x, y, z: trilinear interpolation reproduces it exactly; channel 1 = 1 -
     * channel 0 keeps the rows summing to 1. */
    for (int i = 0; i < 2; i++)
        for (int j = 0; j < 3; j++)
            for (int k = 0; k < 4; k++) {
                double p[3];
                e3g_skin_volume_voxel(v, i, j, k, p);
                float *row = v->weights + ((i * 3 + j) * 4 + k) * 55;
                row[0] = (float)(0.5 + 0.05 * p[0] + 0.04 * p[1] + 0.03 * p[2]);
                row[1] = 1 - row[0];
            }
    double p[3] = {0.3, -0.7, 1.1}, w[55];
    e3g_skin_volume_sample(v, p, w);
    assert_true(fabs(w[0] - (0.5 + 0.05 * 0.3 - 0.04 * 0.7 + 0.03 * 1.1)) < 1e-6);
    assert_true(fabs(w[0] + w[1] - 1) < 1e-6);
    double far[3] = {10, 10, 10}, corner[3] = {1, 2, 3}, wc[55];
    e3g_skin_volume_sample(v, far, w); /* border padding = the box corner */
    e3g_skin_volume_sample(v, corner, wc);
    assert_memory_equal(w, wc, sizeof w);

    e3g_err err = {{0}};
    e3g_npz *z = NULL;
    e3g_skin_volume *r = NULL;
    assert_int_equal(e3g_skin_volume_to_npz(v, &z, &err), 0);
    if (e3g_skin_volume_from_npz(z, &r, &err)) fail_msg("%s", err.msg);
    assert_int_equal(r->d * 100 + r->h * 10 + r->w, 234);
    assert_memory_equal(r->weights, v->weights, 24 * 55 * sizeof(float));
    assert_memory_equal(r->bbox_min, v->bbox_min, sizeof r->bbox_min);
    e3g_skin_volume_free(r);
    double bad[3] = {1, 2, 3};
    int64_t three = 3;
    e3g_npz_add_f64(z, "bbox_max", E3G_F8, bad, 1, &three);
    e3g_npz_add_f64(z, "bbox_min", E3G_F8, bad, 1, &three);
    assert_int_equal(e3g_skin_volume_from_npz(z, &r, &err), -1);
    assert_non_null(strstr(err.msg, "max > min"));
    e3g_npz_free(z);
    e3g_skin_volume_free(v);
}

/* ---- posed Gaussians stay on the posed surface ------------------------------------------------- */

static void lbs_point(const double *A, const double *w, const double p[3], double out[3])
{
    double T[12] = {0};
    for (int j = 0; j < 55; j++)
        for (int e = 0; e < 12; e++) T[e] += w[j] * A[12 * j + e];
    for (int r = 0; r < 3; r++)
        out[r] = T[4 * r] * p[0] + T[4 * r + 1] * p[1] + T[4 * r + 2] * p[2] + T[4 * r + 3];
}

static void test_posed_on_surface(void **state)
{
    (void)state;
    const e3g_dense *d = t_synth_template(); /* built once: tests/testsynth.c */
    e3g_err err = {{0}};
    e3g_pose_params pp;
    e3g_pose_params_zero(&pp);
    pp.body_pose[3 * (18 - 1) + 1] = -0.9; /* left elbow */
    pp.body_pose[3 * (19 - 1) + 1] = 0.9;  /* right elbow */
    pp.body_pose[3 * (4 - 1)] = 0.8;       /* left knee */
    pp.body_pose[3 * (16 - 1) + 2] = -0.7; /* left shoulder down */
    pp.body_pose[3 * (12 - 1) + 1] = 0.4;  /* neck */
    pp.jaw_pose[0] = 0.3;
    double *A = malloc(sizeof(double) * 55 * 12);
    assert_int_equal(e3g_body_lbs(t_synth_body(), &pp, NULL, NULL, A, &err), 0);
    /* Reference posed surface: the dense vertices with their own weights. */
    double *pv = malloc(sizeof(double) * 3 * d->nv);
    for (int i = 0; i < d->nv; i++)
        lbs_point(A, d->weights + 55 * (int64_t)i, d->vertices + 3 * i, pv + 3 * i);
    e3g_closest *surf = e3g_closest_new(NULL, pv, d->nv, d->faces, d->nf, &err);
    assert_non_null(surf);

    e3g_volume_opts o;
    e3g_volume_opts_default(&o);
    e3g_skin_volume *v = NULL;
    assert_int_equal(e3g_volume_bake(NULL, d->vertices, d->weights, d->nv, &o, &v, &err), 0);
    double *w = malloc(sizeof(double) * 55 * d->nf);
    assert_int_equal(e3g_skin_weights(v, d->anchor_position, d->anchor_part, d->anchor_weights,
                                      d->nf, w, &err), 0);
    double worst[2] = {0, 0}, sum[2] = {0, 0};
    int cnt[2] = {0, 0};
    for (int g = 0; g < d->nf; g++) {
        int face = d->anchor_part[g] != E3G_PART_BODY;
        if (face) {
            assert_memory_equal(w + 55 * g, d->anchor_weights + 55 * g, 55 * sizeof(double));
        } else {
            double s = 0;
            for (int j = 0; j < 55; j++) {
                assert_true(w[55 * g + j] >= 0);
                s += w[55 * g + j];
            }
            assert_true(fabs(s - 1) < 1e-5);
        }
        double p[3];
        lbs_point(A, w + 55 * g, d->anchor_position + 3 * g, p);
        if (face) {
            /* Against the centroid of the posed triangle: the difference is
             * sum_j R_j (1/3) sum_k (w_kj - mean_j)(p_k - c), bounded with |R_j| = 1. */
            const int32_t *f = d->faces + 3 * g;
            const double *c = d->anchor_position + 3 * g;
            double cen[3] = {0, 0, 0}, bound = 0;
            for (int k = 0; k < 3; k++) {
                const double *pk = d->vertices + 3 * f[k];
                double r = sqrt((pk[0] - c[0]) * (pk[0] - c[0]) + (pk[1] - c[1]) * (pk[1] - c[1]) +
                                (pk[2] - c[2]) * (pk[2] - c[2]));
                for (int j = 0; j < 55; j++)
                    bound += fabs(d->weights[55 * (int64_t)f[k] + j] - w[55 * g + j]) * r / 3;
                for (int a = 0; a < 3; a++) cen[a] += pv[3 * f[k] + a] / 3;
            }
            double e = sqrt((p[0] - cen[0]) * (p[0] - cen[0]) + (p[1] - cen[1]) * (p[1] - cen[1]) +
                            (p[2] - cen[2]) * (p[2] - cen[2]));
            assert_true(e <= bound + 1e-12);
        }
        e3g_closest_hit h;
        e3g_closest_query(surf, p, &h);
        double dist = sqrt(h.d2);
        worst[face] = fmax(worst[face], dist);
        sum[face] += dist;
        cnt[face]++;
    }
    printf("# posed Gaussian to posed surface: body max %.3g mean %.3g m (%d), "
           "face/hands max %.3g mean %.3g m (%d)\n", worst[0], sum[0] / cnt[0], cnt[0],
           worst[1], sum[1] / cnt[1], cnt[1]);
    assert_true(cnt[0] > 0 && cnt[1] > 0);
    /* Tolerances: body Gaussians within 1 cm (the volume blurs weights over ~10 vertices and a
     * voxel of a few cm); face and hand Gaussians within 1 mm (centroid posed with the mean of its
     * vertices' weights differs from the posed triangle only by the weight variation across the
     * triangle times its size: second order). */
    assert_true(worst[0] < 0.01);
    assert_true(worst[1] < 1e-3);
    free(w);
    e3g_skin_volume_free(v);
    e3g_closest_free(surf);
    free(pv);
    free(A);
}

static void test_skin_weights_errors(void **state)
{
    (void)state;
    e3g_skin_volume *v = e3g_skin_volume_alloc(2, 2, 2);
    double pos[3] = {0, 0, 0}, tri[55] = {0}, out[55];
    int32_t part = 7;
    e3g_err err = {{0}};
    assert_int_equal(e3g_skin_weights(v, pos, &part, tri, 1, out, &err), -1);
    assert_non_null(strstr(err.msg, "part label 7"));
    e3g_skin_volume_free(v);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_volume_sample_npz),
        cmocka_unit_test(test_posed_on_surface),
        cmocka_unit_test(test_skin_weights_errors),
    };
    return cmocka_run_group_tests(tests, t_synth_group_setup, t_synth_group_teardown);
}

/* test_gaussians.c — unit tests of core/splat/gaussians.c: quaternion to matrix and back,
 * axis-angle, the quaternion product against rotation by sandwich, and allocation. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "body.h"
#include "gaussians.h"
#include "testassert.h"
#include "testutil.h"

#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static t_rng g_rng = {0x243F6A8885A308D3ull};

/* Rotates v by q as q (0, v) q* using only the quaternion product. */
static void rotate_by_sandwich(const float q[4], const float v[3], double out[3])
{
    double n = t_qnorm(q);
    float qu[4] = {(float)(q[0] / n), (float)(q[1] / n), (float)(q[2] / n), (float)(q[3] / n)};
    float qc[4] = {qu[0], -qu[1], -qu[2], -qu[3]}, pv[4] = {0, v[0], v[1], v[2]}, t[4], r[4];
    e3g_quat_mul(qu, pv, t);
    e3g_quat_mul(t, qc, r);
    out[0] = r[1], out[1] = r[2], out[2] = r[3];
}

static void assert_rotation(const float R[9], double tol)
{
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            double d = 0;
            for (int k = 0; k < 3; k++)
                d += (double)R[3 * i + k] * R[3 * j + k];
            assert_true(fabs(d - (i == j)) <= tol);
        }
    double det = R[0] * ((double)R[4] * R[8] - (double)R[5] * R[7]) -
                 R[1] * ((double)R[3] * R[8] - (double)R[5] * R[6]) +
                 R[2] * ((double)R[3] * R[7] - (double)R[4] * R[6]);
    assert_true(fabs(det - 1) <= tol);
}

/* ---- quaternions -------------------------------------------------------------------------- */

static void test_quat_matrix(void **state)
{
    (void)state;
    for (int it = 0; it < 2000; it++) {
        float q[4], R[9], v[3] = {(float)t_urange(&g_rng, -1, 1), (float)t_urange(&g_rng, -1, 1),
                                  (float)t_urange(&g_rng, -1, 1)};
        t_random_quat(&g_rng, q);
        if (t_qnorm(q) < 0.05)
            continue;
        e3g_quat_to_matrix(q, R); /* unnormalised input: normalised inside */
        assert_rotation(R, 1e-6);
        double want[3];
        rotate_by_sandwich(q, v, want);
        for (int i = 0; i < 3; i++) {
            double got = R[3 * i] * v[0] + R[3 * i + 1] * v[1] + R[3 * i + 2] * v[2];
            assert_true(fabs(got - want[i]) < 1e-5);
        }
    }
    float z[4] = {0, 0, 0, 0}, R[9];
    e3g_quat_to_matrix(z, R);
    assert_rotation(R, 0); /* identity for the degenerate input, never NaN */
    assert_true(R[0] == 1 && R[4] == 1 && R[8] == 1);
}

/* from_matrix(to_matrix(q)) = ±q/|q| for every branch of Shepperd's method: quaternions with a
 * dominant w, x, y or z, and 180-degree rotations (w = 0) about each axis. */
static void test_quat_from_matrix(void **state)
{
    (void)state;
    for (int it = 0; it < 4000; it++) {
        float q[4], R[9], back[4];
        t_random_quat(&g_rng, q);
        int dom = it % 4;
        q[dom] = (float)(3 * (q[dom] >= 0 ? 1 : -1)) * (float)t_urange(&g_rng, 0.5, 1);
        if (it % 40 == 0)
            q[0] = 0; /* half turns */
        double n = t_qnorm(q);
        e3g_quat_to_matrix(q, R);
        e3g_quat_from_matrix(R, back);
        assert_true(fabs(t_qnorm(back) - 1) < 1e-6);
        assert_true(back[0] >= 0);
        double dot = 0; /* q and -q are the same rotation */
        for (int k = 0; k < 4; k++)
            dot += q[k] / n * back[k];
        assert_true(fabs(fabs(dot) - 1) < 1e-6);
        float R2[9];
        e3g_quat_to_matrix(back, R2);
        for (int k = 0; k < 9; k++)
            assert_true(fabs(R2[k] - R[k]) < 2e-6);
    }
}

static void test_axis_angle(void **state)
{
    (void)state;
    double angles[] = {0, 1e-9, 1e-6, 9.9e-5, 1.01e-4, 1e-3, 0.5, 1.5, 3.0, 3.14159};
    for (size_t a = 0; a < E3G_ARRAY_LEN(angles); a++)
        for (int it = 0; it < 50; it++) {
            double d[3] = {t_urange(&g_rng, -1, 1), t_urange(&g_rng, -1, 1),
                           t_urange(&g_rng, -1, 1)};
            double dn = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
            double r[3];
            float rf[3], q[4], R[9];
            for (int k = 0; k < 3; k++)
                r[k] = d[k] / dn * angles[a], rf[k] = (float)r[k];
            for (int k = 0; k < 3; k++)
                r[k] = rf[k]; /* the same float input for both */
            e3g_quat_from_axis_angle(rf, q);
            assert_true(fabs(t_qnorm(q) - 1) < 1e-6);
            e3g_quat_to_matrix(q, R);
            double Rd[9];
            e3g_rodrigues(r, Rd);
            for (int k = 0; k < 9; k++)
                assert_true(fabs(R[k] - Rd[k]) < 2e-6);
            /* Half the angle: w = cos(theta / 2). */
            assert_true(fabs(q[0] - cos(0.5 * angles[a])) < 1e-6);
        }
    /* The small-angle series joins the exact formula continuously. */
    float r1[3] = {0, 0, 0.99999e-4f}, r2[3] = {0, 0, 1.00001e-4f}, q1[4], q2[4];
    e3g_quat_from_axis_angle(r1, q1);
    e3g_quat_from_axis_angle(r2, q2);
    double t1 = r1[2], t2 = r2[2];
    t_assert_close_rel(q1[3], sin(0.5 * t1), 1e-7);
    t_assert_close_rel(q2[3], sin(0.5 * t2), 1e-7);
    assert_true(q1[0] == (float)cos(0.5 * t1) && q2[0] == (float)cos(0.5 * t2));
}

static void test_quat_mul(void **state)
{
    (void)state;
    for (int it = 0; it < 500; it++) {
        float a[4], b[4], ab[4], Ra[9], Rb[9], Rab[9];
        t_random_quat(&g_rng, a);
        t_random_quat(&g_rng, b);
        double na = t_qnorm(a), nb = t_qnorm(b);
        if (na < 0.1 || nb < 0.1)
            continue;
        e3g_quat_mul(a, b, ab);
        assert_true(fabs(t_qnorm(ab) - na * nb) < 1e-5); /* |ab| = |a||b| */
        e3g_quat_to_matrix(a, Ra);
        e3g_quat_to_matrix(b, Rb);
        e3g_quat_to_matrix(ab, Rab);
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) {
                double s = 0;
                for (int k = 0; k < 3; k++)
                    s += (double)Ra[3 * i + k] * Rb[3 * k + j];
                assert_true(fabs(s - Rab[3 * i + j]) < 2e-6);
            }
    }
}

static void test_alloc(void **state)
{
    (void)state;
    e3g_gaussians *g = e3g_gaussians_alloc(5);
    assert_int_equal(g->n, 5);
    assert_int_equal(g->sh_rest_count, 0);
    assert_null(g->sh_rest);
    for (int i = 0; i < 5; i++) {
        assert_true(g->rot[4 * i] == 1 && g->rot[4 * i + 1] == 0 && g->opacity[i] == 0);
        assert_true(g->pos[3 * i] == 0 && g->scale[3 * i + 2] == 0 && g->rgb[3 * i + 1] == 0);
    }
    e3g_gaussians_free(g);
    g = e3g_gaussians_alloc(0);
    assert_int_equal(g->n, 0);
    e3g_gaussians_free(g);
    e3g_gaussians_free(NULL);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_quat_matrix),
        cmocka_unit_test(test_quat_from_matrix),
        cmocka_unit_test(test_axis_angle),
        cmocka_unit_test(test_quat_mul),
        cmocka_unit_test(test_alloc),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}

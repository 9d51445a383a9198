/* test_body.c — core/body/body.c, the body model and LBS against independent answers: a random
 * SMPL-X-layout fixture (tests/fixtures/make_body_fixture.py, through body_fixture.h) whose LBS
 * outputs numpy computes on its own, analytic cases (zero pose = shaped template, one joint
 * rotated = the blend of known rigid motions, Rodrigues closed form), and loader validation. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "body.h"
#include "body_fixture.h"
#include "npy.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ------------------------------------------------------------------ helpers */

/* Runs LBS for parameter set `name` on b and compares with numpy's answer. */
static void check_case(const e3g_body *b, const char *name)
{
    e3g_pose_params p;
    t_body_load_params(name, &p);
    double *v = e3g_malloc((size_t)b->nv * 3 * sizeof(double)), J[E3G_NJOINTS * 3];
    e3g_err err;
    if (e3g_body_lbs(b, &p, v, J, NULL, &err) != 0)
        fail_msg("%s: %s", name, err.msg);
    char key[128];
    snprintf(key, sizeof key, "%s_vertices", name);
    double *ev = t_body_expected(key, b->nv);
    t_assert_close(v, ev, (size_t)b->nv * 3, T_BODY_TOL, key);
    snprintf(key, sizeof key, "%s_joints", name);
    double *ej = t_body_expected(key, E3G_NJOINTS);
    t_assert_close(J, ej, E3G_NJOINTS * 3, T_BODY_TOL, key);
    free(ev);
    free(ej);
    free(v);
}

static void mat3_vec(const double R[9], const double x[3], double y[3])
{
    for (int r = 0; r < 3; r++)
        y[r] = R[r * 3] * x[0] + R[r * 3 + 1] * x[1] + R[r * 3 + 2] * x[2];
}

/* ------------------------------------------------------------------ Rodrigues */

static void test_rodrigues(void **state)
{
    (void)state;
    const double axes[][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {1, 2, -2}, {-0.3, 0.1, 0.9}};
    const double angles[] = {1e-3, 0.3, 1.0, 2.5, 3.1};
    for (size_t a = 0; a < E3G_ARRAY_LEN(axes); a++)
        for (size_t t = 0; t < E3G_ARRAY_LEN(angles); t++) {
            double n = sqrt(axes[a][0] * axes[a][0] + axes[a][1] * axes[a][1] +
                            axes[a][2] * axes[a][2]);
            double u[3] = {axes[a][0] / n, axes[a][1] / n, axes[a][2] / n}, th = angles[t];
            double r[3] = {u[0] * th, u[1] * th, u[2] * th}, R[9];
            e3g_rodrigues(r, R);
            /* Closed form: cos I + sin [u]x + (1 - cos) u u^T. smplx's +1e-8 moves R by ~1e-8. */
            double ux[9] = {0, -u[2], u[1], u[2], 0, -u[0], -u[1], u[0], 0}, C[9];
            for (int i = 0; i < 9; i++)
                C[i] = (i % 4 == 0 ? cos(th) : 0) + sin(th) * ux[i] +
                       (1 - cos(th)) * u[i / 3] * u[i % 3];
            t_assert_close(R, C, 9, 1e-7, "rodrigues vs closed form");
            double RRt[9], I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
            for (int i = 0; i < 3; i++)
                for (int j = 0; j < 3; j++)
                    RRt[i * 3 + j] = R[i * 3] * R[j * 3] + R[i * 3 + 1] * R[j * 3 + 1] +
                                     R[i * 3 + 2] * R[j * 3 + 2];
            t_assert_close(RRt, I, 9, 1e-7, "R R^T = I");
            /* The axis is fixed by R. */
            double Ru[3];
            mat3_vec(R, u, Ru);
            t_assert_close(Ru, u, 3, 1e-7, "R u = u");
        }
    double zero[3] = {0, 0, 0}, R[9], I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    e3g_rodrigues(zero, R);
    assert_memory_equal(R, I, sizeof R); /* exactly the identity, as in smplx */
}

/* ------------------------------------------------------------------ loading */

static void test_load(void **state)
{
    (void)state;
    const e3g_body *b = t_body_model;
    assert_int_equal(b->nv, 60);
    assert_int_equal(b->nf, 90);
    assert_int_equal(b->nvt, 70);
    assert_int_equal(b->n_shapedirs, 400);
    assert_int_equal(b->shape_space, 300);
    assert_memory_equal(b->parents, e3g_smplx_parents, sizeof b->parents);
    assert_int_equal(b->parents[0], -1);
    assert_string_equal(e3g_joint_names[18], "left_elbow");
    assert_string_equal(e3g_joint_names[54], "right_thumb3");
    /* No part_labels in the file: derived from the argmax joint. */
    for (int v = 0; v < b->nv; v++) {
        const double *w = b->weights + v * E3G_NJOINTS;
        int best = 0;
        for (int j = 0; j < E3G_NJOINTS; j++)
            if (w[j] > w[best])
                best = j;
        int want = (best == 20 || (best >= 25 && best <= 39))   ? E3G_PART_LHAND
                   : (best == 21 || (best >= 40 && best <= 54)) ? E3G_PART_RHAND
                   : (best == 15 || (best >= 22 && best <= 24)) ? E3G_PART_FACE
                                                                : E3G_PART_BODY;
        assert_int_equal(b->parts[v], want);
    }
    e3g_body *v10 = t_body_load_model("model_v10.npz");
    assert_int_equal(v10->n_shapedirs, 20);
    assert_int_equal(v10->shape_space, 10);
    e3g_body_free(v10);
    /* float32 arrays, int64 faces and kintree (root -1), stored entries, C order. */
    e3g_body *f32 = t_body_load_model("model_f32.npz");
    for (int i = 0; i < b->nv * 3; i++)
        assert_true(f32->v_template[i] == (double)(float)b->v_template[i]);
    assert_memory_equal(f32->faces, b->faces, (size_t)b->nf * 3 * sizeof(int32_t));
    assert_memory_equal(f32->parents, e3g_smplx_parents, sizeof f32->parents);
    e3g_body_free(f32);
}

static void test_broken_models(void **state)
{
    (void)state;
    static const struct { const char *file, *key; } cases[] = {
        {"bad_shape.npz", "'weights'"},       {"bad_nan.npz", "'posedirs'"},
        {"bad_face.npz", "'f'"},              {"bad_ft.npz", "'ft'"},
        {"bad_parents.npz", "kintree_table"}, {"bad_order.npz", "kintree_table"},
        {"bad_weights.npz", "'weights'"},     {"bad_missing.npz", "hands_meanr"},
    };
    for (size_t i = 0; i < E3G_ARRAY_LEN(cases); i++) {
        e3g_body *b = (e3g_body *)1;
        e3g_err err = {{0}};
        assert_int_equal(e3g_body_load(t_body_file(cases[i].file), &b, &err), -1);
        assert_null(b);
        if (!strstr(err.msg, cases[i].key) || !strstr(err.msg, cases[i].file))
            fail_msg("%s: message should name the file and %s: %s", cases[i].file, cases[i].key,
                     err.msg);
    }
}

static void test_save_roundtrip(void **state)
{
    (void)state;
    const e3g_body *b = t_body_model;
    e3g_err err;
    if (e3g_body_save(b, t_body_file("saved64.npz"), 1, &err) != 0)
        fail_msg("%s", err.msg);
    e3g_body *c = t_body_load_model("saved64.npz");
    size_t v3 = (size_t)b->nv * 3;
    assert_int_equal(c->nv, b->nv);
    assert_int_equal(c->n_shapedirs, b->n_shapedirs);
    assert_memory_equal(c->v_template, b->v_template, v3 * sizeof(double));
    assert_memory_equal(c->shapedirs, b->shapedirs, v3 * 400 * sizeof(double));
    assert_memory_equal(c->posedirs, b->posedirs, v3 * E3G_NPOSE_FEAT * sizeof(double));
    assert_memory_equal(c->weights, b->weights, (size_t)b->nv * E3G_NJOINTS * sizeof(double));
    assert_memory_equal(c->J_regressor, b->J_regressor, (size_t)b->nv * 55 * sizeof(double));
    assert_memory_equal(c->vt, b->vt, (size_t)b->nvt * 2 * sizeof(double));
    assert_memory_equal(c->ft, b->ft, (size_t)b->nf * 3 * sizeof(int32_t));
    assert_memory_equal(c->hands_components_r, b->hands_components_r, 45 * 45 * sizeof(double));
    assert_memory_equal(c->hands_mean_l, b->hands_mean_l, 45 * sizeof(double));
    assert_memory_equal(c->parts, b->parts, (size_t)b->nv * sizeof(int32_t));
    e3g_body_free(c);

    /* f32: <f4 arrays, kintree int32 with -1, part_labels present. */
    if (e3g_body_save(b, t_body_file("saved32.npz"), 0, &err) != 0)
        fail_msg("%s", err.msg);
    e3g_npz *z = NULL;
    if (e3g_npz_load(t_body_file("saved32.npz"), &z, &err) != 0)
        fail_msg("%s", err.msg);
    assert_int_equal(e3g_npz_get(z, "posedirs")->dtype, E3G_F4);
    const e3g_array *kt = e3g_npz_get(z, "kintree_table");
    assert_int_equal(kt->dtype, E3G_I4);
    assert_int_equal(((const int32_t *)kt->data)[0], -1);
    assert_int_equal(((const int32_t *)kt->data)[E3G_NJOINTS + 54], 54);
    assert_true(e3g_npz_has(z, "part_labels"));
    e3g_npz_free(z);
    c = t_body_load_model("saved32.npz");
    for (size_t i = 0; i < v3; i++)
        assert_true(c->v_template[i] == (double)(float)b->v_template[i]);
    e3g_body_free(c);
}

/* ------------------------------------------------------------------ LBS */

static void test_zero_pose(void **state)
{
    (void)state;
    const e3g_body *b = t_body_model;
    check_case(b, "zero");
    /* Directly: with no pose (and flat hands) every R = I, A = identity, so the output is the
     * shaped template v_template + shapedirs . [betas | expression], and the joints regress from
     * it. */
    e3g_pose_params p;
    t_body_load_params("zero", &p);
    assert_int_equal(p.n_betas, 12);
    assert_int_equal(p.n_expression, 8);
    double *v = e3g_malloc((size_t)b->nv * 3 * sizeof(double));
    double *want = e3g_malloc((size_t)b->nv * 3 * sizeof(double));
    double J[E3G_NJOINTS * 3], wantJ[E3G_NJOINTS * 3] = {0};
    e3g_err err;
    assert_int_equal(e3g_body_lbs(b, &p, v, J, NULL, &err), 0);
    for (int i = 0; i < b->nv * 3; i++) {
        const double *d = b->shapedirs + (size_t)i * 400;
        double x = b->v_template[i];
        for (int k = 0; k < 12; k++)
            x += d[k] * p.betas[k];
        for (int k = 0; k < 8; k++)
            x += d[300 + k] * p.expression[k];
        want[i] = x;
    }
    for (int j = 0; j < E3G_NJOINTS; j++)
        for (int u = 0; u < b->nv; u++)
            for (int c = 0; c < 3; c++)
                wantJ[j * 3 + c] += b->J_regressor[j * b->nv + u] * want[u * 3 + c];
    t_assert_close(v, want, (size_t)b->nv * 3, 1e-12, "zero pose = shaped template");
    t_assert_close(J, wantJ, E3G_NJOINTS * 3, 1e-12, "zero pose joints");
    free(v);
    free(want);
}

static int in_elbow_set(int j)
{
    return j == 18 || j == 20 || (j >= 25 && j <= 39);
}

/* Rotating left_elbow alone: the elbow and its descendants move by x -> R (x - J18) + J18, every
 * other joint stays, and each vertex moves by its weight share s_v of that motion:
 * v = vp + s_v (R (vp - J18) + J18 - vp), vp = v_shaped + posedirs . (R - I) at joint 18. */
static void check_elbow(const e3g_body *b, const e3g_pose_params *p)
{
    size_t n3 = (size_t)b->nv * 3;
    double *vs = e3g_malloc(n3 * sizeof(double)), *v = e3g_malloc(n3 * sizeof(double));
    double J[E3G_NJOINTS * 3], PJ[E3G_NJOINTS * 3], R[9];
    e3g_err err;
    assert_int_equal(e3g_body_lbs(b, p, v, PJ, NULL, &err), 0);
    e3g_body_shape(b, p, vs);
    e3g_body_regress_joints(b, vs, J);
    e3g_rodrigues(p->body_pose + 17 * 3, R);
    const double *c = J + 18 * 3;
    for (int u = 0; u < b->nv; u++) {
        double vp[3], s = 0, d[3], Rd[3], want[3];
        for (int k = 0; k < 3; k++) {
            const double *pd = b->posedirs + ((size_t)u * 3 + k) * E3G_NPOSE_FEAT + 17 * 9;
            vp[k] = vs[u * 3 + k];
            for (int m = 0; m < 9; m++)
                vp[k] += pd[m] * (R[m] - (m % 4 == 0));
            d[k] = vp[k] - c[k];
        }
        for (int j = 0; j < E3G_NJOINTS; j++)
            if (in_elbow_set(j))
                s += b->weights[u * E3G_NJOINTS + j];
        mat3_vec(R, d, Rd);
        for (int k = 0; k < 3; k++)
            want[k] = vp[k] + s * (Rd[k] + c[k] - vp[k]);
        t_assert_close(v + u * 3, want, 3, 1e-12, "elbow: vertex blend of rigid motions");
        if (u < 10) /* bound to the elbow set only: a pure rotation about the elbow */
            t_assert_close(v + u * 3, (double[]){Rd[0] + c[0], Rd[1] + c[1], Rd[2] + c[2]}, 3,
                         1e-12, "elbow: rigid vertex");
        if (u >= 10 && u < 20) /* bound elsewhere only: only the pose corrective moves it */
            t_assert_close(v + u * 3, vp, 3, 1e-12, "elbow: unaffected vertex");
    }
    for (int j = 0; j < E3G_NJOINTS; j++) {
        double d[3] = {J[j * 3] - c[0], J[j * 3 + 1] - c[1], J[j * 3 + 2] - c[2]}, Rd[3];
        mat3_vec(R, d, Rd);
        double want[3] = {Rd[0] + c[0], Rd[1] + c[1], Rd[2] + c[2]};
        t_assert_close(PJ + j * 3, in_elbow_set(j) ? want : J + j * 3, 3, 1e-12, "elbow: joint");
    }
    free(vs);
    free(v);
}

static void test_single_joint(void **state)
{
    (void)state;
    check_case(t_body_model, "elbow");
    e3g_pose_params p;
    t_body_load_params("elbow", &p);
    check_elbow(t_body_model, &p);
    /* Again without pose correctives, where the motion is purely rigid per joint. */
    double *saved = t_body_model->posedirs;
    t_body_model->posedirs = e3g_calloc((size_t)t_body_model->nv * 3 * E3G_NPOSE_FEAT, sizeof(double));
    check_elbow(t_body_model, &p);
    free(t_body_model->posedirs);
    t_body_model->posedirs = saved;
}

static void test_full_poses(void **state)
{
    (void)state;
    check_case(t_body_model, "full");
    check_case(t_body_model, "hands_default"); /* zeros: hands still take hands_mean */
    e3g_body *v10 = t_body_load_model("model_v10.npz");
    check_case(v10, "v10");
    e3g_body_free(v10);
    e3g_body *f32 = t_body_load_model("model_f32.npz");
    check_case(f32, "f32");
    e3g_body_free(f32);
}

static void test_hands(void **state)
{
    (void)state;
    check_case(t_body_model, "pca6");
    check_case(t_body_model, "pca6flat");
    check_case(t_body_model, "flat");
    e3g_pose_params p;
    t_body_load_params("pca6", &p);
    assert_int_equal(p.hand_pca, 6);
    /* PCA: the expanded hand pose is coeffs . components[:6] + hands_mean. */
    double full[165];
    e3g_err err;
    assert_int_equal(e3g_body_full_pose(t_body_model, &p, full, &err), 0);
    for (int k = 0; k < 45; k++) {
        double x = t_body_model->hands_mean_r[k];
        for (int i = 0; i < 6; i++)
            x += p.right_hand_pose[i] * t_body_model->hands_components_r[i * 45 + k];
        assert_true(fabs(full[120 + k] - x) < 1e-13);
    }
    assert_memory_equal(full + 3, p.body_pose, sizeof p.body_pose);
}

static void test_transl(void **state)
{
    (void)state;
    check_case(t_body_model, "transl");
    /* transl is a pure translation added last. */
    e3g_pose_params p;
    t_body_load_params("transl", &p);
    size_t n3 = (size_t)t_body_model->nv * 3;
    double *a = e3g_malloc(n3 * sizeof(double)), *b = e3g_malloc(n3 * sizeof(double));
    double Ja[165], Jb[165], A[E3G_NJOINTS * 12];
    e3g_err err;
    assert_int_equal(e3g_body_lbs(t_body_model, &p, a, Ja, A, &err), 0);
    double t[3] = {p.transl[0], p.transl[1], p.transl[2]};
    memset(p.transl, 0, sizeof p.transl);
    assert_int_equal(e3g_body_lbs(t_body_model, &p, b, Jb, NULL, &err), 0);
    for (size_t i = 0; i < n3; i++)
        b[i] += t[i % 3];
    for (int i = 0; i < 165; i++)
        Jb[i] += t[i % 3];
    t_assert_close(a, b, n3, 1e-12, "transl vertices");
    t_assert_close(Ja, Jb, 165, 1e-12, "transl joints");
    /* A_j maps the rest joint J_j to the posed joint (before transl). */
    double *vs = e3g_malloc(n3 * sizeof(double)), J[165];
    e3g_body_shape(t_body_model, &p, vs);
    e3g_body_regress_joints(t_body_model, vs, J);
    for (int j = 0; j < E3G_NJOINTS; j++)
        for (int r = 0; r < 3; r++) {
            const double *row = A + j * 12 + r * 4;
            double x = row[0] * J[j * 3] + row[1] * J[j * 3 + 1] + row[2] * J[j * 3 + 2] + row[3];
            assert_true(fabs(x + t[r] - Ja[j * 3 + r]) < 1e-12);
        }
    free(a);
    free(b);
    free(vs);
}

static void test_lbs_errors(void **state)
{
    (void)state;
    e3g_body *v10 = t_body_load_model("model_v10.npz");
    e3g_pose_params p;
    e3g_pose_params_zero(&p);
    double J[165];
    e3g_err err = {{0}};
    p.n_betas = 11;
    assert_int_equal(e3g_body_lbs(v10, &p, NULL, J, NULL, &err), -1);
    assert_non_null(strstr(err.msg, "betas"));
    p.n_betas = 10;
    p.n_expression = 11;
    assert_int_equal(e3g_body_lbs(v10, &p, NULL, J, NULL, &err), -1);
    assert_non_null(strstr(err.msg, "expression"));
    p.n_expression = 10;
    assert_int_equal(e3g_body_lbs(v10, &p, NULL, J, NULL, &err), 0);
    p.hand_pca = 46;
    assert_int_equal(e3g_body_lbs(v10, &p, NULL, J, NULL, &err), -1);
    assert_non_null(strstr(err.msg, "hand_pca"));
    e3g_body_free(v10);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_rodrigues),
        cmocka_unit_test(test_load),
        cmocka_unit_test(test_broken_models),
        cmocka_unit_test(test_save_roundtrip),
        cmocka_unit_test(test_zero_pose),
        cmocka_unit_test(test_single_joint),
        cmocka_unit_test(test_full_poses),
        cmocka_unit_test(test_hands),
        cmocka_unit_test(test_transl),
        cmocka_unit_test(test_lbs_errors),
    };
    return cmocka_run_group_tests(tests, t_body_setup, t_body_teardown);
}

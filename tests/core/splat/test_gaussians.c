/* test_gaussians.c — unit tests for core/gaussians (quaternions against rotation by the quaternion
 * sandwich product and against core/body's double-precision Rodrigues), core/gaussians_ply (round
 * trips, the stored bytes decoded independently, files written by numpy in another property
 * order with extra properties and a face element, ASCII, malformed inputs rejected with the right
 * message) and core/camera_json (both matrix forms, exact save/load round trips, bad cameras). */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "body.h"
#include "camera_json.h"
#include "fsutil.h"
#include "gaussians.h"
#include "gaussians_ply.h"
#include "npy.h"
#include "testutil.h"

#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

/* ---- helpers ------------------------------------------------------------------------------ */

static char g_dir[64];

static t_rng g_rng = {0x243F6A8885A308D3ull};

static const char *tmp(const char *name) { return t_path(g_dir, name); }

static int group_setup(void **state)
{
    (void)state;
    return t_tmpdir(g_dir, sizeof g_dir, "test_gaussians");
}

static int group_teardown(void **state)
{
    (void)state;
    t_rmtree(g_dir);
    return 0;
}

/* Runs tests/fixtures/gen_gaussians_ply.py with the given (quoted) arguments. */
static void gen_ply(const char *args)
{
    if (t_run_fixture_args("tests/fixtures/gen_gaussians_ply.py", args) != 0)
        fail_msg("tests/fixtures/gen_gaussians_ply.py %s failed (see stderr)", args);
}

static void random_quat(float q[4])
{
    for (int k = 0; k < 4; k++)
        q[k] = (float)t_urange(&g_rng, -1, 1);
}

static double qnorm(const float q[4])
{
    return sqrt((double)q[0] * q[0] + (double)q[1] * q[1] + (double)q[2] * q[2] +
                (double)q[3] * q[3]);
}

/* Rotates v by q as q (0, v) q* using only the quaternion product. */
static void rotate_by_sandwich(const float q[4], const float v[3], double out[3])
{
    double n = qnorm(q);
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

static void assert_close_rel(double a, double b, double rel)
{
    if (!(fabs(a - b) <= rel * fmax(fabs(b), 1e-30)))
        fail_msg("%.9g vs %.9g (relative tolerance %g)", a, b, rel);
}

static void assert_msg(const e3g_err *err, const char *a, const char *b)
{
    if (!strstr(err->msg, a) || (b && !strstr(err->msg, b)))
        fail_msg("error message '%s' lacks '%s'%s%s", err->msg, a, b ? " / " : "", b ? b : "");
}

/* ---- quaternions -------------------------------------------------------------------------- */

static void test_quat_matrix(void **state)
{
    (void)state;
    for (int it = 0; it < 2000; it++) {
        float q[4], R[9], v[3] = {(float)t_urange(&g_rng, -1, 1), (float)t_urange(&g_rng, -1, 1),
                                  (float)t_urange(&g_rng, -1, 1)};
        random_quat(q);
        if (qnorm(q) < 0.05)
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
        random_quat(q);
        int dom = it % 4;
        q[dom] = (float)(3 * (q[dom] >= 0 ? 1 : -1)) * (float)t_urange(&g_rng, 0.5, 1);
        if (it % 40 == 0)
            q[0] = 0; /* half turns */
        double n = qnorm(q);
        e3g_quat_to_matrix(q, R);
        e3g_quat_from_matrix(R, back);
        assert_true(fabs(qnorm(back) - 1) < 1e-6);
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
            assert_true(fabs(qnorm(q) - 1) < 1e-6);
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
    assert_close_rel(q1[3], sin(0.5 * t1), 1e-7);
    assert_close_rel(q2[3], sin(0.5 * t2), 1e-7);
    assert_true(q1[0] == (float)cos(0.5 * t1) && q2[0] == (float)cos(0.5 * t2));
}

static void test_quat_mul(void **state)
{
    (void)state;
    for (int it = 0; it < 500; it++) {
        float a[4], b[4], ab[4], Ra[9], Rb[9], Rab[9];
        random_quat(a);
        random_quat(b);
        double na = qnorm(a), nb = qnorm(b);
        if (na < 0.1 || nb < 0.1)
            continue;
        e3g_quat_mul(a, b, ab);
        assert_true(fabs(qnorm(ab) - na * nb) < 1e-5); /* |ab| = |a||b| */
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

/* ---- PLY: writer and round trips ---------------------------------------------------------- */

static e3g_gaussians *random_gaussians(int64_t n, int rest)
{
    e3g_gaussians *g = e3g_gaussians_alloc(n);
    g->sh_rest_count = rest;
    g->sh_rest = rest ? e3g_malloc((size_t)(n * rest) * sizeof(float)) : NULL;
    for (int64_t i = 0; i < n; i++) {
        for (int k = 0; k < 3; k++) {
            g->pos[3 * i + k] = (float)t_urange(&g_rng, -2, 2);
            g->scale[3 * i + k] = (float)exp(t_urange(&g_rng, -7, 0));
            g->rgb[3 * i + k] = (float)t_urange(&g_rng, -0.2, 1.2);
        }
        float q[4];
        random_quat(q);
        double nq = qnorm(q);
        for (int k = 0; k < 4; k++)
            g->rot[4 * i + k] = (float)(q[k] / nq);
        g->opacity[i] = (float)t_urange(&g_rng, 0.001, 0.999);
        for (int r = 0; r < rest; r++)
            g->sh_rest[i * rest + r] = (float)t_urange(&g_rng, -1, 1);
    }
    g->opacity[0] = 0; /* the ends of [0, 1] must stay finite */
    if (n > 1)
        g->opacity[1] = 1;
    return g;
}

static float get_f32(const unsigned char *p)
{
    uint32_t u = (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 |
                 (uint32_t)p[3] << 24;
    float f;
    memcpy(&f, &u, 4);
    return f;
}

/* Decodes the writer's bytes by the fixed Inria layout and checks every stored float against
 * the transform computed here in double. */
static void check_stored(const unsigned char *buf, size_t n, const e3g_gaussians *g)
{
    char want[8192];
    int w = snprintf(want, sizeof want, "ply\nformat binary_little_endian 1.0\nelement vertex "
                                        "%lld\nproperty float x\nproperty float y\nproperty "
                                        "float z\nproperty float nx\nproperty float ny\nproperty "
                                        "float nz\nproperty float f_dc_0\nproperty float f_dc_1\n"
                                        "property float f_dc_2\n", (long long)g->n);
    for (int r = 0; r < g->sh_rest_count; r++)
        w += snprintf(want + w, sizeof want - (size_t)w, "property float f_rest_%d\n", r);
    w += snprintf(want + w, sizeof want - (size_t)w,
                  "property float opacity\nproperty float scale_0\nproperty float scale_1\n"
                  "property float scale_2\nproperty float rot_0\nproperty float rot_1\n"
                  "property float rot_2\nproperty float rot_3\nend_header\n");
    assert_true(n >= (size_t)w && memcmp(buf, want, (size_t)w) == 0);
    int K = g->sh_rest_count, stride = 4 * (17 + K);
    assert_int_equal(n, (size_t)w + (size_t)(g->n * stride));
    for (int64_t i = 0; i < g->n; i++) {
        const unsigned char *row = buf + w + i * stride;
        for (int k = 0; k < 3; k++) {
            assert_true(get_f32(row + 4 * k) == g->pos[3 * i + k]);
            assert_true(get_f32(row + 12 + 4 * k) == 0);
            assert_true(get_f32(row + 24 + 4 * k) ==
                        (float)((g->rgb[3 * i + k] - 0.5) / 0.28209479177387814));
            assert_true(get_f32(row + 4 * (10 + K + k)) == (float)log(g->scale[3 * i + k]));
        }
        for (int r = 0; r < K; r++)
            assert_true(get_f32(row + 36 + 4 * r) == g->sh_rest[i * K + r]);
        double o = g->opacity[i];
        float lo = get_f32(row + 4 * (9 + K));
        if (o > 0 && o < 1) /* within a float ulp or two: log(o / (1 - o)) rounds differently */
            assert_close_rel(lo, log(o / (1 - o)), 3e-7);
        else
            assert_true(isfinite(lo) && (o == 0 ? lo < -80 : lo > 16));
        for (int k = 0; k < 4; k++)
            assert_true(get_f32(row + 4 * (13 + K + k)) == g->rot[4 * i + k]);
    }
}

static void test_ply_roundtrip(void **state)
{
    (void)state;
    e3g_gaussians *g = random_gaussians(300, 15);
    e3g_err err;
    void *b1, *b2;
    size_t n1, n2;
    assert_int_equal(e3g_gaussians_serialize_ply(g, &b1, &n1, &err), 0);
    check_stored(b1, n1, g);
    assert_int_equal(e3g_gaussians_serialize_ply(g, &b2, &n2, &err), 0);
    assert_true(n1 == n2 && memcmp(b1, b2, n1) == 0); /* byte-identical */
    assert_int_equal(e3g_gaussians_save_ply(tmp("rt.ply"), g, &err), 0);
    char *disk;
    size_t nd;
    assert_int_equal(e3g_read_file(tmp("rt.ply"), &disk, &nd, &err), 0);
    assert_true(nd == n1 && memcmp(disk, b1, n1) == 0);
    free(disk);
    e3g_gaussians *h;
    assert_int_equal(e3g_gaussians_load_ply(tmp("rt.ply"), &h, &err), 0);
    assert_int_equal(h->n, g->n);
    assert_int_equal(h->sh_rest_count, 15);
    for (int64_t i = 0; i < g->n; i++) {
        for (int k = 0; k < 3; k++) {
            assert_true(h->pos[3 * i + k] == g->pos[3 * i + k]);
            assert_true(fabs(h->rgb[3 * i + k] - g->rgb[3 * i + k]) < 1e-6);
            assert_close_rel(h->scale[3 * i + k], g->scale[3 * i + k], 1e-5);
        }
        for (int k = 0; k < 4; k++)
            assert_true(fabs(h->rot[4 * i + k] - g->rot[4 * i + k]) < 1e-6);
        if (i >= 2) /* logit loses relative precision of 1 - o near 1: compare 1 - o */
            assert_close_rel(1 - h->opacity[i], 1 - g->opacity[i], 1e-4);
        for (int r = 0; r < 15; r++)
            assert_true(h->sh_rest[i * 15 + r] == g->sh_rest[i * 15 + r]);
    }
    assert_true(h->opacity[0] < 1e-30 && h->opacity[1] > 1 - 1e-7);
    /* Writing what was read stores what the loaded values say. */
    void *b3;
    size_t n3;
    assert_int_equal(e3g_gaussians_serialize_ply(h, &b3, &n3, &err), 0);
    check_stored(b3, n3, h);
    free(b1);
    free(b2);
    free(b3);
    e3g_gaussians_free(h);
    e3g_gaussians_free(g);
}

static void test_ply_writer_rejects(void **state)
{
    (void)state;
    e3g_err err;
    void *buf;
    size_t n;
    e3g_gaussians *g = random_gaussians(4, 0);
    g->pos[7] = NAN;
    assert_int_equal(e3g_gaussians_serialize_ply(g, &buf, &n, &err), -1);
    assert_msg(&err, "gaussian 2", "pos[1]");
    assert_null(buf);
    g->pos[7] = 0;
    g->opacity[3] = 1.5f;
    assert_int_equal(e3g_gaussians_serialize_ply(g, &buf, &n, &err), -1);
    assert_msg(&err, "gaussian 3", "opacity");
    g->opacity[3] = 0.5f;
    memset(g->rot + 4, 0, 4 * sizeof(float));
    assert_int_equal(e3g_gaussians_save_ply(tmp("bad.ply"), g, &err), -1);
    assert_msg(&err, "bad.ply", "gaussian 1: rotation");
    assert_false(e3g_file_exists(tmp("bad.ply")));
    g->rot[4] = 1;
    g->scale[0] = -1;
    assert_int_equal(e3g_gaussians_serialize_ply(g, &buf, &n, &err), -1);
    assert_msg(&err, "gaussian 0", "scale[0]");
    e3g_gaussians_free(g);
}

/* ---- PLY: files written by numpy ---------------------------------------------------------- */

/* Checks loaded Gaussians against the stored values numpy wrote (raw.npz). */
static void check_against_raw(const e3g_gaussians *g, const char *raw_path, int64_t n, int rest)
{
    e3g_err err;
    e3g_npz *z;
    assert_int_equal(e3g_npz_load(raw_path, &z, &err), 0);
    float *x, *dc, *fr, *op, *sc, *rot;
    int64_t s3[2] = {n, 3}, s4[2] = {n, 4}, sr[2] = {n, rest}, s1[1] = {n};
    assert_int_equal(e3g_npz_get_f32(z, "x", 2, s3, &x, &err), 0);
    assert_int_equal(e3g_npz_get_f32(z, "f_dc", 2, s3, &dc, &err), 0);
    assert_int_equal(e3g_npz_get_f32(z, "scale", 2, s3, &sc, &err), 0);
    assert_int_equal(e3g_npz_get_f32(z, "rot", 2, s4, &rot, &err), 0);
    assert_int_equal(e3g_npz_get_f32(z, "f_rest", 2, sr, &fr, &err), 0);
    assert_int_equal(e3g_npz_get_f32(z, "opacity", 1, s1, &op, &err), 0);
    assert_int_equal(g->n, n);
    assert_int_equal(g->sh_rest_count, rest);
    for (int64_t i = 0; i < n; i++) {
        for (int k = 0; k < 3; k++) {
            assert_true(g->pos[3 * i + k] == x[3 * i + k]);
            assert_true(fabs(g->rgb[3 * i + k] - (0.5 + 0.28209479177387814 * dc[3 * i + k])) <
                        1e-6);
            assert_close_rel(g->scale[3 * i + k], exp(sc[3 * i + k]), 1e-6);
        }
        assert_true(fabs(g->opacity[i] - 1 / (1 + exp(-op[i]))) < 1e-7);
        double qn = qnorm(rot + 4 * i);
        for (int k = 0; k < 4; k++)
            assert_true(fabs(g->rot[4 * i + k] - rot[4 * i + k] / qn) < 1e-7);
        for (int r = 0; r < rest; r++)
            assert_true(g->sh_rest[i * rest + r] == fr[i * rest + r]);
    }
    free(x), free(dc), free(fr), free(op), free(sc), free(rot);
    e3g_npz_free(z);
}

static void test_ply_numpy_binary(void **state)
{
    (void)state;
    char args[1024];
    snprintf(args, sizeof args, "'%s' --n 200 --rest 9 --shuffle --extras --faces --seed 3 --raw '%s'",
             tmp("np.ply"), tmp("np_raw.npz"));
    gen_ply(args);
    e3g_gaussians *g;
    e3g_err err;
    if (e3g_gaussians_load_ply(tmp("np.ply"), &g, &err) != 0)
        fail_msg("%s", err.msg);
    check_against_raw(g, tmp("np_raw.npz"), 200, 9);
    e3g_gaussians_free(g);
}

static void test_ply_numpy_ascii(void **state)
{
    (void)state;
    char args[1024];
    snprintf(args, sizeof args, "'%s' --n 40 --rest 3 --ascii --shuffle --extras --faces --seed 4 "
                                "--raw '%s'", tmp("np_ascii.ply"), tmp("np_ascii_raw.npz"));
    gen_ply(args);
    e3g_gaussians *g;
    e3g_err err;
    if (e3g_gaussians_load_ply(tmp("np_ascii.ply"), &g, &err) != 0)
        fail_msg("%s", err.msg);
    check_against_raw(g, tmp("np_ascii_raw.npz"), 40, 3);
    e3g_gaussians_free(g);
    /* The plain Inria layout, no extras. */
    snprintf(args, sizeof args, "'%s' --n 7 --raw '%s'", tmp("plain.ply"), tmp("plain_raw.npz"));
    gen_ply(args);
    assert_int_equal(e3g_gaussians_load_ply(tmp("plain.ply"), &g, &err), 0);
    check_against_raw(g, tmp("plain_raw.npz"), 7, 0);
    assert_null(g->sh_rest);
    e3g_gaussians_free(g);
}

/* ---- PLY: malformed inputs ---------------------------------------------------------------- */

static const char *const inria_props[] = {"x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1",
                                          "f_dc_2", "opacity", "scale_0", "scale_1", "scale_2",
                                          "rot_0", "rot_1", "rot_2", "rot_3"};

/* A binary Inria PLY of n rows with every stored value 0.5 except rot = (1 0 0 0); `rename`
 * (if not NULL) replaces the property name `from` in the header; `format` the format word. */
static unsigned char *make_ply(int n, const char *format, const char *from, const char *to,
                               size_t *len)
{
    char h[2048];
    int w = snprintf(h, sizeof h, "ply\nformat %s 1.0\nelement vertex %d\n", format, n);
    for (size_t i = 0; i < E3G_ARRAY_LEN(inria_props); i++) {
        const char *name = from && strcmp(inria_props[i], from) == 0 ? to : inria_props[i];
        w += snprintf(h + w, sizeof h - (size_t)w, "property float %s\n", name);
    }
    w += snprintf(h + w, sizeof h - (size_t)w, "end_header\n");
    size_t total = (size_t)w + (size_t)n * 17 * 4;
    unsigned char *b = e3g_malloc(total + 64);
    memcpy(b, h, (size_t)w);
    for (int i = 0; i < n; i++)
        for (int k = 0; k < 17; k++) {
            float v = k >= 13 ? (k == 13 ? 1.0f : 0.0f) : 0.5f;
            memcpy(b + w + (size_t)(i * 17 + k) * 4, &v, 4);
        }
    *len = total;
    return b;
}

static size_t header_len(const unsigned char *b)
{
    return (size_t)(strstr((const char *)b, "end_header\n") - (const char *)b) + 11;
}

static void set_value(unsigned char *b, int row, int prop, float v)
{
    memcpy(b + header_len(b) + (size_t)(row * 17 + prop) * 4, &v, 4);
}

static void expect_reject(const unsigned char *b, size_t n, const char *a, const char *c)
{
    e3g_gaussians *g = (e3g_gaussians *)1;
    e3g_err err;
    assert_int_equal(e3g_gaussians_parse_ply(b, n, "bad.ply", &g, &err), -1);
    assert_null(g);
    assert_msg(&err, "bad.ply", a);
    if (c)
        assert_msg(&err, c, NULL);
}

static void test_ply_rejected(void **state)
{
    (void)state;
    size_t n;
    unsigned char *b = make_ply(5, "binary_little_endian", NULL, NULL, &n);
    e3g_gaussians *g;
    e3g_err err;
    assert_int_equal(e3g_gaussians_parse_ply(b, n, "good.ply", &g, &err), 0);
    assert_true(g->n == 5 && fabs(g->opacity[2] - 1 / (1 + exp(-0.5))) < 1e-7);
    e3g_gaussians_free(g);

    expect_reject(b, n - 3, "truncated data", "5 rows x 68 bytes");
    b[n] = 0;
    expect_reject(b, n + 1, "count mismatch", "1 bytes follow");
    set_value(b, 3, 9, NAN);
    expect_reject(b, n, "vertex 3 property 'opacity' is NaN", NULL);
    set_value(b, 3, 9, 0.5f);
    set_value(b, 4, 11, INFINITY);
    expect_reject(b, n, "vertex 4 property 'scale_1' is Inf", NULL);
    set_value(b, 4, 11, 0.5f);
    set_value(b, 4, 10, 200.0f);
    expect_reject(b, n, "vertex 4 property 'scale_0'", "overflows");
    set_value(b, 4, 10, 0.5f);
    set_value(b, 2, 13, 0.0f);
    expect_reject(b, n, "vertex 2: rotation", "zero quaternion");
    set_value(b, 2, 13, 1.0f);
    expect_reject(b, header_len(b) - 5, "without 'end_header'", NULL);
    b[2] = 'x';
    expect_reject(b, n, "bad magic", NULL);
    free(b);

    b = make_ply(5, "binary_little_endian", "scale_2", "scale_9", &n);
    expect_reject(b, n, "missing property 'scale_2'", NULL);
    free(b);
    b = make_ply(5, "binary_big_endian", NULL, NULL, &n);
    expect_reject(b, n, "binary_big_endian is not supported", NULL);
    free(b);
    b = make_ply(5, "binary_little_endian", "nz", "x", &n);
    expect_reject(b, n, "property 'x' declared twice", NULL);
    free(b);
    b = make_ply(5, "binary_little_endian", "nx", "f_rest_1", &n); /* f_rest_0 missing */
    expect_reject(b, n, "f_rest_", "without gaps");
    free(b);

    /* A huge declared count is caught before any allocation. */
    const char *huge = "ply\nformat binary_little_endian 1.0\nelement vertex 4000000000000\n"
                       "property float x\nend_header\n";
    expect_reject((const unsigned char *)huge, strlen(huge), "truncated data", NULL);
    const char *nov = "ply\nformat ascii 1.0\nelement face 0\nproperty list uchar int v\n"
                      "end_header\n";
    expect_reject((const unsigned char *)nov, strlen(nov), "no 'vertex' element", NULL);
    const char *badtype = "ply\nformat ascii 1.0\nelement vertex 1\nproperty half x\nend_header\n";
    expect_reject((const unsigned char *)badtype, strlen(badtype), "malformed property", NULL);

    assert_int_equal(e3g_gaussians_load_ply(tmp("does_not_exist.ply"), &g, &err), -1);
    assert_msg(&err, "does_not_exist.ply", NULL);
}

static void test_ply_ascii_rejected(void **state)
{
    (void)state;
    char h[1024];
    int w = snprintf(h, sizeof h, "ply\nformat ascii 1.0\nelement vertex 2\n");
    for (size_t i = 0; i < E3G_ARRAY_LEN(inria_props); i++)
        w += snprintf(h + w, sizeof h - (size_t)w, "property float %s\n", inria_props[i]);
    snprintf(h + w, sizeof h - (size_t)w, "end_header\n");
    const char *row = "0 0 0 0 0 0 0 0 0 0 0 0 0 1 0 0 0\n";
    char buf[2048];
    e3g_gaussians *g;
    e3g_err err;
    snprintf(buf, sizeof buf, "%s%s%s\n", h, row, row);
    assert_int_equal(e3g_gaussians_parse_ply(buf, strlen(buf), "a.ply", &g, &err), 0);
    assert_true(g->n == 2 && g->opacity[1] == 0.5f && g->scale[0] == 1.0f && g->rgb[0] == 0.5f);
    e3g_gaussians_free(g);
    snprintf(buf, sizeof buf, "%s%s", h, row);
    expect_reject((unsigned char *)buf, strlen(buf), "truncated data", "expected 2 rows");
    snprintf(buf, sizeof buf, "%s%s%s%s", h, row, row, row);
    expect_reject((unsigned char *)buf, strlen(buf), "count mismatch", "line 24");
    snprintf(buf, sizeof buf, "%s%s0 0 0 0 0 0 0 0 0 0 0 0 0 1 0 0\n", h, row);
    expect_reject((unsigned char *)buf, strlen(buf), "too few values", "'rot_3'");
    snprintf(buf, sizeof buf, "%s%s0 0 0 0 0 0 0 0 0 0 0 0 0 1 0 0 0 7\n", h, row);
    expect_reject((unsigned char *)buf, strlen(buf), "count mismatch", "more values");
    snprintf(buf, sizeof buf, "%s%s0 0 0 0 0 0 0 0 0 nan 0 0 0 1 0 0 0\n", h, row);
    expect_reject((unsigned char *)buf, strlen(buf), "vertex 1 property 'opacity' is NaN", NULL);
    snprintf(buf, sizeof buf, "%s%s0 0 0 0 0 0 0 0 0 0 0 0 0 1 0 1e39 0\n", h, row);
    expect_reject((unsigned char *)buf, strlen(buf), "vertex 1 property 'rot_2'", "float range");
    snprintf(buf, sizeof buf, "%s%s0 0 0 0 0 0 zero 0 0 0 0 0 0 1 0 0 0\n", h, row);
    expect_reject((unsigned char *)buf, strlen(buf), "not a number", "'f_dc_0'");
}

/* Random byte flips, insertions of header-ish text and truncations of valid files: the parser
 * must either load or fail with a message naming the file, never read out of bounds (the suite
 * also runs under ASan) or leak. */
static void test_ply_mutations(void **state)
{
    (void)state;
    char args[512];
    snprintf(args, sizeof args, "'%s' --n 6 --rest 3 --ascii --extras --faces --seed 9",
             tmp("mut_a.ply"));
    gen_ply(args);
    snprintf(args, sizeof args, "'%s' --n 6 --rest 3 --extras --faces --shuffle --seed 9",
             tmp("mut_b.ply"));
    gen_ply(args);
    const char *files[] = {tmp("mut_a.ply"), tmp("mut_b.ply")};
    int loaded = 0, failed = 0;
    for (int f = 0; f < 2; f++) {
        char *orig;
        size_t n;
        e3g_err err;
        assert_int_equal(e3g_read_file(files[f], &orig, &n, &err), 0);
        unsigned char *buf = e3g_malloc(n + 64);
        for (int it = 0; it < 1500; it++) {
            memcpy(buf, orig, n);
            size_t len = n;
            int edits = 1 + (int)(t_urand(&g_rng) * 3);
            for (int e = 0; e < edits; e++) {
                size_t at = (size_t)(t_urand(&g_rng) * (double)len);
                double kind = t_urand(&g_rng);
                if (kind < 0.6)
                    buf[at] = (unsigned char)(t_urand(&g_rng) * 256);
                else if (kind < 0.8)
                    buf[at] = "0123456789 \n-."[(int)(t_urand(&g_rng) * 14)];
                else
                    len = at;
            }
            /* Exactly len bytes, so reading past them is an ASan error. */
            unsigned char *exact = e3g_malloc(len + 1);
            memcpy(exact, buf, len);
            e3g_gaussians *g;
            if (e3g_gaussians_parse_ply(exact, len, "mut.ply", &g, &err) == 0) {
                loaded++;
                e3g_gaussians_free(g);
            } else {
                failed++;
                assert_non_null(strstr(err.msg, "mut.ply"));
            }
            free(exact);
        }
        free(buf);
        free(orig);
    }
    assert_true(failed > 1000 && loaded > 10); /* both outcomes exercised */
}

/* ---- camera JSON -------------------------------------------------------------------------- */

static void write_text(const char *path, const char *text)
{
    e3g_err err;
    assert_int_equal(e3g_write_file_atomic(path, text, strlen(text), &err), 0);
}

static void look_at_camera(e3g_camera *cam)
{
    e3g_err err;
    memset(cam, 0, sizeof *cam);
    e3g_camera_intrinsics_fov(cam, 320, 240, 0.8);
    cam->cx = 161.25;
    double eye[3] = {1.3, -0.4, 2.9}, target[3] = {0.1, 0.2, -0.3}, up[3] = {0, 1, 0};
    assert_int_equal(e3g_camera_look_at(cam, eye, target, up, &err), 0);
}

static void test_camera_json_forms(void **state)
{
    (void)state;
    e3g_camera cam, got;
    e3g_err err;
    look_at_camera(&cam);
    /* Exact round trips through both forms, and byte-identical files. */
    for (int form = 0; form < 2; form++) {
        assert_int_equal(e3g_camera_save_json(tmp("cam.json"), &cam, (e3g_camera_form)form, &err),
                         0);
        assert_int_equal(e3g_camera_load_json(tmp("cam.json"), &got, &err), 0);
        assert_true(got.width == 320 && got.height == 240 && got.cx == 161.25 &&
                    got.fx == cam.fx && got.fy == cam.fy && got.cy == cam.cy);
        for (int i = 0; i < 9; i++)
            assert_true(fabs(got.R[i] - cam.R[i]) < 1e-15);
        for (int i = 0; i < 3; i++)
            assert_true(fabs(got.t[i] - cam.t[i]) < 1e-14);
        char *a, *b;
        size_t na, nb;
        assert_int_equal(e3g_read_file(tmp("cam.json"), &a, &na, &err), 0);
        assert_int_equal(e3g_camera_save_json(tmp("cam2.json"), &cam, (e3g_camera_form)form, &err),
                         0);
        assert_int_equal(e3g_read_file(tmp("cam2.json"), &b, &nb, &err), 0);
        assert_true(na == nb && memcmp(a, b, na) == 0);
        assert_non_null(strstr(a, form ? "\"camera_to_world\"" : "\"world_to_camera\""));
        free(a);
        free(b);
    }
    /* A camera-to-world with 6 printed digits (a dataset file): loads, converted, re-orthonormal. */
    double c2w[16];
    e3g_camera_c2w(&cam, c2w);
    char text[2048];
    int w = snprintf(text, sizeof text, "{\"width\": 320, \"height\": 240.0, \"fx\": %.6f, "
                     "\"fy\": %.6f, \"cx\": 160, \"cy\": 120, \"camera_to_world\": [[",
                     cam.fx, cam.fy);
    for (int i = 0; i < 16; i++)
        w += snprintf(text + w, sizeof text - (size_t)w, "%.6f%s", c2w[i],
                      i == 15 ? "]]}" : i % 4 == 3 ? "], [" : ", ");
    write_text(tmp("c2w.json"), text);
    if (e3g_camera_load_json(tmp("c2w.json"), &got, &err) != 0)
        fail_msg("%s", err.msg);
    assert_int_equal(e3g_camera_validate(&got, "c2w", &err), 0);
    double C[3], Cw[3];
    e3g_camera_center(&got, C);
    e3g_camera_center(&cam, Cw);
    for (int i = 0; i < 3; i++)
        assert_true(fabs(C[i] - Cw[i]) < 5e-6);
    for (int i = 0; i < 9; i++)
        assert_true(fabs(got.R[i] - cam.R[i]) < 5e-6);
    /* World-to-camera as given: a point projects where the matrix says. */
    write_text(tmp("w2c.json"), "{\"width\": 64, \"height\": 48, \"fx\": 50, \"fy\": 60, "
               "\"cx\": 32, \"cy\": 24, \"world_to_camera\": [0, 0, -1, 1,  0, 1, 0, 0,  "
               "1, 0, 0, 5,  0, 0, 0, 1]}");
    assert_int_equal(e3g_camera_load_json(tmp("w2c.json"), &got, &err), 0);
    double pw[3] = {-1, 0.5, 0.2}, u, v, z;
    assert_int_equal(e3g_camera_project(&got, pw, &u, &v, &z), 1);
    /* camera point = (-0.2 + 1, 0.5, -1 + 5) = (0.8, 0.5, 4) */
    assert_true(fabs(z - 4) < 1e-12 && fabs(u - (50 * 0.2 + 32)) < 1e-12 &&
                fabs(v - (60 * 0.125 + 24)) < 1e-12);
}

static void expect_camera_reject(const char *body, const char *a, const char *b)
{
    char text[2048];
    snprintf(text, sizeof text, "{%s}", body);
    write_text(tmp("badcam.json"), text);
    e3g_camera cam;
    e3g_err err;
    assert_int_equal(e3g_camera_load_json(tmp("badcam.json"), &cam, &err), -1);
    assert_msg(&err, "badcam.json", a);
    if (b)
        assert_msg(&err, b, NULL);
}

#define INTR "\"width\": 64, \"height\": 48, \"fx\": 50, \"fy\": 50, \"cx\": 32, \"cy\": 24, "
#define EYE "\"world_to_camera\": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]"

static void test_camera_json_rejected(void **state)
{
    (void)state;
    expect_camera_reject(INTR EYE ", \"fxx\": 1", "unknown key 'fxx'", "did you mean");
    expect_camera_reject("\"width\": 64, \"height\": 48, \"fx\": 50, \"cx\": 32, \"cy\": 24, " EYE,
                         "missing key 'fy'", NULL);
    expect_camera_reject(INTR "\"world_to_camera\": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0]",
                         "'world_to_camera'", "got 15 entries");
    expect_camera_reject(INTR "\"world_to_camera\": [1,0,0,0, 0,1,0,0, 0,0,1,\"0\", 0,0,0,1]",
                         "'world_to_camera': entry 11", "got a string");
    expect_camera_reject(INTR "\"world_to_camera\": [1.01,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]",
                         "not a rotation", NULL);
    expect_camera_reject(INTR "\"camera_to_world\": [-1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]",
                         "'camera_to_world'", "det = -1");
    expect_camera_reject(INTR "\"world_to_camera\": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,1,1]",
                         "bottom row", NULL);
    expect_camera_reject(INTR "\"near\": 0.2", "unknown key 'near'", NULL);
    expect_camera_reject("\"width\": 64, \"height\": 48, \"fx\": 50, \"fy\": 50, \"cx\": 32, "
                         "\"cy\": 24", "missing key 'world_to_camera'", NULL);
    expect_camera_reject(INTR EYE ", \"camera_to_world\": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]",
                         "both", NULL);
    expect_camera_reject("\"width\": 0, \"height\": 48, \"fx\": 50, \"fy\": 50, \"cx\": 32, "
                         "\"cy\": 24, " EYE, "key 'width'", NULL);
    expect_camera_reject("\"width\": 64.5, \"height\": 48, \"fx\": 50, \"fy\": 50, \"cx\": 32, "
                         "\"cy\": 24, " EYE, "key 'width'", "whole number");
    expect_camera_reject("\"width\": 64, \"height\": 48, \"fx\": -50, \"fy\": 50, \"cx\": 32, "
                         "\"cy\": 24, " EYE, "key 'fx'", "positive");
    expect_camera_reject("\"width\": 64, \"height\": 48, \"fx\": 50, \"fy\": NaN, \"cx\": 32, "
                         "\"cy\": 24, " EYE, "invalid JSON", NULL);
    write_text(tmp("badcam.json"), "[1, 2]");
    e3g_camera cam;
    e3g_err err;
    assert_int_equal(e3g_camera_load_json(tmp("badcam.json"), &cam, &err), -1);
    assert_msg(&err, "badcam.json", "expected a JSON object");
    assert_int_equal(e3g_camera_load_json(tmp("nope.json"), &cam, &err), -1);
    assert_msg(&err, "nope.json", NULL);
}

/* A file of several views in the views stage's layout (extra keys per entry), picked by index
 * and by file name; a bare array works too. */
static void test_camera_json_views(void **state)
{
    (void)state;
    e3g_camera cams[3], got;
    e3g_err err;
    json_t *root = json_object(), *list = json_array();
    for (int k = 0; k < 3; k++) {
        look_at_camera(&cams[k]);
        cams[k].fx += k; /* tell them apart */
        json_t *v = e3g_camera_to_json(&cams[k], E3G_CAMERA_C2W);
        char name[16];
        snprintf(name, sizeof name, "%02d_1.png", k);
        json_object_set_new(v, "file", json_string(name));
        json_object_set_new(v, "azimuth", json_real(0.3 * k));
        json_array_append_new(list, v);
    }
    json_object_set_new(root, "identity", json_string("0001"));
    json_object_set_new(root, "views", list);
    assert_int_equal(json_dump_file(root, tmp("views.json"), JSON_REAL_PRECISION(17)), 0);
    assert_int_equal(json_dump_file(list, tmp("list.json"), JSON_REAL_PRECISION(17)), 0);
    json_decref(root);
    assert_int_equal(e3g_camera_load_json_view(tmp("views.json"), "2", &got, &err), 0);
    assert_true(got.fx == cams[2].fx && fabs(got.t[1] - cams[2].t[1]) < 1e-14);
    assert_int_equal(e3g_camera_load_json_view(tmp("views.json"), "01_1.png", &got, &err), 0);
    assert_true(got.fx == cams[1].fx);
    assert_int_equal(e3g_camera_load_json_view(tmp("list.json"), "0", &got, &err), 0);
    assert_true(got.fx == cams[0].fx);
    assert_int_equal(e3g_camera_load_json_view(tmp("views.json"), "3", &got, &err), -1);
    assert_msg(&err, "views.json: no view '3'", "0..2");
    assert_int_equal(e3g_camera_load_json_view(tmp("views.json"), "05_1.png", &got, &err), -1);
    assert_msg(&err, "views.json", "no view '05_1.png'");
    /* A single-camera file is not a views file, and a views file is not one camera. */
    write_text(tmp("one.json"), "{" INTR EYE "}");
    assert_int_equal(e3g_camera_load_json_view(tmp("one.json"), "0", &got, &err), -1);
    assert_msg(&err, "one.json", "'views' array");
    assert_int_equal(e3g_camera_load_json(tmp("views.json"), &got, &err), -1);
    assert_msg(&err, "views.json", "unknown key");
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_quat_matrix),
        cmocka_unit_test(test_quat_from_matrix),
        cmocka_unit_test(test_axis_angle),
        cmocka_unit_test(test_quat_mul),
        cmocka_unit_test(test_alloc),
        cmocka_unit_test(test_ply_roundtrip),
        cmocka_unit_test(test_ply_writer_rejects),
        cmocka_unit_test(test_ply_numpy_binary),
        cmocka_unit_test(test_ply_numpy_ascii),
        cmocka_unit_test(test_ply_rejected),
        cmocka_unit_test(test_ply_ascii_rejected),
        cmocka_unit_test(test_ply_mutations),
        cmocka_unit_test(test_camera_json_forms),
        cmocka_unit_test(test_camera_json_rejected),
        cmocka_unit_test(test_camera_json_views),
    };
    return cmocka_run_group_tests(tests, group_setup, group_teardown);
}

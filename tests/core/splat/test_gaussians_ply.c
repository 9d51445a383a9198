/* test_gaussians_ply.c — unit tests of core/splat/gaussians_ply.c (Inria 3DGS PLY): round trip,
 * files written by NumPy (binary and ASCII, checked against the raw values), and every kind of
 * malformed header or body rejected with a message naming it. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "fsutil.h"
#include "gaussians.h"
#include "gaussians_ply.h"
#include "npy.h"
#include "testassert.h"
#include "testutil.h"

#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static t_rng g_rng = {0x243F6A8885A308D3ull};

/* ---- helpers ------------------------------------------------------------------------------ */

static char g_dir[64];

static const char *tmp(const char *name) { return t_path(g_dir, name); }

static int group_setup(void **state)
{
    (void)state;
    return t_tmpdir(g_dir, sizeof g_dir, "test_gaussians_ply");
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
        t_random_quat(&g_rng, q);
        double nq = t_qnorm(q);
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
            t_assert_close_rel(lo, log(o / (1 - o)), 3e-7);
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
            t_assert_close_rel(h->scale[3 * i + k], g->scale[3 * i + k], 1e-5);
        }
        for (int k = 0; k < 4; k++)
            assert_true(fabs(h->rot[4 * i + k] - g->rot[4 * i + k]) < 1e-6);
        if (i >= 2) /* logit loses relative precision of 1 - o near 1: compare 1 - o */
            t_assert_close_rel(1 - h->opacity[i], 1 - g->opacity[i], 1e-4);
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
    t_assert_msg(&err, "gaussian 2", "pos[1]");
    assert_null(buf);
    g->pos[7] = 0;
    g->opacity[3] = 1.5f;
    assert_int_equal(e3g_gaussians_serialize_ply(g, &buf, &n, &err), -1);
    t_assert_msg(&err, "gaussian 3", "opacity");
    g->opacity[3] = 0.5f;
    memset(g->rot + 4, 0, 4 * sizeof(float));
    assert_int_equal(e3g_gaussians_save_ply(tmp("bad.ply"), g, &err), -1);
    t_assert_msg(&err, "bad.ply", "gaussian 1: rotation");
    assert_false(e3g_file_exists(tmp("bad.ply")));
    g->rot[4] = 1;
    g->scale[0] = -1;
    assert_int_equal(e3g_gaussians_serialize_ply(g, &buf, &n, &err), -1);
    t_assert_msg(&err, "gaussian 0", "scale[0]");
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
            t_assert_close_rel(g->scale[3 * i + k], exp(sc[3 * i + k]), 1e-6);
        }
        assert_true(fabs(g->opacity[i] - 1 / (1 + exp(-op[i]))) < 1e-7);
        double qn = t_qnorm(rot + 4 * i);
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
    t_assert_msg(&err, "bad.ply", a);
    if (c)
        t_assert_msg(&err, c, NULL);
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
    t_assert_msg(&err, "does_not_exist.ply", NULL);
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

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_ply_roundtrip),
        cmocka_unit_test(test_ply_writer_rejects),
        cmocka_unit_test(test_ply_numpy_binary),
        cmocka_unit_test(test_ply_numpy_ascii),
        cmocka_unit_test(test_ply_rejected),
        cmocka_unit_test(test_ply_ascii_rejected),
        cmocka_unit_test(test_ply_mutations),
    };
    return cmocka_run_group_tests(tests, group_setup, group_teardown);
}

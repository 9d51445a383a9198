/* test_npy.c — the npy/npz reader and writer against files numpy writes (fixtures made by
 * tests/fixtures/make_npy_fixtures.py through $E3G_PYTHON), numpy reading what we write, byte
 * determinism, the typed getters, and clean errors on truncated, corrupt and hostile input.
 * Expected values come from one formula per dtype (see the fixture script), computed here
 * independently of the code under test. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>

#include "fsutil.h"
#include "npy.h"
#include "npy_internal.h"
#include "testutil.h"

static char tmpdir[256];
static char fixdir[300];
static int fixtures_ok;
static char fixtures_why[512];

/* ------------------------------------------------------------------ helpers */

static const char *tmp_path(char *buf, size_t cap, const char *name)
{
    snprintf(buf, cap, "%s/%s", tmpdir, name);
    return buf;
}

static const char *fix_path(char *buf, size_t cap, const char *name)
{
    snprintf(buf, cap, "%s/%s", fixdir, name);
    return buf;
}

/* Runs the fixture script with a mode and a directory; returns its exit status (-1: no run). */
static int run_python(const char *mode, const char *dir)
{
    const char *py = getenv("E3G_PYTHON");
    const char *root = getenv("E3G_SOURCE_ROOT");
    char cmd[2048];
    if (!py || !*py)
        py = "/usr/bin/python3";
    if (!root)
        return -1;
    snprintf(cmd, sizeof cmd, "'%s' '%s/tests/fixtures/make_npy_fixtures.py' %s '%s'", py, root,
             mode, dir);
    int st = system(cmd);
    if (st == -1 || !WIFEXITED(st))
        return -1;
    return WEXITSTATUS(st);
}

#define REQUIRE_NUMPY()                                                                   \
    do {                                                                                  \
        if (!fixtures_ok)                                                                 \
            fail_msg("numpy fixtures unavailable: %s", fixtures_why);                     \
    } while (0)

/* The half bit pattern of x, for the small multiples of 0.5 of the formula (|x| < 2048, exact in
 * half), written independently of npy.c's encoder: sign, exponent of the leading bit, and the 10
 * bits below it. */
static uint16_t half_bits(double x)
{
    uint16_t sign = x < 0 ? 0x8000 : 0;
    double a = x < 0 ? -x : x;
    if (a == 0)
        return sign;
    int e = 0;
    while (a >= 2) { a /= 2; e++; }
    while (a < 1) { a *= 2; e--; }
    return (uint16_t)(sign | (e + 15) << 10 | (int)((a - 1) * 1024));
}

/* The value formula of the fixture script, element i of dtype t, written into dst. */
static void formula(e3g_dtype t, int64_t i, void *dst)
{
    switch (t) {
    case E3G_F4: { float v = (float)(i * 0.5 - 3); memcpy(dst, &v, 4); break; }
    case E3G_F8: { double v = i * 0.5 - 3; memcpy(dst, &v, 8); break; }
    case E3G_I4: { int32_t v = (int32_t)(i * 7 - 50); memcpy(dst, &v, 4); break; }
    case E3G_I8: { int64_t v = (i - 5) * INT64_C(1000000007000); memcpy(dst, &v, 8); break; }
    case E3G_U4: { uint32_t v = (uint32_t)(4000000000u + 3 * i); memcpy(dst, &v, 4); break; }
    case E3G_U8: {
        uint64_t v = UINT64_C(18000000000000000000) + 3 * (uint64_t)i;
        memcpy(dst, &v, 8);
        break;
    }
    case E3G_U1: { uint8_t v = (uint8_t)((i * 37) % 256); memcpy(dst, &v, 1); break; }
    case E3G_B1: { uint8_t v = i % 3 == 0; memcpy(dst, &v, 1); break; }
    case E3G_F2: { uint16_t v = half_bits(i * 0.5 - 3); memcpy(dst, &v, 2); break; }
    case E3G_U2: { uint16_t v = (uint16_t)((i * 4099 + 7) % 65536); memcpy(dst, &v, 2); break; }
    }
}

/* An array filled with the formula. */
static void make_formula(e3g_array *a, const char *name, e3g_dtype t, int ndim,
                         const int64_t *shape)
{
    e3g_array_init(a, name, t, ndim, shape);
    size_t es = e3g_dtype_size(t);
    for (int64_t i = 0; i < a->count; i++)
        formula(t, i, (uint8_t *)a->data + i * es);
}

/* Asserts a holds dtype t, the given shape and the formula values. */
static void check_formula(const e3g_array *a, e3g_dtype t, int ndim, const int64_t *shape)
{
    assert_int_equal(a->dtype, t);
    assert_int_equal(a->ndim, ndim);
    int64_t count = 1;
    for (int i = 0; i < ndim; i++) {
        assert_int_equal(a->shape[i], shape[i]);
        count *= shape[i];
    }
    assert_int_equal(a->count, count);
    size_t es = e3g_dtype_size(t);
    for (int64_t i = 0; i < count; i++) {
        uint8_t want[8];
        formula(t, i, want);
        if (memcmp((const uint8_t *)a->data + i * es, want, es) != 0)
            fail_msg("array '%s' element %lld differs from the formula", a->name, (long long)i);
    }
}

static void assert_contains(const char *msg, const char *part)
{
    if (!strstr(msg, part))
        fail_msg("message \"%s\" does not contain \"%s\"", msg, part);
}

static const e3g_dtype all_dtypes[] = {E3G_F4, E3G_F8, E3G_I4, E3G_U4, E3G_I8,
                                       E3G_U8, E3G_U1, E3G_B1, E3G_F2, E3G_U2};
static const char *const dtype_codes[] = {"f4", "f8", "i4", "u4", "i8",
                                          "u8", "u1", "b1", "f2", "u2"};

/* Builds .npy bytes from a literal header text (padded by us) and raw data. */
static uint8_t *npy_bytes(const char *header, int version, const void *data, size_t dn,
                          size_t *n)
{
    size_t hl = strlen(header), pre = version == 1 ? 10 : 12;
    uint8_t *b = malloc(pre + hl + dn);
    memcpy(b, "\x93NUMPY", 6);
    b[6] = (uint8_t)version;
    b[7] = 0;
    if (version == 1) {
        b[8] = (uint8_t)hl;
        b[9] = (uint8_t)(hl >> 8);
    } else {
        for (int i = 0; i < 4; i++)
            b[8 + i] = (uint8_t)(hl >> (8 * i));
    }
    memcpy(b + pre, header, hl);
    if (dn)
        memcpy(b + pre + hl, data, dn);
    *n = pre + hl + dn;
    return b;
}

static int parse_header_text(const char *header, const void *data, size_t dn, e3g_array *a,
                             e3g_err *err)
{
    size_t n;
    uint8_t *b = npy_bytes(header, 1, data, dn, &n);
    int rc = e3g_npy_parse(b, n, "hdr.npy", "hdr", a, err);
    free(b);
    return rc;
}

static int group_setup(void **state)
{
    (void)state;
    if (t_tmpdir(tmpdir, sizeof tmpdir, "test_npy") != 0)
        return -1;
    snprintf(fixdir, sizeof fixdir, "%s/numpy", tmpdir);
    e3g_err err;
    if (e3g_mkdirs(fixdir, &err) != 0)
        return -1;
    int st = run_python("gen", fixdir);
    fixtures_ok = st == 0;
    if (!fixtures_ok)
        snprintf(fixtures_why, sizeof fixtures_why,
                 "'%s tests/fixtures/make_npy_fixtures.py gen' %s (needs /usr/bin/python3 with "
                 "numpy, and E3G_SOURCE_ROOT set)",
                 getenv("E3G_PYTHON") ? getenv("E3G_PYTHON") : "/usr/bin/python3",
                 st < 0 ? "could not run" : "failed");
    return 0;
}

static int group_teardown(void **state)
{
    (void)state;
    t_rmtree(tmpdir);
    return 0;
}

/* ------------------------------------------------------------------ files numpy wrote */

static void test_numpy_npy_dtypes_orders(void **state)
{
    (void)state;
    REQUIRE_NUMPY();
    static const char *const kinds[] = {"c", "f2", "f3"};
    const int64_t s2[] = {3, 4}, s3[] = {2, 3, 4};
    for (size_t d = 0; d < E3G_ARRAY_LEN(all_dtypes); d++) {
        for (size_t k = 0; k < 3; k++) {
            char name[64], path[512];
            e3g_array a;
            e3g_err err;
            snprintf(name, sizeof name, "%s_%s.npy", kinds[k], dtype_codes[d]);
            if (e3g_npy_load(fix_path(path, sizeof path, name), &a, &err) != 0)
                fail_msg("%s", err.msg);
            snprintf(name, sizeof name, "%s_%s", kinds[k], dtype_codes[d]);
            assert_string_equal(a.name, name);
            check_formula(&a, all_dtypes[d], k == 2 ? 3 : 2, k == 2 ? s3 : s2);
            e3g_array_free(&a);
        }
    }
}

static void load_check(const char *file, e3g_dtype t, int ndim, const int64_t *shape)
{
    char path[512];
    e3g_array a;
    e3g_err err;
    if (e3g_npy_load(fix_path(path, sizeof path, file), &a, &err) != 0)
        fail_msg("%s", err.msg);
    check_formula(&a, t, ndim, shape);
    e3g_array_free(&a);
}

static void test_numpy_npy_special(void **state)
{
    (void)state;
    REQUIRE_NUMPY();
    const int64_t s4[] = {2, 3, 4, 5}, tall[] = {1000, 3}, wide[] = {70, 45}, one[] = {5};
    const int64_t e1[] = {0}, e2[] = {3, 0}, ef[] = {0, 5}, v[] = {3, 4};
    load_check("f4d_f8.npy", E3G_F8, 4, s4);
    load_check("ftall_f4.npy", E3G_F4, 2, tall);
    load_check("fwide_u1.npy", E3G_U1, 2, wide);
    load_check("scalar_f8.npy", E3G_F8, 0, NULL);
    load_check("scalar_i8.npy", E3G_I8, 0, NULL);
    load_check("one_u8.npy", E3G_U8, 1, one);
    load_check("empty_f4.npy", E3G_F4, 1, e1);
    load_check("empty2_i4.npy", E3G_I4, 2, e2);
    load_check("emptyf_f8.npy", E3G_F8, 2, ef);
    load_check("v1_f4.npy", E3G_F4, 2, v);
    load_check("v2_f4.npy", E3G_F4, 2, v);
    load_check("v3_f4.npy", E3G_F4, 2, v);
}

static void expect_load_error(const char *file, const char *part)
{
    char path[512];
    e3g_array a;
    e3g_err err;
    fix_path(path, sizeof path, file);
    assert_int_equal(e3g_npy_load(path, &a, &err), -1);
    assert_null(a.data);
    assert_contains(err.msg, path);
    assert_contains(err.msg, part);
}

static void test_numpy_npy_rejected(void **state)
{
    (void)state;
    REQUIRE_NUMPY();
    expect_load_error("bigendian.npy", "big-endian dtype '>f4'");
    expect_load_error("object.npy", "object");
    expect_load_error("object.npy", "array 'object'");
    expect_load_error("complex.npy", "unsupported dtype '<c8'");
}

/* The content of the fixture npz files (npz_content() in the script). */
static void check_npz_content(const e3g_npz *z)
{
    const int64_t sa[] = {3, 4}, sb[] = {5}, sc[] = {2, 3, 4}, sd[] = {7}, se[] = {0, 3},
                  sbig[] = {1000, 300};
    assert_int_equal(z->count, 7);
    check_formula(e3g_npz_get(z, "a"), E3G_F4, 2, sa);
    check_formula(e3g_npz_get(z, "b"), E3G_I8, 1, sb);
    check_formula(e3g_npz_get(z, "c"), E3G_U1, 3, sc);
    check_formula(e3g_npz_get(z, "d"), E3G_B1, 1, sd);
    check_formula(e3g_npz_get(z, "s"), E3G_F8, 0, NULL);
    check_formula(e3g_npz_get(z, "e"), E3G_F4, 2, se);
    check_formula(e3g_npz_get(z, "big"), E3G_F8, 2, sbig);
    assert_string_equal(z->arrays[0].name, "a"); /* entry order kept */
    assert_int_equal(z->skipped_count, 0);
}

static void test_numpy_npz(void **state)
{
    (void)state;
    REQUIRE_NUMPY();
    static const char *const files[] = {"savez.npz", "savez_compressed.npz", "zip64.npz"};
    for (size_t i = 0; i < 3; i++) {
        char path[512];
        e3g_npz *z;
        e3g_err err;
        if (e3g_npz_load(fix_path(path, sizeof path, files[i]), &z, &err) != 0)
            fail_msg("%s", err.msg);
        assert_string_equal(z->path, path);
        check_npz_content(z);
        e3g_npz_free(z);
    }
}

static void test_numpy_npz_objects(void **state)
{
    (void)state;
    REQUIRE_NUMPY();
    char path[512];
    e3g_npz *z;
    e3g_err err;
    if (e3g_npz_load(fix_path(path, sizeof path, "objects.npz"), &z, &err) != 0)
        fail_msg("%s", err.msg);
    const int64_t sn[] = {4}, sm[] = {2, 2};
    assert_int_equal(z->count, 2);
    check_formula(e3g_npz_get(z, "nums"), E3G_I4, 1, sn);
    check_formula(e3g_npz_get(z, "more"), E3G_F8, 2, sm);
    assert_null(e3g_npz_get(z, "obj"));
    assert_int_equal(z->skipped_count, 4);
    assert_string_equal(z->skipped[0], "obj");
    assert_string_equal(z->skipped[1], "gender");   /* numpy strings: skipped like objects */
    assert_string_equal(z->skipped[2], "kind");
    assert_string_equal(z->skipped[3], "README.txt");
    double *v = (double *)1;
    int64_t shape[1] = {-1};
    assert_int_equal(e3g_npz_get_f64(z, "obj", 1, shape, &v, &err), -1);
    assert_null(v);
    assert_contains(err.msg, path);
    assert_contains(err.msg, "array 'obj': expected a numeric dtype, got object");
    e3g_npz_free(z);
}

/* ------------------------------------------------------------------ our writer, numpy reader */

/* The arrays of the round trip (content in check() of the script). */
static e3g_npz *roundtrip_content(void)
{
    e3g_npz *z = e3g_npz_new();
    const int64_t s[] = {3, 4}, se[] = {0, 3}, sl[] = {20000};
    for (size_t d = 0; d < E3G_ARRAY_LEN(all_dtypes); d++) {
        e3g_array a;
        make_formula(&a, dtype_codes[d], all_dtypes[d], 2, s);
        e3g_npz_take(z, &a);
        assert_null(a.data);
    }
    e3g_array a;
    make_formula(&a, "scalar", E3G_F8, 0, NULL);
    e3g_npz_take(z, &a);
    make_formula(&a, "empty", E3G_F4, 2, se);
    e3g_npz_take(z, &a);
    make_formula(&a, "long", E3G_F8, 1, sl);
    e3g_npz_take(z, &a);
    return z;
}

static void save_single(const char *file, e3g_dtype t, int ndim, const int64_t *shape)
{
    char path[512];
    e3g_array a;
    e3g_err err;
    make_formula(&a, file, t, ndim, shape);
    if (e3g_npy_save(tmp_path(path, sizeof path, file), &a, &err) != 0)
        fail_msg("%s", err.msg);
    e3g_array_free(&a);
    /* and our reader agrees */
    if (e3g_npy_load(path, &a, &err) != 0)
        fail_msg("%s", err.msg);
    check_formula(&a, t, ndim, shape);
    e3g_array_free(&a);
}

static void test_roundtrip_numpy(void **state)
{
    (void)state;
    const int64_t s[] = {3, 4}, s1[] = {5}, se[] = {0, 7}, s5[] = {2, 1, 3, 1, 2};
    char path[512], name[64];
    e3g_err err;
    for (size_t d = 0; d < E3G_ARRAY_LEN(all_dtypes); d++) {
        snprintf(name, sizeof name, "ours_%s.npy", dtype_codes[d]);
        save_single(name, all_dtypes[d], 2, s);
    }
    save_single("ours_0d.npy", E3G_F8, 0, NULL);
    save_single("ours_1d.npy", E3G_I4, 1, s1);
    save_single("ours_empty.npy", E3G_U1, 2, se);
    save_single("ours_5d.npy", E3G_F4, 5, s5);

    e3g_npz *z = roundtrip_content();
    static const char *const files[] = {"ours_stored.npz", "ours_deflated.npz", "ours_zip64.npz"};
    for (int i = 0; i < 3; i++) {
        if (i == 2)
            e3g_npz_set_zip64_limit_for_tests(1);
        int rc = e3g_npz_save(z, tmp_path(path, sizeof path, files[i]), i == 1, &err);
        e3g_npz_set_zip64_limit_for_tests(0);
        if (rc != 0)
            fail_msg("%s", err.msg);
        e3g_npz *back;
        if (e3g_npz_load(path, &back, &err) != 0)
            fail_msg("%s", err.msg);
        assert_int_equal(back->count, z->count);
        for (int k = 0; k < z->count; k++) {
            const e3g_array *a = &z->arrays[k], *b = &back->arrays[k];
            assert_string_equal(a->name, b->name);
            check_formula(b, a->dtype, a->ndim, a->shape);
        }
        e3g_npz_free(back);
    }
    e3g_npz_free(z);
    REQUIRE_NUMPY();
    assert_int_equal(run_python("check", tmpdir), 0);
}

static int files_equal(const char *p, const char *q)
{
    char *a, *b;
    size_t na, nb;
    e3g_err err;
    if (e3g_read_file(p, &a, &na, &err) != 0)
        fail_msg("%s", err.msg);
    if (e3g_read_file(q, &b, &nb, &err) != 0)
        fail_msg("%s", err.msg);
    int eq = na == nb && memcmp(a, b, na) == 0;
    free(a);
    free(b);
    return eq;
}

static void test_deterministic(void **state)
{
    (void)state;
    char p1[512], p2[512];
    e3g_err err;
    for (int deflate = 0; deflate <= 1; deflate++) {
        e3g_npz *z1 = roundtrip_content(), *z2 = roundtrip_content();
        assert_int_equal(e3g_npz_save(z1, tmp_path(p1, sizeof p1, "det1.npz"), deflate, &err), 0);
        assert_int_equal(e3g_npz_save(z2, tmp_path(p2, sizeof p2, "det2.npz"), deflate, &err), 0);
        assert_true(files_equal(p1, p2));
        /* saving again over an existing file gives the same bytes too */
        assert_int_equal(e3g_npz_save(z1, p2, deflate, &err), 0);
        assert_true(files_equal(p1, p2));
        e3g_npz_free(z1);
        e3g_npz_free(z2);
    }
    /* serialize == what save writes */
    e3g_array a;
    const int64_t s[] = {4, 5};
    make_formula(&a, "x", E3G_I8, 2, s);
    void *buf;
    size_t n;
    assert_int_equal(e3g_npy_serialize(&a, &buf, &n, &err), 0);
    assert_int_equal(n % 64, (4 * 5 * 8) % 64); /* header padded to 64 */
    assert_int_equal(e3g_write_file_atomic(tmp_path(p1, sizeof p1, "ser.npy"), buf, n, &err), 0);
    assert_int_equal(e3g_npy_save(tmp_path(p2, sizeof p2, "sav.npy"), &a, &err), 0);
    assert_true(files_equal(p1, p2));
    free(buf);
    e3g_array_free(&a);
}

/* ------------------------------------------------------------------ getters */

static void test_getters(void **state)
{
    (void)state;
    e3g_npz *z = e3g_npz_new();
    e3g_err err;
    const int64_t sw[] = {10475, 54}, s3[] = {2, 3};
    e3g_array w;
    e3g_array_init(&w, "weights", E3G_F4, 2, sw);
    e3g_npz_take(z, &w);
    snprintf(z->path, sizeof z->path, "model.npz");

    float *f = NULL;
    int64_t want[2] = {10475, 55};
    assert_int_equal(e3g_npz_get_f32(z, "weights", 2, want, &f, &err), -1);
    assert_string_equal(err.msg, "model.npz: array 'weights': expected shape (10475,55), got "
                                 "(10475,54)");
    int64_t want1[1] = {-1};
    assert_int_equal(e3g_npz_get_f32(z, "weights", 1, want1, &f, &err), -1);
    assert_string_equal(err.msg, "model.npz: array 'weights': expected shape (any,), got "
                                 "(10475,54)");
    assert_int_equal(e3g_npz_get_f32(z, "shapedirs", 2, want, &f, &err), -1);
    assert_string_equal(err.msg, "model.npz: missing array 'shapedirs'");
    int64_t any[2] = {-1, 54};
    assert_int_equal(e3g_npz_get_f32(z, "weights", 2, any, &f, &err), 0);
    assert_int_equal(any[0], 10475);
    assert_non_null(f);
    free(f);

    /* every dtype converts to every getter type, exactly for these small whole values */
    for (size_t d = 0; d < E3G_ARRAY_LEN(all_dtypes); d++) {
        e3g_array a;
        e3g_array_init(&a, "v", all_dtypes[d], 2, s3);
        for (int i = 0; i < 6; i++) {
            uint8_t *p = (uint8_t *)a.data + i * e3g_dtype_size(a.dtype);
            int v = all_dtypes[d] == E3G_B1 ? i % 2 : i * 3;
            switch (a.dtype) {
            case E3G_F4: { float x = (float)v; memcpy(p, &x, 4); break; }
            case E3G_F8: { double x = v; memcpy(p, &x, 8); break; }
            case E3G_I4: case E3G_U4: { int32_t x = v; memcpy(p, &x, 4); break; }
            case E3G_I8: case E3G_U8: { int64_t x = v; memcpy(p, &x, 8); break; }
            case E3G_U1: case E3G_B1: *p = (uint8_t)v; break;
            case E3G_F2: { uint16_t x = half_bits(v); memcpy(p, &x, 2); break; }
            case E3G_U2: { uint16_t x = (uint16_t)v; memcpy(p, &x, 2); break; }
            }
        }
        e3g_npz_take(z, &a);
        int64_t s[2] = {2, 3};
        double *o64;
        float *o32;
        int32_t *i32;
        int64_t *i64;
        assert_int_equal(e3g_npz_get_f64(z, "v", 2, s, &o64, &err), 0);
        assert_int_equal(e3g_npz_get_f32(z, "v", 2, s, &o32, &err), 0);
        assert_int_equal(e3g_npz_get_i32(z, "v", 2, s, &i32, &err), 0);
        assert_int_equal(e3g_npz_get_i64(z, "v", 2, s, &i64, &err), 0);
        for (int i = 0; i < 6; i++) {
            int v = all_dtypes[d] == E3G_B1 ? i % 2 : i * 3;
            assert_true(o64[i] == v && o32[i] == v && i32[i] == v && i64[i] == v);
        }
        free(o64);
        free(o32);
        free(i32);
        free(i64);
    }

    /* integer fetches refuse fractions, NaN and out-of-range values, naming the element */
    const int64_t s1[] = {3};
    double frac[] = {1, 2, 2.5};
    e3g_npz_add_f64(z, "frac", E3G_F8, frac, 1, s1);
    int64_t s[1] = {3};
    int32_t *i32 = (int32_t *)1;
    int64_t *i64_;
    assert_int_equal(e3g_npz_get_i32(z, "frac", 1, s, &i32, &err), -1);
    assert_null(i32);
    assert_string_equal(err.msg, "model.npz: array 'frac': element 2 is 2.5, expected a whole "
                                 "number that fits int32 (dtype <f8)");
    e3g_npz_add_f64(z, "frac2", E3G_F2, frac, 1, s1);
    assert_int_equal(e3g_npz_get_i64(z, "frac2", 1, s, &i64_, &err), -1);
    assert_string_equal(err.msg, "model.npz: array 'frac2': element 2 is 2.5, expected a whole "
                                 "number that fits int64 (dtype <f2)");
    double big[] = {0, 3e9, 1};
    e3g_npz_add_f64(z, "big", E3G_F8, big, 1, s1);
    assert_int_equal(e3g_npz_get_i32(z, "big", 1, s, &i32, &err), -1);
    assert_contains(err.msg, "element 1 is 3000000000");
    int64_t *i64;
    assert_int_equal(e3g_npz_get_i64(z, "big", 1, s, &i64, &err), 0);
    assert_true(i64[1] == 3000000000LL);
    free(i64);
    double nan[] = {0, 0, 0.0 / 0.0};
    e3g_npz_add_f64(z, "nan", E3G_F4, nan, 1, s1);
    assert_int_equal(e3g_npz_get_i64(z, "nan", 1, s, &i64, &err), -1);
    assert_contains(err.msg, "element 2 is");
    assert_contains(err.msg, "nan, expected a whole number");
    double pow63[] = {0, 9223372036854775808.0, 0};
    e3g_npz_add_f64(z, "pow63", E3G_F8, pow63, 1, s1);
    assert_int_equal(e3g_npz_get_i64(z, "pow63", 1, s, &i64, &err), -1);
    e3g_array u;
    e3g_array_init(&u, "u64", E3G_U8, 1, s1);
    ((uint64_t *)u.data)[1] = UINT64_C(9223372036854775808);
    e3g_npz_take(z, &u);
    assert_int_equal(e3g_npz_get_i64(z, "u64", 1, s, &i64, &err), -1);
    assert_contains(err.msg, "element 1 is 9223372036854775808");
    e3g_array_init(&u, "i64", E3G_I8, 1, s1);
    ((int64_t *)u.data)[0] = -2147483649LL;
    e3g_npz_take(z, &u);
    assert_int_equal(e3g_npz_get_i32(z, "i64", 1, s, &i32, &err), -1);
    assert_contains(err.msg, "element 0 is -2147483649");
    ((int64_t *)e3g_npz_get(z, "i64")->data)[0] = -2147483648LL;
    assert_int_equal(e3g_npz_get_i32(z, "i64", 1, s, &i32, &err), 0);
    assert_int_equal(i32[0], INT32_MIN);
    free(i32);
    e3g_npz_free(z);
}

/* Half precision: every bit pattern numpy wrote decodes to numpy's own double value; encoding
 * gives every half back, rounds the midpoints between neighbours to the even one and points just
 * off them to the nearer one, overflows to inf past 65520 and underflows by the same rule. */
static void test_half(void **state)
{
    (void)state;
    for (uint32_t h = 0; h < 0x10000; h++) {
        double v = e3g_half_to_double((uint16_t)h);
        int nan = (h & 0x7c00) == 0x7c00 && (h & 0x3ff);
        uint16_t back = e3g_half_from_double(v);
        if (nan ? !(v != v) || (back & 0x7c00) != 0x7c00 || !(back & 0x3ff) : back != h)
            fail_msg("half 0x%04x: decoded %.17g, encoded back 0x%04x", h, v, back);
        if (nan || (h & 0x7fff) >= 0x7bff)
            continue; /* the next pattern is not the next larger finite half */
        double w = e3g_half_to_double((uint16_t)(h + 1)), mid = (v + w) / 2;
        uint16_t even = (h & 1) ? (uint16_t)(h + 1) : (uint16_t)h;
        if (e3g_half_from_double(mid) != even ||
            e3g_half_from_double(mid + (w - v) * 1e-6) != h + 1 ||
            e3g_half_from_double(mid - (w - v) * 1e-6) != h)
            fail_msg("half 0x%04x: rounding near the midpoint %.17g is wrong", h, mid);
    }
    assert_int_equal(e3g_half_from_double(65519.99), 0x7bff);
    assert_int_equal(e3g_half_from_double(65520.0), 0x7c00);
    assert_int_equal(e3g_half_from_double(-1e300), 0xfc00);
    assert_int_equal(e3g_half_from_double(0x1p-25), 0x0000);
    assert_int_equal(e3g_half_from_double(0x1.0001p-25), 0x0001);
    assert_int_equal(e3g_half_from_double(-0x1p-1074), 0x8000);
    assert_int_equal(e3g_half_from_double(0x1.8p-24), 0x0002); /* 1.5 units: tie to even 2 */

    REQUIRE_NUMPY();
    char path[512];
    e3g_array f2, f8;
    e3g_err err;
    if (e3g_npy_load(fix_path(path, sizeof path, "halves_f2.npy"), &f2, &err) != 0 ||
        e3g_npy_load(fix_path(path, sizeof path, "halves_f8.npy"), &f8, &err) != 0)
        fail_msg("%s", err.msg);
    assert_int_equal(f2.dtype, E3G_F2);
    e3g_npz *z = e3g_npz_new();
    e3g_npz_take(z, &f2);
    int64_t s[1] = {-1};
    double *got;
    float *got32;
    assert_int_equal(e3g_npz_get_f64(z, "halves_f2", 1, s, &got, &err), 0);
    assert_int_equal(e3g_npz_get_f32(z, "halves_f2", 1, s, &got32, &err), 0);
    assert_int_equal(s[0], 65536);
    const double *want = f8.data;
    for (int i = 0; i < 65536; i++)
        if (want[i] == want[i] ? memcmp(&got[i], &want[i], 8) != 0 || got32[i] != want[i]
                               : got[i] == got[i] || got32[i] == got32[i])
            fail_msg("half 0x%04x: got %.17g, numpy %.17g", i, got[i], want[i]);
    free(got);
    free(got32);
    e3g_array_free(&f8);
    e3g_npz_free(z);
}

static void test_npz_building(void **state)
{
    (void)state;
    e3g_npz *z = e3g_npz_new();
    const int64_t s[] = {6};
    double v[] = {-2.7, -0.5, 0.5, 2.9, 1e300, -1e300};
    e3g_npz_add_f64(z, "i4", E3G_I4, v, 1, s);
    e3g_npz_add_f64(z, "u1", E3G_U1, v, 1, s);
    e3g_npz_add_f64(z, "b1", E3G_B1, v, 1, s);
    e3g_npz_add_f64(z, "f4", E3G_F4, v, 1, s);
    e3g_npz_add_f64(z, "f2", E3G_F2, v, 1, s);
    e3g_npz_add_f64(z, "u2", E3G_U2, v, 1, s);
    const uint16_t ef2[] = {0xc166, 0xb800, 0x3800, 0x41cd, 0x7c00, 0xfc00}, /* numpy's */
                   eu2[] = {0, 0, 0, 2, 65535, 0};
    assert_memory_equal(e3g_npz_get(z, "f2")->data, ef2, sizeof ef2);
    assert_memory_equal(e3g_npz_get(z, "u2")->data, eu2, sizeof eu2);
    const int32_t *i4 = e3g_npz_get(z, "i4")->data;
    const uint8_t *u1 = e3g_npz_get(z, "u1")->data, *b1 = e3g_npz_get(z, "b1")->data;
    const int32_t ei4[] = {-2, 0, 0, 2, INT32_MAX, INT32_MIN};
    const uint8_t eu1[] = {0, 0, 0, 2, 255, 0}, eb1[] = {1, 1, 1, 1, 1, 1};
    assert_memory_equal(i4, ei4, sizeof ei4);
    assert_memory_equal(u1, eu1, sizeof eu1);
    assert_memory_equal(b1, eb1, sizeof eb1);
    assert_true(((const float *)e3g_npz_get(z, "f4")->data)[3] == 2.9f);

    int32_t iv[] = {1, 2, 3, 4, 5, 6};
    uint8_t uv[] = {9, 8, 7, 6, 5, 4};
    e3g_npz_add_i32(z, "i4", iv, 1, s); /* replaces, keeps position */
    e3g_npz_add_u8(z, "bytes", uv, 1, s);
    assert_int_equal(z->count, 7);
    assert_string_equal(z->arrays[0].name, "i4");
    assert_memory_equal(z->arrays[0].data, iv, sizeof iv);
    assert_int_equal(e3g_npz_get(z, "bytes")->dtype, E3G_U1);
    e3g_array c = z->arrays[6];
    snprintf(c.name, sizeof c.name, "copy");
    e3g_npz_add(z, &c); /* a copy: the original stays owned by z */
    assert_ptr_not_equal(e3g_npz_get(z, "copy")->data, e3g_npz_get(z, "bytes")->data);
    assert_true(e3g_npz_has(z, "copy") && !e3g_npz_has(z, "nope"));
    for (int i = 0; i < 40; i++) { /* growth past several powers of two */
        char name[16];
        snprintf(name, sizeof name, "n%d", i);
        e3g_npz_add_u8(z, name, uv, 1, s);
    }
    assert_int_equal(z->count, 48);
    assert_memory_equal(e3g_npz_get(z, "n39")->data, uv, 6);
    e3g_npz_free(z);
}

/* ------------------------------------------------------------------ the header parser */

static void test_header_variants(void **state)
{
    (void)state;
    float data[12];
    for (int i = 0; i < 12; i++)
        data[i] = (float)(i * 0.5 - 3);
    const int64_t s[] = {3, 4};
    static const char *const good[] = {
        "{'descr': '<f4', 'fortran_order': False, 'shape': (3, 4), }          \n",
        "{'shape': (3, 4), 'fortran_order': False, 'descr': '<f4'}\n",
        "{ \"descr\" : \"=f4\" ,'fortran_order':False,'shape':(3,4,)}",
        "{'fortran_order': False, 'descr': '<f4', 'shape': (3L, 4L)}  \t\r\n",
        "{'descr':'|f4','fortran_order':False,'shape':(\n3,\n4\n)\n,\n}\n",
    };
    for (size_t i = 0; i < E3G_ARRAY_LEN(good); i++) {
        e3g_array a;
        e3g_err err;
        if (parse_header_text(good[i], data, sizeof data, &a, &err) != 0)
            fail_msg("header %zu: %s", i, err.msg);
        assert_int_equal(a.ndim, 2);
        assert_int_equal(a.shape[0], s[0]);
        assert_int_equal(a.shape[1], s[1]);
        assert_memory_equal(a.data, data, sizeof data);
        e3g_array_free(&a);
    }
    /* 0-d and (n,) */
    e3g_array a;
    e3g_err err;
    assert_int_equal(parse_header_text("{'descr': '<f4', 'fortran_order': True, 'shape': ()}",
                                       data, 4, &a, &err), 0);
    assert_int_equal(a.ndim, 0);
    assert_int_equal(a.count, 1);
    e3g_array_free(&a);
    assert_int_equal(parse_header_text("{'descr': '<f4', 'fortran_order': True, 'shape': (12,)}",
                                       data, sizeof data, &a, &err), 0);
    assert_int_equal(a.ndim, 1);
    assert_memory_equal(a.data, data, sizeof data); /* 1-D Fortran is C order */
    e3g_array_free(&a);
    /* a big-endian bool or byte is fine: one byte has no order */
    uint8_t bytes[2] = {1, 0};
    assert_int_equal(parse_header_text("{'descr': '>b1', 'fortran_order': False, 'shape': (2,)}",
                                       bytes, 2, &a, &err), 0);
    e3g_array_free(&a);
}

static void test_header_rejected(void **state)
{
    (void)state;
    uint8_t data[64] = {0};
    static const struct {
        const char *header;
        size_t dn;
        const char *part;
    } bad[] = {
        {"{'descr': '<f4', 'fortran_order': False}", 0, "missing key 'shape'"},
        {"{'descr': '<f4', 'descr': '<f4', 'fortran_order': False, 'shape': ()}", 4,
         "key 'descr' appears twice"},
        {"{'descr': '<f4', 'fortran_order': False, 'shape': (), 'x': 1}", 4,
         "unexpected key 'x'"},
        {"{'descr': '<f4', 'fortran_order': False, 'shape': (4)}", 16, "expected (n,)"},
        {"{'descr': '<f4', 'fortran_order': False, 'shape': (-4,)}", 16, "non-negative"},
        {"{'descr': '<f4', 'fortran_order': False, 'shape': [4]}", 16, "must be a tuple"},
        {"{'descr': '<c8', 'fortran_order': False, 'shape': (4,)}", 8, "unsupported dtype '<c8'"},
        {"{'descr': '>f2', 'fortran_order': False, 'shape': (4,)}", 8, "big-endian dtype '>f2'"},
        {"{'descr': '>f8', 'fortran_order': False, 'shape': (4,)}", 32, "big-endian dtype '>f8'"},
        {"{'descr': '>u4', 'fortran_order': False, 'shape': (4,)}", 16, "big-endian"},
        {"{'descr': [('a', '<f4')], 'fortran_order': False, 'shape': (4,)}", 16, "structured"},
        {"{'descr': '<f4', 'fortran_order': 0, 'shape': (4,)}", 16, "True or False"},
        {"{'descr': '<f4, 'fortran_order': False, 'shape': (4,)}", 16, "unsupported dtype '<f4, '"},
        {"{'descr': '<f4', 'fortran_order': False, 'shape': (4,), 'oops}", 16, "unterminated"},
        {"{'descr': '<f4', 'fortran_order': False, 'shape': (4,)} x", 16, "after the dict"},
        {"{'descr': '<f4' 'fortran_order': False, 'shape': (4,)}", 16, "expected ',' or '}'"},
        {"'descr': '<f4', 'fortran_order': False, 'shape': (4,)}", 16, "expected '{'"},
        {"{'descr': '<f4', 'fortran_order': False, 'shape': (1,1,1,1,1,1,1,1,1)}", 4,
         "more than 8 dimensions"},
        {"{'descr': '<f4', 'fortran_order': False, 'shape': (99999999999999999999,)}", 4,
         "too large"},
        {"{'descr': '<f8', 'fortran_order': False, 'shape': (4294967296, 4294967296)}", 8,
         "too large"},
        {"{'descr': '<f8', 'fortran_order': False, 'shape': (1000000, 1000000)}", 8,
         "truncated data: shape (1000000,1000000) <f8 needs 8000000000000 data bytes, 8 present"},
        {"{'descr': '<f4', 'fortran_order': False, 'shape': (4,)}", 20,
         "trailing data: shape (4,) <f4 needs 16 data bytes, 20 present"},
        {"{'descr': '|b1', 'fortran_order': False, 'shape': (3,)}", 3, "holds 2 (expected 0 or 1)"},
        {"{'descr': '<f4', 'fortran_order': False, 'shape': (4,)", 16, "expected ',' or '}'"},
        {"{'descr': 'a\\'b', 'fortran_order': False, 'shape': (4,)}", 16, "escape"},
    };
    data[2] = 2; /* for the bool case */
    for (size_t i = 0; i < E3G_ARRAY_LEN(bad); i++) {
        e3g_array a;
        e3g_err err;
        memset(&err, 0, sizeof err);
        if (parse_header_text(bad[i].header, data, bad[i].dn, &a, &err) == 0)
            fail_msg("header %zu accepted: %s", i, bad[i].header);
        assert_null(a.data);
        assert_contains(err.msg, "hdr.npy: array 'hdr'");
        assert_contains(err.msg, bad[i].part);
    }
    /* preamble problems */
    size_t n;
    e3g_array a;
    e3g_err err;
    uint8_t *b = npy_bytes("{'descr': '<f4', 'fortran_order': False, 'shape': ()}", 1, data, 4, &n);
    b[6] = 4;
    assert_int_equal(e3g_npy_parse(b, n, "v.npy", "v", &a, &err), -1);
    assert_contains(err.msg, "v.npy: array 'v': unsupported .npy version 4.0");
    b[6] = 1;
    b[1] = 'X';
    assert_int_equal(e3g_npy_parse(b, n, "m.npy", "m", &a, &err), -1);
    assert_contains(err.msg, "m.npy: array 'm': not .npy data (bad magic");
    b[1] = 'N';
    b[8] = 0xff; /* header length beyond the buffer */
    assert_int_equal(e3g_npy_parse(b, n, "l.npy", "l", &a, &err), -1);
    assert_contains(err.msg, "l.npy: array 'l': truncated header");
    free(b);
    assert_int_equal(e3g_npy_parse(NULL, 0, "e.npy", "e", &a, &err), -1);
    assert_contains(err.msg, "e.npy: array 'e': truncated preamble");
    b = npy_bytes("{'descr': '<f4', 'fortran_order': False, 'shape': ()}", 2, data, 4, &n);
    assert_int_equal(e3g_npy_parse(b, n, "v2.npy", "v2", &a, &err), 0); /* 4-byte length */
    e3g_array_free(&a);
    free(b);
}

/* Fortran order, brute force: random shapes up to 5-D; element at multi-index I lies at the
 * column-major offset in the file and must land at the row-major offset after loading. */
static void test_fortran_brute_force(void **state)
{
    (void)state;
    uint32_t rng = 12345;
    static const char *const descr[4] = {"<f8", "<u4", "|u1", "<u2"};
    static const size_t sizes[4] = {8, 4, 1, 2};
    for (int trial = 0; trial < 80; trial++) {
        int ndim = 2 + trial % 4;
        int64_t shape[8], count = 1;
        char header[256];
        int k = snprintf(header, sizeof header, "{'descr': '%s', 'fortran_order': True, 'shape': (",
                         descr[trial / 5 % 4]);
        for (int d = 0; d < ndim; d++) {
            rng = rng * 1664525u + 1013904223u;
            shape[d] = 1 + (rng >> 24) % (ndim == 2 ? 70 : 9);
            count *= shape[d];
            k += snprintf(header + k, sizeof header - (size_t)k, "%lld, ", (long long)shape[d]);
        }
        snprintf(header + k, sizeof header - (size_t)k, ")}");
        size_t es = sizes[trial / 5 % 4];
        uint8_t *file = malloc((size_t)count * es);
        for (int64_t f = 0; f < count; f++) { /* file element f holds value f (mod type) */
            uint64_t v = (uint64_t)f;
            double dv = (double)f;
            if (es == 8)
                memcpy(file + f * 8, &dv, 8);
            else if (es == 4)
                memcpy(file + f * 4, &v, 4);
            else if (es == 2)
                memcpy(file + f * 2, &v, 2);
            else
                file[f] = (uint8_t)v;
        }
        e3g_array a;
        e3g_err err;
        if (parse_header_text(header, file, (size_t)count * es, &a, &err) != 0)
            fail_msg("%s", err.msg);
        int64_t idx[8] = {0};
        for (int64_t c = 0; c < count; c++) { /* c: row-major offset of idx */
            int64_t f = 0, stride = 1;
            for (int d = 0; d < ndim; d++) {
                f += idx[d] * stride;
                stride *= shape[d];
            }
            const uint8_t *got = (const uint8_t *)a.data + c * (int64_t)es;
            if (memcmp(got, file + f * (int64_t)es, es) != 0)
                fail_msg("trial %d: element %lld misplaced", trial, (long long)c);
            for (int d = ndim - 1; d >= 0; d--) {
                if (++idx[d] < shape[d])
                    break;
                idx[d] = 0;
            }
        }
        e3g_array_free(&a);
        free(file);
    }
}

/* ------------------------------------------------------------------ damaged files */

static uint8_t *read_whole(const char *path, size_t *n)
{
    char *d;
    e3g_err err;
    if (e3g_read_file(path, &d, n, &err) != 0)
        fail_msg("%s", err.msg);
    return (uint8_t *)d;
}

/* Every prefix of a valid file must be rejected with the file named. */
static void truncations(const char *path, int is_npz)
{
    size_t n;
    uint8_t *whole = read_whole(path, &n);
    size_t step = n > 3000 ? n / 300 : 1;
    for (size_t cut = 0; cut < n; cut += (cut < 200 ? 1 : step)) {
        uint8_t *b = malloc(cut ? cut : 1); /* exact size: ASan sees any overread */
        memcpy(b, whole, cut);
        e3g_err err;
        int rc;
        if (is_npz) {
            e3g_npz *z;
            rc = e3g_npz_parse(b, cut, path, &z, &err);
            assert_null(z);
        } else {
            e3g_array a;
            rc = e3g_npy_parse(b, cut, path, "arr", &a, &err);
            assert_null(a.data);
        }
        if (rc != -1)
            fail_msg("%s cut at %zu accepted", path, cut);
        assert_contains(err.msg, path);
        free(b);
    }
    free(whole);
}

static void test_truncated(void **state)
{
    (void)state;
    char path[512];
    e3g_err err;
    e3g_npz *z = roundtrip_content();
    e3g_array a;
    const int64_t s[] = {7, 9};
    make_formula(&a, "t", E3G_F8, 2, s);
    assert_int_equal(e3g_npy_save(tmp_path(path, sizeof path, "trunc.npy"), &a, &err), 0);
    truncations(path, 0);
    /* a cut inside the data names the array and the byte counts */
    size_t n;
    uint8_t *b = read_whole(path, &n);
    e3g_array back;
    assert_int_equal(e3g_npy_parse(b, n - 10, path, "t", &back, &err), -1);
    assert_contains(err.msg, "array 't': truncated data: shape (7,9) <f8 needs 504 data bytes, "
                             "494 present");
    free(b);
    e3g_array_free(&a);
    assert_int_equal(e3g_npz_save(z, tmp_path(path, sizeof path, "trunc_s.npz"), 0, &err), 0);
    truncations(path, 1);
    assert_int_equal(e3g_npz_save(z, tmp_path(path, sizeof path, "trunc_d.npz"), 1, &err), 0);
    truncations(path, 1);
    e3g_npz_free(z);
    if (fixtures_ok) {
        truncations(fix_path(path, sizeof path, "savez_compressed.npz"), 1);
        truncations(fix_path(path, sizeof path, "zip64.npz"), 1);
        truncations(fix_path(path, sizeof path, "f3_u8.npy"), 0);
    }
    REQUIRE_NUMPY();
}

/* Offset of the first occurrence of pat at or after `from`. */
static size_t find_bytes(const uint8_t *b, size_t n, const void *pat, size_t pn, size_t from)
{
    for (size_t i = from; i + pn <= n; i++)
        if (memcmp(b + i, pat, pn) == 0)
            return i;
    fail_msg("pattern not found");
    return 0;
}

static int parse_npz_bytes(const uint8_t *b, size_t n, e3g_err *err)
{
    e3g_npz *z;
    int rc = e3g_npz_parse(b, n, "bad.npz", &z, err);
    e3g_npz_free(z);
    return rc;
}

static void test_corrupt_npz(void **state)
{
    (void)state;
    char path[512];
    e3g_err err;
    e3g_npz *z = e3g_npz_new();
    const int64_t s[] = {50};
    e3g_array a;
    make_formula(&a, "alpha", E3G_F8, 1, s);
    e3g_npz_take(z, &a);
    make_formula(&a, "beta", E3G_I4, 1, s);
    e3g_npz_take(z, &a);

    for (int deflate = 0; deflate <= 1; deflate++) {
        assert_int_equal(e3g_npz_save(z, tmp_path(path, sizeof path, "c.npz"), deflate, &err), 0);
        size_t n;
        uint8_t *orig = read_whole(path, &n), *b = malloc(n);

        /* a flipped data byte: CRC (stored) or deflate/CRC (deflated) error naming the array */
        memcpy(b, orig, n);
        size_t beta = find_bytes(b, n, "beta.npy", 8, 0);
        b[beta + 8 + (deflate ? 30 : 128 + 20)] ^= 0x10;
        assert_int_equal(parse_npz_bytes(b, n, &err), -1);
        assert_contains(err.msg, "bad.npz: array 'beta'");
        if (!deflate)
            assert_contains(err.msg, "CRC-32 mismatch");

        /* both names changed alike is still a valid file */
        memcpy(b, orig, n);
        size_t p1 = find_bytes(b, n, "beta.npy", 8, 0);
        size_t p2 = find_bytes(b, n, "beta.npy", 8, p1 + 1);
        memcpy(b + p1, "ieta", 4);
        memcpy(b + p2, "ieta", 4);
        assert_int_equal(parse_npz_bytes(b, n, &err), 0); /* renamed consistently: fine */

        /* central and local names disagree */
        memcpy(b, orig, n);
        b[p2] = 'z';
        assert_int_equal(parse_npz_bytes(b, n, &err), -1);
        assert_contains(err.msg, "bad.npz: entry 'zeta.npy': local header names a different file");

        /* unknown compression method and encryption */
        memcpy(b, orig, n);
        size_t cd = find_bytes(b, n, "PK\x01\x02", 4, 0);
        b[cd + 10] = 12;
        assert_int_equal(parse_npz_bytes(b, n, &err), -1);
        assert_contains(err.msg, "bad.npz: entry 'alpha.npy': compression method 12");
        memcpy(b, orig, n);
        b[cd + 8] |= 1;
        assert_int_equal(parse_npz_bytes(b, n, &err), -1);
        assert_contains(err.msg, "encrypted");

        /* central directory signature, local offset, sizes */
        memcpy(b, orig, n);
        b[cd] = 'Q';
        assert_int_equal(parse_npz_bytes(b, n, &err), -1);
        assert_contains(err.msg, "bad.npz: damaged npz: central directory entry 0");
        memcpy(b, orig, n);
        b[cd + 45] = 0x7f;
        assert_int_equal(parse_npz_bytes(b, n, &err), -1);
        assert_contains(err.msg, "damaged local header");
        memcpy(b, orig, n);
        b[cd + 23] = 0x7f; /* compressed size */
        assert_int_equal(parse_npz_bytes(b, n, &err), -1);
        assert_contains(err.msg, "bad.npz: entry 'alpha.npy'");
        memcpy(b, orig, n);
        b[cd + 27] = 0x7f; /* uncompressed size: impossible ratio, or stored sizes differ */
        assert_int_equal(parse_npz_bytes(b, n, &err), -1);
        assert_contains(err.msg, "bad.npz: entry 'alpha.npy'");
        if (!deflate) { /* sizes within the file, but not from this entry's offset */
            memcpy(b, orig, n);
            uint32_t big = (uint32_t)(n - 10);
            for (int i = 0; i < 4; i++)
                b[cd + 20 + i] = b[cd + 24 + i] = (uint8_t)(big >> (8 * i));
            assert_int_equal(parse_npz_bytes(b, n, &err), -1);
            assert_contains(err.msg, "bad.npz: entry 'alpha.npy'");
            assert_contains(err.msg, "run past the end of the file");
        }
        memcpy(b, orig, n);
        size_t eocd = find_bytes(b, n, "PK\x05\x06", 4, 0);
        b[eocd + 10] = 200; /* entry count */
        assert_int_equal(parse_npz_bytes(b, n, &err), -1);
        assert_contains(err.msg, "bad.npz: damaged npz");

        /* every single-byte corruption: no crash, and a failure names the file */
        for (size_t i = 0; i < n; i++) {
            memcpy(b, orig, n);
            b[i] ^= 0x5a;
            if (parse_npz_bytes(b, n, &err) != 0)
                assert_contains(err.msg, "bad.npz");
        }
        free(b);
        free(orig);
    }
    /* duplicates: two entries with the same name */
    e3g_npz *dup = e3g_npz_new();
    make_formula(&a, "aa", E3G_U1, 1, s);
    e3g_npz_take(dup, &a);
    make_formula(&a, "bb", E3G_U1, 1, s);
    e3g_npz_take(dup, &a);
    assert_int_equal(e3g_npz_save(dup, tmp_path(path, sizeof path, "dup.npz"), 0, &err), 0);
    size_t n;
    uint8_t *b = read_whole(path, &n);
    size_t p1 = find_bytes(b, n, "bb.npy", 6, 0), p2 = find_bytes(b, n, "bb.npy", 6, p1 + 1);
    memcpy(b + p1, "aa", 2);
    memcpy(b + p2, "aa", 2);
    assert_int_equal(parse_npz_bytes(b, n, &err), -1);
    assert_string_equal(err.msg, "bad.npz: duplicate entry 'aa.npy'");
    free(b);
    e3g_npz_free(dup);

    /* not a zip at all, and an empty file */
    assert_int_equal(parse_npz_bytes((const uint8_t *)"hello, this is not a zip archive", 32, &err),
                     -1);
    assert_string_equal(err.msg, "bad.npz: not an npz (zip) file");
    assert_int_equal(parse_npz_bytes(NULL, 0, &err), -1);
    assert_contains(err.msg, "bad.npz: not an npz file");
    e3g_npz *none;
    assert_int_equal(e3g_npz_load(tmp_path(path, sizeof path, "does-not-exist.npz"), &none, &err),
                     -1);
    assert_contains(err.msg, "does-not-exist.npz: cannot open");
    e3g_npz_free(z);
}

/* Writer input checks: inconsistent arrays are refused, and nothing is left behind. */
static void test_writer_rejects(void **state)
{
    (void)state;
    char path[512];
    e3g_err err;
    e3g_npz *z = e3g_npz_new();
    const int64_t s[] = {4};
    e3g_npz_add_u8(z, "", (const uint8_t *)"abcd", 1, s);
    assert_int_equal(e3g_npz_save(z, tmp_path(path, sizeof path, "w.npz"), 0, &err), -1);
    assert_contains(err.msg, "empty name");
    assert_false(e3g_file_exists(path));
    snprintf(z->arrays[0].name, sizeof z->arrays[0].name, "ok");
    z->arrays[0].count = 5;
    assert_int_equal(e3g_npz_save(z, path, 0, &err), -1);
    assert_contains(err.msg, "array 'ok': count 5 does not match its shape");
    z->arrays[0].count = 4;
    assert_int_equal(e3g_npz_save(z, path, 1, &err), 0);
    e3g_npz_free(z);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_numpy_npy_dtypes_orders),
        cmocka_unit_test(test_numpy_npy_special),
        cmocka_unit_test(test_numpy_npy_rejected),
        cmocka_unit_test(test_numpy_npz),
        cmocka_unit_test(test_numpy_npz_objects),
        cmocka_unit_test(test_roundtrip_numpy),
        cmocka_unit_test(test_deterministic),
        cmocka_unit_test(test_getters),
        cmocka_unit_test(test_half),
        cmocka_unit_test(test_npz_building),
        cmocka_unit_test(test_header_variants),
        cmocka_unit_test(test_header_rejected),
        cmocka_unit_test(test_fortran_brute_force),
        cmocka_unit_test(test_truncated),
        cmocka_unit_test(test_corrupt_npz),
        cmocka_unit_test(test_writer_rejects),
    };
    return cmocka_run_group_tests(tests, group_setup, group_teardown);
}

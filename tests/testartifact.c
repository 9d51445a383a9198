/* testartifact.c — the artifact tests' helpers of testartifact.h: npz variants, the expected
 * loader and save failures, and file comparisons. Test code only. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "testartifact.h"
#include "testutil.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

e3g_npz *t_npz_variant(const e3g_npz *z, const char *drop, const e3g_array *put)
{
    e3g_npz *c = e3g_npz_new();
    for (int i = 0; i < z->count; i++)
        if (!drop || strcmp(z->arrays[i].name, drop) != 0) e3g_npz_add(c, &z->arrays[i]);
    if (put) e3g_npz_add(c, put);
    return c;
}

e3g_array t_f64_array(const char *name, int ndim, const int64_t *shape, double value)
{
    e3g_array a;
    e3g_array_init(&a, name, E3G_F8, ndim, shape);
    for (int64_t i = 0; i < a.count; i++) ((double *)a.data)[i] = value;
    return a;
}

e3g_array t_array_copy(const e3g_npz *z, const char *name)
{
    const e3g_array *s = e3g_npz_get(z, name);
    assert_non_null(s);
    e3g_array a = *s;
    size_t n = (size_t)s->count * e3g_dtype_size(s->dtype);
    a.data = malloc(n ? n : 1);
    assert_non_null(a.data);
    memcpy(a.data, s->data, n);
    return a;
}

double t_npz_entry(const e3g_npz *z, const char *key, int64_t i)
{
    const e3g_array *a = e3g_npz_get(z, key);
    assert_non_null(a);
    assert_true(i >= 0 && i < a->count);
    switch (a->dtype) {
    case E3G_F8: return ((const double *)a->data)[i];
    case E3G_F4: return ((const float *)a->data)[i];
    case E3G_I4: return ((const int32_t *)a->data)[i];
    case E3G_U1: return ((const uint8_t *)a->data)[i];
    default: fail_msg("array '%s': dtype %s not handled", key, e3g_dtype_name(a->dtype));
    }
    return 0;
}

e3g_npz *t_npz_with_entry(const e3g_npz *z, const char *key, int64_t i, double value)
{
    e3g_array x = t_array_copy(z, key);
    assert_true(i >= 0 && i < x.count);
    switch (x.dtype) {
    case E3G_F8: ((double *)x.data)[i] = value; break;
    case E3G_F4: ((float *)x.data)[i] = (float)value; break;
    case E3G_I4: ((int32_t *)x.data)[i] = (int32_t)value; break;
    case E3G_U1: ((uint8_t *)x.data)[i] = (uint8_t)value; break;
    default: fail_msg("array '%s': dtype %s not handled", key, e3g_dtype_name(x.dtype));
    }
    e3g_npz *c = t_npz_variant(z, NULL, &x);
    e3g_array_free(&x);
    return c;
}

void t_assert_msg2(const e3g_err *err, const char *a, const char *b)
{
    if (!strstr(err->msg, a) || !strstr(err->msg, b))
        fail_msg("message '%s' lacks '%s' or '%s'", err->msg, a, b);
}

int t_file_exists(const char *path) { return access(path, F_OK) == 0; }

int t_same_bytes(const char *p, const char *q)
{
    FILE *a = fopen(p, "rb"), *b = fopen(q, "rb");
    int same = a && b;
    while (same) {
        int x = fgetc(a), y = fgetc(b);
        same = x == y;
        if (x == EOF || y == EOF) break;
    }
    if (a) fclose(a);
    if (b) fclose(b);
    return same;
}

void t_assert_npz_bytes(e3g_npz *z, const char *old, const char *path)
{
    e3g_err err = {{0}};
    if (e3g_npz_save(z, old, 1, &err) != 0) fail_msg("%s", err.msg);
    assert_true(t_same_bytes(old, path));
    e3g_npz_free(z);
}

void t_expect_load_error(e3g_npz *z, t_load_fn load, const void *ctx, const char *key,
                         const char *also)
{
    char path[1024];
    snprintf(path, sizeof path, "%s", t_path(t_scratch(), "bad.npz"));
    e3g_err err = {{0}};
    assert_int_equal(e3g_npz_save(z, path, 0, &err), 0);
    assert_int_equal(load(path, ctx, &err), -1);
    t_assert_msg2(&err, path, key);
    t_assert_msg2(&err, key, also);
    e3g_npz_free(z);
}

void t_expect_each_key_missing(const e3g_npz *z, t_load_fn load, const void *ctx)
{
    for (int i = 0; i < z->count; i++) {
        char key[300];
        snprintf(key, sizeof key, "'%s'", z->arrays[i].name);
        t_expect_load_error(t_npz_variant(z, z->arrays[i].name, NULL), load, ctx, key, "missing");
    }
}

void t_expect_save_failed(int rc, const e3g_err *err, const char *path, const char *key)
{
    assert_int_equal(rc, -1);
    t_assert_msg2(err, path, key);
    assert_false(t_file_exists(path));
}

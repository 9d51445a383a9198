/* artifact_test.h — helpers the core/body artifact tests share (test_anchors.c, test_uvmap.c,
 * test_skin_volume.c): an npz copied with one key dropped or replaced, saving it under a test
 * folder, asserting a loader's message names the file and the key, and file comparisons. Header
 * only: each test includes it once. */
#ifndef E3G_ARTIFACT_TEST_H
#define E3G_ARTIFACT_TEST_H

#include "npy.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

/* A copy of z without key `drop` (NULL: none), then with `put` added (replacing its name). */
static e3g_npz *npz_variant(const e3g_npz *z, const char *drop, const e3g_array *put)
{
    e3g_npz *c = e3g_npz_new();
    for (int i = 0; i < z->count; i++)
        if (!drop || strcmp(z->arrays[i].name, drop) != 0) e3g_npz_add(c, &z->arrays[i]);
    if (put) e3g_npz_add(c, put);
    return c;
}

/* An f64 array of name and shape filled with `value`; free with e3g_array_free. */
static e3g_array f64_array(const char *name, int ndim, const int64_t *shape, double value)
{
    e3g_array a;
    e3g_array_init(&a, name, E3G_F8, ndim, shape);
    for (int64_t i = 0; i < a.count; i++) ((double *)a.data)[i] = value;
    return a;
}

/* A copy of z's array `name` (data copied); free with e3g_array_free. */
static e3g_array array_copy(const e3g_npz *z, const char *name)
{
    const e3g_array *s = e3g_npz_get(z, name);
    assert_non_null(s);
    e3g_array a = *s;
    size_t n = (size_t)s->count * e3g_dtype_size(s->dtype);
    a.data = malloc(n ? n : 1);
    memcpy(a.data, s->data, n);
    return a;
}

/* Whether the message holds both strings; prints it when not. */
static void assert_msg2(const e3g_err *err, const char *a, const char *b)
{
    if (!strstr(err->msg, a) || !strstr(err->msg, b))
        fail_msg("message '%s' lacks '%s' or '%s'", err->msg, a, b);
}

static int file_exists(const char *path) { return access(path, F_OK) == 0; }

/* Whether two files hold the same bytes. */
static int same_bytes(const char *p, const char *q)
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

#endif

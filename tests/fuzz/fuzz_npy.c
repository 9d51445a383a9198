/* fuzz_npy.c — libFuzzer target for the npy/npz readers: every input goes through
 * e3g_npz_parse and e3g_npy_parse, and whatever loads is fetched through all typed getters. It
 * must never crash, leak or hang. Built with -DE3G_FUZZ_SEEDS instead, it is the seed writer:
 * `fuzz_npy_seeds DIR` writes a few small valid .npy/.npz files (made by our writer) there. */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "npy.h"
#include "npy_internal.h"

#ifndef E3G_FUZZ_SEEDS

static void fetch_all(const e3g_npz *z)
{
    e3g_err err;
    for (int i = 0; i < z->count; i++) {
        const e3g_array *a = &z->arrays[i];
        int64_t shape[E3G_MAX_DIMS];
        for (int d = 0; d < E3G_MAX_DIMS; d++)
            shape[d] = -1;
        double *f64 = NULL;
        float *f32 = NULL;
        int32_t *i32 = NULL;
        int64_t *i64 = NULL;
        e3g_npz_get_f64(z, a->name, a->ndim, shape, &f64, &err);
        e3g_npz_get_f32(z, a->name, a->ndim, shape, &f32, &err);
        e3g_npz_get_i32(z, a->name, a->ndim, shape, &i32, &err);
        e3g_npz_get_i64(z, a->name, a->ndim, shape, &i64, &err);
        free(f64);
        free(f32);
        free(i32);
        free(i64);
    }
    for (int i = 0; i < z->skipped_count; i++) {
        double *f64 = NULL;
        int64_t shape[1] = {-1};
        e3g_npz_get_f64(z, z->skipped[i], 1, shape, &f64, &err);
        free(f64);
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    e3g_err err;
    e3g_npz *z = NULL;
    if (e3g_npz_parse(data, size, "fuzz.npz", &z, &err) == 0)
        fetch_all(z);
    e3g_npz_free(z);

    e3g_array a;
    if (e3g_npy_parse(data, size, "fuzz.npy", "x", &a, &err) == 0) {
        /* serialising what we read must work and read back */
        void *buf;
        size_t n;
        if (e3g_npy_serialize(&a, &buf, &n, &err) != 0)
            abort();
        e3g_array b;
        if (e3g_npy_parse(buf, n, "re.npy", "x", &b, &err) != 0 || b.count != a.count)
            abort();
        e3g_array_free(&b);
        free(buf);
    }
    e3g_array_free(&a);
    return 0;
}

#else /* seed writer */

static void fill(e3g_array *a)
{
    uint8_t *p = a->data;
    size_t n = (size_t)a->count * e3g_dtype_size(a->dtype);
    for (size_t i = 0; i < n; i++)
        p[i] = a->dtype == E3G_B1 ? (uint8_t)(i % 2) : (uint8_t)(i * 7 + 1);
}

static int write_npy(const char *dir, const char *file, e3g_dtype t, int ndim,
                     const int64_t *shape, int fortran)
{
    char path[4096];
    e3g_array a;
    e3g_err err;
    void *buf;
    size_t n;
    e3g_array_init(&a, "x", t, ndim, shape);
    fill(&a);
    int rc = e3g_npy_serialize(&a, &buf, &n, &err);
    e3g_array_free(&a);
    if (rc != 0)
        return -1;
    char *f = strstr(buf, "False");
    if (fortran && f)
        memcpy(f, "True ", 5); /* same length: the data now reads as Fortran order */
    snprintf(path, sizeof path, "%s/%s", dir, file);
    FILE *fp = fopen(path, "wb");
    rc = fp && fwrite(buf, 1, n, fp) == n ? 0 : -1;
    if (fp)
        fclose(fp);
    free(buf);
    return rc;
}

static int write_npz(const char *dir, const char *file, int deflate, int zip64)
{
    char path[4096];
    e3g_err err;
    e3g_npz *z = e3g_npz_new();
    const int64_t s2[] = {3, 4}, s1[] = {5};
    static const e3g_dtype types[] = {E3G_F4, E3G_I8, E3G_U1, E3G_B1};
    static const char *const names[] = {"a", "b", "c", "d"};
    for (int i = 0; i < 4; i++) {
        e3g_array a;
        e3g_array_init(&a, names[i], types[i], i % 2 ? 1 : 2, i % 2 ? s1 : s2);
        fill(&a);
        e3g_npz_take(z, &a);
    }
    snprintf(path, sizeof path, "%s/%s", dir, file);
    e3g_npz_set_zip64_limit_for_tests(zip64 ? 1 : 0);
    int rc = e3g_npz_save(z, path, deflate, &err);
    e3g_npz_set_zip64_limit_for_tests(0);
    e3g_npz_free(z);
    if (rc != 0)
        fprintf(stderr, "%s\n", err.msg);
    return rc;
}

int main(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: %s DIR\n", argv[0]);
        return 2;
    }
    const char *d = argv[1];
    const int64_t s2[] = {3, 4}, s3[] = {2, 3, 2}, s0[] = {0, 3};
    int bad = 0;
    bad |= write_npy(d, "f4.npy", E3G_F4, 2, s2, 0);
    bad |= write_npy(d, "f8_fortran.npy", E3G_F8, 3, s3, 1);
    bad |= write_npy(d, "u8.npy", E3G_U8, 1, s2, 0);
    bad |= write_npy(d, "b1.npy", E3G_B1, 2, s2, 0);
    bad |= write_npy(d, "scalar.npy", E3G_I4, 0, NULL, 0);
    bad |= write_npy(d, "empty.npy", E3G_U4, 2, s0, 0);
    bad |= write_npz(d, "stored.npz", 0, 0);
    bad |= write_npz(d, "deflated.npz", 1, 0);
    bad |= write_npz(d, "zip64.npz", 1, 1);
    return bad ? 1 : 0;
}

#endif

/* test_uvmap.c — bake/uvmap.npz through core/body/uvmap.h: save then load gives the same arrays
 * and the bytes the bake wrote before the loader existed; every validation error (missing key,
 * wrong dtype, shapes that disagree, face out of range of the triangle count, barycentrics that
 * do not sum to 1 or are not finite, covered not 0/1) names the file and the key; a failed save
 * writes nothing. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "testartifact.h"
#include "testutil.h"
#include "uvmap.h"

#include <math.h>
#include <stdio.h>

#define H 5
#define W 7
#define NFACES 40

static e3g_uvmap *sample_map(void)
{
    t_rng r;
    t_rng_seed(&r, 11);
    e3g_uvmap *m = e3g_uvmap_alloc(H, W);
    for (int i = 0; i < H * W; i++) {
        m->face[i] = (int32_t)(t_urand(&r) * NFACES);
        double b0 = t_urand(&r), b1 = (1 - b0) * t_urand(&r);
        m->bary[3 * i] = b0;
        m->bary[3 * i + 1] = b1;
        m->bary[3 * i + 2] = 1 - b0 - b1;
        for (int q = 0; q < 3; q++) m->position[3 * i + q] = t_urange(&r, -1, 1);
        m->covered[i] = i % 3 != 0;
    }
    return m;
}

static void test_round_trip(void **state)
{
    (void)state;
    e3g_uvmap *m = sample_map(), *b = NULL;
    e3g_err err = {{0}};
    char path[256];
    snprintf(path, sizeof path, "%s", t_path(t_scratch(), "uvmap.npz"));
    if (e3g_uvmap_save(m, path, &err)) fail_msg("%s", err.msg);
    if (e3g_uvmap_load(path, NFACES, &b, &err)) fail_msg("%s", err.msg);
    assert_int_equal(b->h, H);
    assert_int_equal(b->w, W);
    assert_memory_equal(m->face, b->face, H * W * sizeof(int32_t));
    assert_memory_equal(m->bary, b->bary, H * W * 3 * sizeof(double));
    assert_memory_equal(m->position, b->position, H * W * 3 * sizeof(double));
    assert_memory_equal(m->covered, b->covered, H * W);
    e3g_uvmap_free(b);
    /* The bytes of the bake's writer before uvmap.h held the layout. */
    e3g_npz *z = e3g_npz_new();
    int64_t s2[2] = {H, W}, s3[3] = {H, W, 3};
    e3g_npz_add_i32(z, "face", m->face, 2, s2);
    e3g_npz_add_f64(z, "bary", E3G_F8, m->bary, 3, s3);
    e3g_npz_add_f64(z, "position", E3G_F8, m->position, 3, s3);
    e3g_npz_add_u8(z, "covered", m->covered, 2, s2);
    t_assert_npz_bytes(z, t_path(t_scratch(), "old.npz"), path);
    double uv[2];
    e3g_uvmap_texel_uv(H, W, 0, W - 1, uv);
    assert_true(uv[0] == (W - 0.5) / W && uv[1] == 0.5 / H);
    e3g_uvmap_free(m);
}

/* The loader under test, as testartifact.h's t_load_fn. */
static int load(const char *path, const void *nfaces, e3g_err *err)
{
    e3g_uvmap *b = NULL;
    int rc = e3g_uvmap_load(path, *(const int64_t *)nfaces, &b, err);
    if (rc) assert_null(b);
    e3g_uvmap_free(b);
    return rc;
}

/* The loader (faces bounded by nfaces) must fail on z naming the file and the key. */
static void expect_bad(e3g_npz *z, int64_t nfaces, const char *key, const char *also)
{
    t_expect_load_error(z, load, &nfaces, key, also);
}

static void test_load_errors(void **state)
{
    (void)state;
    e3g_uvmap *m = sample_map();
    e3g_err err = {{0}};
    e3g_npz *z = NULL;
    assert_int_equal(e3g_uvmap_to_npz(m, &z, &err), 0);
    const int64_t any = 0;
    t_expect_each_key_missing(z, load, &any);
    int64_t s2[2] = {H, W}, s3[3] = {H, W + 1, 3};
    e3g_array x = t_f64_array("face", 2, s2, 1);
    expect_bad(t_npz_variant(z, NULL, &x), 0, "'face'", "dtype <f8, expected <i4");
    e3g_array_free(&x);
    x = t_f64_array("position", 3, s3, 0); /* (H,W+1,3): disagrees with face */
    expect_bad(t_npz_variant(z, NULL, &x), 0, "'position'", "shape");
    e3g_array_free(&x);
    expect_bad(t_npz_with_entry(z, "face", 4, NFACES), NFACES, "'face'", "expected 0..39");
    expect_bad(t_npz_with_entry(z, "face", 4, -1), 0, "'face'", "entry 4");
    x = t_array_copy(z, "bary");
    ((double *)x.data)[3 * 6] = 0.9, ((double *)x.data)[3 * 6 + 1] = 0.9;
    expect_bad(t_npz_variant(z, NULL, &x), 0, "'bary'", "row 6");
    e3g_array_free(&x);
    expect_bad(t_npz_with_entry(z, "bary", 2, NAN), 0, "'bary'", "entry 2");
    expect_bad(t_npz_with_entry(z, "position", 7, -INFINITY), 0, "'position'", "entry 7");
    expect_bad(t_npz_with_entry(z, "covered", 8, 2), 0, "'covered'", "0 or 1");
    e3g_npz_free(z);
    e3g_uvmap_free(m);
}

static void test_failed_save_writes_nothing(void **state)
{
    (void)state;
    e3g_uvmap *m = sample_map();
    e3g_err err = {{0}};
    const char *path = t_path(t_scratch(), "nosave.npz");
    m->bary[0] = 2;
    t_expect_save_failed(e3g_uvmap_save(m, path, &err), &err, path, "'bary'");
    m->bary[0] = m->bary[1] = 0.5, m->bary[2] = 0;
    m->covered[3] = 7;
    t_expect_save_failed(e3g_uvmap_save(m, path, &err), &err, path, "'covered'");
    e3g_uvmap_free(m);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_round_trip),
        cmocka_unit_test(test_load_errors),
        cmocka_unit_test(test_failed_save_writes_nothing),
    };
    return cmocka_run_group_tests(tests, t_scratch_setup, t_scratch_teardown);
}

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

#include "artifact_test.h"
#include "testutil.h"
#include "uvmap.h"

#include <math.h>

#define H 5
#define W 7
#define NFACES 40

static char g_dir[64];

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
    snprintf(path, sizeof path, "%s", t_path(g_dir, "uvmap.npz"));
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
    const char *old = t_path(g_dir, "old.npz");
    assert_int_equal(e3g_npz_save(z, old, 1, &err), 0);
    assert_true(same_bytes(old, path));
    e3g_npz_free(z);
    double uv[2];
    e3g_uvmap_texel_uv(H, W, 0, W - 1, uv);
    assert_true(uv[0] == (W - 0.5) / W && uv[1] == 0.5 / H);
    e3g_uvmap_free(m);
}

/* Saves z as bad.npz; the loader (faces bounded by nfaces) must fail naming file and key. */
static void expect_bad(e3g_npz *z, int64_t nfaces, const char *key, const char *also)
{
    char path[256];
    snprintf(path, sizeof path, "%s", t_path(g_dir, "bad.npz"));
    e3g_err err = {{0}};
    assert_int_equal(e3g_npz_save(z, path, 0, &err), 0);
    e3g_uvmap *b = NULL;
    assert_int_equal(e3g_uvmap_load(path, nfaces, &b, &err), -1);
    assert_null(b);
    assert_msg2(&err, path, key);
    assert_msg2(&err, key, also);
    e3g_npz_free(z);
}

static void test_load_errors(void **state)
{
    (void)state;
    e3g_uvmap *m = sample_map();
    e3g_err err = {{0}};
    e3g_npz *z = NULL;
    assert_int_equal(e3g_uvmap_to_npz(m, &z, &err), 0);
    expect_bad(npz_variant(z, "covered", NULL), 0, "'covered'", "missing");
    int64_t s2[2] = {H, W}, s3[3] = {H, W + 1, 3};
    e3g_array x = f64_array("face", 2, s2, 1);
    expect_bad(npz_variant(z, NULL, &x), 0, "'face'", "dtype <f8, expected <i4");
    e3g_array_free(&x);
    x = f64_array("position", 3, s3, 0); /* (H,W+1,3): disagrees with face */
    expect_bad(npz_variant(z, NULL, &x), 0, "'position'", "shape");
    e3g_array_free(&x);
    x = array_copy(z, "face");
    ((int32_t *)x.data)[4] = NFACES;
    expect_bad(npz_variant(z, NULL, &x), NFACES, "'face'", "expected 0..39");
    e3g_array_free(&x);
    x = array_copy(z, "face");
    ((int32_t *)x.data)[4] = -1;
    expect_bad(npz_variant(z, NULL, &x), 0, "'face'", "entry 4");
    e3g_array_free(&x);
    x = array_copy(z, "bary");
    ((double *)x.data)[3 * 6] = 0.9, ((double *)x.data)[3 * 6 + 1] = 0.9;
    expect_bad(npz_variant(z, NULL, &x), 0, "'bary'", "row 6");
    e3g_array_free(&x);
    x = array_copy(z, "bary");
    ((double *)x.data)[2] = NAN;
    expect_bad(npz_variant(z, NULL, &x), 0, "'bary'", "entry 2");
    e3g_array_free(&x);
    x = array_copy(z, "position");
    ((double *)x.data)[7] = -INFINITY;
    expect_bad(npz_variant(z, NULL, &x), 0, "'position'", "entry 7");
    e3g_array_free(&x);
    x = array_copy(z, "covered");
    ((uint8_t *)x.data)[8] = 2;
    expect_bad(npz_variant(z, NULL, &x), 0, "'covered'", "0 or 1");
    e3g_array_free(&x);
    e3g_npz_free(z);
    e3g_uvmap_free(m);
}

static void test_failed_save_writes_nothing(void **state)
{
    (void)state;
    e3g_uvmap *m = sample_map();
    e3g_err err = {{0}};
    const char *path = t_path(g_dir, "nosave.npz");
    m->bary[0] = 2;
    assert_int_equal(e3g_uvmap_save(m, path, &err), -1);
    assert_msg2(&err, path, "'bary'");
    assert_false(file_exists(path));
    m->bary[0] = m->bary[1] = 0.5, m->bary[2] = 0;
    m->covered[3] = 7;
    assert_int_equal(e3g_uvmap_save(m, path, &err), -1);
    assert_msg2(&err, path, "'covered'");
    assert_false(file_exists(path));
    e3g_uvmap_free(m);
}

static int setup(void **state)
{
    (void)state;
    return t_tmpdir(g_dir, sizeof g_dir, "test_uvmap");
}

static int teardown(void **state)
{
    (void)state;
    return t_rmtree(g_dir);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_round_trip),
        cmocka_unit_test(test_load_errors),
        cmocka_unit_test(test_failed_save_writes_nothing),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}

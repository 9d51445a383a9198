/* test_skin_volume.c — bake/skin_volume.npz through core/body/skin_volume.h: save then load
 * gives the same volume and the bytes the bake wrote before save existed; load errors (missing
 * key, wrong dtype, extents below 2, an empty box, negative or non-finite weights, rows not
 * summing to 1) name the file and the key; a failed save writes nothing. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "artifact_test.h"
#include "skin_volume.h"
#include "testutil.h"

#include <math.h>

static char g_dir[64];

/* A 2x3x4 volume whose rows put weight 1 - f on joint 0 and f on joint (voxel % 55). */
static e3g_skin_volume *sample_volume(void)
{
    e3g_skin_volume *v = e3g_skin_volume_alloc(2, 3, 4);
    for (int a = 0; a < 3; a++) {
        v->bbox_min[a] = -1 - 0.5 * a;
        v->bbox_max[a] = 1 + 0.25 * a;
    }
    for (int i = 0; i < 24; i++) {
        float f = 0.25f * (float)(i % 4);
        v->weights[55 * i] = 1 - f;
        v->weights[55 * i + 1 + i % 54] += f;
    }
    return v;
}

static void test_round_trip(void **state)
{
    (void)state;
    e3g_skin_volume *v = sample_volume(), *b = NULL;
    e3g_err err = {{0}};
    char path[256];
    snprintf(path, sizeof path, "%s", t_path(g_dir, "skin_volume.npz"));
    if (e3g_skin_volume_save(v, path, &err)) fail_msg("%s", err.msg);
    if (e3g_skin_volume_load(path, &b, &err)) fail_msg("%s", err.msg);
    assert_int_equal(b->d * 100 + b->h * 10 + b->w, 234);
    assert_memory_equal(v->weights, b->weights, 24 * 55 * sizeof(float));
    assert_memory_equal(v->bbox_min, b->bbox_min, sizeof v->bbox_min);
    assert_memory_equal(v->bbox_max, b->bbox_max, sizeof v->bbox_max);
    e3g_skin_volume_free(b);
    /* Before save existed the bake wrote to_npz's result deflated: the same bytes. */
    e3g_npz *z = NULL;
    assert_int_equal(e3g_skin_volume_to_npz(v, &z, &err), 0);
    const char *old = t_path(g_dir, "old.npz");
    assert_int_equal(e3g_npz_save(z, old, 1, &err), 0);
    assert_true(same_bytes(old, path));
    e3g_npz_free(z);
    e3g_skin_volume_free(v);
}

static void expect_bad(e3g_npz *z, const char *key, const char *also)
{
    char path[256];
    snprintf(path, sizeof path, "%s", t_path(g_dir, "bad.npz"));
    e3g_err err = {{0}};
    assert_int_equal(e3g_npz_save(z, path, 0, &err), 0);
    e3g_skin_volume *b = NULL;
    assert_int_equal(e3g_skin_volume_load(path, &b, &err), -1);
    assert_null(b);
    assert_msg2(&err, path, key);
    assert_msg2(&err, key, also);
    e3g_npz_free(z);
}

static void test_load_errors(void **state)
{
    (void)state;
    e3g_skin_volume *v = sample_volume();
    e3g_err err = {{0}};
    e3g_npz *z = NULL;
    assert_int_equal(e3g_skin_volume_to_npz(v, &z, &err), 0);
    expect_bad(npz_variant(z, "bbox_min", NULL), "'bbox_min'", "missing");
    int64_t s4[4] = {2, 3, 4, 55}, s1[4] = {1, 3, 4, 55}, three = 3;
    e3g_array x = f64_array("weights", 4, s4, 1.0 / 55);
    expect_bad(npz_variant(z, NULL, &x), "'weights'", "dtype <f8, expected <f4");
    e3g_array_free(&x);
    e3g_array_init(&x, "weights", E3G_F4, 4, s1);
    expect_bad(npz_variant(z, NULL, &x), "'weights'", "2..4096");
    e3g_array_free(&x);
    x = f64_array("bbox_max", 1, &three, -1);
    expect_bad(npz_variant(z, NULL, &x), "'bbox_max'", "max > min");
    e3g_array_free(&x);
    x = array_copy(z, "weights");
    ((float *)x.data)[55 * 5 + 3] = -0.5f;
    expect_bad(npz_variant(z, NULL, &x), "'weights'", "entry");
    e3g_array_free(&x);
    x = array_copy(z, "weights");
    ((float *)x.data)[55 * 5] = NAN;
    expect_bad(npz_variant(z, NULL, &x), "'weights'", "entry 275");
    e3g_array_free(&x);
    x = array_copy(z, "weights");
    ((float *)x.data)[55 * 7] += 0.5f;
    expect_bad(npz_variant(z, NULL, &x), "'weights'", "row 7");
    e3g_array_free(&x);
    e3g_npz_free(z);
    e3g_skin_volume_free(v);
}

static void test_failed_save_writes_nothing(void **state)
{
    (void)state;
    e3g_skin_volume *v = e3g_skin_volume_alloc(2, 2, 2); /* zero rows: do not sum to 1 */
    v->bbox_max[0] = v->bbox_max[1] = v->bbox_max[2] = 1;
    e3g_err err = {{0}};
    const char *path = t_path(g_dir, "nosave.npz");
    assert_int_equal(e3g_skin_volume_save(v, path, &err), -1);
    assert_msg2(&err, path, "'weights'");
    assert_false(file_exists(path));
    e3g_skin_volume_free(v);
}

static int setup(void **state)
{
    (void)state;
    return t_tmpdir(g_dir, sizeof g_dir, "test_skin_volume");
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

/* test_skin_volume.c — bake/skin_volume.npz through core/body/skin_volume.h: save then load
 * gives the same volume and the bytes the bake wrote before save existed; load errors (missing
 * key, wrong dtype, extents below 2, an empty box, negative or non-finite weights, rows not
 * summing to 1) name the file and the key; a failed save writes nothing; the sampler's gradient
 * (e3g_skin_volume_sample_grad) against central differences, zero where the border clamps. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "testartifact.h"
#include "skin_volume.h"
#include "testutil.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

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
    snprintf(path, sizeof path, "%s", t_path(t_scratch(), "skin_volume.npz"));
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
    t_assert_npz_bytes(z, t_path(t_scratch(), "old.npz"), path);
    e3g_skin_volume_free(v);
}

/* The loader under test, as testartifact.h's t_load_fn. */
static int load(const char *path, const void *ctx, e3g_err *err)
{
    (void)ctx;
    e3g_skin_volume *b = NULL;
    int rc = e3g_skin_volume_load(path, &b, err);
    if (rc) assert_null(b);
    e3g_skin_volume_free(b);
    return rc;
}

static void test_load_errors(void **state)
{
    (void)state;
    e3g_skin_volume *v = sample_volume();
    e3g_err err = {{0}};
    e3g_npz *z = NULL;
    assert_int_equal(e3g_skin_volume_to_npz(v, &z, &err), 0);
    t_expect_each_key_missing(z, load, NULL);
    int64_t s4[4] = {2, 3, 4, 55}, s1[4] = {1, 3, 4, 55}, three = 3;
    e3g_array x = t_f64_array("weights", 4, s4, 1.0 / 55);
    t_expect_load_error(t_npz_variant(z, NULL, &x), load, NULL,
                        "'weights'", "dtype <f8, expected <f4");
    e3g_array_free(&x);
    e3g_array_init(&x, "weights", E3G_F4, 4, s1);
    t_expect_load_error(t_npz_variant(z, NULL, &x), load, NULL, "'weights'", "2..4096");
    e3g_array_free(&x);
    x = t_f64_array("bbox_max", 1, &three, -1);
    t_expect_load_error(t_npz_variant(z, NULL, &x), load, NULL, "'bbox_max'", "max > min");
    e3g_array_free(&x);
    t_expect_load_error(t_npz_with_entry(z, "weights", 55 * 5 + 3, -0.5), load, NULL,
                        "'weights'", "entry");
    t_expect_load_error(t_npz_with_entry(z, "weights", 55 * 5, NAN), load, NULL,
                        "'weights'", "entry 275");
    double w = t_npz_entry(z, "weights", 55 * 7) + 0.5;
    t_expect_load_error(t_npz_with_entry(z, "weights", 55 * 7, w), load, NULL, "'weights'",
                        "row 7");
    e3g_npz_free(z);
    e3g_skin_volume_free(v);
}

static void test_failed_save_writes_nothing(void **state)
{
    (void)state;
    e3g_skin_volume *v = e3g_skin_volume_alloc(2, 2, 2); /* zero rows: do not sum to 1 */
    v->bbox_max[0] = v->bbox_max[1] = v->bbox_max[2] = 1;
    e3g_err err = {{0}};
    const char *path = t_path(t_scratch(), "nosave.npz");
    t_expect_save_failed(e3g_skin_volume_save(v, path, &err), &err, path, "'weights'");
    e3g_skin_volume_free(v);
}

static void test_sample_grad(void **state)
{
    (void)state;
    e3g_skin_volume *v = e3g_skin_volume_alloc(3, 4, 5);
    t_rng rng = {21};
    for (int a = 0; a < 3; a++) {
        v->bbox_min[a] = -1 - 0.5 * a;
        v->bbox_max[a] = 1 + 0.25 * a;
    }
    for (int i = 0; i < 60 * 55; i++)
        v->weights[i] = (float)t_urand(&rng);
    const double h = 1e-7;
    for (int q = 0; q < 200; q++) {
        /* Inside the box, off the voxel planes; every 4th point beyond one face on axis q % 3. */
        double p[3], w[55], ws[55], jac[3 * 55];
        const int n[3] = {5, 4, 3};
        for (int a = 0; a < 3; a++) {
            double cell = (v->bbox_max[a] - v->bbox_min[a]) / (n[a] - 1);
            p[a] = v->bbox_min[a] + cell * (floor(t_urange(&rng, 0, n[a] - 1)) +
                                            t_urange(&rng, 0.01, 0.99));
        }
        int out = q % 4 == 0 ? q % 3 : -1;
        if (out >= 0)
            p[out] = q % 8 ? v->bbox_max[out] + 0.3 : v->bbox_min[out] - 0.3;
        e3g_skin_volume_sample_grad(v, p, w, jac);
        e3g_skin_volume_sample(v, p, ws);
        assert_memory_equal(w, ws, sizeof w);
        for (int a = 0; a < 3; a++) {
            double pp[3] = {p[0], p[1], p[2]}, pm[3] = {p[0], p[1], p[2]}, wp[55], wm[55];
            pp[a] += h;
            pm[a] -= h;
            e3g_skin_volume_sample(v, pp, wp);
            e3g_skin_volume_sample(v, pm, wm);
            for (int j = 0; j < 55; j++) {
                double fd = (wp[j] - wm[j]) / (2 * h);
                if (a == out)
                    assert_true(jac[a * 55 + j] == 0.0 && fd == 0.0);
                else if (fabs(fd - jac[a * 55 + j]) > 1e-6)
                    fail_msg("point %d axis %d joint %d: analytic %.9g, finite difference %.9g",
                             q, a, j, jac[a * 55 + j], fd);
            }
        }
    }
    e3g_skin_volume_free(v);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_round_trip),
        cmocka_unit_test(test_load_errors),
        cmocka_unit_test(test_failed_save_writes_nothing),
        cmocka_unit_test(test_sample_grad),
    };
    return cmocka_run_group_tests(tests, t_scratch_setup, t_scratch_teardown);
}

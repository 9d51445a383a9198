/* test_perceptual.c — train/perceptual.c: the LPIPS-mode VGG distance and its gradients against
 * PyTorch's on the committed narrow random network (tests/fixtures/make_vgg_fixture.py wrote
 * vgg_tiny.npz and vgg_tiny_expected.npz; torch is not needed here), its symmetry and zero on
 * equal images, the same value with the tape off, bit-identical results for 1 and 3 threads,
 * and the loader's errors (missing key, chained shape mismatch, dtype, extra key, non-finite
 * value, negative LPIPS weight, zero std), each naming the file and the key, plus the
 * distance's shape errors. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "nn.h"
#include "npy.h"
#include "perceptual.h"
#include "testartifact.h"
#include "testutil.h"
#include "threads.h"

#define IMG_N 2
#define IMG_H 32
#define IMG_COUNT (IMG_N * 3 * IMG_H * IMG_H)

static const char *fixture(const char *name)
{
    const char *root = getenv("E3G_SOURCE_ROOT");
    assert_non_null(root);
    static char path[4096];
    snprintf(path, sizeof path, "%s/tests/fixtures/%s", root, name);
    return path;
}

typedef struct {
    float *a, *b, *grad_a, *grad_b;
    double distance;
} expected;

static void load_expected(expected *e)
{
    e3g_npz *z = NULL;
    e3g_err err;
    if (e3g_npz_load(fixture("vgg_tiny_expected.npz"), &z, &err))
        fail_msg("%s", err.msg);
    int64_t s[4] = {IMG_N, 3, IMG_H, IMG_H}, one[1] = {1};
    double *d = NULL;
    assert_int_equal(e3g_npz_get_f32(z, "a", 4, s, &e->a, &err), 0);
    assert_int_equal(e3g_npz_get_f32(z, "b", 4, s, &e->b, &err), 0);
    assert_int_equal(e3g_npz_get_f32(z, "grad_a", 4, s, &e->grad_a, &err), 0);
    assert_int_equal(e3g_npz_get_f32(z, "grad_b", 4, s, &e->grad_b, &err), 0);
    assert_int_equal(e3g_npz_get_f64(z, "distance", 1, one, &d, &err), 0);
    e->distance = d[0];
    free(d);
    e3g_npz_free(z);
}

static void free_expected(expected *e)
{
    free(e->a);
    free(e->b);
    free(e->grad_a);
    free(e->grad_b);
}

static e3g_nn_tensor *image(e3g_nn_graph *g, const float *v, int needs_grad)
{
    e3g_nn_tensor *t = e3g_nn_tensor_new(g, IMG_N, 3, IMG_H, IMG_H);
    assert_non_null(t);
    memcpy(t->v, v, IMG_COUNT * sizeof(float));
    t->needs_grad = needs_grad;
    return t;
}

/* max |got - want| / max |want|. */
static double grad_error(const float *got, const float *want)
{
    double err = 0.0, scale = 0.0;
    for (int i = 0; i < IMG_COUNT; i++) {
        err = fmax(err, fabs((double)got[i] - want[i]));
        scale = fmax(scale, fabs((double)want[i]));
    }
    assert_true(scale > 0.0);
    return err / scale;
}

/* Distance and both images' gradients against torch (float64 reference). */
static void test_matches_torch(void **state)
{
    (void)state;
    e3g_err err;
    e3g_vgg *v = e3g_vgg_load(fixture("vgg_tiny.npz"), &err);
    if (!v)
        fail_msg("%s", err.msg);
    expected e;
    load_expected(&e);
    e3g_nn_graph *g = e3g_nn_graph_create(0);
    e3g_nn_tensor *a = image(g, e.a, 1), *b = image(g, e.b, 1);
    e3g_nn_tensor *d = e3g_vgg_distance(g, v, a, b);
    if (!d)
        fail_msg("%s", e3g_nn_graph_error(g));
    assert_int_equal(e3g_nn_numel(d), 1);
    double rel = fabs(d->v[0] - e.distance) / e.distance;
    assert_int_equal(e3g_nn_backward(g, d, &err), 0);
    double ea = grad_error(a->g, e.grad_a), eb = grad_error(b->g, e.grad_b);
    print_message("distance %.8g (torch %.8g, rel error %.2e); gradient error a %.2e, b %.2e\n",
                  (double)d->v[0], e.distance, rel, ea, eb);
    assert_true(rel < 1e-4);
    assert_true(ea < 1e-3);
    assert_true(eb < 1e-3);
    float d_ab = d->v[0];

    /* The tape off (no gradient anywhere): the same value; swapped: the same value; equal
     * images: 0. */
    e3g_nn_graph_reset(g);
    e3g_nn_graph_set_record(g, 0);
    d = e3g_vgg_distance(g, v, image(g, e.b, 0), image(g, e.a, 0));
    assert_non_null(d);
    assert_float_equal(d->v[0], d_ab, 1e-6 * d_ab);
    e3g_nn_graph_reset(g);
    e3g_nn_tensor *x = image(g, e.a, 0);
    d = e3g_vgg_distance(g, v, x, x);
    assert_non_null(d);
    assert_true(d->v[0] == 0.0f);
    e3g_nn_graph_set_record(g, 1);

    e3g_nn_graph_free(g);
    free_expected(&e);
    e3g_vgg_free(v);
}

/* The distance and gradient of one run with `threads` threads (grad: IMG_COUNT floats). */
static float run_with_threads(const e3g_vgg *v, const expected *e, int threads, float *grad)
{
    e3g_threads_set(threads);
    e3g_nn_graph *g = e3g_nn_graph_create(0);
    e3g_nn_tensor *a = image(g, e->a, 1), *b = image(g, e->b, 0);
    e3g_nn_tensor *d = e3g_vgg_distance(g, v, a, b);
    assert_non_null(d);
    e3g_err err;
    assert_int_equal(e3g_nn_backward(g, d, &err), 0);
    memcpy(grad, a->g, IMG_COUNT * sizeof(float));
    float out = d->v[0];
    e3g_nn_graph_free(g);
    e3g_threads_set(0);
    return out;
}

/* Bit-identical distance and gradient for 1 and 3 threads. */
static void test_threads(void **state)
{
    (void)state;
    e3g_err err;
    e3g_vgg *v = e3g_vgg_load(fixture("vgg_tiny.npz"), &err);
    assert_non_null(v);
    expected e;
    load_expected(&e);
    static float g1[IMG_COUNT], g3[IMG_COUNT];
    float d1 = run_with_threads(v, &e, 1, g1), d3 = run_with_threads(v, &e, 3, g3);
    assert_memory_equal(&d1, &d3, sizeof d1);
    assert_memory_equal(g1, g3, sizeof g1);
    free_expected(&e);
    e3g_vgg_free(v);
}

/* Shape errors of the distance are recorded in the graph. */
static void test_distance_errors(void **state)
{
    (void)state;
    e3g_err err;
    e3g_vgg *v = e3g_vgg_load(fixture("vgg_tiny.npz"), &err);
    assert_non_null(v);
    e3g_nn_graph *g = e3g_nn_graph_create(0);
    e3g_nn_tensor *a = e3g_nn_tensor_zeros(g, 1, 3, 24, 32);
    e3g_nn_tensor *b = e3g_nn_tensor_zeros(g, 1, 3, 24, 32);
    assert_null(e3g_vgg_distance(g, v, a, b));
    assert_non_null(strstr(e3g_nn_graph_error(g), "divisible by 16"));
    e3g_nn_graph_reset(g);
    a = e3g_nn_tensor_zeros(g, 1, 4, 32, 32), b = e3g_nn_tensor_zeros(g, 1, 4, 32, 32);
    assert_null(e3g_vgg_distance(g, v, a, b));
    assert_non_null(strstr(e3g_nn_graph_error(g), "(N,3,H,W)"));
    e3g_nn_graph_free(g);
    e3g_vgg_free(v);
}

/* ------------------------------------------------------------------ loader errors */

static int load(const char *path, const void *ctx, e3g_err *err)
{
    (void)ctx;
    e3g_vgg *v = e3g_vgg_load(path, err);
    e3g_vgg_free(v);
    return v ? 0 : -1;
}

static e3g_npz *weights(void)
{
    e3g_npz *z = NULL;
    e3g_err err;
    if (e3g_npz_load(fixture("vgg_tiny.npz"), &z, &err))
        fail_msg("%s", err.msg);
    return z;
}

static void test_load_errors(void **state)
{
    (void)state;
    e3g_npz *z = weights();
    t_expect_each_key_missing(z, load, NULL);

    /* conv3 reads 4 channels where conv2 gives 8: the chain is broken at conv3. */
    int64_t s43[4] = {8, 4, 3, 3};
    e3g_array f4;
    e3g_array_init(&f4, "conv3.weight", E3G_F4, 4, s43);
    t_expect_load_error(t_npz_variant(z, NULL, &f4), load, NULL, "'conv3.weight'",
                        "expected 8 (the output channels of conv2)");
    e3g_array_free(&f4);
    /* A bias of the wrong length, an LPIPS weight vector not matching its tap's channels. */
    int64_t s5[1] = {5};
    e3g_array_init(&f4, "conv7.bias", E3G_F4, 1, s5);
    t_expect_load_error(t_npz_variant(z, NULL, &f4), load, NULL, "'conv7.bias'", "shape");
    e3g_array_free(&f4);
    e3g_array_init(&f4, "lin1", E3G_F4, 1, s5);
    t_expect_load_error(t_npz_variant(z, NULL, &f4), load, NULL, "'lin1'",
                        "expected 8 (the output channels of conv3)");
    e3g_array_free(&f4);
    /* The first convolution reads RGB; a 3x3 kernel is the format. */
    int64_t s23[4] = {4, 2, 3, 3}, s55[4] = {4, 3, 5, 5};
    e3g_array_init(&f4, "conv0.weight", E3G_F4, 4, s23);
    t_expect_load_error(t_npz_variant(z, NULL, &f4), load, NULL, "'conv0.weight'", "RGB");
    e3g_array_free(&f4);
    e3g_array_init(&f4, "conv0.weight", E3G_F4, 4, s55);
    t_expect_load_error(t_npz_variant(z, NULL, &f4), load, NULL, "'conv0.weight'",
                        "expected shape (any,3,3,3)");
    e3g_array_free(&f4);
    /* Float64 where float32 is the format; a key the format does not have. */
    int64_t s3[1] = {3};
    e3g_array bad = t_f64_array("mean", 1, s3, 0.5);
    t_expect_load_error(t_npz_variant(z, NULL, &bad), load, NULL, "'mean'", "dtype");
    e3g_array_free(&bad);
    e3g_array_init(&f4, "conv13.weight", E3G_F4, 1, s3);
    t_expect_load_error(t_npz_variant(z, NULL, &f4), load, NULL, "'conv13.weight'",
                        "unexpected");
    e3g_array_free(&f4);
    /* Values: non-finite weights and biases, a negative LPIPS weight, a zero std. */
    t_expect_load_error(t_npz_with_entry(z, "conv5.weight", 17, NAN), load, NULL,
                        "'conv5.weight'", "finite");
    t_expect_load_error(t_npz_with_entry(z, "conv12.bias", 2, INFINITY), load, NULL,
                        "'conv12.bias'", "finite");
    t_expect_load_error(t_npz_with_entry(z, "lin3", 2, -0.25), load, NULL, "'lin3'", "[0, ");
    t_expect_load_error(t_npz_with_entry(z, "std", 1, 0.0), load, NULL, "'std'", "> 0");
    e3g_npz_free(z);

    e3g_err err;
    assert_null(e3g_vgg_load(t_path(t_scratch(), "absent.npz"), &err));
    assert_non_null(strstr(err.msg, "absent.npz"));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_matches_torch),
        cmocka_unit_test(test_threads),
        cmocka_unit_test(test_distance_errors),
        cmocka_unit_test(test_load_errors),
    };
    return cmocka_run_group_tests(tests, t_scratch_setup, t_scratch_teardown);
}

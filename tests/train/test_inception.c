/* test_inception.c — train/inception.c and train/fid.c: the FID Inception-v3's pool3 features
 * against PyTorch's (float64) on the committed narrow random network (width / 16, made by
 * tests/fixtures/make_inception_fixtures.py; torch is not needed here), for images upsampled and
 * downsampled to 299; bit-identical features for 1 and 2 threads and wherever an image sits in the
 * batch; the loader's errors (missing key, chained and kernel shapes, BatchNorm lengths, values,
 * dtype, unexpected keys), each naming the file, the key and what was expected; FID and KID
 * against numpy on full-rank and rank-deficient feature sets (the same subsets through the
 * documented draw), FID's analytic cases (a shifted copy, one dimension), its symmetry and its
 * zero on equal sets, and the bad-input errors. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fid.h"
#include "inception.h"
#include "npy.h"
#include "testartifact.h"
#include "testutil.h"
#include "threads.h"

static const char *fixture(const char *name)
{
    const char *root = getenv("E3G_SOURCE_ROOT");
    assert_non_null(root);
    static char path[4096];
    snprintf(path, sizeof path, "%s/tests/fixtures/inception/%s", root, name);
    return path;
}

static e3g_npz *load_npz(const char *name)
{
    e3g_npz *z = NULL;
    e3g_err err;
    if (e3g_npz_load(fixture(name), &z, &err))
        fail_msg("%s", err.msg);
    return z;
}

static e3g_inception *load_net(void)
{
    e3g_err err;
    e3g_inception *net = e3g_inception_load(fixture("inception_tiny.npz"), &err);
    if (!net)
        fail_msg("%s", err.msg);
    return net;
}

/* An image set of the expected fixture: n images of h x w x 3 and their reference features. */
typedef struct {
    float *img;
    double *feat;
    int n, h, w, d;
} image_set;

static image_set get_set(const e3g_npz *z, const char *name)
{
    image_set s;
    e3g_err err;
    int64_t is[4] = {-1, -1, -1, 3}, fs[2] = {-1, -1};
    char key[64];
    if (e3g_npz_get_f32(z, name, 4, is, &s.img, &err))
        fail_msg("%s", err.msg);
    snprintf(key, sizeof key, "%s_features", name);
    fs[0] = is[0];
    if (e3g_npz_get_f64(z, key, 2, fs, &s.feat, &err))
        fail_msg("%s", err.msg);
    s.n = (int)is[0], s.h = (int)is[1], s.w = (int)is[2], s.d = (int)fs[1];
    return s;
}

static void free_set(image_set *s)
{
    free(s->img);
    free(s->feat);
}

static double *features(const e3g_inception *net, const float *img, int n, int h, int w)
{
    double *f = e3g_malloc((size_t)n * e3g_inception_dim(net) * sizeof(double));
    e3g_err err;
    if (e3g_inception_features(net, img, n, h, w, f, &err))
        fail_msg("%s", err.msg);
    return f;
}

/* ------------------------------------------------------------------ the network */

/* Features of both image sets against torch's float64 features: max |got - want| / max |want|. */
static void test_features_match_torch(void **state)
{
    (void)state;
    e3g_inception *net = load_net();
    e3g_npz *z = load_npz("inception_tiny_expected.npz");
    assert_int_equal(e3g_inception_dim(net), 2048 / 16);
    const char *names[] = {"small", "tall"};
    for (int k = 0; k < 2; k++) {
        image_set s = get_set(z, names[k]);
        assert_int_equal(s.d, e3g_inception_dim(net));
        double *f = features(net, s.img, s.n, s.h, s.w);
        double err = 0.0, scale = 0.0;
        int alive = 0;
        for (int i = 0; i < s.n * s.d; i++) {
            err = fmax(err, fabs(f[i] - s.feat[i]));
            scale = fmax(scale, fabs(s.feat[i]));
            alive += s.feat[i] > 0.0;
        }
        print_message("%s (%d images of %dx%d): max error %.2e of max %.3g (%d of %d features "
                      "> 0)\n", names[k], s.n, s.h, s.w, err, scale, alive, s.n * s.d);
        assert_true(alive > s.n * s.d / 2);   /* the fixture tests a live network */
        assert_true(err < 2e-5 * scale);
        free(f);
        free_set(&s);
    }
    e3g_npz_free(z);
    e3g_inception_free(net);
}

/* 1 and 2 threads give the same bits; so does an image alone or second in a batch. */
static void test_threads_and_batch(void **state)
{
    (void)state;
    e3g_inception *net = load_net();
    e3g_npz *z = load_npz("inception_tiny_expected.npz");
    image_set s = get_set(z, "small");
    int d = e3g_inception_dim(net);
    e3g_threads_set(1);
    double *f1 = features(net, s.img, s.n, s.h, s.w);
    e3g_threads_set(2);
    double *f2 = features(net, s.img, s.n, s.h, s.w);
    e3g_threads_set(0);
    assert_memory_equal(f1, f2, (size_t)s.n * d * sizeof(double));
    double *alone = features(net, s.img + (size_t)s.h * s.w * 3, 1, s.h, s.w);
    assert_memory_equal(alone, f1 + d, (size_t)d * sizeof(double));
    free(f1);
    free(f2);
    free(alone);
    free_set(&s);
    e3g_npz_free(z);
    e3g_inception_free(net);
}

static void test_feature_errors(void **state)
{
    (void)state;
    e3g_inception *net = load_net();
    float img[3] = {0.5f, 0.5f, 0.5f};
    double f[128];
    e3g_err err;
    assert_int_equal(e3g_inception_features(net, img, 0, 1, 1, f, &err), -1);
    assert_non_null(strstr(err.msg, "at least one image"));
    assert_int_equal(e3g_inception_features(net, img, 1, 0, 1, f, &err), -1);
    assert_non_null(strstr(err.msg, "0 x 1"));
    /* A 1x1 image is a constant image: its features are finite. */
    assert_int_equal(e3g_inception_features(net, img, 1, 1, 1, f, &err), 0);
    for (int i = 0; i < e3g_inception_dim(net); i++)
        assert_true(isfinite(f[i]));
    e3g_inception_free(net);
}

/* ------------------------------------------------------------------ loader errors */

static int load(const char *path, const void *ctx, e3g_err *err)
{
    (void)ctx;
    e3g_inception *net = e3g_inception_load(path, err);
    e3g_inception_free(net);
    return net ? 0 : -1;
}

static e3g_array f32_array(const char *name, int ndim, const int64_t *shape)
{
    e3g_array a;
    e3g_array_init(&a, name, E3G_F4, ndim, shape);
    return a;
}

/* z without key must fail naming it, "missing" and the expected shape. */
static void expect_missing(const e3g_npz *z, const char *key, const char *shape)
{
    char quoted[200];
    snprintf(quoted, sizeof quoted, "'%s'", key);
    char want[100];
    snprintf(want, sizeof want, "expected shape %s", shape);
    e3g_err err = {{0}};
    const char *path = t_path(t_scratch(), "bad.npz");
    e3g_npz *v = t_npz_variant(z, key, NULL);
    assert_int_equal(e3g_npz_save(v, path, 0, &err), 0);
    e3g_npz_free(v);
    assert_int_equal(load(path, NULL, &err), -1);
    t_assert_msg2(&err, path, quoted);
    t_assert_msg2(&err, "missing", want);
}

static void test_missing_keys(void **state)
{
    (void)state;
    e3g_npz *z = load_npz("inception_tiny.npz");
    /* Every convolution's weight (the layer table walks each), every BatchNorm vector of one
     * block of each kind and of a stem conv. */
    int weights = 0;
    for (int i = 0; i < z->count; i++) {
        const char *key = z->arrays[i].name;
        size_t n = strlen(key);
        if (n > 12 && !strcmp(key + n - 12, ".conv.weight")) {
            const e3g_array *a = &z->arrays[i];
            char shape[64];
            snprintf(shape, sizeof shape, "(any,%lld,%lld,%lld)", (long long)a->shape[1],
                     (long long)a->shape[2], (long long)a->shape[3]);
            expect_missing(z, key, shape);
            weights++;
        }
    }
    assert_int_equal(weights, 94);   /* Inception-v3's BasicConv2d count */
    const char *convs[] = {"Conv2d_2b_3x3", "Mixed_5b.branch_pool", "Mixed_6a.branch3x3",
                           "Mixed_6e.branch7x7dbl_5", "Mixed_7a.branch7x7x3_4",
                           "Mixed_7c.branch3x3dbl_3b"};
    const char *parts[] = {"bn.weight", "bn.bias", "bn.running_mean", "bn.running_var"};
    for (size_t c = 0; c < E3G_ARRAY_LEN(convs); c++)
        for (size_t p = 0; p < E3G_ARRAY_LEN(parts); p++) {
            char key[160], wkey[160], shape[32];
            snprintf(key, sizeof key, "%s.%s", convs[c], parts[p]);
            snprintf(wkey, sizeof wkey, "%s.conv.weight", convs[c]);
            const e3g_array *w = e3g_npz_get(z, wkey);
            assert_non_null(w);
            snprintf(shape, sizeof shape, "(%lld,)", (long long)w->shape[0]);
            expect_missing(z, key, shape);
        }
    e3g_npz_free(z);
}

static void test_load_errors(void **state)
{
    (void)state;
    e3g_npz *z = load_npz("inception_tiny.npz");
    /* Mixed_5c reads Mixed_5b's output (4+4+6+2 = 16 channels at width / 16). */
    int64_t s1[4] = {4, 15, 1, 1};
    e3g_array a = f32_array("Mixed_5c.branch1x1.conv.weight", 4, s1);
    t_expect_load_error(t_npz_variant(z, NULL, &a), load, NULL,
                        "'Mixed_5c.branch1x1.conv.weight'",
                        "expected shape (any,16,1,1) (16 input channels: the output channels of "
                        "Mixed_5b)");
    e3g_array_free(&a);
    /* Inside a block: branch7x7_2 reads branch7x7_1, with a 1x7 kernel. */
    int64_t s2[4] = {8, 8, 7, 1};
    a = f32_array("Mixed_6b.branch7x7_2.conv.weight", 4, s2);
    t_expect_load_error(t_npz_variant(z, NULL, &a), load, NULL,
                        "'Mixed_6b.branch7x7_2.conv.weight'", "expected shape (any,8,1,7)");
    e3g_array_free(&a);
    int64_t s3[4] = {2, 5, 3, 3};
    a = f32_array("Conv2d_1a_3x3.conv.weight", 4, s3);
    t_expect_load_error(t_npz_variant(z, NULL, &a), load, NULL, "'Conv2d_1a_3x3.conv.weight'",
                        "expected shape (any,3,3,3) (3 input channels: RGB)");
    e3g_array_free(&a);
    /* A BatchNorm vector of the wrong length. */
    int64_t s4[1] = {3};
    a = f32_array("Mixed_7b.branch1x1.bn.running_var", 1, s4);
    t_expect_load_error(t_npz_variant(z, NULL, &a), load, NULL,
                        "'Mixed_7b.branch1x1.bn.running_var'", "expected shape (20,)");
    e3g_array_free(&a);
    /* Values: a non-finite weight, a negative variance; an integer dtype. */
    t_expect_load_error(t_npz_with_entry(z, "Mixed_6c.branch_pool.conv.weight", 5, NAN), load,
                        NULL, "'Mixed_6c.branch_pool.conv.weight'", "finite");
    t_expect_load_error(t_npz_with_entry(z, "Mixed_5d.branch5x5_1.bn.running_var", 1, -0.5),
                        load, NULL, "'Mixed_5d.branch5x5_1.bn.running_var'", "0");
    e3g_array ia;
    int64_t s5[1] = {20};
    e3g_array_init(&ia, "Mixed_7b.branch1x1.bn.bias", E3G_I4, 1, s5);
    t_expect_load_error(t_npz_variant(z, NULL, &ia), load, NULL, "'Mixed_7b.branch1x1.bn.bias'",
                        "float dtype");
    e3g_array_free(&ia);
    /* Keys outside the format: torchvision's auxiliary classifier, a typo. */
    a = f32_array("AuxLogits.conv0.conv.weight", 1, s4);
    t_expect_load_error(t_npz_variant(z, NULL, &a), load, NULL, "'AuxLogits.conv0.conv.weight'",
                        "torchvision's ImageNet Inception");
    e3g_array_free(&a);
    a = f32_array("Mixed_5b.branch1x1.bn.runing_mean", 1, s4);
    t_expect_load_error(t_npz_variant(z, NULL, &a), load, NULL,
                        "'Mixed_5b.branch1x1.bn.runing_mean'", "unexpected");
    e3g_array_free(&a);

    /* What the state_dict holds besides the weights is optional: without fc and a BatchNorm
     * counter the same file loads. */
    e3g_npz *v = t_npz_variant(z, "fc.weight", NULL), *v2 = t_npz_variant(v, "fc.bias", NULL);
    e3g_npz_free(v);
    v = t_npz_variant(v2, "Mixed_6a.branch3x3.bn.num_batches_tracked", NULL);
    e3g_npz_free(v2);
    e3g_err err;
    const char *path = t_path(t_scratch(), "lean.npz");
    assert_int_equal(e3g_npz_save(v, path, 0, &err), 0);
    assert_int_equal(load(path, NULL, &err), 0);
    e3g_npz_free(v);
    e3g_npz_free(z);

    assert_null(e3g_inception_load(t_path(t_scratch(), "absent.npz"), &err));
    assert_non_null(strstr(err.msg, "absent.npz"));
}

/* ------------------------------------------------------------------ FID and KID */

typedef struct {
    double *a, *b;
    int na, nb, d;
} feature_pair;

static feature_pair get_pair(const e3g_npz *z, const char *name)
{
    feature_pair p;
    e3g_err err;
    char key[64];
    int64_t sa[2] = {-1, -1}, sb[2] = {-1, -1};
    snprintf(key, sizeof key, "%s_a", name);
    if (e3g_npz_get_f64(z, key, 2, sa, &p.a, &err))
        fail_msg("%s", err.msg);
    snprintf(key, sizeof key, "%s_b", name);
    sb[1] = sa[1];
    if (e3g_npz_get_f64(z, key, 2, sb, &p.b, &err))
        fail_msg("%s", err.msg);
    p.na = (int)sa[0], p.nb = (int)sb[0], p.d = (int)sa[1];
    return p;
}

static double ref_value(const e3g_npz *z, const char *name, const char *what, int i)
{
    char key[64];
    snprintf(key, sizeof key, "%s_%s", name, what);
    assert_true(e3g_npz_has(z, key));
    return t_npz_entry(z, key, i);
}

static double fid_ok(const double *a, int na, const double *b, int nb, int d)
{
    e3g_err err;
    double f = e3g_fid(a, na, b, nb, d, &err);
    if (isnan(f))
        fail_msg("%s", err.msg);
    return f;
}

static void test_fid_matches_numpy(void **state)
{
    (void)state;
    e3g_npz *z = load_npz("fid_kid_expected.npz");
    const char *names[] = {"full", "lowrank"};
    for (int k = 0; k < 2; k++) {
        feature_pair p = get_pair(z, names[k]);
        double want = ref_value(z, names[k], "fid", 0);
        double ab = fid_ok(p.a, p.na, p.b, p.nb, p.d), ba = fid_ok(p.b, p.nb, p.a, p.na, p.d);
        double aa = fid_ok(p.a, p.na, p.a, p.na, p.d);
        print_message("%s (%d, %d rows of %d): fid %.12g (numpy %.12g), swapped %.12g, with "
                      "itself %.3g\n", names[k], p.na, p.nb, p.d, ab, want, ba, aa);
        assert_true(fabs(ab - want) < 1e-9 * want);
        assert_true(fabs(ba - ab) < 1e-9 * ab);
        assert_true(fabs(aa) < 1e-9 * ab);
        free(p.a);
        free(p.b);
    }
    e3g_npz_free(z);
}

/* A shifted copy: equal covariances, so FID = |shift|^2. One dimension: FID = (mu_a - mu_b)^2 +
 * (sd_a - sd_b)^2 with the ddof-1 standard deviations. */
static void test_fid_analytic(void **state)
{
    (void)state;
    t_rng r;
    t_rng_seed(&r, 41);
    enum { N = 30, D = 12 };
    static double a[N * D], b[N * D];
    double shift2 = 0.0, shift[D];
    for (int j = 0; j < D; j++) {
        shift[j] = t_urange(&r, -2.0, 2.0);
        shift2 += shift[j] * shift[j];
    }
    for (int i = 0; i < N; i++)
        for (int j = 0; j < D; j++) {
            a[i * D + j] = t_urange(&r, -1.0, 1.0) * (1 + j % 3);
            b[i * D + j] = a[i * D + j] + shift[j];
        }
    double f = fid_ok(a, N, b, N, D);
    assert_true(fabs(f - shift2) < 1e-9 * shift2);

    double ma = 0.0, mb = 0.0, va = 0.0, vb = 0.0;
    for (int i = 0; i < N; i++)
        ma += a[i * D] / N, mb += 3.0 * b[i * D + 1] / N;
    static double x[N], y[N];
    for (int i = 0; i < N; i++) {
        x[i] = a[i * D], y[i] = 3.0 * b[i * D + 1];
        va += (x[i] - ma) * (x[i] - ma) / (N - 1);
        vb += (y[i] - mb) * (y[i] - mb) / (N - 1);
    }
    double want = (ma - mb) * (ma - mb) + (sqrt(va) - sqrt(vb)) * (sqrt(va) - sqrt(vb));
    f = fid_ok(x, N, y, N, 1);
    assert_true(fabs(f - want) < 1e-11 * want);
}

static void test_fid_errors(void **state)
{
    (void)state;
    double a[6] = {0, 1, 2, 3, 4, 5}, b[6] = {1, 0, 3, 2, 5, 4};
    e3g_err err;
    assert_true(isnan(e3g_fid(a, 1, b, 3, 2, &err)));
    assert_non_null(strstr(err.msg, "at least 2 rows"));
    b[3] = INFINITY;
    assert_true(isnan(e3g_fid(a, 3, b, 3, 2, &err)));
    assert_non_null(strstr(err.msg, "set b: row 1, feature 1"));
    b[3] = 2.0;
    assert_true(isnan(e3g_fid(a, 3, b, 3, 0, &err)));
}

static void kid_ok(const feature_pair *p, int na, int nb, int subsets, int size, uint64_t seed,
                   double *mean, double *std)
{
    e3g_err err;
    if (e3g_kid(p->a, na, p->b, nb, p->d, subsets, size, seed, mean, std, &err))
        fail_msg("%s", err.msg);
}

/* The drawn subsets (seed 12345, 5 of 5) and one subset that is the whole of both sets. */
static void test_kid_matches_numpy(void **state)
{
    (void)state;
    e3g_npz *z = load_npz("fid_kid_expected.npz");
    const char *names[] = {"full", "lowrank"};
    for (int k = 0; k < 2; k++) {
        feature_pair p = get_pair(z, names[k]);
        double mean, std;
        kid_ok(&p, p.na, p.nb, 5, 5, 12345, &mean, &std);
        double wm = ref_value(z, names[k], "kid_drawn", 0), ws = ref_value(z, names[k],
                                                                            "kid_drawn", 1);
        print_message("%s: kid %.12g +- %.12g (numpy %.12g +- %.12g)\n", names[k], mean, std, wm,
                      ws);
        assert_true(fabs(mean - wm) < 1e-10 * fabs(wm));
        assert_true(fabs(std - ws) < 1e-10 * ws);
        int n = p.na < p.nb ? p.na : p.nb;
        kid_ok(&p, n, n, 1, 1000, 1, &mean, &std);
        wm = ref_value(z, names[k], "kid_whole", 0);
        assert_true(fabs(mean - wm) < 1e-10 * fabs(wm));
        assert_true(std == 0.0);
        /* Another seed draws other subsets. */
        double m2, s2;
        kid_ok(&p, p.na, p.nb, 5, 5, 12346, &m2, &s2);
        assert_true(m2 != ref_value(z, names[k], "kid_drawn", 0));
        free(p.a);
        free(p.b);
    }
    e3g_npz_free(z);
}

static void test_kid_threads_and_errors(void **state)
{
    (void)state;
    e3g_npz *z = load_npz("fid_kid_expected.npz");
    feature_pair p = get_pair(z, "full");
    double m1, s1, m2, s2;
    e3g_threads_set(1);
    kid_ok(&p, p.na, p.nb, 9, 20, 7, &m1, &s1);
    e3g_threads_set(2);
    kid_ok(&p, p.na, p.nb, 9, 20, 7, &m2, &s2);
    e3g_threads_set(0);
    assert_memory_equal(&m1, &m2, sizeof m1);
    assert_memory_equal(&s1, &s2, sizeof s1);
    e3g_err err;
    assert_int_equal(e3g_kid(p.a, p.na, p.b, p.nb, p.d, 0, 10, 1, &m1, &s1, &err), -1);
    assert_non_null(strstr(err.msg, "at least 1 subset of at least 2"));
    assert_int_equal(e3g_kid(p.a, p.na, p.b, p.nb, p.d, 3, 1, 1, &m1, &s1, &err), -1);
    p.a[7] = NAN;
    assert_int_equal(e3g_kid(p.a, p.na, p.b, p.nb, p.d, 3, 10, 1, &m1, &s1, &err), -1);
    assert_non_null(strstr(err.msg, "set a: row 0, feature 7"));
    free(p.a);
    free(p.b);
    e3g_npz_free(z);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_features_match_torch),
        cmocka_unit_test(test_threads_and_batch),
        cmocka_unit_test(test_feature_errors),
        cmocka_unit_test(test_missing_keys),
        cmocka_unit_test(test_load_errors),
        cmocka_unit_test(test_fid_matches_numpy),
        cmocka_unit_test(test_fid_analytic),
        cmocka_unit_test(test_fid_errors),
        cmocka_unit_test(test_kid_matches_numpy),
        cmocka_unit_test(test_kid_threads_and_errors),
    };
    return cmocka_run_group_tests(tests, t_scratch_setup, t_scratch_teardown);
}

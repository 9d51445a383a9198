/* test_codecache.c — train/codecache.h: the half and bfloat16 conversions (every half pattern
 * round trip; a few million floats against references written here differently — the nearest
 * entry of the sorted table of all finite halves, and bfloat16 by rint at the float's binade —
 * and against numpy's float16 / bfloat16-by-bits through /usr/bin/python3), the seeded initial
 * codes, get/put, the Adam step against a double-precision reference, determinism for 1, 2 and 3
 * threads, and train/codes.npz: round trip, numpy reading it, each check and expectation failing
 * with the key named, and nothing written by a failed save. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "codecache.h"
#include "e3g_math.h"
#include "testartifact.h"
#include "testutil.h"
#include "threads.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static uint32_t bits(float x)
{
    uint32_t u;
    memcpy(&u, &x, 4);
    return u;
}

static float from_bits(uint32_t u)
{
    float x;
    memcpy(&x, &u, 4);
    return x;
}

static int numpy_available(void)
{
    return access("/usr/bin/python3", X_OK) == 0 &&
           system("/usr/bin/python3 -c 'import numpy' 2>/dev/null") == 0;
}

/* ------------------------------------------------------------------ references */

/* The 63487 finite halves (one zero) as doubles, ascending, with their patterns: a half is sign,
 * 5-bit exponent e and 10-bit fraction f, value f * 2^-24 (e = 0) or (1024 + f) * 2^(e - 25). */
#define NHALF 63487
static double half_table[NHALF];
static uint16_t half_table_bits[NHALF];

static double half_magnitude(int m)
{
    int e = m >> 10, f = m & 1023;
    return e == 0 ? ldexp(f, -24) : ldexp(1024 + f, e - 25);
}

static void build_half_table(void)
{
    int k = 0;
    for (int m = 0x7bff; m >= 1; m--, k++)
        half_table[k] = -half_magnitude(m), half_table_bits[k] = (uint16_t)(0x8000 | m);
    half_table[k] = 0, half_table_bits[k] = 0, k++;
    for (int m = 1; m <= 0x7bff; m++, k++)
        half_table[k] = half_magnitude(m), half_table_bits[k] = (uint16_t)m;
    assert_int_equal(k, NHALF);
}

/* The nearest finite half to x (clamped to +-65504), ties to the even pattern; by binary search
 * in the table. */
static uint16_t ref_f16(float xf)
{
    double x = xf;
    if (x != x) return 0x7e00;
    if (x > 65504) x = 65504;
    if (x < -65504) x = -65504;
    if (x == 0) return signbit(x) ? 0x8000 : 0;
    int lo = 0, hi = NHALF - 1; /* half_table[lo] <= x <= half_table[hi] */
    while (hi - lo > 1) {
        int mid = (lo + hi) / 2;
        if (half_table[mid] <= x) lo = mid;
        else hi = mid;
    }
    double dl = x - half_table[lo], dh = half_table[hi] - x;
    int pick = dl < dh ? lo : dh < dl ? hi : (half_table_bits[lo] & 1) ? hi : lo;
    uint16_t b = half_table_bits[pick];
    if (b == 0 && x < 0) b = 0x8000; /* a negative value rounding to zero keeps its sign */
    return b;
}

/* bfloat16 by rint: x scaled so its 8 significant bits are the integer part (binade of x, never
 * below the smallest normal's, as subnormals share that spacing), rounded in the default
 * (nearest-even) mode, scaled back. */
static uint32_t ref_bf16_bits(float xf)
{
    double x = xf;
    if (x != x) return 0x7fc00000u;
    if (isinf(x) || x == 0) return bits(xf);
    int e = ilogb(x);
    if (e < -126) e = -126;
    double r = ldexp(rint(ldexp(x, 7 - e)), e - 7);
    float rf = (float)r; /* exact, or +-inf past the largest float */
    return bits(rf);
}

/* A float drawn from a mix meant to hit every path: any bit pattern, the half range's binades
 * (subnormals included), exact half midpoints, and bfloat16 midpoints. */
static float draw_float(t_rng *r)
{
    uint64_t u = e3g_splitmix64(&r->state);
    switch (u & 3) {
    case 0: return from_bits((uint32_t)(u >> 32));
    case 1: { /* binades 2^-27 .. 2^17 */
        int e = (int)((u >> 8) % 45) - 27;
        float x = ldexpf(1.0f + (float)((u >> 32) & 0xffffff) * 0x1p-24f, e);
        return (u >> 2) & 1 ? -x : x;
    }
    case 2: { /* a half midpoint, or a float next to it */
        uint16_t h = (uint16_t)((u >> 16) & 0x7bfe);
        float v = (float)(e3g_half_to_double(h) + e3g_half_to_double((uint16_t)(h + 1))) / 2;
        int d = (int)((u >> 40) % 3) - 1;
        return from_bits(bits(v) + (uint32_t)d) * ((u >> 2) & 1 ? -1 : 1);
    }
    default: { /* a bfloat16 midpoint: low 16 bits 0x8000, or next to it */
        uint32_t b = (uint32_t)(u >> 32) & 0xffff0000u;
        int d = (int)((u >> 8) % 3) - 1;
        return from_bits(b | (uint32_t)(0x8000 + d));
    }
    }
}

/* ------------------------------------------------------------------ conversions */

static void test_f16_all_patterns(void **state)
{
    (void)state;
    for (uint32_t h = 0; h < 0x10000; h++) {
        float x = e3g_f16_to_f32((uint16_t)h);
        int e = h >> 10 & 31, f = h & 1023;
        if (e == 31 && f) { /* NaN stays NaN */
            assert_true(x != x);
            uint16_t b = e3g_f32_to_f16(x);
            assert_true((b & 0x7c00) == 0x7c00 && (b & 0x3ff));
            continue;
        }
        double want = e == 31 ? INFINITY : e == 0 ? ldexp(f, -24) : ldexp(1024 + f, e - 25);
        if (h & 0x8000) want = -want;
        if ((double)x != want || !!signbit(x) != !!(h & 0x8000))
            fail_msg("half 0x%04x decodes to %.9g, expected %.9g", h, (double)x, want);
        uint16_t back = e3g_f32_to_f16(x);
        uint16_t expect = e == 31 ? (uint16_t)((h & 0x8000) | 0x7bff) : (uint16_t)h; /* inf clamps */
        if (back != expect) fail_msg("half 0x%04x -> %.9g -> 0x%04x", h, (double)x, back);
    }
    /* the clamp and the rounding at the top of the range */
    assert_int_equal(e3g_f32_to_f16(65504.0f), 0x7bff);
    assert_int_equal(e3g_f32_to_f16(65519.0f), 0x7bff);
    assert_int_equal(e3g_f32_to_f16(65520.0f), 0x7bff);
    assert_int_equal(e3g_f32_to_f16(1e30f), 0x7bff);
    assert_int_equal(e3g_f32_to_f16(-INFINITY), 0xfbff);
    assert_int_equal(e3g_f32_to_f16(0x1p-25f), 0x0000);        /* tie to even zero */
    assert_int_equal(e3g_f32_to_f16(0x1.000002p-25f), 0x0001); /* just above: smallest */
    assert_int_equal(e3g_f32_to_f16(-0x1p-26f), 0x8000);
    assert_int_equal(e3g_f32_to_f16(0x1.8p-24f), 0x0002);      /* 1.5 units: tie to 2 */
    assert_int_equal(e3g_f32_to_f16(0x1.ff8p-15f), 0x03ff);    /* largest subnormal */
    assert_int_equal(e3g_f32_to_f16(0x1.ffbp-15f), 0x03ff);
    assert_int_equal(e3g_f32_to_f16(0x1.ffcp-15f), 0x0400);    /* tie: up to the even normal */
}

static void test_bf16_all_patterns(void **state)
{
    (void)state;
    for (uint32_t b = 0; b < 0x10000; b++) {
        float x = e3g_bf16_to_f32((uint16_t)b);
        assert_true(bits(x) == b << 16);
        uint16_t back = e3g_f32_to_bf16(x);
        int nan = (b & 0x7f80) == 0x7f80 && (b & 0x7f);
        if (nan ? !((back & 0x7f80) == 0x7f80 && (back & 0x7f)) : back != b)
            fail_msg("bf16 0x%04x -> 0x%04x", b, back);
    }
    assert_int_equal(e3g_f32_to_bf16(from_bits(0x3f808000u)), 0x3f80); /* tie: even */
    assert_int_equal(e3g_f32_to_bf16(from_bits(0x3f818000u)), 0x3f82); /* tie: up to even */
    assert_int_equal(e3g_f32_to_bf16(from_bits(0x3f808001u)), 0x3f81);
    assert_int_equal(e3g_f32_to_bf16(from_bits(0x7f7fffffu)), 0x7f80); /* FLT_MAX -> inf */
    assert_int_equal(e3g_f32_to_bf16(from_bits(0x7f800001u)) & 0x7f80, 0x7f80); /* NaN */
    assert_true(e3g_f32_to_bf16(from_bits(0x7f800001u)) & 0x7f);
}

#define NRANDOM (3 << 20)

static void test_random_against_references(void **state)
{
    (void)state;
    build_half_table();
    t_rng r;
    t_rng_seed(&r, 2024);
    float *x = malloc(NRANDOM * sizeof *x);
    for (int i = 0; i < NRANDOM; i++) x[i] = draw_float(&r);
    for (int i = 0; i < NRANDOM; i++) {
        uint16_t h = e3g_f32_to_f16(x[i]), hr = ref_f16(x[i]);
        int nan = x[i] != x[i];
        if (nan ? !((h & 0x7c00) == 0x7c00 && (h & 0x3ff)) : h != hr)
            fail_msg("f16 of %a (0x%08x): 0x%04x, reference 0x%04x", (double)x[i], bits(x[i]), h,
                     hr);
        uint16_t b = e3g_f32_to_bf16(x[i]);
        uint32_t br = ref_bf16_bits(x[i]);
        if (nan ? !((b & 0x7f80) == 0x7f80 && (b & 0x7f)) : (uint32_t)b << 16 != br)
            fail_msg("bf16 of %a (0x%08x): 0x%04x, reference 0x%08x", (double)x[i], bits(x[i]),
                     b, br);
    }

    /* numpy: float16 of the clipped floats, bfloat16 by bits (RNE on the top half) */
    if (!numpy_available()) {
        free(x);
        skip();
    }
    e3g_err err = {{0}};
    e3g_array a;
    int64_t n = NRANDOM;
    e3g_array_init(&a, "x", E3G_F4, 1, &n);
    memcpy(a.data, x, NRANDOM * sizeof *x);
    const char *in = t_path(t_scratch(), "floats.npy");
    if (e3g_npy_save(in, &a, &err)) fail_msg("%s", err.msg);
    e3g_array_free(&a);
    char cmd[2048];
    snprintf(cmd, sizeof cmd,
             "/usr/bin/python3 -c \"import numpy as np\n"
             "x = np.load('%s')\n"
             "with np.errstate(all='ignore'):\n"
             "    h = np.clip(x, -65504, 65504).astype('<f2').view('<u2')\n"
             "u = x.view('<u4').astype(np.uint64)\n"
             "b = ((u + 0x7fff + ((u >> 16) & 1)) >> 16).astype('<u2')\n"
             "nan = np.isnan(x)\n"
             "b[nan] = 0x7fc0\n"
             "h[nan] = 0x7e00\n"
             "np.save('%s', h)\n"
             "np.save('%s', b)\n\"",
             in, t_path(t_scratch(), "np_f16.npy"), t_path(t_scratch(), "np_bf16.npy"));
    assert_int_equal(system(cmd), 0);
    e3g_array hf, bf;
    if (e3g_npy_load(t_path(t_scratch(), "np_f16.npy"), &hf, &err) ||
        e3g_npy_load(t_path(t_scratch(), "np_bf16.npy"), &bf, &err))
        fail_msg("%s", err.msg);
    assert_int_equal(hf.dtype, E3G_U2);
    assert_int_equal(hf.count, NRANDOM);
    const uint16_t *nh = hf.data, *nb = bf.data;
    for (int i = 0; i < NRANDOM; i++) {
        if (x[i] != x[i]) continue; /* NaN-ness is checked above */
        uint16_t h = e3g_f32_to_f16(x[i]), b = e3g_f32_to_bf16(x[i]);
        if (h != nh[i] || b != nb[i])
            fail_msg("%a: f16 0x%04x (numpy 0x%04x), bf16 0x%04x (numpy 0x%04x)", (double)x[i],
                     h, nh[i], b, nb[i]);
    }
    e3g_array_free(&hf);
    e3g_array_free(&bf);
    free(x);
}

/* ------------------------------------------------------------------ the cache in memory */

static const char *const ids3[] = {"s000", "subject_1.a", "Z-9"};

static void test_new(void **state)
{
    (void)state;
    e3g_err err = {{0}};
    const float init = 1e-4f;
    e3g_codecache *cc = e3g_codecache_new(3, ids3, 4, 16, 16, init, 7, &err);
    if (!cc) fail_msg("%s", err.msg);
    int64_t n = e3g_codecache_numel(cc);
    assert_int_equal(n, 4 * 16 * 16);
    float *code = malloc((size_t)n * sizeof *code), *m = malloc((size_t)n * sizeof *m),
          *v = malloc((size_t)n * sizeof *v);
    for (int i = 0; i < 3; i++) {
        assert_string_equal(cc->ids[i], ids3[i]);
        assert_int_equal(cc->step[i], 0);
        e3g_codecache_get(cc, i, code, m, v);
        double sum = 0, sq = 0, lo = 1, hi = -1;
        for (int64_t k = 0; k < n; k++) {
            assert_true(fabsf(code[k]) <= init * (1 + 1e-3f)); /* half rounding of the bound */
            assert_true(m[k] == 0 && v[k] == 0);
            sum += code[k], sq += (double)code[k] * code[k];
            lo = fmin(lo, code[k]), hi = fmax(hi, code[k]);
        }
        /* uniform on [-init, init]: mean 0 (sd init/sqrt(3n)), variance init^2/3 */
        assert_true(fabs(sum / n) < 4 * init / sqrt(3.0 * n));
        assert_true(fabs(sq / n / (init * init / 3) - 1) < 0.1);
        assert_true(lo < -0.99 * init && hi > 0.99 * init);
    }
    /* a subject's code depends on (seed, index) alone; another seed gives another code */
    static const char *const ids2[] = {"other", "x"};
    e3g_codecache *c2 = e3g_codecache_new(2, ids2, 4, 16, 16, init, 7, &err);
    e3g_codecache *c3 = e3g_codecache_new(2, ids2, 4, 16, 16, init, 8, &err);
    assert_memory_equal(c2->code + n, cc->code + n, (size_t)n * 2);
    assert_memory_equal(c2->code, cc->code, (size_t)n * 2);
    assert_true(memcmp(c3->code, cc->code, (size_t)n * 2) != 0);
    assert_true(memcmp(cc->code, cc->code + n, (size_t)n * 2) != 0);
    e3g_codecache_free(c2);
    e3g_codecache_free(c3);

    /* errors */
    static const char *const dup[] = {"a", "b", "a"}, *const bad[] = {"a", "b c"},
                             *const empty[] = {""},
                             *const lng[] = {"abcdefghijklmnopqrstuvwxyz012345"};
    assert_null(e3g_codecache_new(3, dup, 1, 1, 1, init, 0, &err));
    t_assert_msg2(&err, "'ids'", "entry 2 'a' repeats entry 0");
    assert_null(e3g_codecache_new(2, bad, 1, 1, 1, init, 0, &err));
    t_assert_msg2(&err, "'ids'", "entry 1 has a character outside");
    assert_null(e3g_codecache_new(1, empty, 1, 1, 1, init, 0, &err));
    t_assert_msg2(&err, "'ids'", "empty");
    assert_null(e3g_codecache_new(1, lng, 1, 1, 1, init, 0, &err));
    t_assert_msg2(&err, "'ids'", "longer than 31");
    assert_null(e3g_codecache_new(1, ids3, 0, 1, 1, init, 0, &err));
    t_assert_msg2(&err, "'code'", "extents (1,0,1,1)");
    assert_null(e3g_codecache_new(1, ids3, 1, 1, 1, NAN, 0, &err));
    t_assert_msg2(&err, "init", "finite");
    free(code), free(m), free(v);
    e3g_codecache_free(cc);
}

static void test_get_put(void **state)
{
    (void)state;
    e3g_err err = {{0}};
    e3g_codecache *cc = e3g_codecache_new(2, ids3, 1, 2, 4, 1e-4f, 1, &err);
    const float code[8] = {0.1f, -3.3f, 1e6f, -INFINITY, 65519.0f, 0x1p-25f, 0x1.8p-24f, 2.5f};
    const float m[8] = {0.1f, -1.00390625f, 1.01171875f, 3e38f, -2e-40f, 0, -0.0f, 7};
    const float v[8] = {1, 2, 3, 4, 5, 6, 7, 8};
    uint16_t before[8];
    memcpy(before, cc->code, sizeof before);
    e3g_codecache_put(cc, 1, code, m, v);
    assert_memory_equal(cc->code, before, sizeof before); /* subject 0 untouched */
    float c2[8], m2[8], v2[8];
    e3g_codecache_get(cc, 1, c2, m2, v2);
    for (int k = 0; k < 8; k++) {
        assert_int_equal(cc->code[8 + k], ref_f16(code[k]));
        assert_int_equal(bits(m2[k]), ref_bf16_bits(m[k]));
        assert_true(v2[k] == v[k]);
    }
    assert_true(c2[2] == 65504 && c2[3] == -65504 && c2[4] == 65504);
    /* m and v may be NULL: only the code changes */
    float z8[8] = {0};
    e3g_codecache_put(cc, 1, z8, NULL, NULL);
    e3g_codecache_get(cc, 1, c2, NULL, NULL);
    e3g_codecache_get(cc, 1, NULL, m2, NULL);
    assert_true(c2[5] == 0 && m2[1] == e3g_bf16_to_f32(e3g_f32_to_bf16(m[1])));
    e3g_codecache_free(cc);
}

/* Adam in double from the decoded 16-bit state: the step the float32 one approximates. */
static void ref_adam(double *p, double *m, double *v, const float *g, int64_t n, int64_t t,
                     double lr, double b1, double b2, double eps)
{
    double bc1 = 1 - pow(b1, (double)t), bc2 = 1 - pow(b2, (double)t);
    for (int64_t k = 0; k < n; k++) {
        m[k] = b1 * m[k] + (1 - b1) * g[k];
        v[k] = b2 * v[k] + (1 - b2) * (double)g[k] * g[k];
        p[k] -= lr / bc1 * m[k] / (sqrt(v[k]) / sqrt(bc2) + eps);
    }
}

/* |a - b| within `ulps` units of the 16-bit format at b (11 significant bits for half, 8 for
 * bfloat16, and the half's subnormal spacing), plus `abs`. */
static int close16(double a, double b, int mant_bits, double ulps, double abs)
{
    double unit = b == 0 ? 0 : ldexp(1.0, ilogb(b) - (mant_bits - 1));
    if (mant_bits == 11 && unit < 0x1p-24) unit = 0x1p-24;
    return fabs(a - b) <= ulps * unit + abs;
}

static void test_adam(void **state)
{
    (void)state;
    e3g_err err = {{0}};
    const int64_t n = 3 * 8 * 8;
    e3g_codecache *cc = e3g_codecache_new(2, ids3, 3, 8, 8, 0.5f, 3, &err);
    t_rng r;
    t_rng_seed(&r, 5);
    float *g = malloc((size_t)n * sizeof *g), *c = malloc((size_t)n * sizeof *c),
          *m = malloc((size_t)n * sizeof *m), *v = malloc((size_t)n * sizeof *v);
    double *P = malloc((size_t)n * sizeof *P), *M = malloc((size_t)n * sizeof *M),
           *V = malloc((size_t)n * sizeof *V), *p1 = malloc((size_t)n * sizeof *p1),
           *m1 = malloc((size_t)n * sizeof *m1), *v1 = malloc((size_t)n * sizeof *v1);
    e3g_codecache_get(cc, 1, c, m, v);
    for (int64_t k = 0; k < n; k++) P[k] = c[k], M[k] = 0, V[k] = 0;
    const double lr[5] = {0.04, 0.04, 0.02, 0.02, 0.01}; /* lr may change between steps */
    uint16_t s0[3 * 8 * 8];
    memcpy(s0, cc->code, sizeof s0);
    for (int t = 1; t <= 5; t++) {
        for (int64_t k = 0; k < n; k++) g[k] = (float)t_urange(&r, -1, 1) * (k % 7 == 0 ? 1e-3f : 1);
        /* one step in double from exactly this 16-bit state */
        e3g_codecache_get(cc, 1, c, m, v);
        for (int64_t k = 0; k < n; k++) p1[k] = c[k], m1[k] = m[k], v1[k] = v[k];
        ref_adam(p1, m1, v1, g, n, t, lr[t - 1], 0.9, 0.999, 1e-8);
        ref_adam(P, M, V, g, n, t, lr[t - 1], 0.9, 0.999, 1e-8);
        e3g_codecache_adam_step(cc, 1, g, (float)lr[t - 1], 0.9f, 0.999f, 1e-8f);
        assert_int_equal(cc->step[1], t);
        assert_int_equal(cc->step[0], 0);
        e3g_codecache_get(cc, 1, c, m, v);
        for (int64_t k = 0; k < n; k++) {
            /* this step: the 16-bit result is the double step rounded, within one unit (float32
             * arithmetic may fall on the other side of a rounding boundary) */
            if (!close16(c[k], p1[k], 11, 1.0, 1e-6) || !close16(m[k], m1[k], 8, 1.0, 1e-6) ||
                !close16(v[k], v1[k], 8, 1.0, 1e-6))
                fail_msg("step %d entry %lld: got (%.9g, %.9g, %.9g), double step (%.9g, %.9g, "
                         "%.9g)", t, (long long)k, (double)c[k], (double)m[k], (double)v[k],
                         p1[k], m1[k], v1[k]);
            /* all steps: the 16-bit state drifts from the exact one by its rounding only: the
             * moments by a few bfloat16 units, the code by t half units plus the update's
             * relative error from the moments (2^-8 each, a few per step) times lr */
            double drift = 0;
            for (int s = 0; s < t; s++) drift += lr[s] * 4 * 0x1p-8 * 3;
            double gscale = k % 7 == 0 ? 1e-3 : 1;
            if (!close16(c[k], P[k], 11, t, drift) ||
                !close16(m[k], M[k], 8, 2.0 * t, t * 0x1p-8 * gscale))
                fail_msg("step %d entry %lld: code %.9g (exact %.9g), m %.9g (exact %.9g)", t,
                         (long long)k, (double)c[k], P[k], (double)m[k], M[k]);
        }
    }
    assert_memory_equal(cc->code, s0, sizeof s0); /* subject 0 untouched */
    /* the first step moves every element by lr against its gradient's sign (|m/denom| = 1) */
    e3g_codecache *c1 = e3g_codecache_new(1, ids3, 3, 8, 8, 0.5f, 3, &err);
    float *before = malloc((size_t)n * sizeof *before);
    e3g_codecache_get(c1, 0, before, NULL, NULL);
    for (int64_t k = 0; k < n; k++) g[k] = k % 2 ? 0.3f : -2e-3f;
    e3g_codecache_adam_step(c1, 0, g, 0.04f, 0.9f, 0.999f, 1e-8f);
    e3g_codecache_get(c1, 0, c, NULL, NULL);
    for (int64_t k = 0; k < n; k++) {
        double want = before[k] - 0.04 * (g[k] > 0 ? 1 : -1);
        assert_true(close16(c[k], want, 11, 1.0, 1e-6));
    }
    e3g_codecache_free(c1);
    free(before);
    free(g), free(c), free(m), free(v), free(P), free(M), free(V), free(p1), free(m1), free(v1);
    e3g_codecache_free(cc);
}

static void test_threads_deterministic(void **state)
{
    (void)state;
    e3g_err err = {{0}};
    const int C = 5, Hh = 61, Ww = 67; /* numel 20435: two chunks, the second partial */
    uint16_t *ref[3] = {NULL, NULL, NULL};
    for (int nt = 1; nt <= 3; nt++) {
        e3g_threads_set(nt);
        e3g_codecache *cc = e3g_codecache_new(3, ids3, C, Hh, Ww, 1e-2f, 99, &err);
        int64_t n = e3g_codecache_numel(cc);
        float *g = malloc((size_t)n * sizeof *g);
        t_rng r;
        t_rng_seed(&r, 17);
        for (int step = 0; step < 3; step++) {
            for (int64_t k = 0; k < n; k++) g[k] = (float)t_urange(&r, -1, 1);
            e3g_codecache_adam_step(cc, step % 3, g, 0.04f, 0.9f, 0.999f, 1e-8f);
        }
        free(g);
        uint16_t *all = malloc((size_t)(3 * 3 * n) * 2);
        memcpy(all, cc->code, (size_t)(3 * n) * 2);
        memcpy(all + 3 * n, cc->exp_avg, (size_t)(3 * n) * 2);
        memcpy(all + 6 * n, cc->exp_avg_sq, (size_t)(3 * n) * 2);
        ref[nt - 1] = all;
        if (nt > 1) assert_memory_equal(ref[0], all, (size_t)(9 * n) * 2);
        e3g_codecache_free(cc);
    }
    e3g_threads_set(0);
    for (int i = 0; i < 3; i++) free(ref[i]);
}

/* ------------------------------------------------------------------ train/codes.npz */

/* A small valid cache with non-trivial moments and steps. */
static e3g_codecache *sample_cache(void)
{
    e3g_err err = {{0}};
    e3g_codecache *cc = e3g_codecache_new(3, ids3, 2, 3, 4, 1e-4f, 1, &err);
    int64_t n = e3g_codecache_numel(cc);
    float *g = malloc((size_t)n * sizeof *g);
    for (int i = 0; i < 3; i++)
        for (int s = 0; s <= i; s++) {
            for (int64_t k = 0; k < n; k++) g[k] = (float)sin((double)(k + 7 * i + s));
            e3g_codecache_adam_step(cc, i, g, 0.04f, 0.9f, 0.999f, 1e-8f);
        }
    free(g);
    return cc;
}

typedef struct expect {
    int s;
    const char *const *ids;
    int c, h, w;
} expect;

static int load(const char *path, const void *ctx, e3g_err *err)
{
    const expect *x = ctx;
    e3g_codecache *b = NULL;
    int rc = x ? e3g_codecache_load(path, x->s, x->ids, x->c, x->h, x->w, &b, err)
               : e3g_codecache_load(path, 0, NULL, 0, 0, 0, &b, err);
    if (rc) assert_null(b);
    e3g_codecache_free(b);
    return rc;
}

static void test_file_round_trip(void **state)
{
    (void)state;
    e3g_codecache *a = sample_cache(), *b = NULL;
    e3g_err err = {{0}};
    const char *path = t_path(t_scratch(), "codes.npz");
    if (e3g_codecache_save(a, path, &err)) fail_msg("%s", err.msg);
    if (e3g_codecache_load(path, 3, ids3, 2, 3, 4, &b, &err)) fail_msg("%s", err.msg);
    int64_t n = 3 * e3g_codecache_numel(a);
    assert_true(b->s == 3 && b->c == 2 && b->h == 3 && b->w == 4);
    assert_memory_equal(a->ids, b->ids, 3 * E3G_CODE_ID_MAX);
    assert_memory_equal(a->code, b->code, (size_t)n * 2);
    assert_memory_equal(a->exp_avg, b->exp_avg, (size_t)n * 2);
    assert_memory_equal(a->exp_avg_sq, b->exp_avg_sq, (size_t)n * 2);
    assert_memory_equal(a->step, b->step, 3 * sizeof(int64_t));
    assert_true(b->step[0] == 1 && b->step[2] == 3);
    e3g_codecache_free(b);
    /* the npz view is the file's: same keys in the header's order */
    e3g_npz *z = NULL;
    assert_int_equal(e3g_codecache_to_npz(a, &z, &err), 0);
    static const char *const keys[] = {"ids", "code", "exp_avg", "exp_avg_sq", "step"};
    for (int k = 0; k < 5; k++) assert_string_equal(z->arrays[k].name, keys[k]);
    e3g_npz_free(z);

    if (!numpy_available()) {
        e3g_codecache_free(a);
        skip();
    }
    /* numpy: dtypes, shapes, ids, and values: the half as float16, bfloat16 by bits */
    float *c0 = malloc(24 * sizeof *c0), *m0 = malloc(24 * sizeof *m0);
    e3g_codecache_get(a, 2, c0, m0, NULL);
    char cmd[4096];
    snprintf(cmd, sizeof cmd,
             "/usr/bin/python3 -c \"import numpy as np\n"
             "z = np.load('%s')\n"
             "assert z.files == ['ids', 'code', 'exp_avg', 'exp_avg_sq', 'step'], z.files\n"
             "assert z['ids'].dtype == np.uint8 and z['ids'].shape == (3, 32)\n"
             "ids = [bytes(r).rstrip(bytes(1)).decode() for r in z['ids']]\n"
             "assert ids == ['s000', 'subject_1.a', 'Z-9'], ids\n"
             "assert z['code'].dtype == np.dtype('<f2') and z['code'].shape == (3, 2, 3, 4)\n"
             "assert z['exp_avg'].dtype == np.dtype('<u2') and z['exp_avg_sq'].shape == (3, 2, 3, 4)\n"
             "assert z['step'].dtype == np.dtype('<i8') and list(z['step']) == [1, 2, 3]\n"
             "m = (z['exp_avg'].astype(np.uint32) << 16).view(np.float32)\n"
             "assert z['code'][2, 0, 0, 0].astype(np.float32) == np.float32('%.9g')\n"
             "assert m[2, 1, 2, 3] == np.float32('%.9g')\n\"",
             path, (double)c0[0], (double)m0[23]);
    assert_int_equal(system(cmd), 0);
    free(c0), free(m0);
    e3g_codecache_free(a);
}

/* z with array `key`'s 2-byte entry i set to the bit pattern b. */
static e3g_npz *with_u16(const e3g_npz *z, const char *key, int64_t i, uint16_t b)
{
    e3g_array x = t_array_copy(z, key);
    ((uint16_t *)x.data)[i] = b;
    e3g_npz *c = t_npz_variant(z, NULL, &x);
    e3g_array_free(&x);
    return c;
}

static e3g_npz *with_id(const e3g_npz *z, int i, const char *bytes, size_t n)
{
    e3g_array x = t_array_copy(z, "ids");
    memset((uint8_t *)x.data + i * E3G_CODE_ID_MAX, 0, E3G_CODE_ID_MAX);
    memcpy((uint8_t *)x.data + i * E3G_CODE_ID_MAX, bytes, n);
    e3g_npz *c = t_npz_variant(z, NULL, &x);
    e3g_array_free(&x);
    return c;
}

static void test_file_errors(void **state)
{
    (void)state;
    e3g_codecache *a = sample_cache();
    e3g_err err = {{0}};
    e3g_npz *z = NULL;
    assert_int_equal(e3g_codecache_to_npz(a, &z, &err), 0);
    t_expect_each_key_missing(z, load, NULL);

    /* dtypes and shapes */
    int64_t s3[1] = {3}, s2[1] = {2}, sc[4] = {3, 2, 3, 5}, sc3[3] = {3, 2, 3},
            si[2] = {3, 31}, sc2[4] = {2, 2, 3, 4};
    e3g_array x = t_f64_array("step", 1, s3, 1);
    t_expect_load_error(t_npz_variant(z, NULL, &x), load, NULL, "'step'",
                        "dtype <f8, expected <i8");
    e3g_array_free(&x);
    e3g_array y;
    e3g_array_init(&y, "code", E3G_U2, 4, sc2);
    t_expect_load_error(t_npz_variant(z, NULL, &y), load, NULL, "'code'",
                        "dtype <u2, expected <f2");
    e3g_array_free(&y);
    const struct {
        const char *key;
        e3g_dtype t;
        int ndim;
        const int64_t *shape;
        const char *also;
    } shp[] = {
        {"exp_avg", E3G_U2, 4, sc, "expected shape (3,2,3,4), got (3,2,3,5)"},
        {"exp_avg_sq", E3G_U2, 4, sc2, "expected shape (3,2,3,4)"},
        {"step", E3G_I8, 1, s2, "expected shape (3,), got (2,)"},
        {"ids", E3G_U1, 2, si, "expected shape (3,32), got (3,31)"},
        {"code", E3G_F2, 3, sc3, "3 dimensions, expected 4"},
    };
    for (size_t k = 0; k < sizeof shp / sizeof shp[0]; k++) {
        e3g_array_init(&y, shp[k].key, shp[k].t, shp[k].ndim, shp[k].shape);
        char key[64];
        snprintf(key, sizeof key, "'%s'", shp[k].key);
        t_expect_load_error(t_npz_variant(z, NULL, &y), load, NULL, key, shp[k].also);
        e3g_array_free(&y);
    }
    x = t_f64_array("extra", 1, s3, 1);
    t_expect_load_error(t_npz_variant(z, NULL, &x), load, NULL, "'extra'", "unexpected");
    e3g_array_free(&x);

    /* values */
    t_expect_load_error(with_u16(z, "code", 5, 0x7c00), load, NULL, "'code'", "entry 5 = inf");
    t_expect_load_error(with_u16(z, "code", 6, 0xfe00), load, NULL, "'code'", "entry 6");
    t_expect_load_error(with_u16(z, "exp_avg", 7, 0x7fc0), load, NULL, "'exp_avg'", "entry 7");
    t_expect_load_error(with_u16(z, "exp_avg_sq", 8, 0xbf80), load, NULL, "'exp_avg_sq'",
                        "entry 8 = -1: expected a finite bfloat16 >= 0");
    t_expect_load_error(with_u16(z, "exp_avg_sq", 9, 0x7f80), load, NULL, "'exp_avg_sq'",
                        "entry 9");
    e3g_array st = t_array_copy(z, "step");
    ((int64_t *)st.data)[1] = -1;
    t_expect_load_error(t_npz_variant(z, NULL, &st), load, NULL, "'step'", "entry 1 = -1");
    e3g_array_free(&st);
    t_expect_load_error(with_id(z, 1, "", 0), load, NULL, "'ids'", "entry 1 is empty");
    t_expect_load_error(with_id(z, 0, "a/b", 3), load, NULL, "'ids'", "entry 0 has a character");
    t_expect_load_error(with_id(z, 2, "ab\0c", 4), load, NULL, "'ids'", "not NUL-padded");
    t_expect_load_error(with_id(z, 2, "abcdefghijklmnopqrstuvwxyz012345", 32), load, NULL,
                        "'ids'", "no NUL");
    t_expect_load_error(with_id(z, 2, "s000", 4), load, NULL, "'ids'", "entry 2 's000' repeats");

    /* the caller's expectations: the first differing id or extent is named */
    static const char *const other[] = {"s000", "subject_1.b", "Z-9"}, *const four[] = {
        "s000", "subject_1.a", "Z-9", "new"};
    const expect e1 = {3, other, 0, 0, 0}, e2 = {4, four, 0, 0, 0}, e3 = {2, NULL, 0, 0, 0},
                 e4 = {3, ids3, 2, 3, 5}, e5 = {3, ids3, 4, 0, 0}, e6 = {2, ids3, 0, 0, 0};
    t_expect_load_error(t_npz_variant(z, NULL, NULL), load, &e1, "'ids'",
                        "entry 1 is 'subject_1.a', expected 'subject_1.b'");
    t_expect_load_error(t_npz_variant(z, NULL, NULL), load, &e2, "'ids'",
                        "3 subjects, expected 4 (first difference: entry 3, missing)");
    t_expect_load_error(t_npz_variant(z, NULL, NULL), load, &e3, "'ids'", "3 subjects, expected 2");
    t_expect_load_error(t_npz_variant(z, NULL, NULL), load, &e4, "'code'", "extent W = 4, expected 5");
    t_expect_load_error(t_npz_variant(z, NULL, NULL), load, &e5, "'code'", "extent C = 2, expected 4");
    t_expect_load_error(t_npz_variant(z, NULL, NULL), load, &e6, "'ids'",
                        "entry 2, not expected");
    e3g_npz_free(z);
    e3g_codecache_free(a);
}

static void test_failed_save_writes_nothing(void **state)
{
    (void)state;
    e3g_codecache *a = sample_cache();
    e3g_err err = {{0}};
    const char *path = t_path(t_scratch(), "nosave.npz");
    a->code[3] = 0x7c01;
    t_expect_save_failed(e3g_codecache_save(a, path, &err), &err, path, "'code'");
    a->code[3] = 0;
    a->exp_avg_sq[0] = 0xc000;
    t_expect_save_failed(e3g_codecache_save(a, path, &err), &err, path, "'exp_avg_sq'");
    a->exp_avg_sq[0] = 0;
    a->step[2] = -5;
    t_expect_save_failed(e3g_codecache_save(a, path, &err), &err, path, "'step'");
    a->step[2] = 0;
    a->ids[1][0] = ' ';
    t_expect_save_failed(e3g_codecache_save(a, path, &err), &err, path, "'ids'");
    e3g_npz *z = NULL;
    assert_int_equal(e3g_codecache_to_npz(a, &z, &err), -1);
    assert_null(z);
    e3g_codecache_free(a);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_f16_all_patterns),
        cmocka_unit_test(test_bf16_all_patterns),
        cmocka_unit_test(test_random_against_references),
        cmocka_unit_test(test_new),
        cmocka_unit_test(test_get_put),
        cmocka_unit_test(test_adam),
        cmocka_unit_test(test_threads_deterministic),
        cmocka_unit_test(test_file_round_trip),
        cmocka_unit_test(test_file_errors),
        cmocka_unit_test(test_failed_save_writes_nothing),
    };
    return cmocka_run_group_tests(tests, t_scratch_setup, t_scratch_teardown);
}

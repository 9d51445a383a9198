/* test_spz.c — unit tests of export/spz.c: the bytes of one hand-computed Gaussian, round trips
 * of random sets (versions 2 and 3, SH degrees 0-3) within the derived per-attribute bounds
 * (spz_bounds.c), the glTF axis change checked against the SH polynomials, fixed-point range
 * handling, determinism, and every kind of bad input, truncated or corrupt file rejected with a
 * message naming the field. Interoperability with other readers and writers is
 * test_spz_interop.sh's. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "fsutil.h"
#include "gaussians_ply.h"
#include "spz.h"
#include "spz_bounds.h"
#include "testassert.h"
#include "testutil.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <zlib.h>

static t_rng g_rng = {0x5A17C0DEu};
static char g_dir[64];

static int group_setup(void **state)
{
    (void)state;
    return t_tmpdir(g_dir, sizeof g_dir, "test_spz");
}

static int group_teardown(void **state)
{
    (void)state;
    t_rmtree(g_dir);
    return 0;
}

/* ---- helpers ------------------------------------------------------------------------------ */

/* Random Gaussians of avatar size, plus the edge cases: opacity 0 and 1, w = 0 and w ~ 0
 * rotations, scale 0 and out of range, colours outside what SPZ represents. */
static e3g_gaussians *random_gaussians(int64_t n, int sh_degree)
{
    static const int dims[4] = {0, 3, 8, 15};
    int rest = 3 * dims[sh_degree];
    e3g_gaussians *g = e3g_gaussians_alloc(n);
    g->sh_rest_count = rest;
    g->sh_rest = rest ? e3g_malloc((size_t)(n * rest) * sizeof(float)) : NULL;
    for (int64_t i = 0; i < n; i++) {
        for (int k = 0; k < 3; k++) {
            g->pos[3 * i + k] = (float)t_urange(&g_rng, -1, 1);
            g->scale[3 * i + k] = (float)exp(t_urange(&g_rng, -7, -1));
            g->rgb[3 * i + k] = (float)t_urange(&g_rng, 0, 1);
        }
        float q[4];
        t_random_quat(&g_rng, q);
        double nq = t_qnorm(q);
        for (int k = 0; k < 4; k++)
            g->rot[4 * i + k] = (float)(q[k] / nq);
        g->opacity[i] = (float)t_urange(&g_rng, 0, 1);
        for (int r = 0; r < rest; r++)
            g->sh_rest[i * rest + r] = (float)t_urange(&g_rng, -0.9, 0.9);
    }
    if (n >= 8) {
        g->opacity[0] = 0, g->opacity[1] = 1;
        const float w0[4] = {0, 0.6f, 0, 0.8f}, wsmall[4] = {0.01f, 0.7f, -0.5f, 0.5099f};
        memcpy(g->rot + 8, w0, sizeof w0);
        memcpy(g->rot + 12, wsmall, sizeof wsmall);
        g->scale[9] = 0, g->scale[10] = 1e-6f, g->scale[11] = 1000;
        g->rgb[12] = -1, g->rgb[13] = 2;
    }
    return g;
}

static e3g_gaussians *round_trip(const e3g_gaussians *g, const e3g_spz_opts *o, size_t *bytes,
                                 e3g_spz_info *info)
{
    void *buf;
    size_t n;
    e3g_err err;
    if (e3g_spz_encode_opts(g, o, &buf, &n, &err) != 0)
        fail_msg("encode: %s", err.msg);
    e3g_gaussians *d;
    if (e3g_spz_decode_opts(buf, n, "mem.spz", o ? o->gltf_axes : 0, &d, info, &err) != 0)
        fail_msg("decode: %s", err.msg);
    free(buf);
    if (bytes)
        *bytes = n;
    return d;
}

static void assert_within(const e3g_gaussians *ref, const e3g_gaussians *dec, int version,
                          int bits, spz_errors *e)
{
    spz_compare(ref, dec, version, bits, e);
    if (e->failures)
        fail_msg("%lld values out of bounds; first: %s", (long long)e->failures, e->first);
}

/* gzip of raw bytes (as any SPZ writer would produce), malloc'd. */
static unsigned char *gzip(const unsigned char *raw, size_t n, size_t *out_n)
{
    z_stream z;
    memset(&z, 0, sizeof z);
    assert_int_equal(deflateInit2(&z, 6, Z_DEFLATED, 16 + MAX_WBITS, 8, Z_DEFAULT_STRATEGY), Z_OK);
    size_t cap = deflateBound(&z, n);
    unsigned char *out = malloc(cap);
    z.next_in = (Bytef *)raw, z.avail_in = (uInt)n, z.next_out = out, z.avail_out = (uInt)cap;
    assert_int_equal(deflate(&z, Z_FINISH), Z_STREAM_END);
    *out_n = cap - z.avail_out;
    deflateEnd(&z);
    return out;
}

static unsigned char *gunzip(const void *buf, size_t n, size_t cap, size_t *out_n)
{
    unsigned char *out = malloc(cap);
    z_stream z;
    memset(&z, 0, sizeof z);
    assert_int_equal(inflateInit2(&z, 16 + MAX_WBITS), Z_OK);
    z.next_in = (Bytef *)buf, z.avail_in = (uInt)n, z.next_out = out, z.avail_out = (uInt)cap;
    assert_int_equal(inflate(&z, Z_FINISH), Z_STREAM_END);
    *out_n = cap - z.avail_out;
    inflateEnd(&z);
    return out;
}

/* A raw SPZ header. */
static void header(unsigned char *h, uint32_t version, uint32_t n, int sh, int bits, int flags)
{
    const uint32_t v[3] = {E3G_SPZ_MAGIC, version, n};
    for (int k = 0; k < 3; k++)
        for (int b = 0; b < 4; b++)
            h[4 * k + b] = (unsigned char)(v[k] >> (8 * b));
    h[12] = (unsigned char)sh, h[13] = (unsigned char)bits, h[14] = (unsigned char)flags, h[15] = 0;
}

/* Decodes gzip(raw) and expects failure naming a and b. */
static void expect_decode_fail(const unsigned char *raw, size_t n, const char *a, const char *b)
{
    size_t zn;
    unsigned char *z = gzip(raw, n, &zn);
    e3g_gaussians *g = (e3g_gaussians *)1;
    e3g_err err = {{0}};
    assert_int_equal(e3g_spz_decode(z, zn, "bad.spz", &g, &err), -1);
    assert_null(g);
    t_assert_msg(&err, "bad.spz", NULL);
    t_assert_msg(&err, a, b);
    free(z);
}

/* ---- the bytes ---------------------------------------------------------------------------- */

/* One Gaussian whose bytes follow from the format's formulas by hand. */
static void test_known_bytes(void **state)
{
    (void)state;
    e3g_gaussians *g = e3g_gaussians_alloc(1);
    const float pos[3] = {1.0f, -0.5f, 0.25f}, scale[3] = {1.0f, 0.0f, 1e-3f};
    memcpy(g->pos, pos, sizeof pos);
    memcpy(g->scale, scale, sizeof scale);
    g->opacity[0] = 0.5f;
    g->rgb[0] = 0.5f, g->rgb[1] = 0.0f, g->rgb[2] = 1.0f;
    for (int version = 2; version <= 3; version++) {
        e3g_spz_opts o = {.version = version};
        void *buf;
        size_t n, rn;
        e3g_err err;
        assert_int_equal(e3g_spz_encode_opts(g, &o, &buf, &n, &err), 0);
        unsigned char *raw = gunzip(buf, n, 256, &rn);
        assert_int_equal(rn, 16 + 9 + 1 + 3 + 3 + (version == 3 ? 4 : 3));
        unsigned char h[16];
        header(h, (uint32_t)version, 1, 0, 12, 0);
        assert_memory_equal(raw, h, 16);
        /* 4096, -2048 (0xfff800), 1024 in 24-bit little-endian two's complement. */
        const unsigned char p[9] = {0x00, 0x10, 0x00, 0x00, 0xf8, 0xff, 0x00, 0x04, 0x00};
        assert_memory_equal(raw + 16, p, 9);
        assert_int_equal(raw[25], 128); /* round(0.5 * 255) = round(127.5) */
        /* rgb 0.5 -> sh 0 -> 127.5 -> 128; rgb 0 -> -0.5 / C0 * 38.25 + 127.5 = 59.70 -> 60;
         * rgb 1 -> 195.30 -> 195 */
        assert_int_equal(raw[26], 128);
        assert_int_equal(raw[27], 60);
        assert_int_equal(raw[28], 195);
        /* scale 1 -> (0 + 10) * 16 = 160; 0 -> 0; 1e-3 -> (ln 1e-3 + 10) * 16 = 49.48 -> 49 */
        assert_int_equal(raw[29], 160);
        assert_int_equal(raw[30], 0);
        assert_int_equal(raw[31], 49);
        if (version == 2) { /* identity: x = y = z = 0 -> 127.5 -> 128 */
            const unsigned char r[3] = {128, 128, 128};
            assert_memory_equal(raw + 32, r, 3);
        } else { /* identity: largest is w (index 3), the others 0: 3 << 30 */
            const unsigned char r[4] = {0, 0, 0, 0xc0};
            assert_memory_equal(raw + 32, r, 4);
        }
        free(raw);
        free(buf);
    }
    e3g_gaussians_free(g);
}

/* ---- round trips -------------------------------------------------------------------------- */

static void test_round_trip(void **state)
{
    (void)state;
    const int64_t n = 10000;
    e3g_gaussians *g = random_gaussians(n, 0);
    void *ply;
    size_t ply_n;
    e3g_err err;
    assert_int_equal(e3g_gaussians_serialize_ply(g, &ply, &ply_n, &err), 0);
    free(ply);
    for (int version = 2; version <= 3; version++) {
        e3g_spz_opts o = {.version = version};
        size_t bytes;
        e3g_spz_info info;
        e3g_gaussians *d = round_trip(g, &o, &bytes, &info);
        assert_int_equal(info.version, version);
        assert_int_equal(info.fractional_bits, 12);
        assert_int_equal(info.sh_degree, 0);
        assert_int_equal(info.n, n);
        spz_errors e;
        assert_within(g, d, version, 12, &e);
        printf("spz v%d, %lld random Gaussians: %.2f bytes/Gaussian (PLY %.1f, ratio %.1f); max "
               "errors pos %.3g, opacity %.3g, rgb %.3g, |dln scale| %.3g, rotation %.3g deg "
               "(mean %.3g)\n", version, (long long)n, (double)bytes / (double)n,
               (double)ply_n / (double)n, (double)ply_n / (double)bytes, e.pos, e.opacity, e.rgb,
               e.log_scale, e.rot_deg, e.rot_deg_mean);
        /* The bounds are worst cases; the measured errors must come close to them where the
         * format is the limit (so a decoder off by a whole step would show). */
        assert_true(e.pos > 0.9 * ldexp(1.0, -13));
        assert_true(e.opacity > 0.9 / 510);
        e3g_gaussians_free(d);
    }
    e3g_gaussians_free(g);
}

static void test_round_trip_sh(void **state)
{
    (void)state;
    for (int deg = 1; deg <= 3; deg++)
        for (int version = 2; version <= 3; version++) {
            e3g_gaussians *g = random_gaussians(300, deg);
            e3g_spz_opts o = {.version = version};
            e3g_spz_info info;
            e3g_gaussians *d = round_trip(g, &o, NULL, &info);
            assert_int_equal(info.sh_degree, deg);
            spz_errors e;
            assert_within(g, d, version, 12, &e);
            assert_true(e.sh > 0.02); /* near the bucket bound: the quantisation did happen */
            e3g_gaussians_free(d);
            e3g_gaussians_free(g);
        }
}

/* Version 2 rotations: the encoder's search beats plain rounding where w is small. */
static void test_rotation_v2_search(void **state)
{
    (void)state;
    e3g_gaussians *g = e3g_gaussians_alloc(1);
    /* w = 0.02: plain rounding of x y z alone leaves w = sqrt(1 - |v'|^2) far from 0.02 */
    double q[4] = {0.02, 0.7, -0.5, 0.0};
    q[3] = sqrt(1 - q[0] * q[0] - q[1] * q[1] - q[2] * q[2]);
    for (int k = 0; k < 4; k++)
        g->rot[k] = (float)q[k];
    g->scale[0] = g->scale[1] = g->scale[2] = 0.01f;
    e3g_gaussians *d = round_trip(g, NULL, NULL, NULL);
    double dot = 0;
    for (int k = 0; k < 4; k++)
        dot += d->rot[k] * q[k];
    double deg = 2 * acos(fmin(1, fabs(dot))) * 180 / M_PI;
    /* plain rounding: x y z bytes 217, 64, 217 (v = 0.702, -0.498, 0.702...) */
    uint8_t b[3];
    double v2 = 0, pd = 0;
    for (int k = 0; k < 3; k++) {
        b[k] = (uint8_t)round(q[k + 1] * 127.5 + 127.5);
        double v = b[k] / 127.5 - 1;
        v2 += v * v, pd += v * q[k + 1];
    }
    double w = sqrt(fmax(0, 1 - v2));
    double plain = 2 * acos(fmin(1, fabs(pd + w * q[0]) / sqrt(v2 + w * w))) * 180 / M_PI;
    printf("w = 0.02 rotation, version 2: %.3f degrees off (plain rounding: %.3f)\n", deg, plain);
    assert_true(deg < 0.6 * plain);
    e3g_gaussians_free(d);
    e3g_gaussians_free(g);
}

/* The real SH basis up to degree 3 (Inria's order and signs), to check the glTF axis change. */
static void sh_basis(const double d[3], double Y[15])
{
    double x = d[0], y = d[1], z = d[2];
    const double C1 = 0.4886025119029199;
    const double C2[5] = {1.0925484305920792, -1.0925484305920792, 0.31539156525252005,
                          -1.0925484305920792, 0.5462742152960396};
    const double C3[7] = {-0.5900435899266435, 2.890611442640554, -0.4570457994644658,
                          0.3731763325901154, -0.4570457994644658, 1.445305721320277,
                          -0.5900435899266435};
    Y[0] = -C1 * y, Y[1] = C1 * z, Y[2] = -C1 * x;
    Y[3] = C2[0] * x * y, Y[4] = C2[1] * y * z, Y[5] = C2[2] * (2 * z * z - x * x - y * y);
    Y[6] = C2[3] * x * z, Y[7] = C2[4] * (x * x - y * y);
    Y[8] = C3[0] * y * (3 * x * x - y * y), Y[9] = C3[1] * x * y * z;
    Y[10] = C3[2] * y * (4 * z * z - x * x - y * y);
    Y[11] = C3[3] * z * (2 * z * z - 3 * x * x - 3 * y * y);
    Y[12] = C3[4] * x * (4 * z * z - x * x - y * y), Y[13] = C3[5] * z * (x * x - y * y);
    Y[14] = C3[6] * x * (x * x - 3 * y * y);
}

static void test_gltf_axes(void **state)
{
    (void)state;
    e3g_gaussians *g = random_gaussians(200, 3);
    e3g_spz_opts o = {.gltf_axes = 1};
    /* Stored and read back in glTF axes: the round trip bounds hold. */
    e3g_gaussians *d = round_trip(g, &o, NULL, NULL);
    spz_errors e;
    assert_within(g, d, 2, 12, &e);
    e3g_gaussians_free(d);
    /* Read raw, the file holds the Gaussians rotated by pi about y (x, z negated). */
    e3g_spz_opts raw_o = {.gltf_axes = 0};
    void *buf;
    size_t n;
    e3g_err err;
    assert_int_equal(e3g_spz_encode_opts(g, &o, &buf, &n, &err), 0);
    e3g_gaussians *r;
    assert_int_equal(e3g_spz_decode(buf, n, "mem.spz", &r, &err), 0);
    free(buf);
    (void)raw_o;
    for (int64_t i = 0; i < g->n; i++) {
        assert_true(fabs(r->pos[3 * i] + g->pos[3 * i]) <= 2.5e-4);
        assert_true(fabs(r->pos[3 * i + 1] - g->pos[3 * i + 1]) <= 2.5e-4);
        assert_true(fabs(r->pos[3 * i + 2] + g->pos[3 * i + 2]) <= 2.5e-4);
        /* R_raw = F R F with F = diag(-1, 1, -1) */
        float Rg[9], Rr[9];
        e3g_quat_to_matrix(g->rot + 4 * i, Rg);
        e3g_quat_to_matrix(r->rot + 4 * i, Rr);
        const double F[3] = {-1, 1, -1};
        double worst = 0;
        for (int a = 0; a < 3; a++)
            for (int b = 0; b < 3; b++)
                worst = fmax(worst, fabs(Rr[3 * a + b] - F[a] * F[b] * Rg[3 * a + b]));
        assert_true(worst < 0.6); /* version 2 rotations near w = 0 are coarse */
        /* The view-dependent colour seen from d in glTF axes equals the raw file's seen from
         * F d (SH evaluated from the polynomials, not from the sign table). */
        for (int t = 0; t < 4; t++) {
            double dir[3] = {t_urange(&g_rng, -1, 1), t_urange(&g_rng, -1, 1),
                             t_urange(&g_rng, -1, 1)};
            double nd = sqrt(dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]);
            double Fd[3] = {-dir[0] / nd, dir[1] / nd, -dir[2] / nd}, dn[3];
            for (int k = 0; k < 3; k++)
                dn[k] = dir[k] / nd;
            double Y[15], YF[15];
            sh_basis(dn, Y);
            sh_basis(Fd, YF);
            for (int c = 0; c < 3; c++) {
                double fg = 0, fr = 0;
                for (int k = 0; k < 15; k++) {
                    fg += Y[k] * g->sh_rest[i * 45 + c * 15 + k];
                    fr += YF[k] * r->sh_rest[i * 45 + c * 15 + k];
                }
                /* 15 coefficients, each off by <= 8.5/128, basis values below ~1.1 */
                assert_true(fabs(fg - fr) <= 15 * 1.1 * 8.5 / 128);
            }
        }
    }
    e3g_gaussians_free(r);
    e3g_gaussians_free(g);
}

static void test_fractional_bits(void **state)
{
    (void)state;
    e3g_gaussians *g = random_gaussians(100, 0);
    g->pos[5] = 3000.0f; /* > 2^11 = 2048: the default 12 bits cannot hold it */
    e3g_spz_info info;
    e3g_gaussians *d = round_trip(g, NULL, NULL, &info);
    assert_int_equal(info.fractional_bits, 11);
    spz_errors e;
    assert_within(g, d, 2, 11, &e);
    e3g_gaussians_free(d);
    /* More bits where asked: finer positions. */
    g->pos[5] = 0.5f;
    e3g_spz_opts o = {.fractional_bits = 18};
    d = round_trip(g, &o, NULL, &info);
    assert_int_equal(info.fractional_bits, 18);
    assert_within(g, d, 2, 18, &e);
    assert_true(e.pos <= ldexp(1.0, -19) * 1.01);
    e3g_gaussians_free(d);
    /* Asked bits that do not hold a position: an error naming the Gaussian. */
    g->pos[5] = 40.0f; /* 2^(23 - 18) = 32 */
    void *buf = (void *)1;
    size_t n;
    e3g_err err;
    assert_int_equal(e3g_spz_encode_opts(g, &o, &buf, &n, &err), -1);
    assert_null(buf);
    t_assert_msg(&err, "Gaussian 1", "fixed-point range");
    e3g_gaussians_free(g);
}

static void test_deterministic_and_empty(void **state)
{
    (void)state;
    e3g_gaussians *g = random_gaussians(500, 1);
    void *a, *b;
    size_t na, nb;
    e3g_err err;
    assert_int_equal(e3g_spz_encode(g, &a, &na, &err), 0);
    assert_int_equal(e3g_spz_encode(g, &b, &nb, &err), 0);
    assert_int_equal(na, nb);
    assert_memory_equal(a, b, na);
    free(a);
    free(b);
    e3g_gaussians_free(g);
    g = e3g_gaussians_alloc(0);
    e3g_spz_info info;
    e3g_gaussians *d = round_trip(g, NULL, NULL, &info);
    assert_int_equal(d->n, 0);
    assert_int_equal(info.n, 0);
    e3g_gaussians_free(d);
    e3g_gaussians_free(g);
}

/* Version 1 files (float16 positions) still decode. */
static void test_decode_v1(void **state)
{
    (void)state;
    unsigned char raw[16 + 6 + 1 + 3 + 3 + 3];
    header(raw, 1, 1, 0, 0, 0);
    /* float16: 1.5 = 0x3e00, -2 = 0xc000, 0.25 = 0x3400 */
    const unsigned char p[6] = {0x00, 0x3e, 0x00, 0xc0, 0x00, 0x34};
    memcpy(raw + 16, p, 6);
    raw[22] = 255;
    raw[23] = raw[24] = raw[25] = 128;
    raw[26] = raw[27] = raw[28] = 160;
    raw[29] = raw[30] = raw[31] = 128;
    size_t zn;
    unsigned char *z = gzip(raw, sizeof raw, &zn);
    e3g_gaussians *g;
    e3g_err err;
    assert_int_equal(e3g_spz_decode(z, zn, "v1.spz", &g, &err), 0);
    assert_true(g->pos[0] == 1.5f && g->pos[1] == -2.0f && g->pos[2] == 0.25f);
    assert_true(g->opacity[0] == 1.0f);
    assert_true(fabs(g->scale[0] - 1.0) < 1e-6);
    assert_true(g->rot[0] > 0.9999f);
    e3g_gaussians_free(g);
    free(z);
}

/* ---- bad input ---------------------------------------------------------------------------- */

static void test_encode_errors(void **state)
{
    (void)state;
    struct {
        const char *what, *expect;
    } cases[] = {
        {"nan pos", "position y"}, {"opacity", "opacity 1.5"}, {"scale", "scale 1 = -1"},
        {"zero quat", "zero quaternion"}, {"cov3", "cov3"}, {"sh count", "sh_rest_count 5"},
        {"version", "version 4"},
    };
    for (size_t c = 0; c < E3G_ARRAY_LEN(cases); c++) {
        e3g_gaussians *g = random_gaussians(10, 0);
        e3g_spz_opts o = {0};
        switch (c) {
        case 0: g->pos[3 * 7 + 1] = NAN; break;
        case 1: g->opacity[7] = 1.5f; break;
        case 2: g->scale[3 * 7 + 1] = -1; break;
        case 3: memset(g->rot + 4 * 7, 0, 4 * sizeof(float)); break;
        case 4: /* covariances alone (with scale and rotation too, cov3 is ignored) */
            e3g_gaussians_alloc_cov3(g), free(g->rot), g->rot = NULL;
            break;
        case 5: g->sh_rest_count = 5, g->sh_rest = e3g_calloc(50, sizeof(float)); break;
        case 6: o.version = 4; break;
        }
        void *buf = (void *)1;
        size_t n;
        e3g_err err = {{0}};
        assert_int_equal(e3g_spz_encode_opts(g, &o, &buf, &n, &err), -1);
        assert_null(buf);
        t_assert_msg(&err, cases[c].expect, c < 4 ? "Gaussian 7" : NULL);
        /* A failed save leaves nothing under the name. */
        const char *path = t_path(g_dir, "fail.spz");
        assert_int_equal(e3g_spz_save_opts(path, g, &o, &err), -1);
        t_assert_msg(&err, path, cases[c].expect);
        assert_int_equal(access(path, F_OK), -1);
        assert_int_equal(t_count_entries(g_dir), 0);
        e3g_gaussians_free(g);
    }
}

static void test_decode_errors(void **state)
{
    (void)state;
    /* A valid raw body of 2 points, version 2, degree 0, from our encoder. */
    e3g_gaussians *g = random_gaussians(2, 0);
    void *good;
    size_t good_n, rn;
    e3g_err err;
    assert_int_equal(e3g_spz_encode(g, &good, &good_n, &err), 0);
    unsigned char *raw = gunzip(good, good_n, 4096, &rn);
    assert_int_equal(rn, 16 + 2 * 19);
    unsigned char bad[256];

    memcpy(bad, raw, rn), bad[0] ^= 1;
    expect_decode_fail(bad, rn, "magic", NULL);
    memcpy(bad, raw, rn), header(bad, 5, 2, 0, 12, 0);
    expect_decode_fail(bad, rn, "version 5", NULL);
    memcpy(bad, raw, rn), header(bad, 2, 2, 4, 12, 0);
    expect_decode_fail(bad, rn, "shDegree 4", NULL);
    memcpy(bad, raw, rn), header(bad, 2, 2, 0, 24, 0);
    expect_decode_fail(bad, rn, "fractionalBits 24", NULL);
    memcpy(bad, raw, rn), header(bad, 2, 2, 0, 12, 0x82);
    expect_decode_fail(bad, rn, "flags 0x82", NULL);
    memcpy(bad, raw, rn), bad[15] = 7;
    expect_decode_fail(bad, rn, "reserved byte is 7", NULL);
    memcpy(bad, raw, rn), header(bad, 2, E3G_SPZ_MAX_POINTS + 1u, 0, 12, 0);
    expect_decode_fail(bad, rn, "numPoints 33554433", "limit");
    /* Within the limit, but far more than a 90-byte gzip stream can inflate to: refused before
     * the 600 MB buffer is allocated. */
    memcpy(bad, raw, rn), header(bad, 2, 30000000u, 0, 12, 0);
    expect_decode_fail(bad, rn, "numPoints 30000000", "can hold");
    memcpy(bad, raw, rn), header(bad, 2, 3, 0, 12, 0);
    expect_decode_fail(bad, rn, "ends after 54 of the 73 bytes", NULL);
    memcpy(bad, raw, rn), header(bad, 2, 1, 0, 12, 0);
    expect_decode_fail(bad, rn, "longer than the 35 bytes", NULL);
    expect_decode_fail(raw, 10, "shorter than the 16-byte header", NULL);

    e3g_gaussians *d = (e3g_gaussians *)1;
    /* Not gzip at all; an uncompressed (or version 4) NGSP header. */
    assert_int_equal(e3g_spz_decode("hello, world, not gzip", 22, "x.spz", &d, &err), -1);
    t_assert_msg(&err, "x.spz", "1f 8b");
    assert_int_equal(e3g_spz_decode(raw, rn, "x.spz", &d, &err), -1);
    t_assert_msg(&err, "x.spz", "version 4");
    /* Truncated at every length: always an error, never a crash. */
    for (size_t cut = 0; cut < good_n; cut++) {
        d = (e3g_gaussians *)1;
        assert_int_equal(e3g_spz_decode(good, cut, "cut.spz", &d, &err), -1);
        assert_null(d);
        t_assert_msg(&err, "cut.spz", NULL);
    }
    d = (e3g_gaussians *)1;
    assert_int_equal(e3g_spz_decode(good, good_n - 3, "cut.spz", &d, &err), -1);
    t_assert_msg(&err, "truncated", NULL);
    /* A flipped bit in the deflate data or the CRC: corrupt. */
    unsigned char *c = malloc(good_n + 4);
    memcpy(c, good, good_n);
    c[good_n - 6] ^= 0x10; /* inside the CRC-32 */
    assert_int_equal(e3g_spz_decode(c, good_n, "crc.spz", &d, &err), -1);
    t_assert_msg(&err, "crc.spz", "corrupt");
    /* Bytes after the gzip stream. */
    memcpy(c, good, good_n);
    memcpy(c + good_n, "junk", 4);
    assert_int_equal(e3g_spz_decode(c, good_n + 4, "tail.spz", &d, &err), -1);
    t_assert_msg(&err, "4 bytes follow", NULL);
    free(c);
    free(raw);
    free(good);
    e3g_gaussians_free(g);
}

static void test_save_load(void **state)
{
    (void)state;
    e3g_gaussians *g = random_gaussians(50, 2);
    const char *path = t_path(g_dir, "a/b.spz");
    e3g_err err;
    assert_int_equal(e3g_spz_save(path, g, &err), 0);
    e3g_gaussians *d;
    assert_int_equal(e3g_spz_load(path, &d, &err), 0);
    spz_errors e;
    assert_within(g, d, 2, 12, &e);
    e3g_gaussians_free(d);
    assert_int_equal(e3g_spz_load(t_path(g_dir, "missing.spz"), &d, &err), -1);
    t_assert_msg(&err, "missing.spz", NULL);
    e3g_gaussians_free(g);
    t_rmtree(t_path(g_dir, "a"));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_known_bytes),
        cmocka_unit_test(test_round_trip),
        cmocka_unit_test(test_round_trip_sh),
        cmocka_unit_test(test_rotation_v2_search),
        cmocka_unit_test(test_gltf_axes),
        cmocka_unit_test(test_fractional_bits),
        cmocka_unit_test(test_deterministic_and_empty),
        cmocka_unit_test(test_decode_v1),
        cmocka_unit_test(test_encode_errors),
        cmocka_unit_test(test_decode_errors),
        cmocka_unit_test(test_save_load),
    };
    return cmocka_run_group_tests(tests, group_setup, group_teardown);
}

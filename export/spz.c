/* spz.c — the SPZ encoder and decoder declared in spz.h: the attribute packing of versions 1-3
 * (fixed-point positions, byte alphas, colours, log scales, first-three or smallest-three
 * rotations, bucketed SH), the gzip layer through zlib, and the checks a reader of outside data
 * needs (every count against the bytes and a limit before allocating). It does not read or
 * write version 4 (ZSTD), SPZ extensions, or reorder Gaussians: point i of the file is
 * Gaussian i. */
#include "spz.h"

#include "fsutil.h"

#include <limits.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <zlib.h>

#define SPZ_HEADER_BYTES 16
#define SPZ_COLOR_SCALE 0.15
#define SPZ_FLAG_ANTIALIASED 0x1
#define SPZ_DEFAULT_FRACTIONAL_BITS 12
#define SPZ_MAX_FRACTIONAL_BITS 23
#define SPZ_INT24_MAX 8388607
/* deflate never compresses better than about 1032:1; a header claiming more data than that
 * ratio allows from the compressed size is rejected before its buffer is allocated. */
#define SPZ_MAX_INFLATE_RATIO 1032
/* SH quantisation of the reference encoder: 5 bits for degree 1, 4 bits above. */
/* Version 2 rotations: how far around the rounded bytes the encoder searches (+-2: 125 triples;
 * on random rotations the mean error drops from 0.99 to 0.68 degrees, the worst from 10.8 to 7.6). */
#define SPZ_ROT_SEARCH 2
#define SPZ_SH1_BUCKET 8
#define SPZ_SHREST_BUCKET 16

/* Coefficients per channel for SH degree 0..3. */
static const int sh_dim[4] = {0, 3, 8, 15};

/* Signs of the SH coefficients (Inria order: y z x | xy yz z2 xz x2-y2 | seven cubics) under
 * x -> -x, z -> -z, the rotation by pi about y that takes glTF's LUF to SPZ's RUB: each basis
 * polynomial changes sign with the parity of its x and z powers. */
static const int sh_sign_gltf[15] = {1, -1, -1, -1, -1, 1, 1, 1, 1, 1, 1, -1, -1, -1, -1};

typedef struct spz_layout {
    size_t pos, alpha, color, scale, rot, sh; /* bytes per point of each attribute */
} spz_layout;

static spz_layout layout_for(int version, int sh_degree)
{
    spz_layout l = {version == 1 ? 6 : 9, 1, 3, 3, version >= 3 ? 4 : 3,
                    (size_t)sh_dim[sh_degree] * 3};
    return l;
}

static size_t layout_point_bytes(const spz_layout *l)
{
    return l->pos + l->alpha + l->color + l->scale + l->rot + l->sh;
}

static uint8_t to_u8(double x)
{
    double r = round(x);
    return (uint8_t)(r < 0 ? 0 : r > 255 ? 255 : r);
}

static void put_u32(unsigned char *p, uint32_t v)
{
    p[0] = (unsigned char)v, p[1] = (unsigned char)(v >> 8), p[2] = (unsigned char)(v >> 16);
    p[3] = (unsigned char)(v >> 24);
}

static uint32_t get_u32(const unsigned char *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

/* ---- encoding ------------------------------------------------------------------------------- */

static int check_input(const e3g_gaussians *g, int *sh_degree, e3g_err *err)
{
    if (g->cov3 && (!g->scale || !g->rot))
        return e3g_fail(err, "SPZ: the Gaussians carry only precomputed covariances (cov3); SPZ "
                             "stores scale and rotation: convert the covariances first");
    if (!g->pos || !g->scale || !g->rot || !g->opacity || !g->rgb)
        return e3g_fail(err, "SPZ: the Gaussians lack one of pos, scale, rot, opacity, rgb");
    if (g->n < 0 || g->n > E3G_SPZ_MAX_POINTS)
        return e3g_fail(err, "SPZ: %lld Gaussians (expected 0..%d, the format's limit here)",
                        (long long)g->n, E3G_SPZ_MAX_POINTS);
    int d = -1;
    for (int k = 0; k < 4; k++)
        if (g->sh_rest_count == sh_dim[k] * 3)
            d = k;
    if (d < 0 || (d > 0 && !g->sh_rest))
        return e3g_fail(err, "SPZ: sh_rest_count %d (expected 0, 9, 24 or 45 coefficients: SH "
                             "degree 0..3)", g->sh_rest_count);
    *sh_degree = d;
    static const char *axis = "xyz";
    for (int64_t i = 0; i < g->n; i++) {
        for (int k = 0; k < 3; k++) {
            if (!isfinite(g->pos[3 * i + k]))
                return e3g_fail(err, "SPZ: Gaussian %lld: position %c is not finite",
                                (long long)i, axis[k]);
            float s = g->scale[3 * i + k];
            if (!(isfinite(s) && s >= 0))
                return e3g_fail(err, "SPZ: Gaussian %lld: scale %d = %g (expected a finite "
                                     "number >= 0)", (long long)i, k, (double)s);
            if (!isfinite(g->rgb[3 * i + k]))
                return e3g_fail(err, "SPZ: Gaussian %lld: rgb %d is not finite", (long long)i, k);
        }
        double n2 = 0;
        for (int k = 0; k < 4; k++) {
            float q = g->rot[4 * i + k];
            if (!isfinite(q))
                return e3g_fail(err, "SPZ: Gaussian %lld: rotation %d is not finite",
                                (long long)i, k);
            n2 += (double)q * q;
        }
        if (!(n2 > 0))
            return e3g_fail(err, "SPZ: Gaussian %lld: rotation is the zero quaternion",
                            (long long)i);
        float o = g->opacity[i];
        if (!(o >= 0 && o <= 1))
            return e3g_fail(err, "SPZ: Gaussian %lld: opacity %g (expected 0..1)", (long long)i,
                            (double)o);
        for (int r = 0; r < g->sh_rest_count; r++)
            if (!isfinite(g->sh_rest[i * g->sh_rest_count + r]))
                return e3g_fail(err, "SPZ: Gaussian %lld: sh_rest %d is not finite",
                                (long long)i, r);
    }
    return 0;
}

/* The fractional bits: as asked (checked), or the default lowered until every position fits. */
static int choose_fractional_bits(const e3g_gaussians *g, int asked, int *bits, e3g_err *err)
{
    double maxabs = 0;
    int64_t imax = 0;
    for (int64_t i = 0; i < 3 * g->n; i++)
        if (fabs(g->pos[i]) > maxabs)
            maxabs = fabs(g->pos[i]), imax = i / 3;
    if (asked < 0 || asked > SPZ_MAX_FRACTIONAL_BITS)
        return e3g_fail(err, "SPZ: fractional_bits %d (expected 1..%d, or 0 for automatic)", asked,
                        SPZ_MAX_FRACTIONAL_BITS);
    int b = asked ? asked : SPZ_DEFAULT_FRACTIONAL_BITS;
    while (!asked && b > 1 && round(ldexp(maxabs, b)) > SPZ_INT24_MAX)
        b--;
    if (round(ldexp(maxabs, b)) > SPZ_INT24_MAX)
        return e3g_fail(err, "SPZ: Gaussian %lld: position coordinate %g is out of the 24-bit "
                             "fixed-point range +-%g of %d fractional bits", (long long)imax,
                        maxabs, ldexp(1.0, 23 - b), b);
    *bits = b;
    return 0;
}

/* The unit quaternion of Gaussian i in SPZ order x y z w (double), with the glTF axis change. */
static void unit_quat_xyzw(const float *wxyz, int gltf_axes, double q[4])
{
    double w = wxyz[0], x = wxyz[1], y = wxyz[2], z = wxyz[3];
    double n = sqrt(w * w + x * x + y * y + z * z);
    q[0] = x / n, q[1] = y / n, q[2] = z / n, q[3] = w / n;
    if (gltf_axes)
        q[0] = -q[0], q[2] = -q[2];
}

/* How a reader decodes version-2 bytes: v = b / 127.5 - 1, w = sqrt(max(0, 1 - |v|^2)). */
static void decode_first_three(const uint8_t b[3], double q[4])
{
    double v2 = 0;
    for (int k = 0; k < 3; k++)
        q[k] = b[k] / 127.5 - 1, v2 += q[k] * q[k];
    q[3] = sqrt(v2 < 1 ? 1 - v2 : 0);
}

/* |cos| of half the angle between unit q and the normalised decode of b. */
static double first_three_fit(const double q[4], const uint8_t b[3])
{
    double d[4], dot = 0, n2 = 0;
    decode_first_three(b, d);
    for (int k = 0; k < 4; k++)
        dot += d[k] * q[k], n2 += d[k] * d[k];
    return fabs(dot) / sqrt(n2);
}

/* Version 2: x y z bytes of q with w >= 0. Rounding each component alone can lose much of w
 * where w is small (w is derived from the other three), so the triples around the rounded one
 * (SPZ_ROT_SEARCH) are tried, those inside the unit ball, and the one that decodes closest to q
 * is kept (ties: the first in a fixed order, so the bytes are deterministic). */
static void pack_first_three(const double qin[4], uint8_t out[3])
{
    double q[4];
    double s = qin[3] < 0 ? -1 : 1;
    for (int k = 0; k < 4; k++)
        q[k] = s * qin[k];
    uint8_t base[3], best[3];
    for (int k = 0; k < 3; k++)
        base[k] = best[k] = to_u8(q[k] * 127.5 + 127.5);
    double best_fit = first_three_fit(q, base);
    enum { R = SPZ_ROT_SEARCH, W = 2 * R + 1 };
    for (int c = 0; c < W * W * W; c++) {
        int d[3] = {c % W - R, c / W % W - R, c / (W * W) - R};
        uint8_t b[3];
        double v2 = 0;
        int ok = d[0] || d[1] || d[2];
        for (int k = 0; k < 3 && ok; k++) {
            int v = base[k] + d[k];
            ok = v >= 0 && v <= 255;
            b[k] = (uint8_t)v;
            double x = v / 127.5 - 1;
            v2 += x * x;
        }
        if (!ok || v2 > 1)
            continue;
        double fit = first_three_fit(q, b);
        if (fit > best_fit)
            best_fit = fit, memcpy(best, b, 3);
    }
    memcpy(out, best, 3);
}

/* Version 3: the largest |component| dropped (made positive), the other three as sign and 9 bits
 * of |q_i| / sqrt(1/2), packed first to last from the high bits down. */
static void pack_smallest_three(const double q[4], uint8_t out[4])
{
    int il = 0;
    for (int k = 1; k < 4; k++)
        if (fabs(q[k]) > fabs(q[il]))
            il = k;
    int negate = q[il] < 0;
    uint32_t comp = (uint32_t)il;
    for (int k = 0; k < 4; k++) {
        if (k == il)
            continue;
        uint32_t neg = (uint32_t)((q[k] < 0) ^ negate);
        double m = floor(511.0 * fabs(q[k]) / M_SQRT1_2 + 0.5);
        uint32_t mag = (uint32_t)(m > 511 ? 511 : m);
        comp = comp << 10 | neg << 9 | mag;
    }
    put_u32(out, comp);
}

static uint8_t pack_sh(double x, int bucket)
{
    double q = round(x * 128.0 + 128.0);
    q = floor((q + bucket / 2) / bucket) * bucket;
    return (uint8_t)(q < 0 ? 0 : q > 255 ? 255 : q);
}

/* The uncompressed SPZ bytes (header + attributes). */
static unsigned char *pack(const e3g_gaussians *g, int version, int bits, int sh_degree,
                           const e3g_spz_opts *o, size_t *size)
{
    spz_layout l = layout_for(version, sh_degree);
    size_t n = (size_t)g->n;
    *size = SPZ_HEADER_BYTES + n * layout_point_bytes(&l);
    unsigned char *buf = e3g_malloc(*size), *h = buf;
    put_u32(h, E3G_SPZ_MAGIC);
    put_u32(h + 4, (uint32_t)version);
    put_u32(h + 8, (uint32_t)n);
    h[12] = (unsigned char)sh_degree, h[13] = (unsigned char)bits;
    h[14] = o->antialiased ? SPZ_FLAG_ANTIALIASED : 0, h[15] = 0;
    unsigned char *pos = buf + SPZ_HEADER_BYTES, *alpha = pos + n * l.pos;
    unsigned char *color = alpha + n * l.alpha, *scale = color + n * l.color;
    unsigned char *rot = scale + n * l.scale, *sh = rot + n * l.rot;
    const double flip[3] = {o->gltf_axes ? -1 : 1, 1, o->gltf_axes ? -1 : 1};
    int K = sh_dim[sh_degree];
    for (size_t i = 0; i < n; i++) {
        for (int k = 0; k < 3; k++) {
            int32_t v = (int32_t)round(ldexp(flip[k] * g->pos[3 * i + k], bits));
            uint32_t u = (uint32_t)v;
            unsigned char *p = pos + 9 * i + 3 * k;
            p[0] = (unsigned char)u, p[1] = (unsigned char)(u >> 8), p[2] = (unsigned char)(u >> 16);
            double sh0 = ((double)g->rgb[3 * i + k] - 0.5) / E3G_SH_C0;
            color[3 * i + k] = to_u8(sh0 * (SPZ_COLOR_SCALE * 255.0) + 127.5);
            double s = g->scale[3 * i + k];
            scale[3 * i + k] = s > 0 ? to_u8((log(s) + 10.0) * 16.0) : 0;
        }
        alpha[i] = to_u8(g->opacity[i] * 255.0);
        double q[4];
        unit_quat_xyzw(g->rot + 4 * i, o->gltf_axes, q);
        if (version >= 3)
            pack_smallest_three(q, rot + 4 * i);
        else
            pack_first_three(q, rot + 3 * i);
        /* sh_rest is channel-major (c * K + k); SPZ coefficient-major (k * 3 + c). */
        for (int k = 0; k < K; k++)
            for (int c = 0; c < 3; c++) {
                double x = g->sh_rest[i * (size_t)(3 * K) + (size_t)(c * K + k)];
                if (o->gltf_axes)
                    x *= sh_sign_gltf[k];
                sh[i * (size_t)(3 * K) + (size_t)(k * 3 + c)] =
                    pack_sh(x, k < 3 ? SPZ_SH1_BUCKET : SPZ_SHREST_BUCKET);
            }
    }
    return buf;
}

/* gzip (RFC 1952 through zlib: no name, mtime 0), level 9: deterministic bytes. */
static int gzip_bytes(const unsigned char *in, size_t n, void **out, size_t *nout, e3g_err *err)
{
    z_stream z;
    memset(&z, 0, sizeof z);
    if (deflateInit2(&z, 9, Z_DEFLATED, 16 + MAX_WBITS, 9, Z_DEFAULT_STRATEGY) != Z_OK)
        return e3g_fail(err, "SPZ: zlib deflateInit2 failed");
    size_t cap = deflateBound(&z, (uLong)n);
    unsigned char *buf = e3g_malloc(cap);
    z.next_in = (Bytef *)in;
    z.avail_in = (uInt)n; /* n <= E3G_SPZ_MAX_POINTS * 64 + 16 < 4 GiB */
    z.next_out = buf;
    z.avail_out = (uInt)cap;
    int rc = deflate(&z, Z_FINISH);
    size_t got = cap - z.avail_out;
    deflateEnd(&z);
    if (rc != Z_STREAM_END) {
        free(buf);
        return e3g_fail(err, "SPZ: zlib deflate failed (%d)", rc);
    }
    *out = buf;
    *nout = got;
    return 0;
}

int e3g_spz_encode_opts(const e3g_gaussians *g, const e3g_spz_opts *opts, void **buf, size_t *n,
                        e3g_err *err)
{
    *buf = NULL;
    *n = 0;
    e3g_spz_opts o = opts ? *opts : (e3g_spz_opts){0};
    int version = o.version ? o.version : 2;
    if (version != 2 && version != 3)
        return e3g_fail(err, "SPZ: version %d (expected 2 or 3; 2 is what spz-js, Babylon.js, "
                             "three.js and splat-transform all read)", o.version);
    int sh_degree = 0, bits = 0;
    if (check_input(g, &sh_degree, err) != 0 ||
        choose_fractional_bits(g, o.fractional_bits, &bits, err) != 0)
        return -1;
    size_t raw_n;
    unsigned char *raw = pack(g, version, bits, sh_degree, &o, &raw_n);
    int rc = gzip_bytes(raw, raw_n, buf, n, err);
    free(raw);
    return rc;
}

int e3g_spz_encode(const e3g_gaussians *g, void **buf, size_t *n, e3g_err *err)
{
    return e3g_spz_encode_opts(g, NULL, buf, n, err);
}

int e3g_spz_save_opts(const char *path, const e3g_gaussians *g, const e3g_spz_opts *opts,
                      e3g_err *err)
{
    void *buf;
    size_t n;
    if (e3g_spz_encode_opts(g, opts, &buf, &n, err) != 0)
        return e3g_failwrap(err, "%s", path);
    int rc = e3g_write_file_atomic(path, buf, n, err);
    free(buf);
    return rc;
}

int e3g_spz_save(const char *path, const e3g_gaussians *g, e3g_err *err)
{
    return e3g_spz_save_opts(path, g, NULL, err);
}

/* ---- decoding ------------------------------------------------------------------------------- */

/* A gunzip cursor over a buffer of any size (zlib counts in 32 bits, so input and output are
 * fed in pieces). */
typedef struct gz_reader {
    z_stream z;
    const unsigned char *in;
    size_t in_left; /* not yet handed to zlib */
    int ended;      /* the gzip trailer (CRC-32 and length, checked by zlib) was reached */
    const char *path;
} gz_reader;

/* Inflates up to n bytes into out, fewer only where the stream ends (*got says how many). */
static int gz_read(gz_reader *r, unsigned char *out, size_t n, size_t *got, e3g_err *err)
{
    *got = 0;
    while (*got < n && !r->ended) {
        if (r->z.avail_in == 0 && r->in_left > 0) {
            size_t chunk = r->in_left < UINT_MAX ? r->in_left : UINT_MAX;
            r->z.next_in = (Bytef *)r->in;
            r->z.avail_in = (uInt)chunk;
            r->in += chunk;
            r->in_left -= chunk;
        }
        size_t want = n - *got < UINT_MAX ? n - *got : UINT_MAX;
        r->z.next_out = out + *got;
        r->z.avail_out = (uInt)want;
        int rc = inflate(&r->z, Z_NO_FLUSH);
        *got += want - r->z.avail_out;
        if (rc == Z_STREAM_END)
            r->ended = 1;
        else if (rc == Z_BUF_ERROR && r->z.avail_in == 0 && r->in_left == 0)
            return e3g_fail(err, "%s: truncated SPZ file: the gzip stream ends early (after %zu "
                                 "decompressed bytes)", r->path, (size_t)r->z.total_out);
        else if (rc != Z_OK && rc != Z_BUF_ERROR)
            return e3g_fail(err, "%s: corrupt SPZ file: bad gzip data (%s)", r->path,
                            r->z.msg ? r->z.msg : "zlib error");
    }
    return 0;
}

static int parse_header(const unsigned char *h, const char *path, size_t compressed,
                        e3g_spz_info *info, e3g_err *err)
{
    uint32_t magic = get_u32(h), version = get_u32(h + 4), count = get_u32(h + 8);
    if (magic != E3G_SPZ_MAGIC)
        return e3g_fail(err, "%s: SPZ header: magic 0x%08x (expected 0x%08x, \"NGSP\")", path,
                        magic, E3G_SPZ_MAGIC);
    if (version < 1 || version > 3)
        return e3g_fail(err, "%s: SPZ header: version %u (expected 1, 2 or 3)", path, version);
    if (count > E3G_SPZ_MAX_POINTS)
        return e3g_fail(err, "%s: SPZ header: numPoints %u exceeds the limit %d", path, count,
                        E3G_SPZ_MAX_POINTS);
    if (h[12] > 3)
        return e3g_fail(err, "%s: SPZ header: shDegree %d (expected 0..3)", path, h[12]);
    if (version >= 2 && h[13] > SPZ_MAX_FRACTIONAL_BITS)
        return e3g_fail(err, "%s: SPZ header: fractionalBits %d (expected 0..%d)", path, h[13],
                        SPZ_MAX_FRACTIONAL_BITS);
    if (h[14] & ~SPZ_FLAG_ANTIALIASED)
        return e3g_fail(err, "%s: SPZ header: flags 0x%02x has unknown bits (expected 0 or 0x01, "
                             "antialiased)", path, h[14]);
    if (h[15] != 0)
        return e3g_fail(err, "%s: SPZ header: reserved byte is %d (expected 0)", path, h[15]);
    info->version = (int)version;
    info->n = count;
    info->sh_degree = h[12];
    info->fractional_bits = h[13];
    info->antialiased = h[14] & SPZ_FLAG_ANTIALIASED;
    spz_layout l = layout_for(info->version, info->sh_degree);
    size_t need = (size_t)count * layout_point_bytes(&l);
    if (need / SPZ_MAX_INFLATE_RATIO > compressed)
        return e3g_fail(err, "%s: SPZ header: numPoints %u needs %zu bytes of data, more than "
                             "a gzip stream of %zu bytes can hold", path, count, need, compressed);
    return 0;
}

static float half_to_float(uint16_t h)
{
    int e = h >> 10 & 0x1f, m = h & 0x3ff;
    double v = e == 0 ? ldexp(m, -24) : e == 31 ? (m ? NAN : INFINITY) : ldexp(m + 1024, e - 25);
    return (float)(h & 0x8000 ? -v : v);
}

static void normalise_store(const double q[4] /* x y z w */, int gltf_axes, float *wxyz)
{
    double n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    double s = gltf_axes ? -1 : 1;
    wxyz[0] = (float)(q[3] / n), wxyz[1] = (float)(s * q[0] / n);
    wxyz[2] = (float)(q[1] / n), wxyz[3] = (float)(s * q[2] / n);
}

static void unpack_smallest_three(const unsigned char *b, double q[4])
{
    uint32_t comp = get_u32(b);
    int il = (int)(comp >> 30);
    double sum = 0;
    for (int k = 3; k >= 0; k--) {
        if (k == il)
            continue;
        double v = M_SQRT1_2 * (double)(comp & 511) / 511.0;
        q[k] = comp >> 9 & 1 ? -v : v;
        sum += q[k] * q[k];
        comp >>= 10;
    }
    q[il] = sqrt(sum < 1 ? 1 - sum : 0);
}

/* Attributes to Gaussians (data holds exactly what the header declares). */
static int unpack(const unsigned char *data, const e3g_spz_info *info, int gltf_axes,
                  const char *path, e3g_gaussians *g, e3g_err *err)
{
    spz_layout l = layout_for(info->version, info->sh_degree);
    size_t n = (size_t)info->n;
    const unsigned char *pos = data + SPZ_HEADER_BYTES, *alpha = pos + n * l.pos;
    const unsigned char *color = alpha + n * l.alpha, *scale = color + n * l.color;
    const unsigned char *rot = scale + n * l.scale, *sh = rot + n * l.rot;
    const double flip[3] = {gltf_axes ? -1 : 1, 1, gltf_axes ? -1 : 1};
    int K = sh_dim[info->sh_degree];
    for (size_t i = 0; i < n; i++) {
        for (int k = 0; k < 3; k++) {
            double p;
            if (info->version == 1) {
                const unsigned char *b = pos + 6 * i + 2 * k;
                p = half_to_float((uint16_t)(b[0] | b[1] << 8));
                if (!isfinite(p))
                    return e3g_fail(err, "%s: SPZ point %zu: float16 position %c is not finite",
                                    path, i, "xyz"[k]);
            } else {
                const unsigned char *b = pos + 9 * i + 3 * k;
                int32_t v = (int32_t)(b[0] | b[1] << 8 | (uint32_t)b[2] << 16);
                if (v & 0x800000)
                    v -= 0x1000000;
                p = ldexp((double)v, -info->fractional_bits);
            }
            g->pos[3 * i + k] = (float)(flip[k] * p);
            double sh0 = (color[3 * i + k] / 255.0 - 0.5) / SPZ_COLOR_SCALE;
            g->rgb[3 * i + k] = (float)(0.5 + E3G_SH_C0 * sh0);
            g->scale[3 * i + k] = (float)exp(scale[3 * i + k] / 16.0 - 10.0);
        }
        g->opacity[i] = (float)(alpha[i] / 255.0);
        double q[4];
        if (info->version >= 3)
            unpack_smallest_three(rot + 4 * i, q);
        else
            decode_first_three(rot + 3 * i, q);
        normalise_store(q, gltf_axes, g->rot + 4 * i);
        for (int k = 0; k < K; k++)
            for (int c = 0; c < 3; c++) {
                double x = (sh[i * (size_t)(3 * K) + (size_t)(k * 3 + c)] - 128.0) / 128.0;
                g->sh_rest[i * (size_t)(3 * K) + (size_t)(c * K + k)] =
                    (float)(gltf_axes ? x * sh_sign_gltf[k] : x);
            }
    }
    return 0;
}

int e3g_spz_decode_opts(const void *buf, size_t n, const char *path, int gltf_axes,
                        e3g_gaussians **out, e3g_spz_info *info_out, e3g_err *err)
{
    *out = NULL;
    const unsigned char *b = buf;
    if (n >= 4 && get_u32(b) == E3G_SPZ_MAGIC)
        return e3g_fail(err, "%s: SPZ version 4 or an uncompressed SPZ (plain \"NGSP\" header): "
                             "not supported (expected a gzipped SPZ of version 1-3)", path);
    if (n < 18 || b[0] != 0x1f || b[1] != 0x8b)
        return e3g_fail(err, "%s: not an SPZ file (expected a gzip stream: bytes 1f 8b)", path);
    gz_reader r = {.in = b, .in_left = n, .path = path};
    if (inflateInit2(&r.z, 16 + MAX_WBITS) != Z_OK)
        return e3g_fail(err, "%s: zlib inflateInit2 failed", path);
    unsigned char h[SPZ_HEADER_BYTES];
    size_t got;
    e3g_spz_info info;
    unsigned char *data = NULL;
    int rc = gz_read(&r, h, sizeof h, &got, err);
    if (rc == 0 && got < sizeof h)
        rc = e3g_fail(err, "%s: SPZ data of %zu bytes is shorter than the 16-byte header", path,
                      got);
    if (rc == 0)
        rc = parse_header(h, path, n, &info, err);
    size_t total = 0;
    if (rc == 0) {
        spz_layout l = layout_for(info.version, info.sh_degree);
        total = SPZ_HEADER_BYTES + (size_t)info.n * layout_point_bytes(&l);
        data = e3g_malloc(total);
        memcpy(data, h, sizeof h);
        rc = gz_read(&r, data + sizeof h, total - sizeof h, &got, err);
        if (rc == 0 && got < total - sizeof h)
            rc = e3g_fail(err, "%s: SPZ data ends after %zu of the %zu bytes its header declares "
                               "(numPoints %lld)", path, sizeof h + got, total,
                          (long long)info.n);
    }
    if (rc == 0 && !r.ended) { /* the stream must end exactly here */
        unsigned char extra;
        rc = gz_read(&r, &extra, 1, &got, err);
        if (rc == 0 && got)
            rc = e3g_fail(err, "%s: SPZ data is longer than the %zu bytes its header declares "
                               "(numPoints %lld)", path, total, (long long)info.n);
    }
    if (rc == 0 && r.z.avail_in + r.in_left > 0)
        rc = e3g_fail(err, "%s: %zu bytes follow the SPZ gzip stream", path,
                      (size_t)r.z.avail_in + r.in_left);
    inflateEnd(&r.z);
    e3g_gaussians *g = NULL;
    if (rc == 0) {
        g = e3g_gaussians_alloc(info.n);
        int K3 = sh_dim[info.sh_degree] * 3;
        g->sh_rest_count = K3;
        g->sh_rest = K3 ? e3g_malloc((size_t)info.n * (size_t)K3 * sizeof(float)) : NULL;
        rc = unpack(data, &info, gltf_axes, path, g, err);
    }
    free(data);
    if (rc != 0) {
        e3g_gaussians_free(g);
        return -1;
    }
    if (info_out)
        *info_out = info;
    *out = g;
    return 0;
}

int e3g_spz_decode(const void *buf, size_t n, const char *path, e3g_gaussians **out, e3g_err *err)
{
    return e3g_spz_decode_opts(buf, n, path, 0, out, NULL, err);
}

int e3g_spz_load(const char *path, e3g_gaussians **out, e3g_err *err)
{
    *out = NULL;
    char *data;
    size_t n;
    if (e3g_read_file(path, &data, &n, err) != 0)
        return -1;
    int rc = e3g_spz_decode(data, n, path, out, err);
    free(data);
    return rc;
}

/* npy.c — NumPy .npy and .npz reading and writing; npy.h is the contract.
 * Reading: a byte source (a memory slice, or raw inflate over one) feeds the .npy parser, so npz
 * entries inflate straight into the array buffer; every size a header claims is checked against
 * the bytes really present before anything is allocated, so hostile files cannot make us allocate
 * more than a small multiple of their own size. Writing streams each zip entry (stored or
 * deflated) into an atomic output file, with fixed timestamps and zip64 fields only when needed. */
#define ZLIB_CONST
#include "npy.h"
#include "fsutil.h"
#include "npy_internal.h"

#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

#if !defined(__BYTE_ORDER__) || __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "npy.c assumes a little-endian host: array data is kept in memory as stored on disk"
#endif

/* ---------------------------------------------------------------- dtypes, shapes, arrays */

static const struct {
    const char *name;
    size_t size;
} dtype_info[] = {
    [E3G_F4] = {"<f4", 4}, [E3G_F8] = {"<f8", 8}, [E3G_I4] = {"<i4", 4}, [E3G_U4] = {"<u4", 4},
    [E3G_I8] = {"<i8", 8}, [E3G_U8] = {"<u8", 8}, [E3G_U1] = {"|u1", 1}, [E3G_B1] = {"|b1", 1},
    [E3G_F2] = {"<f2", 2}, [E3G_U2] = {"<u2", 2},
};

static int dtype_valid(e3g_dtype t)
{
    return (unsigned)t < E3G_ARRAY_LEN(dtype_info);
}

size_t e3g_dtype_size(e3g_dtype t)
{
    return dtype_valid(t) ? dtype_info[t].size : 0;
}

const char *e3g_dtype_name(e3g_dtype t)
{
    return dtype_valid(t) ? dtype_info[t].name : "?";
}

/* ---------------------------------------------------------------- half precision */

double e3g_half_to_double(uint16_t h)
{
    int e = h >> 10 & 0x1f, m = h & 0x3ff;
    double v = e == 0 ? ldexp(m, -24) : e == 31 ? (m ? NAN : INFINITY) : ldexp(m | 0x400, e - 25);
    return h & 0x8000 ? -v : v;
}

/* Works on the double's bits so the one rounding is exact: the 52-bit mantissa is cut to the
 * half's 10 bits (normal) or to multiples of 2^-24 (subnormal), rounding half to even; a carry
 * out of the mantissa steps the exponent, up to infinity. */
uint16_t e3g_half_from_double(double x)
{
    uint64_t b;
    memcpy(&b, &x, sizeof b);
    uint16_t sign = (uint16_t)(b >> 48 & 0x8000);
    uint64_t ab = b & 0x7fffffffffffffffull;
    if (ab > 0x7ff0000000000000ull)
        return sign | 0x7e00; /* NaN stays NaN (quiet) */
    int e = (int)(ab >> 52) - 1023;
    if (e > 15)
        return sign | 0x7c00;
    if (ab >> 52 == 0)
        return sign; /* double subnormals are far below half's smallest subnormal */
    uint64_t m = (ab & 0xfffffffffffffull) | 1ull << 52; /* value = m * 2^(e-52) */
    int shift;                                            /* bits cut off m */
    uint32_t base;                                        /* the half's exponent field */
    if (e >= -14) {
        shift = 42;
        base = (uint32_t)(e + 14) << 10; /* + the implicit bit in m gives e + 15 */
    } else {
        shift = 28 - e; /* half subnormal unit 2^-24: m * 2^(e-52) / 2^-24 */
        base = 0;
        if (shift > 63)
            return sign;
    }
    uint64_t q = m >> shift, rem = m & ((1ull << shift) - 1), half = 1ull << (shift - 1);
    uint32_t h = base + (uint32_t)q;
    if (rem > half || (rem == half && (q & 1)))
        h++;
    return sign | (uint16_t)h;
}

/* Product of the extents into *count; -1 if an extent is negative or the product overflows.
 * A zero extent gives 0 whatever the others are (numpy allows shape (0, huge)). */
static int shape_count(int ndim, const int64_t *shape, int64_t *count)
{
    for (int i = 0; i < ndim; i++) {
        if (shape[i] < 0)
            return -1;
        if (shape[i] == 0) {
            *count = 0;
            return 0;
        }
    }
    int64_t c = 1;
    for (int i = 0; i < ndim; i++) {
        if (shape[i] > INT64_MAX / c)
            return -1;
        c *= shape[i];
    }
    *count = c;
    return 0;
}

/* "(3,4)", "(5,)", "()"; -1 extents (wildcards in the getters) print as "any". */
static const char *fmt_shape(char *buf, size_t cap, int ndim, const int64_t *shape)
{
    size_t k = (size_t)snprintf(buf, cap, "(");
    for (int i = 0; i < ndim && k < cap; i++) {
        const char *sep = i + 1 < ndim ? "," : (ndim == 1 ? "," : "");
        if (shape[i] == -1)
            k += (size_t)snprintf(buf + k, cap - k, "any%s", sep);
        else
            k += (size_t)snprintf(buf + k, cap - k, "%lld%s", (long long)shape[i], sep);
    }
    if (k < cap)
        snprintf(buf + k, cap - k, ")");
    return buf;
}

void e3g_array_free(e3g_array *a)
{
    if (!a)
        return;
    free(a->data);
    a->data = NULL;
    a->count = 0;
}

void e3g_array_init(e3g_array *a, const char *name, e3g_dtype t, int ndim, const int64_t *shape)
{
    memset(a, 0, sizeof *a);
    snprintf(a->name, sizeof a->name, "%s", name ? name : "");
    a->dtype = dtype_valid(t) ? t : E3G_F8;
    a->ndim = ndim < 0 ? 0 : ndim > E3G_MAX_DIMS ? E3G_MAX_DIMS : ndim;
    for (int i = 0; i < a->ndim; i++)
        a->shape[i] = !shape || shape[i] < 0 ? 0 : shape[i];
    if (shape_count(a->ndim, a->shape, &a->count) != 0)
        a->count = INT64_MAX; /* e3g_calloc reports this as out of memory */
    a->data = e3g_calloc((size_t)a->count, e3g_dtype_size(a->dtype));
}

/* Checks an array handed to a writer: consistent shape, count and data. */
static int check_array(const e3g_array *a, const char *path, e3g_err *err)
{
    int64_t count;
    if (!dtype_valid(a->dtype))
        return e3g_fail(err, "%s: array '%s': invalid dtype code %d", path, a->name,
                        (int)a->dtype);
    if (a->ndim < 0 || a->ndim > E3G_MAX_DIMS)
        return e3g_fail(err, "%s: array '%s': ndim %d outside 0..%d", path, a->name, a->ndim,
                        E3G_MAX_DIMS);
    if (shape_count(a->ndim, a->shape, &count) != 0 || count != a->count ||
        count > INT64_MAX / 8)
        return e3g_fail(err, "%s: array '%s': count %lld does not match its shape", path,
                        a->name, (long long)a->count);
    if (count > 0 && !a->data)
        return e3g_fail(err, "%s: array '%s': no data", path, a->name);
    return 0;
}

static uint64_t array_bytes(const e3g_array *a)
{
    return (uint64_t)a->count * e3g_dtype_size(a->dtype);
}

/* ---------------------------------------------------------------- little-endian fields */

static uint16_t rd16(const uint8_t *p)
{
    return (uint16_t)(p[0] | p[1] << 8);
}

static uint32_t rd32(const uint8_t *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

static uint64_t rd64(const uint8_t *p)
{
    return (uint64_t)rd32(p) | (uint64_t)rd32(p + 4) << 32;
}

static uint8_t *put16(uint8_t *p, uint64_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    return p + 2;
}

static uint8_t *put32(uint8_t *p, uint64_t v)
{
    for (int i = 0; i < 4; i++)
        p[i] = (uint8_t)(v >> (8 * i));
    return p + 4;
}

static uint8_t *put64(uint8_t *p, uint64_t v)
{
    for (int i = 0; i < 8; i++)
        p[i] = (uint8_t)(v >> (8 * i));
    return p + 8;
}

static uint32_t crc_update(uint32_t crc, const void *p, uint64_t n)
{
    return n ? (uint32_t)crc32_z(crc, p, (z_size_t)n) : crc;
}

/* ---------------------------------------------------------------- byte source */

/* Bytes of one .npy image: either a slice of memory or raw-deflate data inflated on demand. */
typedef struct src {
    const uint8_t *in;   /* input not yet handed to the consumer or to zlib */
    uint64_t in_left;
    int inflating;
    z_stream zs;
    int zdone;           /* inflate reached the end of the deflate stream */
    int zerr;            /* the deflate stream is corrupt or truncated */
    uint32_t crc;
} src;

static void src_init_mem(src *s, const void *p, uint64_t n)
{
    memset(s, 0, sizeof *s);
    s->in = p;
    s->in_left = n;
}

static int src_init_inflate(src *s, const void *p, uint64_t n)
{
    src_init_mem(s, p, n);
    if (inflateInit2(&s->zs, -15) != Z_OK)
        return -1;
    s->inflating = 1;
    return 0;
}

static void src_end(src *s)
{
    if (s->inflating)
        inflateEnd(&s->zs);
    s->inflating = 0;
}

enum { ZCHUNK = 1 << 30 }; /* zlib counts in uInt: feed it at most this much at a time */

static uint64_t inflate_some(src *s, uint8_t *d, uint64_t n)
{
    uint64_t got = 0;
    while (got < n && !s->zdone && !s->zerr) {
        if (s->zs.avail_in == 0 && s->in_left) {
            uInt k = s->in_left < ZCHUNK ? (uInt)s->in_left : ZCHUNK;
            s->zs.next_in = s->in;
            s->zs.avail_in = k;
            s->in += k;
            s->in_left -= k;
        }
        uInt want = n - got < ZCHUNK ? (uInt)(n - got) : ZCHUNK;
        s->zs.next_out = d + got;
        s->zs.avail_out = want;
        int r = inflate(&s->zs, Z_NO_FLUSH);
        got += want - s->zs.avail_out;
        if (r == Z_STREAM_END)
            s->zdone = 1;
        else if (r != Z_OK) /* Z_BUF_ERROR here means the input ran out: truncated */
            s->zerr = 1;
    }
    return got;
}

/* Delivers up to n bytes; fewer only at the end of the data or on a corrupt deflate stream. */
static uint64_t src_read(src *s, void *dst, uint64_t n)
{
    uint64_t got;
    if (s->inflating) {
        got = inflate_some(s, dst, n);
    } else {
        got = n < s->in_left ? n : s->in_left;
        if (got)
            memcpy(dst, s->in, got);
        s->in += got;
        s->in_left -= got;
    }
    s->crc = crc_update(s->crc, dst, got);
    return got;
}

/* After the declared bytes were read: the deflate stream must end exactly here. */
static int src_at_end(src *s)
{
    if (!s->inflating)
        return s->in_left == 0;
    if (!s->zdone) {
        uint8_t b;
        if (inflate_some(s, &b, 1) != 0)
            return 0;
    }
    return s->zdone;
}

/* ---------------------------------------------------------------- .npy header dict */

typedef struct npy_hdr {
    e3g_dtype dtype;
    int is_object;
    int fortran;
    int ndim;
    int64_t shape[E3G_MAX_DIMS];
} npy_hdr;

/* Cursor over the header text, with what error messages need. */
typedef struct hcur {
    const char *p, *start, *end;
    const char *file, *name;
    e3g_err *err;
} hcur;

static int hfail(hcur *c, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static int hfail(hcur *c, const char *fmt, ...)
{
    char msg[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    return e3g_fail(c->err, "%s: array '%s': bad .npy header: %s (at header byte %ld)", c->file,
                    c->name, msg, (long)(c->p - c->start));
}

static void skip_ws(hcur *c)
{
    while (c->p < c->end && (*c->p == ' ' || *c->p == '\t' || *c->p == '\n' || *c->p == '\r'))
        c->p++;
}

/* Skips whitespace, then consumes ch if it is next; returns whether it did. */
static int take(hcur *c, char ch)
{
    skip_ws(c);
    if (c->p < c->end && *c->p == ch) {
        c->p++;
        return 1;
    }
    return 0;
}

/* A quoted Python string without escapes (all that dtype strings and keys need). */
static int parse_str(hcur *c, char *out, size_t cap)
{
    skip_ws(c);
    if (c->p >= c->end || (*c->p != '\'' && *c->p != '"'))
        return hfail(c, "expected a quoted string");
    char q = *c->p++;
    size_t k = 0;
    while (c->p < c->end && *c->p != q) {
        if (*c->p == '\\')
            return hfail(c, "escape sequences in strings are not supported");
        if (k + 1 >= cap)
            return hfail(c, "string longer than %zu characters", cap - 1);
        out[k++] = *c->p++;
    }
    if (c->p >= c->end)
        return hfail(c, "unterminated string");
    c->p++;
    out[k] = '\0';
    return 0;
}

static int parse_bool(hcur *c, int *v)
{
    skip_ws(c);
    size_t left = (size_t)(c->end - c->p);
    if (left >= 4 && memcmp(c->p, "True", 4) == 0) {
        c->p += 4;
        *v = 1;
    } else if (left >= 5 && memcmp(c->p, "False", 5) == 0) {
        c->p += 5;
        *v = 0;
    } else {
        return hfail(c, "'fortran_order' must be True or False");
    }
    return 0;
}

static int parse_dim(hcur *c, int64_t *v)
{
    skip_ws(c);
    if (c->p >= c->end || *c->p < '0' || *c->p > '9')
        return hfail(c, "expected a non-negative integer dimension");
    int64_t x = 0;
    while (c->p < c->end && *c->p >= '0' && *c->p <= '9') {
        int d = *c->p++ - '0';
        if (x > (INT64_MAX - d) / 10)
            return hfail(c, "dimension too large");
        x = x * 10 + d;
    }
    if (c->p < c->end && (*c->p == 'L' || *c->p == 'l')) /* Python 2 longs: (3L, 4L) */
        c->p++;
    *v = x;
    return 0;
}

/* A Python tuple of ints: (), (n,), (a, b), with optional trailing comma; "(n)" is an int in
 * Python, not a tuple, and numpy rejects it, so we do too. */
static int parse_shape(hcur *c, npy_hdr *h)
{
    if (!take(c, '('))
        return hfail(c, "'shape' must be a tuple like (3, 4)");
    h->ndim = 0;
    if (take(c, ')'))
        return 0;
    for (;;) {
        if (h->ndim == E3G_MAX_DIMS)
            return hfail(c, "more than %d dimensions", E3G_MAX_DIMS);
        if (parse_dim(c, &h->shape[h->ndim]) != 0)
            return -1;
        h->ndim++;
        int comma = take(c, ',');
        if (take(c, ')')) {
            if (h->ndim == 1 && !comma)
                return hfail(c, "'shape' (n) is not a tuple; expected (n,)");
            return 0;
        }
        if (!comma)
            return hfail(c, "expected ',' or ')' in 'shape'");
    }
}

static int parse_descr(hcur *c, npy_hdr *h)
{
    skip_ws(c);
    if (c->p < c->end && *c->p == '[')
        return hfail(c, "structured dtypes (a list 'descr') are not supported");
    char s[64];
    if (parse_str(c, s, sizeof s) != 0)
        return -1;
    const char *t = s;
    char order = 0;
    if (*t == '<' || *t == '>' || *t == '=' || *t == '|')
        order = *t++;
    if (t[0] == 'O' && (t[1] == '\0' || strcmp(t + 1, "8") == 0 || strcmp(t + 1, "4") == 0)) {
        h->is_object = 1;
        return 0;
    }
    /* numpy strings ('<U7', '|S4': e.g. AMASS's gender): never numbers, skipped like objects */
    if ((t[0] == 'U' || t[0] == 'S') && t[1] && strspn(t + 1, "0123456789") == strlen(t + 1)) {
        h->is_object = 1;
        return 0;
    }
    for (size_t i = 0; i < E3G_ARRAY_LEN(dtype_info); i++) {
        if (strcmp(t, dtype_info[i].name + 1) != 0)
            continue;
        if (order == '>' && dtype_info[i].size > 1)
            return e3g_fail(c->err,
                            "%s: array '%s': big-endian dtype '%s' is not supported (expected "
                            "little-endian, e.g. '<%s'; convert with a.astype('<%s'))",
                            c->file, c->name, s, t, t);
        h->dtype = (e3g_dtype)i;
        return 0;
    }
    return e3g_fail(c->err,
                    "%s: array '%s': unsupported dtype '%s' (expected one of <f4 <f8 <i4 <u4 "
                    "<i8 <u8 |u1 |b1 <f2 <u2)",
                    c->file, c->name, s);
}

/* The header: a Python dict literal with exactly 'descr', 'fortran_order' and 'shape', in any
 * order, any spacing, optional trailing comma, followed only by padding. */
static int parse_header(const char *text, size_t n, const char *file, const char *name,
                        npy_hdr *h, e3g_err *err)
{
    hcur c = {text, text, text + n, file, name, err};
    int seen[3] = {0, 0, 0};
    static const char *const keys[3] = {"descr", "fortran_order", "shape"};
    memset(h, 0, sizeof *h);
    if (!take(&c, '{'))
        return hfail(&c, "expected '{'");
    while (!take(&c, '}')) {
        char key[64];
        if (parse_str(&c, key, sizeof key) != 0)
            return -1;
        int k = 0;
        while (k < 3 && strcmp(key, keys[k]) != 0)
            k++;
        if (k == 3)
            return hfail(&c, "unexpected key '%s' (expected 'descr', 'fortran_order', 'shape')",
                         key);
        if (seen[k]++)
            return hfail(&c, "key '%s' appears twice", key);
        if (!take(&c, ':'))
            return hfail(&c, "expected ':' after '%s'", key);
        int rc = k == 0 ? parse_descr(&c, h) : k == 1 ? parse_bool(&c, &h->fortran)
                                                      : parse_shape(&c, h);
        if (rc != 0)
            return -1;
        if (!take(&c, ',')) {
            if (!take(&c, '}'))
                return hfail(&c, "expected ',' or '}'");
            break;
        }
    }
    skip_ws(&c);
    if (c.p != c.end && !(c.end - c.p == 1 && *c.p == '\0'))
        return hfail(&c, "unexpected text after the dict");
    for (int k = 0; k < 3; k++)
        if (!seen[k])
            return hfail(&c, "missing key '%s'", keys[k]);
    return 0;
}

/* ---------------------------------------------------------------- Fortran order */

enum { TILE = 32 };

/* dst[r*drow + c] = src[r + c*scol] (element units) for r < rows, c < cols, in cache tiles.
 * Inlined per element size so the copy becomes one load and one store. */
static inline __attribute__((always_inline)) void transpose2d(uint8_t *dst, const uint8_t *src,
                                                              int64_t rows, int64_t cols,
                                                              int64_t drow, int64_t scol,
                                                              size_t es)
{
    for (int64_t r0 = 0; r0 < rows; r0 += TILE) {
        int64_t r1 = r0 + TILE < rows ? r0 + TILE : rows;
        for (int64_t c0 = 0; c0 < cols; c0 += TILE) {
            int64_t c1 = c0 + TILE < cols ? c0 + TILE : cols;
            for (int64_t r = r0; r < r1; r++)
                for (int64_t col = c0; col < c1; col++)
                    memcpy(dst + (size_t)(r * drow + col) * es,
                           src + (size_t)(r + col * scol) * es, es);
        }
    }
}

/* Fortran-order data of shape d (= C order of the reversed shape) into C order. Reversing the
 * axes swaps the first and last axis and mirrors the middle ones, so for every middle index it is
 * one 2-D transpose between the two contiguous axes. Needs ndim >= 2 and no zero extent. */
static void fortran_to_c(void *dstv, const void *srcv, int ndim, const int64_t *d, size_t es)
{
    int64_t ds[E3G_MAX_DIMS], ss[E3G_MAX_DIMS], idx[E3G_MAX_DIMS] = {0};
    uint8_t *dst = dstv;
    const uint8_t *src = srcv;
    ds[ndim - 1] = 1;
    for (int j = ndim - 2; j >= 0; j--)
        ds[j] = ds[j + 1] * d[j + 1];
    ss[0] = 1;
    for (int j = 1; j < ndim; j++)
        ss[j] = ss[j - 1] * d[j - 1];
    int64_t middle = 1;
    for (int j = 1; j < ndim - 1; j++)
        middle *= d[j];
    int64_t rows = d[0], cols = d[ndim - 1];
    for (int64_t m = 0; m < middle; m++) {
        int64_t bd = 0, bs = 0;
        for (int j = 1; j < ndim - 1; j++) {
            bd += idx[j] * ds[j];
            bs += idx[j] * ss[j];
        }
        uint8_t *o = dst + (size_t)bd * es;
        const uint8_t *i = src + (size_t)bs * es;
        if (es == 8)
            transpose2d(o, i, rows, cols, ds[0], ss[ndim - 1], 8);
        else if (es == 4)
            transpose2d(o, i, rows, cols, ds[0], ss[ndim - 1], 4);
        else if (es == 2)
            transpose2d(o, i, rows, cols, ds[0], ss[ndim - 1], 2);
        else
            transpose2d(o, i, rows, cols, ds[0], ss[ndim - 1], 1);
        for (int j = ndim - 2; j >= 1; j--) {
            if (++idx[j] < d[j])
                break;
            idx[j] = 0;
        }
    }
}

/* ---------------------------------------------------------------- .npy reader */

enum { NPY_OK = 0, NPY_OBJECT = 1, NPY_NOT_NPY = 2 }; /* or -1: error */

static const char npy_magic[6] = {'\x93', 'N', 'U', 'M', 'P', 'Y'};

/* Reads exactly n bytes of a part of the image, or fails saying which part was cut short. */
static int need(src *s, void *dst, uint64_t n, const char *file, const char *name,
                const char *what, e3g_err *err)
{
    uint64_t got = src_read(s, dst, n);
    if (got == n)
        return 0;
    if (s->zerr)
        return e3g_fail(err, "%s: array '%s': corrupt or truncated deflate data in the %s", file,
                        name, what);
    return e3g_fail(err, "%s: array '%s': truncated %s: expected %llu bytes, %llu present", file,
                    name, what, (unsigned long long)n, (unsigned long long)got);
}

/* Checks bool bytes are 0 or 1: anything else is not a numpy bool numpy would write. */
static int check_bools(const uint8_t *p, int64_t n, const char *file, const char *name,
                       e3g_err *err)
{
    for (int64_t i = 0; i < n; i++)
        if (p[i] > 1)
            return e3g_fail(err, "%s: array '%s': bool element %lld holds %u (expected 0 or 1)",
                            file, name, (long long)i, p[i]);
    return 0;
}

/* Parses an .npy image of `total` bytes from s into out. Returns NPY_OK, NPY_OBJECT (header of
 * an object array; data not read), NPY_NOT_NPY (bad magic; err filled) or -1. */
static int npy_read(src *s, uint64_t total, const char *file, const char *name, e3g_array *out,
                    e3g_err *err)
{
    uint8_t pre[12];
    uint64_t k = total < 8 ? total : 8;
    memset(out, 0, sizeof *out);
    if (need(s, pre, k, file, name, "preamble", err) != 0)
        return -1;
    if (memcmp(pre, npy_magic, k < 6 ? k : 6) != 0) {
        e3g_fail(err, "%s: array '%s': not .npy data (bad magic; expected \\x93NUMPY)", file,
                 name);
        return NPY_NOT_NPY;
    }
    if (k < 8)
        return e3g_fail(err, "%s: array '%s': truncated preamble: expected at least 10 bytes, "
                             "%llu present", file, name, (unsigned long long)total);
    int major = pre[6], minor = pre[7];
    if (minor != 0 || major < 1 || major > 3)
        return e3g_fail(err, "%s: array '%s': unsupported .npy version %d.%d (expected 1.0, 2.0 "
                             "or 3.0)", file, name, major, minor);
    uint64_t lbytes = major == 1 ? 2 : 4, prefix = 8 + lbytes;
    if (total < prefix)
        return e3g_fail(err, "%s: array '%s': truncated preamble: expected %llu bytes, %llu "
                             "present", file, name, (unsigned long long)prefix,
                        (unsigned long long)total);
    if (need(s, pre + 8, lbytes, file, name, "preamble", err) != 0)
        return -1;
    uint64_t hlen = major == 1 ? rd16(pre + 8) : rd32(pre + 8);
    if (hlen > total - prefix)
        return e3g_fail(err, "%s: array '%s': truncated header: expected %llu bytes, %llu "
                             "present", file, name, (unsigned long long)hlen,
                        (unsigned long long)(total - prefix));
    char *text = e3g_malloc(hlen + 1);
    npy_hdr h;
    int rc = need(s, text, hlen, file, name, "header", err);
    if (rc == 0)
        rc = parse_header(text, hlen, file, name, &h, err);
    free(text);
    if (rc != 0)
        return -1;
    if (h.is_object)
        return NPY_OBJECT;

    int64_t count;
    size_t es = e3g_dtype_size(h.dtype);
    char sh[160];
    fmt_shape(sh, sizeof sh, h.ndim, h.shape);
    if (shape_count(h.ndim, h.shape, &count) != 0 || count > INT64_MAX / (int64_t)es)
        return e3g_fail(err, "%s: array '%s': shape %s is too large", file, name, sh);
    uint64_t want = (uint64_t)count * es, have = total - prefix - hlen;
    if (want != have)
        return e3g_fail(err, "%s: array '%s': %s: shape %s %s needs %llu data bytes, %llu "
                             "present", file, name, want > have ? "truncated data" : "trailing data",
                        sh, dtype_info[h.dtype].name, (unsigned long long)want,
                        (unsigned long long)have);

    int transpose = h.fortran && h.ndim >= 2 && count > 0;
    void *data = e3g_malloc(want);
    void *raw = transpose ? e3g_malloc(want) : data;
    rc = need(s, raw, want, file, name, "data", err);
    if (rc == 0 && h.dtype == E3G_B1)
        rc = check_bools(raw, count, file, name, err);
    if (rc == 0 && transpose)
        fortran_to_c(data, raw, h.ndim, h.shape, es);
    if (transpose)
        free(raw);
    if (rc != 0) {
        free(data);
        return -1;
    }
    snprintf(out->name, sizeof out->name, "%s", name);
    out->dtype = h.dtype;
    out->ndim = h.ndim;
    memcpy(out->shape, h.shape, sizeof h.shape);
    out->count = count;
    out->data = data;
    return NPY_OK;
}

static const uint8_t empty_buf[1];

int e3g_npy_parse(const void *buf, size_t n, const char *file, const char *name, e3g_array *out,
                  e3g_err *err)
{
    src s;
    file = file ? file : "(memory)";
    name = name ? name : "array";
    src_init_mem(&s, buf ? buf : empty_buf, buf ? n : 0);
    int rc = npy_read(&s, buf ? n : 0, file, name, out, err);
    if (rc == NPY_OK)
        return 0;
    if (rc == NPY_OBJECT)
        e3g_fail(err, "%s: array '%s': expected a numeric dtype, got object ('|O') or string data: pickled "
                      "data is never loaded", file, name);
    memset(out, 0, sizeof *out);
    return -1;
}

/* ---------------------------------------------------------------- .npy writer */

/* The header exactly as numpy 1.24 writes it: sorted keys, repr spacing, the 21-digit growth
 * allowance after the dict, padded with spaces and '\n' so data starts at a multiple of 64.
 * Version 1.0 unless the header exceeds 65535 bytes. Returns the malloc'd bytes in *out. */
static size_t npy_header(const e3g_array *a, uint8_t **out)
{
    char shape[E3G_MAX_DIMS * 24 + 8], dict[E3G_MAX_DIMS * 24 + 128];
    size_t k = (size_t)snprintf(shape, sizeof shape, "(");
    for (int i = 0; i < a->ndim; i++)
        k += (size_t)snprintf(shape + k, sizeof shape - k, "%s%lld", i ? ", " : "",
                              (long long)a->shape[i]);
    snprintf(shape + k, sizeof shape - k, "%s)", a->ndim == 1 ? "," : "");
    int n = snprintf(dict, sizeof dict, "{'descr': '%s', 'fortran_order': False, 'shape': %s, }",
                     dtype_info[a->dtype].name, shape);
    if (a->ndim > 0) {
        int digits = snprintf(NULL, 0, "%lld", (long long)a->shape[0]);
        for (int i = digits; i < 21; i++)
            dict[n++] = ' ';
    }
    size_t hlen = (size_t)n + 1, prefix = 10;
    size_t pad = 64 - (prefix + hlen) % 64;
    if (hlen + pad > 65535) {
        prefix = 12;
        pad = 64 - (prefix + hlen) % 64;
    }
    size_t total = prefix + hlen + pad;
    uint8_t *h = e3g_malloc(total);
    memcpy(h, npy_magic, 6);
    h[6] = prefix == 10 ? 1 : 2;
    h[7] = 0;
    if (prefix == 10)
        put16(h + 8, hlen + pad);
    else
        put32(h + 8, hlen + pad);
    memcpy(h + prefix, dict, (size_t)n);
    memset(h + prefix + n, ' ', pad);
    h[total - 1] = '\n';
    *out = h;
    return total;
}

int e3g_npy_serialize(const e3g_array *a, void **buf, size_t *n, e3g_err *err)
{
    *buf = NULL;
    *n = 0;
    if (check_array(a, "(npy)", err) != 0)
        return -1;
    uint8_t *h;
    size_t hlen = npy_header(a, &h);
    uint64_t dbytes = array_bytes(a);
    uint8_t *b = e3g_realloc(h, hlen + dbytes);
    if (dbytes)
        memcpy(b + hlen, a->data, dbytes);
    *buf = b;
    *n = hlen + dbytes;
    return 0;
}

int e3g_npy_save(const char *path, const e3g_array *a, e3g_err *err)
{
    if (check_array(a, path, err) != 0)
        return -1;
    e3g_out o;
    if (e3g_out_open(&o, path, err) != 0)
        return -1;
    uint8_t *h;
    size_t hlen = npy_header(a, &h);
    uint64_t dbytes = array_bytes(a);
    int bad = fwrite(h, 1, hlen, o.fp) != hlen || (dbytes && fwrite(a->data, 1, dbytes, o.fp) != dbytes);
    free(h);
    if (bad) {
        int e = errno;
        e3g_out_abort(&o);
        return e3g_fail(err, "%s: write failed: %s", path, strerror(e));
    }
    return e3g_out_commit(&o, err);
}

/* ---------------------------------------------------------------- whole-file input */

typedef struct mapped {
    const uint8_t *p;
    size_t n;
    int is_mmap;
} mapped;

/* Maps a file read-only (prefaulted, since every byte is read); falls back to reading it. */
static int map_file(const char *path, mapped *m, e3g_err *err)
{
    memset(m, 0, sizeof *m);
    int fd = open(path, O_RDONLY | O_CLOEXEC);
    if (fd < 0)
        return e3g_fail(err, "%s: cannot open: %s", path, strerror(errno));
    struct stat st;
    if (fstat(fd, &st) == 0 && S_ISREG(st.st_mode)) {
        m->n = (size_t)st.st_size;
        if (m->n == 0) {
            close(fd);
            m->p = empty_buf;
            return 0;
        }
        void *p = mmap(NULL, m->n, PROT_READ, MAP_PRIVATE | MAP_POPULATE, fd, 0);
        if (p != MAP_FAILED) {
            close(fd);
            m->p = p;
            m->is_mmap = 1;
            return 0;
        }
    }
    close(fd);
    char *data;
    if (e3g_read_file(path, &data, &m->n, err) != 0)
        return -1;
    m->p = (const uint8_t *)data;
    return 0;
}

static void unmap_file(mapped *m)
{
    if (m->is_mmap)
        munmap((void *)m->p, m->n);
    else if (m->p != empty_buf)
        free((void *)m->p);
    memset(m, 0, sizeof *m);
}

/* Base name without directory and without ".npy": the array name of a lone .npy file. */
static void npy_base_name(const char *path, char *name, size_t cap)
{
    const char *b = strrchr(path, '/');
    b = b ? b + 1 : path;
    size_t n = strlen(b);
    if (n > 4 && strcmp(b + n - 4, ".npy") == 0)
        n -= 4;
    if (n >= cap)
        n = cap - 1;
    memcpy(name, b, n);
    name[n] = '\0';
}

int e3g_npy_load(const char *path, e3g_array *out, e3g_err *err)
{
    mapped m;
    memset(out, 0, sizeof *out);
    if (map_file(path, &m, err) != 0)
        return -1;
    char name[256];
    npy_base_name(path, name, sizeof name);
    int rc = e3g_npy_parse(m.p, m.n, path, name, out, err);
    unmap_file(&m);
    return rc;
}

/* ---------------------------------------------------------------- npz container */

e3g_npz *e3g_npz_new(void)
{
    return e3g_calloc(1, sizeof(e3g_npz));
}

void e3g_npz_free(e3g_npz *z)
{
    if (!z)
        return;
    for (int i = 0; i < z->count; i++)
        free(z->arrays[i].data);
    free(z->arrays);
    for (int i = 0; i < z->skipped_count; i++)
        free(z->skipped[i]);
    free(z->skipped);
    free(z);
}

const e3g_array *e3g_npz_get(const e3g_npz *z, const char *name)
{
    for (int i = 0; z && name && i < z->count; i++)
        if (strcmp(z->arrays[i].name, name) == 0)
            return &z->arrays[i];
    return NULL;
}

int e3g_npz_has(const e3g_npz *z, const char *name)
{
    return e3g_npz_get(z, name) != NULL;
}

static int is_skipped(const e3g_npz *z, const char *name)
{
    for (int i = 0; i < z->skipped_count; i++)
        if (strcmp(z->skipped[i], name) == 0)
            return 1;
    return 0;
}

/* Growing arrays without a capacity field: capacity is the next power of two of count. */
static void *grow(void *p, int count, size_t elem)
{
    if (count > 0 && (count & (count - 1)) != 0)
        return p;
    return e3g_realloc(p, (size_t)(count ? 2 * count : 1) * elem);
}

void e3g_npz_take(e3g_npz *z, e3g_array *a)
{
    e3g_array *slot = (e3g_array *)e3g_npz_get(z, a->name);
    if (slot) {
        free(slot->data);
    } else {
        z->arrays = grow(z->arrays, z->count, sizeof *z->arrays);
        slot = &z->arrays[z->count++];
    }
    *slot = *a;
    memset(a, 0, sizeof *a);
}

void e3g_npz_add(e3g_npz *z, const e3g_array *a)
{
    e3g_array c = *a;
    uint64_t n = array_bytes(a);
    c.data = e3g_malloc(n);
    if (n)
        memcpy(c.data, a->data, n);
    e3g_npz_take(z, &c);
}

static void add_skipped(e3g_npz *z, const char *name)
{
    z->skipped = grow(z->skipped, z->skipped_count, sizeof *z->skipped);
    z->skipped[z->skipped_count++] = e3g_strdup(name);
}

/* double -> integer rounding toward zero, saturating (and NaN -> 0) so no cast is undefined. */
static int64_t sat_i64(double x, double lo, double hi_excl)
{
    if (!(x == x))
        return 0;
    if (x <= lo)
        return (int64_t)lo;
    if (x >= hi_excl)
        return hi_excl > 9.2e18 ? INT64_MAX : (int64_t)hi_excl - 1;
    return (int64_t)x;
}

static uint64_t sat_u64(double x)
{
    if (!(x > 0))
        return 0;
    if (x >= 18446744073709551616.0)
        return UINT64_MAX;
    return (uint64_t)x;
}

void e3g_npz_add_f64(e3g_npz *z, const char *name, e3g_dtype t, const double *data, int ndim,
                     const int64_t *shape)
{
    e3g_array a;
    e3g_array_init(&a, name, t, ndim, shape);
    int64_t n = a.count;
    switch (a.dtype) {
    case E3G_F4: for (int64_t i = 0; i < n; i++) ((float *)a.data)[i] = (float)data[i]; break;
    case E3G_F8: if (n) memcpy(a.data, data, (size_t)n * 8); break;
    case E3G_I4:
        for (int64_t i = 0; i < n; i++)
            ((int32_t *)a.data)[i] = (int32_t)sat_i64(data[i], -2147483648.0, 2147483648.0);
        break;
    case E3G_U4:
        for (int64_t i = 0; i < n; i++)
            ((uint32_t *)a.data)[i] = (uint32_t)sat_i64(data[i], 0.0, 4294967296.0);
        break;
    case E3G_I8:
        for (int64_t i = 0; i < n; i++)
            ((int64_t *)a.data)[i] = sat_i64(data[i], -9223372036854775808.0,
                                             9223372036854775808.0);
        break;
    case E3G_U8: for (int64_t i = 0; i < n; i++) ((uint64_t *)a.data)[i] = sat_u64(data[i]); break;
    case E3G_U1:
        for (int64_t i = 0; i < n; i++)
            ((uint8_t *)a.data)[i] = (uint8_t)sat_i64(data[i], 0.0, 256.0);
        break;
    case E3G_B1: for (int64_t i = 0; i < n; i++) ((uint8_t *)a.data)[i] = data[i] != 0; break;
    case E3G_F2:
        for (int64_t i = 0; i < n; i++)
            ((uint16_t *)a.data)[i] = e3g_half_from_double(data[i]);
        break;
    case E3G_U2:
        for (int64_t i = 0; i < n; i++)
            ((uint16_t *)a.data)[i] = (uint16_t)sat_i64(data[i], 0.0, 65536.0);
        break;
    }
    e3g_npz_take(z, &a);
}

void e3g_npz_add_i32(e3g_npz *z, const char *name, const int32_t *data, int ndim,
                     const int64_t *shape)
{
    e3g_array a;
    e3g_array_init(&a, name, E3G_I4, ndim, shape);
    if (a.count)
        memcpy(a.data, data, (size_t)a.count * 4);
    e3g_npz_take(z, &a);
}

void e3g_npz_add_u8(e3g_npz *z, const char *name, const uint8_t *data, int ndim,
                    const int64_t *shape)
{
    e3g_array a;
    e3g_array_init(&a, name, E3G_U1, ndim, shape);
    if (a.count)
        memcpy(a.data, data, (size_t)a.count);
    e3g_npz_take(z, &a);
}

/* ---------------------------------------------------------------- zip reader */

enum {
    SIG_LOCAL = 0x04034b50, SIG_CENTRAL = 0x02014b50, SIG_EOCD = 0x06054b50,
    SIG_EOCD64 = 0x06064b50, SIG_LOC64 = 0x07064b50,
};

/* Deflate cannot expand more than 1032:1; a larger claim is a lie we refuse to allocate for. */
#define MAX_INFLATE_RATIO 1032

typedef struct zdir {
    uint64_t cd_off, cd_size, count;
} zdir;

/* Finds the end-of-central-directory record (and the zip64 one when its locator is present). */
static int find_eocd(const uint8_t *b, uint64_t n, const char *path, zdir *d, e3g_err *err)
{
    if (n < 22)
        return e3g_fail(err, "%s: not an npz file: %llu bytes is too short for a zip archive",
                        path, (unsigned long long)n);
    uint64_t lo = n > 22 + 65535 ? n - 22 - 65535 : 0, at = UINT64_MAX;
    for (uint64_t i = n - 22 + 1; i-- > lo;) {
        if (rd32(b + i) == SIG_EOCD && i + 22 + rd16(b + i + 20) == n) {
            at = i;
            break;
        }
    }
    if (at == UINT64_MAX) {
        if (rd32(b) == SIG_LOCAL)
            return e3g_fail(err, "%s: truncated or damaged npz: no end-of-central-directory "
                                 "record", path);
        return e3g_fail(err, "%s: not an npz (zip) file", path);
    }
    if (rd16(b + at + 4) != 0 || rd16(b + at + 6) != 0)
        return e3g_fail(err, "%s: multi-disk zip archives are not supported", path);
    d->count = rd16(b + at + 10);
    d->cd_size = rd32(b + at + 12);
    d->cd_off = rd32(b + at + 16);
    uint64_t limit = at;
    if (at >= 20 && rd32(b + at - 20) == SIG_LOC64) {
        uint64_t z = rd64(b + at - 20 + 8);
        if (z > at - 20 || at - 20 - z < 56 || rd32(b + z) != SIG_EOCD64)
            return e3g_fail(err, "%s: damaged zip64 end-of-central-directory record", path);
        d->count = rd64(b + z + 32);
        d->cd_size = rd64(b + z + 40);
        d->cd_off = rd64(b + z + 48);
        limit = z;
    }
    if (d->cd_off > limit || d->cd_size > limit - d->cd_off)
        return e3g_fail(err, "%s: damaged npz: central directory (offset %llu, %llu bytes) lies "
                             "outside the file", path, (unsigned long long)d->cd_off,
                        (unsigned long long)d->cd_size);
    if (d->count > d->cd_size / 46)
        return e3g_fail(err, "%s: damaged npz: %llu entries cannot fit in a %llu-byte central "
                             "directory", path, (unsigned long long)d->count,
                        (unsigned long long)d->cd_size);
    return 0;
}

typedef struct zentry {
    const uint8_t *name;
    uint16_t nlen, flags, method;
    uint32_t crc;
    uint64_t comp, uncomp, local;
} zentry;

/* Reads the zip64 extended-information field: the 64-bit values of whichever of uncompressed
 * size, compressed size and local offset were saturated to 0xFFFFFFFF, in that order. */
static int read_zip64_extra(const uint8_t *x, uint16_t xlen, zentry *e, const char *ename,
                            const char *path, e3g_err *err)
{
    uint64_t *fields[3] = {&e->uncomp, &e->comp, &e->local};
    for (uint32_t q = 0; q + 4 <= xlen;) {
        uint16_t id = rd16(x + q), sz = rd16(x + q + 2);
        if (q + 4 + sz > xlen)
            return e3g_fail(err, "%s: entry '%s': extra field runs past its end", path, ename);
        if (id == 0x0001) {
            uint32_t off = 0;
            for (int f = 0; f < 3; f++) {
                if (*fields[f] != 0xFFFFFFFFu)
                    continue;
                if (off + 8 > sz)
                    return e3g_fail(err, "%s: entry '%s': zip64 extra field too short", path,
                                    ename);
                *fields[f] = rd64(x + q + 4 + off);
                off += 8;
            }
        }
        q += 4 + (uint32_t)sz;
    }
    return 0;
}

/* Copies a zip name into a C string for messages (NULs and overlong names are rejected later). */
static void entry_label(const zentry *e, char *buf, size_t cap)
{
    size_t n = e->nlen < cap - 1 ? e->nlen : cap - 1;
    memcpy(buf, e->name, n);
    buf[n] = '\0';
}

static int parse_central(const uint8_t *b, uint64_t pos, uint64_t end, int index, zentry *e,
                         uint64_t *next, const char *path, e3g_err *err)
{
    if (end - pos < 46 || rd32(b + pos) != SIG_CENTRAL)
        return e3g_fail(err, "%s: damaged npz: central directory entry %d (offset %llu) has a "
                             "bad signature", path, index, (unsigned long long)pos);
    const uint8_t *c = b + pos;
    uint16_t xlen = rd16(c + 30);
    uint64_t len = 46 + (uint64_t)rd16(c + 28) + xlen + rd16(c + 32);
    if (len > end - pos)
        return e3g_fail(err, "%s: damaged npz: central directory entry %d runs past the "
                             "directory", path, index);
    memset(e, 0, sizeof *e);
    e->flags = rd16(c + 8);
    e->method = rd16(c + 10);
    e->crc = rd32(c + 16);
    e->comp = rd32(c + 20);
    e->uncomp = rd32(c + 24);
    e->nlen = rd16(c + 28);
    e->local = rd32(c + 42);
    e->name = c + 46;
    char label[300];
    entry_label(e, label, sizeof label);
    if (read_zip64_extra(c + 46 + e->nlen, xlen, e, label, path, err) != 0)
        return -1;
    *next = pos + len;
    return 0;
}

/* Locates an entry's data through its local header, checking everything against the file. */
static int locate_data(const uint8_t *b, uint64_t n, const zentry *e, const char *label,
                       const char *path, uint64_t *data_off, e3g_err *err)
{
    if (e->local > n || n - e->local < 30 || rd32(b + e->local) != SIG_LOCAL)
        return e3g_fail(err, "%s: entry '%s': damaged local header at offset %llu", path, label,
                        (unsigned long long)e->local);
    uint64_t lnlen = rd16(b + e->local + 26), lxlen = rd16(b + e->local + 28);
    if (30 + lnlen + lxlen > n - e->local)
        return e3g_fail(err, "%s: entry '%s': local header runs past the end of the file", path,
                        label);
    if (lnlen != e->nlen || memcmp(b + e->local + 30, e->name, e->nlen) != 0)
        return e3g_fail(err, "%s: entry '%s': local header names a different file", path, label);
    *data_off = e->local + 30 + lnlen + lxlen;
    if (e->comp > n - *data_off)
        return e3g_fail(err, "%s: entry '%s': %llu bytes of data at offset %llu run past the end "
                             "of the file (%llu bytes)", path, label,
                        (unsigned long long)e->comp, (unsigned long long)*data_off,
                        (unsigned long long)n);
    return 0;
}

/* Array name of an entry ("x.npy" -> "x"); rejects names we cannot represent. */
static int entry_array_name(const zentry *e, const char *label, const char *path, char *out,
                            size_t cap, e3g_err *err)
{
    if (e->nlen == 0)
        return e3g_fail(err, "%s: damaged npz: entry with an empty name", path);
    if (memchr(e->name, '\0', e->nlen))
        return e3g_fail(err, "%s: entry '%s': name contains a NUL byte", path, label);
    size_t n = e->nlen;
    if (n > 4 && memcmp(e->name + n - 4, ".npy", 4) == 0)
        n -= 4;
    if (n >= cap)
        return e3g_fail(err, "%s: entry '%s': name longer than %zu bytes", path, label, cap - 1);
    memcpy(out, e->name, n);
    out[n] = '\0';
    return 0;
}

static int has_npy_suffix(const zentry *e)
{
    return e->nlen > 4 && memcmp(e->name + e->nlen - 4, ".npy", 4) == 0;
}

/* Loads one entry into z (or records it in z->skipped). */
static int load_entry(e3g_npz *z, const uint8_t *b, uint64_t n, const zentry *e,
                      const char *path, e3g_err *err)
{
    char label[300], name[sizeof z->arrays[0].name];
    uint64_t off = 0;
    entry_label(e, label, sizeof label);
    if (entry_array_name(e, label, path, name, sizeof name, err) != 0)
        return -1;
    if (e3g_npz_has(z, name) || is_skipped(z, name))
        return e3g_fail(err, "%s: duplicate entry '%s'", path, label);
    if (e->name[e->nlen - 1] == '/') { /* a directory: nothing to load */
        add_skipped(z, name);
        return 0;
    }
    if (e->flags & 0x41)
        return e3g_fail(err, "%s: entry '%s': encrypted entries are not supported", path, label);
    if (e->method != 0 && e->method != 8)
        return e3g_fail(err, "%s: entry '%s': compression method %u is not supported (expected "
                             "0 stored or 8 deflated)", path, label, e->method);
    if (e->method == 0 && e->comp != e->uncomp)
        return e3g_fail(err, "%s: entry '%s': stored entry with compressed size %llu != size "
                             "%llu", path, label, (unsigned long long)e->comp,
                        (unsigned long long)e->uncomp);
    if (e->method == 8 && e->uncomp / MAX_INFLATE_RATIO > e->comp)
        return e3g_fail(err, "%s: entry '%s': declared size %llu is impossible for %llu "
                             "deflated bytes", path, label, (unsigned long long)e->uncomp,
                        (unsigned long long)e->comp);
    if (locate_data(b, n, e, label, path, &off, err) != 0)
        return -1;

    src s;
    if (e->method == 8) {
        if (src_init_inflate(&s, b + off, e->comp) != 0)
            return e3g_fail(err, "%s: entry '%s': cannot start zlib inflate", path, label);
    } else {
        src_init_mem(&s, b + off, e->comp);
    }
    e3g_array a;
    int rc = npy_read(&s, e->uncomp, path, name, &a, err);
    if (rc == NPY_OK && !src_at_end(&s))
        rc = e3g_fail(err, "%s: array '%s': deflate data %s the declared %llu bytes", path, name,
                      s.zerr ? "is corrupt after" : "continues past", (unsigned long long)e->uncomp);
    if (rc == NPY_OK && s.crc != e->crc)
        rc = e3g_fail(err, "%s: array '%s': CRC-32 mismatch (zip says %08x, data gives %08x): "
                           "the file is damaged", path, name, e->crc, s.crc);
    src_end(&s);
    if (rc == NPY_OBJECT || (rc == NPY_NOT_NPY && !has_npy_suffix(e))) {
        add_skipped(z, name); /* object arrays are never unpickled; foreign files are ignored */
        return 0;
    }
    if (rc != NPY_OK) {
        e3g_array_free(&a);
        return -1;
    }
    e3g_npz_take(z, &a);
    return 0;
}

int e3g_npz_parse(const void *buf, size_t n, const char *path, e3g_npz **out, e3g_err *err)
{
    const uint8_t *b = buf ? buf : empty_buf;
    zdir d = {0, 0, 0};
    *out = NULL;
    path = path ? path : "(memory)";
    if (!buf)
        n = 0;
    if (find_eocd(b, n, path, &d, err) != 0)
        return -1;
    e3g_npz *z = e3g_npz_new();
    snprintf(z->path, sizeof z->path, "%s", path);
    uint64_t pos = d.cd_off, end = d.cd_off + d.cd_size, comp_total = 0;
    for (uint64_t i = 0; i < d.count; i++) {
        zentry e = {0};
        if (parse_central(b, pos, end, (int)i, &e, &pos, path, err) != 0)
            goto fail;
        comp_total += e.comp < n ? e.comp : n;
        if (comp_total > n) { /* entries overlap: a crafted file, not one a zip writer makes */
            e3g_fail(err, "%s: damaged npz: entries claim more data than the file holds", path);
            goto fail;
        }
        if (load_entry(z, b, n, &e, path, err) != 0)
            goto fail;
    }
    *out = z;
    return 0;
fail:
    e3g_npz_free(z);
    return -1;
}

int e3g_npz_load(const char *path, e3g_npz **out, e3g_err *err)
{
    mapped m;
    *out = NULL;
    if (map_file(path, &m, err) != 0)
        return -1;
    int rc = e3g_npz_parse(m.p, m.n, path, out, err);
    unmap_file(&m);
    return rc;
}

/* ---------------------------------------------------------------- zip writer */

/* Values at or above this use zip64 fields. 0xFFFFFFFF itself is the "see zip64" marker, so a
 * value equal to it must go to zip64 too. Tests lower it to exercise the zip64 path on small
 * files (the hook is declared in npy_internal.h, deliberately not in npy.h). */
static uint64_t zip64_limit = 0xFFFFFFFFu;
void e3g_npz_set_zip64_limit_for_tests(uint64_t limit)
{
    zip64_limit = limit ? limit : 0xFFFFFFFFu;
}

enum { DOS_DATE_1980_01_01 = (0 << 9) | (1 << 5) | 1, OBUF = 1 << 18 };

typedef struct zwriter {
    FILE *fp;
    uint64_t pos;
    const char *path;
    e3g_err *err;
} zwriter;

typedef struct zrec {
    char name[sizeof ((e3g_array *)0)->name + 4];
    uint16_t nlen, flags, method;
    uint32_t crc;
    uint64_t comp, uncomp, off;
    int z64local;
} zrec;

static int zw_write(zwriter *w, const void *p, uint64_t n)
{
    if (n && fwrite(p, 1, n, w->fp) != n)
        return e3g_fail(w->err, "%s: write failed: %s", w->path, strerror(errno));
    w->pos += n;
    return 0;
}

/* Overwrites bytes already written at absolute offset `at`, then returns to the end. */
static int zw_patch(zwriter *w, uint64_t at, const void *p, size_t n)
{
    if (fseeko(w->fp, (off_t)at, SEEK_SET) != 0 || fwrite(p, 1, n, w->fp) != n ||
        fseeko(w->fp, 0, SEEK_END) != 0)
        return e3g_fail(w->err, "%s: write failed: %s", w->path, strerror(errno));
    return 0;
}

static int write_stored(zwriter *w, const uint8_t *hdr, size_t hlen, const void *data,
                        uint64_t dbytes, zrec *r)
{
    r->crc = crc_update(crc_update(0, hdr, hlen), data, dbytes);
    r->comp = hlen + dbytes;
    if (zw_write(w, hdr, hlen) != 0 || zw_write(w, data, dbytes) != 0)
        return -1;
    return 0;
}

/* Raw deflate, level 1, streamed through a fixed buffer: same input, same bytes. Level 1 because
 * artifacts are intermediate and large (posedirs): it is 2-3x faster than level 6 on them and the
 * files come out at most ~10% larger. */
static int write_deflated(zwriter *w, const uint8_t *hdr, size_t hlen, const void *data,
                          uint64_t dbytes, zrec *r)
{
    z_stream zs;
    memset(&zs, 0, sizeof zs);
    if (deflateInit2(&zs, 1, Z_DEFLATED, -15, 8, Z_DEFAULT_STRATEGY) != Z_OK)
        return e3g_fail(w->err, "%s: cannot start zlib deflate", w->path);
    uint8_t *obuf = e3g_malloc(OBUF);
    const uint8_t *piece[2] = {hdr, data};
    uint64_t left[2] = {hlen, dbytes}, start = w->pos;
    int rc = 0, zr = Z_OK;
    r->crc = crc_update(crc_update(0, hdr, hlen), data, dbytes);
    for (int k = 0; k <= 2 && rc == 0 && zr != Z_STREAM_END;) {
        int flush = k == 2 ? Z_FINISH : Z_NO_FLUSH;
        if (k < 2 && zs.avail_in == 0) {
            if (left[k] == 0) {
                k++;
                continue;
            }
            uInt take_n = left[k] < ZCHUNK ? (uInt)left[k] : ZCHUNK;
            zs.next_in = piece[k];
            zs.avail_in = take_n;
            piece[k] += take_n;
            left[k] -= take_n;
        }
        zs.next_out = obuf;
        zs.avail_out = OBUF;
        zr = deflate(&zs, flush);
        if (zr == Z_STREAM_ERROR)
            rc = e3g_fail(w->err, "%s: zlib deflate failed", w->path);
        else
            rc = zw_write(w, obuf, OBUF - zs.avail_out);
    }
    deflateEnd(&zs);
    free(obuf);
    r->comp = w->pos - start;
    return rc;
}

static int has_high_bytes(const char *s)
{
    for (; *s; s++)
        if ((unsigned char)*s >= 0x80)
            return 1;
    return 0;
}

/* Local header, then the .npy image, then the CRC and size patched into the header. */
static int write_entry(zwriter *w, const e3g_array *a, int deflate, zrec *r)
{
    snprintf(r->name, sizeof r->name, "%s.npy", a->name);
    r->nlen = (uint16_t)strlen(r->name);
    r->flags = has_high_bytes(r->name) ? 0x0800 : 0; /* bit 11: name is UTF-8 */
    r->method = deflate ? 8 : 0;
    r->off = w->pos;
    uint8_t *hdr;
    size_t hlen = npy_header(a, &hdr);
    uint64_t dbytes = array_bytes(a);
    r->uncomp = hlen + dbytes;
    /* The compressed size is unknown until written: size the header for deflate's worst case. */
    uint64_t worst = deflate ? r->uncomp + (r->uncomp >> 10) + 64 : r->uncomp;
    r->z64local = worst >= zip64_limit;

    uint8_t lh[30 + 20], *p = lh;
    p = put32(p, SIG_LOCAL);
    p = put16(p, r->z64local ? 45 : 20);
    p = put16(p, r->flags);
    p = put16(p, r->method);
    p = put16(p, 0);                   /* time 00:00:00 */
    p = put16(p, DOS_DATE_1980_01_01);
    p = put32(p, 0);                   /* CRC, patched */
    p = put32(p, r->z64local ? 0xFFFFFFFFu : 0); /* compressed size, patched */
    p = put32(p, r->z64local ? 0xFFFFFFFFu : r->uncomp);
    p = put16(p, r->nlen);
    p = put16(p, r->z64local ? 20 : 0);
    uint8_t *x = p;
    if (r->z64local) {
        x = put16(x, 0x0001);
        x = put16(x, 16);
        x = put64(x, r->uncomp);
        x = put64(x, 0);               /* compressed size, patched */
    }
    int rc = zw_write(w, lh, 30);
    if (rc == 0)
        rc = zw_write(w, r->name, r->nlen);
    if (rc == 0)
        rc = zw_write(w, p, (uint64_t)(x - p));
    if (rc == 0)
        rc = deflate ? write_deflated(w, hdr, hlen, a->data, dbytes, r)
                     : write_stored(w, hdr, hlen, a->data, dbytes, r);
    free(hdr);
    if (rc != 0)
        return -1;
    uint8_t fix[8];
    put32(fix, r->crc);
    put32(fix + 4, r->comp);
    if (zw_patch(w, r->off + 14, fix, r->z64local ? 4 : 8) != 0)
        return -1;
    if (r->z64local) {
        put64(fix, r->comp);
        if (zw_patch(w, r->off + 30 + r->nlen + 12, fix, 8) != 0)
            return -1;
    }
    return 0;
}

static int write_central_entry(zwriter *w, const zrec *r)
{
    uint64_t vals[3] = {r->uncomp, r->comp, r->off};
    uint8_t ch[46 + 28], *p = ch, ext[28], *x = ext + 4;
    for (int f = 0; f < 3; f++)
        if (vals[f] >= zip64_limit)
            x = put64(x, vals[f]);
    uint16_t xlen = x == ext + 4 ? 0 : (uint16_t)(x - ext);
    put16(ext, 0x0001);
    put16(ext + 2, xlen ? xlen - 4 : 0);
    int z64 = xlen || r->z64local;
    p = put32(p, SIG_CENTRAL);
    p = put16(p, 0x0314);              /* made by: Unix, zip 2.0 */
    p = put16(p, z64 ? 45 : 20);
    p = put16(p, r->flags);
    p = put16(p, r->method);
    p = put16(p, 0);
    p = put16(p, DOS_DATE_1980_01_01);
    p = put32(p, r->crc);
    p = put32(p, r->comp >= zip64_limit ? 0xFFFFFFFFu : r->comp);
    p = put32(p, r->uncomp >= zip64_limit ? 0xFFFFFFFFu : r->uncomp);
    p = put16(p, r->nlen);
    p = put16(p, xlen);
    p = put16(p, 0);                   /* comment */
    p = put16(p, 0);                   /* disk */
    p = put16(p, 0);                   /* internal attributes */
    p = put32(p, 0100644u << 16);      /* external: regular file, rw-r--r-- */
    p = put32(p, r->off >= zip64_limit ? 0xFFFFFFFFu : r->off);
    if (zw_write(w, ch, 46) != 0 || zw_write(w, r->name, r->nlen) != 0)
        return -1;
    return zw_write(w, ext, xlen);
}

static int write_end(zwriter *w, uint64_t count, uint64_t cd_off)
{
    uint64_t cd_size = w->pos - cd_off, eocd64 = w->pos;
    uint8_t e[56 + 20 + 22], *p = e;
    int z64 = count >= 0xFFFF || cd_size >= zip64_limit || cd_off >= zip64_limit;
    if (z64) {
        p = put32(p, SIG_EOCD64);
        p = put64(p, 44);              /* size of the rest of this record */
        p = put16(p, 45);
        p = put16(p, 45);
        p = put32(p, 0);
        p = put32(p, 0);
        p = put64(p, count);
        p = put64(p, count);
        p = put64(p, cd_size);
        p = put64(p, cd_off);
        p = put32(p, SIG_LOC64);
        p = put32(p, 0);
        p = put64(p, eocd64);
        p = put32(p, 1);
    }
    p = put32(p, SIG_EOCD);
    p = put16(p, 0);
    p = put16(p, 0);
    p = put16(p, count >= 0xFFFF ? 0xFFFF : count);
    p = put16(p, count >= 0xFFFF ? 0xFFFF : count);
    p = put32(p, cd_size >= zip64_limit ? 0xFFFFFFFFu : cd_size);
    p = put32(p, cd_off >= zip64_limit ? 0xFFFFFFFFu : cd_off);
    p = put16(p, 0);
    return zw_write(w, e, (uint64_t)(p - e));
}

static int check_npz(const e3g_npz *z, const char *path, e3g_err *err)
{
    for (int i = 0; i < z->count; i++) {
        const e3g_array *a = &z->arrays[i];
        if (check_array(a, path, err) != 0)
            return -1;
        if (!a->name[0])
            return e3g_fail(err, "%s: array %d has an empty name", path, i);
        if (!memchr(a->name, '\0', sizeof a->name))
            return e3g_fail(err, "%s: array %d: name is not NUL-terminated", path, i);
        for (int j = 0; j < i; j++)
            if (strcmp(z->arrays[j].name, a->name) == 0)
                return e3g_fail(err, "%s: array '%s' appears twice", path, a->name);
    }
    return 0;
}

int e3g_npz_save(const e3g_npz *z, const char *path, int deflate, e3g_err *err)
{
    if (check_npz(z, path, err) != 0)
        return -1;
    e3g_out o;
    if (e3g_out_open(&o, path, err) != 0)
        return -1;
    zwriter w = {o.fp, 0, path, err};
    zrec *recs = e3g_calloc((size_t)z->count, sizeof *recs);
    int rc = 0;
    for (int i = 0; i < z->count && rc == 0; i++)
        rc = write_entry(&w, &z->arrays[i], deflate, &recs[i]);
    uint64_t cd_off = w.pos;
    for (int i = 0; i < z->count && rc == 0; i++)
        rc = write_central_entry(&w, &recs[i]);
    if (rc == 0)
        rc = write_end(&w, (uint64_t)z->count, cd_off);
    free(recs);
    if (rc != 0) {
        e3g_out_abort(&o);
        return -1;
    }
    return e3g_out_commit(&o, err);
}

/* ---------------------------------------------------------------- typed getters */

static const char *npz_label(const e3g_npz *z)
{
    return z && z->path[0] ? z->path : "(npz in memory)";
}

/* Finds `name` and checks its shape against `shape` (-1 = any extent), writing the real shape
 * back. */
static int fetch(const e3g_npz *z, const char *name, int ndim, int64_t *shape,
                 const e3g_array **out, e3g_err *err)
{
    const char *file = npz_label(z);
    const e3g_array *a = e3g_npz_get(z, name);
    *out = NULL;
    if (!a) {
        if (z && name && is_skipped(z, name))
            return e3g_fail(err, "%s: array '%s': expected a numeric dtype, got object ('|O') or string data; "
                                 "pickled arrays are never loaded", file, name);
        return e3g_fail(err, "%s: missing array '%s'", file, name ? name : "(null)");
    }
    int ok = a->ndim == ndim;
    for (int i = 0; ok && i < ndim; i++)
        ok = shape[i] == -1 || shape[i] == a->shape[i];
    if (!ok) {
        char want[200], got[200];
        int wn = ndim < 0 ? 0 : ndim > E3G_MAX_DIMS ? E3G_MAX_DIMS : ndim;
        return e3g_fail(err, "%s: array '%s': expected shape %s, got %s", file, name,
                        fmt_shape(want, sizeof want, wn, shape),
                        fmt_shape(got, sizeof got, a->ndim, a->shape));
    }
    if (ndim > 0)
        memcpy(shape, a->shape, sizeof(int64_t) * (size_t)ndim);
    *out = a;
    return 0;
}

/* out[i] = (OT)source[i] for every element, with the switch on the source dtype outside the
 * loop so each case is a tight loop the compiler can vectorise. */
#define CONVERT_ALL(OT, out, a)                                                              \
    do {                                                                                     \
        OT *o_ = (out);                                                                      \
        int64_t n_ = (a)->count;                                                             \
        const void *d_ = (a)->data;                                                          \
        switch ((a)->dtype) {                                                                \
        case E3G_F4: for (int64_t i = 0; i < n_; i++) o_[i] = (OT)((const float *)d_)[i]; break; \
        case E3G_F8: for (int64_t i = 0; i < n_; i++) o_[i] = (OT)((const double *)d_)[i]; break; \
        case E3G_I4: for (int64_t i = 0; i < n_; i++) o_[i] = (OT)((const int32_t *)d_)[i]; break; \
        case E3G_U4: for (int64_t i = 0; i < n_; i++) o_[i] = (OT)((const uint32_t *)d_)[i]; break; \
        case E3G_I8: for (int64_t i = 0; i < n_; i++) o_[i] = (OT)((const int64_t *)d_)[i]; break; \
        case E3G_U8: for (int64_t i = 0; i < n_; i++) o_[i] = (OT)((const uint64_t *)d_)[i]; break; \
        case E3G_U1:                                                                         \
        case E3G_B1: for (int64_t i = 0; i < n_; i++) o_[i] = (OT)((const uint8_t *)d_)[i]; break; \
        case E3G_F2:                                                                         \
            for (int64_t i = 0; i < n_; i++)                                                 \
                o_[i] = (OT)e3g_half_to_double(((const uint16_t *)d_)[i]);                   \
            break;                                                                           \
        case E3G_U2: for (int64_t i = 0; i < n_; i++) o_[i] = (OT)((const uint16_t *)d_)[i]; break; \
        }                                                                                    \
    } while (0)

int e3g_npz_get_f64(const e3g_npz *z, const char *name, int ndim, int64_t *shape, double **out,
                    e3g_err *err)
{
    const e3g_array *a;
    *out = NULL;
    if (fetch(z, name, ndim, shape, &a, err) != 0)
        return -1;
    double *o = e3g_malloc((size_t)a->count * sizeof *o);
    CONVERT_ALL(double, o, a);
    *out = o;
    return 0;
}

int e3g_npz_get_f32(const e3g_npz *z, const char *name, int ndim, int64_t *shape, float **out,
                    e3g_err *err)
{
    const e3g_array *a;
    *out = NULL;
    if (fetch(z, name, ndim, shape, &a, err) != 0)
        return -1;
    float *o = e3g_malloc((size_t)a->count * sizeof *o);
    CONVERT_ALL(float, o, a);
    *out = o;
    return 0;
}

/* Index of the first element that is not a whole number in [lo, hi], or -1. The float bounds
 * are exact powers of two ([-2^(b-1), 2^(b-1))), so the checked cast below is always defined. */
static int64_t first_non_int(const e3g_array *a, int64_t lo, int64_t hi)
{
    double flo = (double)lo, fhi = -(double)lo; /* -lo = hi + 1 = 2^(b-1) */
    int64_t n = a->count;
    switch (a->dtype) {
    case E3G_F4:
    case E3G_F8:
        for (int64_t i = 0; i < n; i++) {
            double x = a->dtype == E3G_F4 ? ((const float *)a->data)[i]
                                          : ((const double *)a->data)[i];
            if (!(x >= flo && x < fhi) || (double)(int64_t)x != x)
                return i;
        }
        return -1;
    case E3G_F2:
        for (int64_t i = 0; i < n; i++) {
            double x = e3g_half_to_double(((const uint16_t *)a->data)[i]);
            if (!(x >= flo && x < fhi) || (double)(int64_t)x != x)
                return i;
        }
        return -1;
    case E3G_I4:
        for (int64_t i = 0; i < n; i++)
            if (((const int32_t *)a->data)[i] < lo || ((const int32_t *)a->data)[i] > hi)
                return i;
        return -1;
    case E3G_I8:
        for (int64_t i = 0; i < n; i++)
            if (((const int64_t *)a->data)[i] < lo || ((const int64_t *)a->data)[i] > hi)
                return i;
        return -1;
    case E3G_U4:
        for (int64_t i = 0; i < n; i++)
            if (((const uint32_t *)a->data)[i] > (uint64_t)hi)
                return i;
        return -1;
    case E3G_U8:
        for (int64_t i = 0; i < n; i++)
            if (((const uint64_t *)a->data)[i] > (uint64_t)hi)
                return i;
        return -1;
    case E3G_U1:
    case E3G_B1:
    case E3G_U2: /* every getter's integer type holds 0..65535 */
        return -1;
    }
    return -1;
}

static int int_error(const e3g_npz *z, const e3g_array *a, int64_t i, const char *type,
                     e3g_err *err)
{
    char v[64];
    const void *d = a->data;
    switch (a->dtype) {
    case E3G_F4: snprintf(v, sizeof v, "%.9g", ((const float *)d)[i]); break;
    case E3G_F8: snprintf(v, sizeof v, "%.17g", ((const double *)d)[i]); break;
    case E3G_F2: snprintf(v, sizeof v, "%.5g", e3g_half_to_double(((const uint16_t *)d)[i])); break;
    case E3G_I4: snprintf(v, sizeof v, "%d", ((const int32_t *)d)[i]); break;
    case E3G_I8: snprintf(v, sizeof v, "%lld", (long long)((const int64_t *)d)[i]); break;
    case E3G_U4: snprintf(v, sizeof v, "%u", ((const uint32_t *)d)[i]); break;
    case E3G_U8: snprintf(v, sizeof v, "%llu", (unsigned long long)((const uint64_t *)d)[i]); break;
    default: snprintf(v, sizeof v, "?"); break;
    }
    return e3g_fail(err, "%s: array '%s': element %lld is %s, expected a whole number that fits "
                         "%s (dtype %s)", npz_label(z), a->name, (long long)i, v, type,
                    dtype_info[a->dtype].name);
}

/* fetch() plus the whole-number check of the integer getters: the array, or -1 naming the first
 * element that does not fit [lo, hi]. */
static int fetch_int(const e3g_npz *z, const char *name, int ndim, int64_t *shape, int64_t lo,
                     int64_t hi, const char *type, const e3g_array **a, e3g_err *err)
{
    if (fetch(z, name, ndim, shape, a, err) != 0)
        return -1;
    int64_t bad = first_non_int(*a, lo, hi);
    return bad >= 0 ? int_error(z, *a, bad, type, err) : 0;
}

int e3g_npz_get_i32(const e3g_npz *z, const char *name, int ndim, int64_t *shape, int32_t **out,
                    e3g_err *err)
{
    const e3g_array *a;
    *out = NULL;
    if (fetch_int(z, name, ndim, shape, INT32_MIN, INT32_MAX, "int32", &a, err) != 0)
        return -1;
    int32_t *o = e3g_malloc((size_t)a->count * sizeof *o);
    CONVERT_ALL(int32_t, o, a);
    *out = o;
    return 0;
}

int e3g_npz_get_i64(const e3g_npz *z, const char *name, int ndim, int64_t *shape, int64_t **out,
                    e3g_err *err)
{
    const e3g_array *a;
    *out = NULL;
    if (fetch_int(z, name, ndim, shape, INT64_MIN, INT64_MAX, "int64", &a, err) != 0)
        return -1;
    int64_t *o = e3g_malloc((size_t)a->count * sizeof *o);
    CONVERT_ALL(int64_t, o, a);
    *out = o;
    return 0;
}

/* codecache.c — the code cache (codecache.h): the 16-bit conversions, the seeded initial codes,
 * float32 access to one subject, its Adam step, and train/codes.npz with its checks. Holds no
 * network and computes no gradient (the trainer hands grad in). Element loops run on the
 * fixed-chunk pool of core/base/threads.h; every element is independent, so results are the same
 * for any thread count. The half conversion itself is npy.h's (the one rounding from double). */
#include "codecache.h"

#include "array_checks.h"
#include "e3g_math.h"
#include "threads.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define CHUNK ((int64_t)1 << 14)
#define HALF_MAX 65504.0f

/* ---------------------------------------------------------------- 16-bit conversions */

uint16_t e3g_f32_to_f16(float x)
{
    if (x > HALF_MAX) x = HALF_MAX; /* NaN compares false and passes through */
    if (x < -HALF_MAX) x = -HALF_MAX;
    return e3g_half_from_double((double)x); /* exact widening: the one rounding is to half */
}

float e3g_f16_to_f32(uint16_t h)
{
    return (float)e3g_half_to_double(h); /* every half is a float */
}

/* bfloat16 is the top half of a float32: add just under half of the dropped 16 bits, plus the
 * kept part's lowest bit, and truncate (round to nearest, ties to even). A carry into the
 * exponent rounds up a binade, up to infinity. */
uint16_t e3g_f32_to_bf16(float x)
{
    uint32_t u;
    memcpy(&u, &x, sizeof u);
    if ((u & 0x7fffffffu) > 0x7f800000u)
        return (uint16_t)(u >> 16 | 0x0040); /* NaN stays NaN (quiet) */
    u += 0x7fffu + (u >> 16 & 1);
    return (uint16_t)(u >> 16);
}

float e3g_bf16_to_f32(uint16_t b)
{
    uint32_t u = (uint32_t)b << 16;
    float x;
    memcpy(&x, &u, sizeof x);
    return x;
}

static int f16_finite(uint16_t h) { return (h & 0x7c00) != 0x7c00; }
static int bf16_finite(uint16_t b) { return (b & 0x7f80) != 0x7f80; }

/* ---------------------------------------------------------------- the cache */

/* An id of 1..31 characters of [A-Za-z0-9_.-], NUL-padded to E3G_CODE_ID_MAX bytes; returns 0,
 * or -1 with what is wrong in why. */
static int id_bytes_ok(const char *b, const char **why)
{
    int len = 0;
    while (len < E3G_CODE_ID_MAX && b[len]) len++;
    if (len == 0) return *why = "is empty", -1;
    if (len == E3G_CODE_ID_MAX) return *why = "has no NUL within 32 bytes (at most 31 characters)", -1;
    for (int k = 0; k < len; k++) {
        unsigned char ch = (unsigned char)b[k];
        int ok = (ch >= 'A' && ch <= 'Z') || (ch >= 'a' && ch <= 'z') ||
                 (ch >= '0' && ch <= '9') || ch == '_' || ch == '.' || ch == '-';
        if (!ok) return *why = "has a character outside [A-Za-z0-9_.-]", -1;
    }
    for (int k = len; k < E3G_CODE_ID_MAX; k++)
        if (b[k]) return *why = "is not NUL-padded after its end", -1;
    return 0;
}

static int check_extents(const char *path, int s, int c, int h, int w, e3g_err *err)
{
    if (s < 1 || c < 1 || h < 1 || w < 1)
        return e3g_fail(err, "%s: array 'code': extents (%d,%d,%d,%d): expected S, C, H, W >= 1",
                        path, s, c, h, w);
    if ((int64_t)c * h > INT64_MAX / w / s)
        return e3g_fail(err, "%s: array 'code': extents (%d,%d,%d,%d) are too large", path, s, c,
                        h, w);
    return 0;
}

/* Ids valid and distinct (quadratic: S is a few hundred). */
static int check_ids(const char *path, int s, const char (*ids)[E3G_CODE_ID_MAX], e3g_err *err)
{
    for (int i = 0; i < s; i++) {
        const char *why;
        if (id_bytes_ok(ids[i], &why))
            return e3g_fail(err, "%s: array 'ids': entry %d %s", path, i, why);
        for (int j = 0; j < i; j++)
            if (memcmp(ids[i], ids[j], E3G_CODE_ID_MAX) == 0)
                return e3g_fail(err, "%s: array 'ids': entry %d '%s' repeats entry %d", path, i,
                                ids[i], j);
    }
    return 0;
}

static e3g_codecache *cache_alloc(int s, int c, int h, int w)
{
    e3g_codecache *cc = e3g_calloc(1, sizeof *cc);
    size_t n = (size_t)s * (size_t)c * (size_t)h * (size_t)w;
    cc->s = s, cc->c = c, cc->h = h, cc->w = w;
    cc->ids = e3g_calloc((size_t)s, sizeof *cc->ids);
    cc->code = e3g_calloc(n, sizeof *cc->code);
    cc->exp_avg = e3g_calloc(n, sizeof *cc->exp_avg);
    cc->exp_avg_sq = e3g_calloc(n, sizeof *cc->exp_avg_sq);
    cc->step = e3g_calloc((size_t)s, sizeof *cc->step);
    return cc;
}

void e3g_codecache_free(e3g_codecache *cc)
{
    if (!cc) return;
    free(cc->ids);
    free(cc->code);
    free(cc->exp_avg);
    free(cc->exp_avg_sq);
    free(cc->step);
    free(cc);
}

int64_t e3g_codecache_numel(const e3g_codecache *cc)
{
    return (int64_t)cc->c * cc->h * cc->w;
}

typedef struct init_ctx {
    e3g_codecache *cc;
    float init;
    uint64_t seed;
} init_ctx;

/* Subject i's stream: splitmix64 from a state mixed from (seed, i) alone; each draw's top 24 bits
 * give u in [0, 1) exactly in float, x = init * (2u - 1). */
static void init_range(void *vctx, int64_t begin, int64_t end, int64_t chunk)
{
    (void)chunk;
    init_ctx *x = vctx;
    int64_t numel = e3g_codecache_numel(x->cc);
    for (int64_t i = begin; i < end; i++) {
        uint64_t st = x->seed ^ 0x6A09E667F3BCC909ull;
        st = e3g_splitmix64(&st) ^ (uint64_t)i * 0x9E3779B97F4A7C15ull;
        uint16_t *code = x->cc->code + i * numel;
        for (int64_t k = 0; k < numel; k++) {
            float u = (float)(e3g_splitmix64(&st) >> 40) * 0x1p-24f;
            code[k] = e3g_f32_to_f16(x->init * (2.0f * u - 1.0f));
        }
    }
}

e3g_codecache *e3g_codecache_new(int s, const char *const *ids, int c, int h, int w, float init,
                                 uint64_t seed, e3g_err *err)
{
    const char *what = "code cache";
    if (check_extents(what, s, c, h, w, err)) return NULL;
    if (!(init >= 0) || !isfinite(init)) {
        e3g_fail(err, "%s: init %g: expected a finite value >= 0", what, (double)init);
        return NULL;
    }
    if (!ids) {
        e3g_fail(err, "%s: array 'ids': no ids given for %d subjects", what, s);
        return NULL;
    }
    e3g_codecache *cc = cache_alloc(s, c, h, w);
    for (int i = 0; i < s; i++) {
        if (!ids[i] || strlen(ids[i]) >= E3G_CODE_ID_MAX) {
            e3g_fail(err, "%s: array 'ids': entry %d '%s' is %s", what, i,
                     ids[i] ? ids[i] : "(null)",
                     ids[i] ? "longer than 31 characters" : "missing");
            e3g_codecache_free(cc);
            return NULL;
        }
        memcpy(cc->ids[i], ids[i], strlen(ids[i]));
    }
    if (check_ids(what, s, (const char (*)[E3G_CODE_ID_MAX])cc->ids, err)) {
        e3g_codecache_free(cc);
        return NULL;
    }
    init_ctx x = {cc, init, seed};
    e3g_parallel_for(s, 1, init_range, &x);
    return cc;
}

/* ---------------------------------------------------------------- float32 access, Adam */

typedef struct access_ctx {
    uint16_t *code, *m, *v;   /* subject's 16-bit arrays */
    float *fc, *fm, *fv;      /* float32 side (get: out, put: in) */
    const float *g;
    float lr, b1, b2, eps, step_size, bc2_sqrt;
} access_ctx;

static void get_range(void *vctx, int64_t begin, int64_t end, int64_t chunk)
{
    (void)chunk;
    access_ctx *x = vctx;
    for (int64_t k = begin; k < end; k++) {
        if (x->fc) x->fc[k] = e3g_f16_to_f32(x->code[k]);
        if (x->fm) x->fm[k] = e3g_bf16_to_f32(x->m[k]);
        if (x->fv) x->fv[k] = e3g_bf16_to_f32(x->v[k]);
    }
}

static void put_range(void *vctx, int64_t begin, int64_t end, int64_t chunk)
{
    (void)chunk;
    access_ctx *x = vctx;
    for (int64_t k = begin; k < end; k++) {
        if (x->fc) x->code[k] = e3g_f32_to_f16(x->fc[k]);
        if (x->fm) x->m[k] = e3g_f32_to_bf16(x->fm[k]);
        if (x->fv) x->v[k] = e3g_f32_to_bf16(x->fv[k]);
    }
}

static access_ctx subject(e3g_codecache *cc, int i)
{
    int64_t off = (int64_t)i * e3g_codecache_numel(cc);
    access_ctx x = {.code = cc->code + off, .m = cc->exp_avg + off, .v = cc->exp_avg_sq + off};
    return x;
}

void e3g_codecache_get(const e3g_codecache *cc, int i, float *code, float *m, float *v)
{
    access_ctx x = subject((e3g_codecache *)cc, i);
    x.fc = code, x.fm = m, x.fv = v;
    e3g_parallel_for(e3g_codecache_numel(cc), CHUNK, get_range, &x);
}

void e3g_codecache_put(e3g_codecache *cc, int i, const float *code, const float *m,
                       const float *v)
{
    access_ctx x = subject(cc, i);
    x.fc = (float *)code, x.fm = (float *)m, x.fv = (float *)v; /* only read by put_range */
    e3g_parallel_for(e3g_codecache_numel(cc), CHUNK, put_range, &x);
}

/* torch.optim.Adam's single-tensor step in float32, element by element, from and back to the
 * 16-bit state. */
static void adam_range(void *vctx, int64_t begin, int64_t end, int64_t chunk)
{
    (void)chunk;
    access_ctx *x = vctx;
    for (int64_t k = begin; k < end; k++) {
        float g = x->g[k];
        float p = e3g_f16_to_f32(x->code[k]);
        float m = x->b1 * e3g_bf16_to_f32(x->m[k]) + (1.0f - x->b1) * g;
        float v = x->b2 * e3g_bf16_to_f32(x->v[k]) + (1.0f - x->b2) * g * g;
        float denom = sqrtf(v) / x->bc2_sqrt + x->eps;
        p -= x->step_size * m / denom;
        x->code[k] = e3g_f32_to_f16(p);
        x->m[k] = e3g_f32_to_bf16(m);
        x->v[k] = e3g_f32_to_bf16(v);
    }
}

void e3g_codecache_adam_step(e3g_codecache *cc, int i, const float *grad, float lr, float beta1,
                             float beta2, float eps)
{
    access_ctx x = subject(cc, i);
    double t = (double)(cc->step[i] + 1);
    /* as torch: the bias corrections in double (Python floats), used as float32 scalars */
    double bc1 = 1.0 - pow((double)beta1, t), bc2 = 1.0 - pow((double)beta2, t);
    x.g = grad, x.lr = lr, x.b1 = beta1, x.b2 = beta2, x.eps = eps;
    x.step_size = (float)(lr / bc1);
    x.bc2_sqrt = (float)sqrt(bc2);
    e3g_parallel_for(e3g_codecache_numel(cc), CHUNK, adam_range, &x);
    cc->step[i]++;
}

/* ---------------------------------------------------------------- checks and the file */

typedef struct scan_ctx {
    const uint16_t *a;
    int kind;        /* 0: half finite, 1: bf16 finite, 2: bf16 finite and >= 0 */
    int64_t *first;  /* per chunk: first bad index or -1 */
} scan_ctx;

static void scan_range(void *vctx, int64_t begin, int64_t end, int64_t chunk)
{
    scan_ctx *x = vctx;
    x->first[chunk] = -1;
    for (int64_t k = begin; k < end; k++) {
        uint16_t b = x->a[k];
        int ok = x->kind == 0 ? f16_finite(b)
                 : x->kind == 1 ? bf16_finite(b)
                                : bf16_finite(b) && (!(b & 0x8000) || b == 0x8000);
        if (!ok) {
            x->first[chunk] = k;
            return;
        }
    }
}

/* The first entry of a (n) that fails its kind's test, or -1. */
static int64_t first_bad(const uint16_t *a, int64_t n, int kind)
{
    int64_t chunks = e3g_parallel_chunks(n, CHUNK);
    scan_ctx x = {a, kind, e3g_malloc((size_t)(chunks ? chunks : 1) * sizeof(int64_t))};
    e3g_parallel_for(n, CHUNK, scan_range, &x);
    int64_t bad = -1;
    for (int64_t c = 0; c < chunks && bad < 0; c++) bad = x.first[c];
    free(x.first);
    return bad;
}

int e3g_codecache_check(const e3g_codecache *cc, const char *path, e3g_err *err)
{
    if (check_extents(path, cc->s, cc->c, cc->h, cc->w, err) ||
        check_ids(path, cc->s, (const char (*)[E3G_CODE_ID_MAX])cc->ids, err))
        return -1;
    int64_t n = (int64_t)cc->s * e3g_codecache_numel(cc), bad;
    if ((bad = first_bad(cc->code, n, 0)) >= 0)
        return e3g_fail(err, "%s: array 'code': entry %lld = %g: expected a finite half", path,
                        (long long)bad, (double)e3g_f16_to_f32(cc->code[bad]));
    if ((bad = first_bad(cc->exp_avg, n, 1)) >= 0)
        return e3g_fail(err, "%s: array 'exp_avg': entry %lld = %g: expected a finite bfloat16",
                        path, (long long)bad, (double)e3g_bf16_to_f32(cc->exp_avg[bad]));
    if ((bad = first_bad(cc->exp_avg_sq, n, 2)) >= 0)
        return e3g_fail(err, "%s: array 'exp_avg_sq': entry %lld = %g: expected a finite "
                             "bfloat16 >= 0", path, (long long)bad,
                        (double)e3g_bf16_to_f32(cc->exp_avg_sq[bad]));
    for (int i = 0; i < cc->s; i++)
        if (cc->step[i] < 0)
            return e3g_fail(err, "%s: array 'step': entry %d = %lld: expected >= 0", path, i,
                            (long long)cc->step[i]);
    return 0;
}

/* The five arrays of the file in its order. With copy 0 the npz's data point into cc (no copy
 * of gigabytes for a save): the caller must detach them (detach()) before freeing it. */
static e3g_npz *build_npz(const e3g_codecache *cc, int copy)
{
    int64_t si[2] = {cc->s, E3G_CODE_ID_MAX}, sc[4] = {cc->s, cc->c, cc->h, cc->w},
            ss[1] = {cc->s};
    struct {
        const char *name;
        e3g_dtype t;
        int ndim;
        const int64_t *shape;
        const void *data;
    } e[5] = {
        {"ids", E3G_U1, 2, si, cc->ids},         {"code", E3G_F2, 4, sc, cc->code},
        {"exp_avg", E3G_U2, 4, sc, cc->exp_avg}, {"exp_avg_sq", E3G_U2, 4, sc, cc->exp_avg_sq},
        {"step", E3G_I8, 1, ss, cc->step},
    };
    e3g_npz *z = e3g_npz_new();
    for (int k = 0; k < 5; k++) {
        e3g_array a;
        if (copy) {
            e3g_array_init(&a, e[k].name, e[k].t, e[k].ndim, e[k].shape);
            memcpy(a.data, e[k].data, (size_t)a.count * e3g_dtype_size(a.dtype));
        } else {
            memset(&a, 0, sizeof a);
            snprintf(a.name, sizeof a.name, "%s", e[k].name);
            a.dtype = e[k].t;
            a.ndim = e[k].ndim;
            a.count = 1;
            for (int d = 0; d < a.ndim; d++) a.count *= a.shape[d] = e[k].shape[d];
            a.data = (void *)e[k].data;
        }
        e3g_npz_take(z, &a);
    }
    return z;
}

static void detach(e3g_npz *z)
{
    for (int k = 0; k < z->count; k++) z->arrays[k].data = NULL;
}

int e3g_codecache_to_npz(const e3g_codecache *cc, e3g_npz **out, e3g_err *err)
{
    *out = NULL;
    if (e3g_codecache_check(cc, "code cache", err)) return -1;
    *out = build_npz(cc, 1);
    return 0;
}

int e3g_codecache_save(const e3g_codecache *cc, const char *path, e3g_err *err)
{
    if (e3g_codecache_check(cc, path, err)) return -1;
    e3g_npz *z = build_npz(cc, 0);
    int rc = e3g_npz_save(z, path, 0, err);
    detach(z);
    e3g_npz_free(z);
    return rc;
}

static const e3g_npz_key layout[] = {
    {"ids", E3G_U1, 0}, {"code", E3G_F2, 0}, {"exp_avg", E3G_U2, 0}, {"exp_avg_sq", E3G_U2, 0},
    {"step", E3G_I8, 0},
};

/* The npz's array `name` of exactly `shape`, or an error in the typed fetches' words. */
static e3g_array *take_shaped(e3g_npz *z, const char *path, const char *name, int ndim,
                              const int64_t *shape, e3g_err *err)
{
    e3g_array *a = NULL;
    for (int k = 0; k < z->count && !a; k++)
        if (strcmp(z->arrays[k].name, name) == 0) a = &z->arrays[k];
    int ok = a && a->ndim == ndim;
    for (int d = 0; ok && d < ndim; d++) ok = a->shape[d] == shape[d];
    if (!ok) {
        char want[128], got[128];
        size_t kw = 0, kg = 0;
        for (int d = 0; d < ndim; d++)
            kw += (size_t)snprintf(want + kw, sizeof want - kw, "%s%lld", d ? "," : "",
                                   (long long)shape[d]);
        got[0] = 0;
        for (int d = 0; a && d < a->ndim && kg < sizeof got; d++)
            kg += (size_t)snprintf(got + kg, sizeof got - kg, "%s%lld", d ? "," : "",
                                   (long long)a->shape[d]);
        e3g_fail(err, "%s: array '%s': expected shape (%s%s), got (%s%s)", path, name, want,
                 ndim == 1 ? "," : "", got, a && a->ndim == 1 ? "," : "");
        return NULL;
    }
    return a;
}

/* Moves array `name` (checked shape) into *dst without copying its data. */
static int steal(e3g_npz *z, const char *path, const char *name, int ndim, const int64_t *shape,
                 void **dst, e3g_err *err)
{
    e3g_array *a = take_shaped(z, path, name, ndim, shape, err);
    if (!a) return -1;
    free(*dst);
    *dst = a->data;
    a->data = NULL;
    a->count = 0;
    return 0;
}

static int compare_expected(const e3g_codecache *cc, const char *path, int expect_s,
                            const char *const *expect_ids, int expect_c, int expect_h,
                            int expect_w, e3g_err *err)
{
    if (expect_ids) {
        int n = cc->s < expect_s ? cc->s : expect_s;
        for (int i = 0; i < n; i++)
            if (strncmp(cc->ids[i], expect_ids[i], E3G_CODE_ID_MAX) != 0)
                return e3g_fail(err, "%s: array 'ids': entry %d is '%s', expected '%s'", path, i,
                                cc->ids[i], expect_ids[i]);
        if (cc->s != expect_s)
            return e3g_fail(err, "%s: array 'ids': %d subjects, expected %d (first difference: "
                                 "entry %d, %s)", path, cc->s, expect_s, n,
                            cc->s > expect_s ? "not expected" : "missing");
    } else if (expect_s > 0 && cc->s != expect_s) {
        return e3g_fail(err, "%s: array 'ids': %d subjects, expected %d", path, cc->s, expect_s);
    }
    const struct {
        const char *name;
        int got, want;
    } ext[3] = {{"C", cc->c, expect_c}, {"H", cc->h, expect_h}, {"W", cc->w, expect_w}};
    for (int k = 0; k < 3; k++)
        if (ext[k].want > 0 && ext[k].got != ext[k].want)
            return e3g_fail(err, "%s: array 'code': extent %s = %d, expected %d", path,
                            ext[k].name, ext[k].got, ext[k].want);
    return 0;
}

int e3g_codecache_load(const char *path, int expect_s, const char *const *expect_ids,
                       int expect_c, int expect_h, int expect_w, e3g_codecache **out,
                       e3g_err *err)
{
    *out = NULL;
    e3g_npz *z = NULL;
    if (e3g_npz_load(path, &z, err)) return -1;
    e3g_codecache *cc = NULL;
    if (e3g_npz_check_layout(z, path, layout, (int)E3G_ARRAY_LEN(layout), err)) goto fail;
    const e3g_array *code = e3g_npz_get(z, "code");
    if (code->ndim != 4) {
        e3g_fail(err, "%s: array 'code': %d dimensions, expected 4 (S,C,H,W)", path, code->ndim);
        goto fail;
    }
    for (int d = 0; d < 4; d++)
        if (code->shape[d] < 1 || code->shape[d] > INT32_MAX) {
            e3g_fail(err, "%s: array 'code': extent %d = %lld: expected 1..%d", path, d,
                     (long long)code->shape[d], INT32_MAX);
            goto fail;
        }
    int64_t sc[4] = {code->shape[0], code->shape[1], code->shape[2], code->shape[3]};
    int64_t si[2] = {sc[0], E3G_CODE_ID_MAX}, ss[1] = {sc[0]};
    cc = e3g_calloc(1, sizeof *cc);
    cc->s = (int)sc[0], cc->c = (int)sc[1], cc->h = (int)sc[2], cc->w = (int)sc[3];
    if (check_extents(path, cc->s, cc->c, cc->h, cc->w, err) ||
        steal(z, path, "ids", 2, si, (void **)&cc->ids, err) ||
        steal(z, path, "code", 4, sc, (void **)&cc->code, err) ||
        steal(z, path, "exp_avg", 4, sc, (void **)&cc->exp_avg, err) ||
        steal(z, path, "exp_avg_sq", 4, sc, (void **)&cc->exp_avg_sq, err) ||
        steal(z, path, "step", 1, ss, (void **)&cc->step, err) ||
        e3g_codecache_check(cc, path, err) ||
        compare_expected(cc, path, expect_s, expect_ids, expect_c, expect_h, expect_w, err))
        goto fail;
    e3g_npz_free(z);
    *out = cc;
    return 0;
fail:
    e3g_codecache_free(cc);
    e3g_npz_free(z);
    return -1;
}

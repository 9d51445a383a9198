/* glb.c — the .glb writer of glb.h: checks the Gaussians, turns them into the glTF attributes of
 * KHR_gaussian_splatting (quaternions w,x,y,z -> x,y,z,w, rgb -> SH dc and a COLOR_0 fallback),
 * quantises them for the chosen compression, compresses (meshoptimizer's C API here, Draco through
 * draco_bridge; SPZ through export/spz.h), lets gltf_bridge write the JSON and packs the GLB
 * container. Also the skin: joint nodes from bind transforms, inverse binds, top-4 weights, the
 * Draco body mesh. It does not pose Gaussians or read avatar files (export/ posing code does). */
#include "glb.h"

#include "draco_bridge.h"
#include "fsutil.h"
#include "gltf_bridge.h"
#include "spz.h"

#include <math.h>
#include <meshoptimizer.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MAX_ITEMS 64            /* views / accessors / patches of one document: ~30 at most */
#define SH_REST_MAX 45          /* degree 3: 15 coefficients x 3 channels */

static const char *const compression_names[] = {"meshopt", "quantized", "draco", "none", "spz"};

int e3g_glb_compression_from_name(const char *name, e3g_glb_compression *out)
{
    for (size_t i = 0; name && i < E3G_ARRAY_LEN(compression_names); i++)
        if (strcmp(name, compression_names[i]) == 0) {
            *out = (e3g_glb_compression)i;
            return 0;
        }
    return -1;
}

const char *e3g_glb_compression_name(e3g_glb_compression c)
{
    return (unsigned)c < E3G_ARRAY_LEN(compression_names) ? compression_names[c] : "unknown";
}

void e3g_glb_options_default(e3g_glb_options *o)
{
    memset(o, 0, sizeof *o);
    o->compression = E3G_GLB_MESHOPT;
    o->color_fallback = 1;
}

/* ---- checked, converted input: the attribute values as glTF defines them (float) ---- */

typedef struct splats {
    int64_t n;
    float *pos;      /* n x 3 */
    float *quat;     /* n x 4, x y z w, unit, w >= 0 */
    float *scale;    /* n x 3 */
    float *opacity;  /* n */
    float *sh0;      /* n x 3 */
    float *color;    /* n x 4: clamp(rgb), opacity */
    int sh_coefs;    /* higher-degree coefficients (3, 8 or 15), 0 for none */
    float *sh_rest;  /* sh_coefs x n x 3: one VEC3 array per coefficient */
    uint16_t *joints;  /* n x 4 or NULL */
    float *weights;    /* n x 4, renormalised, or NULL */
} splats;

static void splats_free(splats *s)
{
    free(s->pos); free(s->quat); free(s->scale); free(s->opacity); free(s->sh0); free(s->color);
    free(s->sh_rest); free(s->joints); free(s->weights);
}

static int finite_all(const float *v, int64_t n, int k, int64_t *bad)
{
    for (int64_t i = 0; i < n * k; i++)
        if (!isfinite(v[i])) {
            *bad = i / k;
            return 0;
        }
    return 1;
}

/* Symmetric 3x3 eigen-decomposition by cyclic Jacobi rotations: a (row-major) -> eigenvalues ev,
 * eigenvectors as the columns of V. */
static void sym3_eigen(const double a_in[9], double ev[3], double V[9])
{
    double a[9];
    memcpy(a, a_in, sizeof a);
    for (int i = 0; i < 9; i++) V[i] = (i % 4 == 0);
    for (int sweep = 0; sweep < 50; sweep++) {
        const double off = a[1] * a[1] + a[2] * a[2] + a[5] * a[5];
        if (off < 1e-30 * (a[0] * a[0] + a[4] * a[4] + a[8] * a[8]) || off == 0) break;
        for (int p = 0; p < 2; p++)
            for (int q = p + 1; q < 3; q++) {
                const double apq = a[p * 3 + q];
                if (apq == 0) continue;
                const double theta = (a[q * 4] - a[p * 4]) / (2 * apq);
                const double t = (theta >= 0 ? 1 : -1) / (fabs(theta) + sqrt(theta * theta + 1));
                const double c = 1 / sqrt(t * t + 1), s = t * c;
                for (int k = 0; k < 3; k++) {  /* a = J^T a J, columns then rows */
                    const double akp = a[k * 3 + p], akq = a[k * 3 + q];
                    a[k * 3 + p] = c * akp - s * akq;
                    a[k * 3 + q] = s * akp + c * akq;
                }
                for (int k = 0; k < 3; k++) {
                    const double apk = a[p * 3 + k], aqk = a[q * 3 + k];
                    a[p * 3 + k] = c * apk - s * aqk;
                    a[q * 3 + k] = s * apk + c * aqk;
                }
                for (int k = 0; k < 3; k++) {
                    const double vkp = V[k * 3 + p], vkq = V[k * 3 + q];
                    V[k * 3 + p] = c * vkp - s * vkq;
                    V[k * 3 + q] = s * vkp + c * vkq;
                }
            }
    }
    for (int i = 0; i < 3; i++) ev[i] = a[i * 4];
}

/* Scale and rotation (w, x, y, z) of one covariance (xx, xy, xz, yy, yz, zz). */
static void cov_to_scale_rot(const float c[6], float scale[3], float q[4])
{
    const double a[9] = {c[0], c[1], c[2], c[1], c[3], c[4], c[2], c[4], c[5]};
    double ev[3], V[9];
    sym3_eigen(a, ev, V);
    const double det = V[0] * (V[4] * V[8] - V[5] * V[7]) - V[1] * (V[3] * V[8] - V[5] * V[6])
                     + V[2] * (V[3] * V[7] - V[4] * V[6]);
    if (det < 0)
        for (int k = 0; k < 3; k++) V[k * 3 + 2] = -V[k * 3 + 2];
    float R[9];
    for (int i = 0; i < 9; i++) R[i] = (float)V[i];
    for (int i = 0; i < 3; i++) scale[i] = (float)sqrt(ev[i] > 0 ? ev[i] : 0);
    e3g_quat_from_matrix(R, q);
}

static int check_skin(const e3g_glb_skin *sk, int64_t n, e3g_err *err)
{
    if (sk->n_joints < 1 || sk->n_joints > 65535 || !sk->parents || !sk->bind_world ||
        !sk->joints || !sk->weights)
        return e3g_fail(err, "skin: expected 1..65535 joints with parents, bind_world, joints "
                        "and weights (got %d joints%s)", sk->n_joints,
                        (!sk->parents || !sk->bind_world || !sk->joints || !sk->weights)
                            ? ", some arrays NULL" : "");
    for (int j = 0; j < sk->n_joints; j++) {
        const int p = sk->parents[j];
        if ((j == 0) != (p == -1) || p >= j || p < -1)
            return e3g_fail(err, "skin: parents[%d] = %d: expected joint 0 to be the one root "
                            "(-1) and every other parent to be an earlier joint", j, p);
        const float *G = sk->bind_world + (size_t)j * 16;
        if (!finite_all(G, 1, 16, &(int64_t){0}))
            return e3g_fail(err, "skin: bind_world[%d] is not finite", j);
        for (int a = 0; a < 3; a++)
            for (int b = 0; b < 3; b++) {
                double d = 0;
                for (int k = 0; k < 3; k++) d += (double)G[k * 4 + a] * G[k * 4 + b];
                if (fabs(d - (a == b)) > 1e-3)
                    return e3g_fail(err, "skin: bind_world[%d]: expected a rigid transform "
                                    "(orthonormal rotation part)", j);
            }
        if (G[12] != 0 || G[13] != 0 || G[14] != 0 || G[15] != 1)
            return e3g_fail(err, "skin: bind_world[%d]: expected last row 0 0 0 1", j);
    }
    if (sk->body_nv < 0 || sk->body_nf < 0 || (sk->body_nv > 0) != (sk->body_nf > 0) ||
        (sk->body_nv > 0 && (!sk->body_pos || !sk->body_faces || !sk->body_joints ||
                             !sk->body_weights)))
        return e3g_fail(err, "skin: body mesh: expected body_nv and body_nf both 0 or both > 0 "
                        "with positions, faces, joints and weights");
    if (sk->body_nv > 0) {
        int64_t bad;
        if (!finite_all(sk->body_pos, sk->body_nv, 3, &bad))
            return e3g_fail(err, "skin: body_pos[%lld] is not finite", (long long)bad);
        for (int64_t i = 0; i < sk->body_nf * 3; i++)
            if ((int64_t)sk->body_faces[i] >= sk->body_nv)
                return e3g_fail(err, "skin: body_faces[%lld] = %u: expected < body_nv (%lld)",
                                (long long)(i / 3), sk->body_faces[i], (long long)sk->body_nv);
    }
    (void)n;
    return 0;
}

/* Renormalised weights; JOINTS checked against n_joints. */
static int skin_rows(const char *what, const uint16_t *jin, const float *win, int64_t n, int nj,
                     uint16_t *jout, float *wout, e3g_err *err)
{
    for (int64_t i = 0; i < n; i++) {
        double sum = 0;
        for (int k = 0; k < 4; k++) {
            const float w = win[i * 4 + k];
            if (!isfinite(w) || w < 0)
                return e3g_fail(err, "skin: %s weights[%lld][%d] = %g: expected a finite value "
                                ">= 0", what, (long long)i, k, (double)w);
            if (jin[i * 4 + k] >= nj)
                return e3g_fail(err, "skin: %s joints[%lld][%d] = %u: expected < %d joints",
                                what, (long long)i, k, jin[i * 4 + k], nj);
            sum += w;
        }
        if (!(sum > 0))
            return e3g_fail(err, "skin: %s weights[%lld]: all four are 0", what, (long long)i);
        for (int k = 0; k < 4; k++) {
            jout[i * 4 + k] = jin[i * 4 + k];
            wout[i * 4 + k] = (float)(win[i * 4 + k] / sum);
        }
    }
    return 0;
}

static int prepare(const e3g_gaussians *g, const e3g_glb_options *o, splats *s, e3g_err *err)
{
    memset(s, 0, sizeof *s);
    if (!g || g->n < 1 || g->n > INT32_MAX)
        return e3g_fail(err, "gaussians: expected 1..2^31-1 Gaussians, got %lld",
                        g ? (long long)g->n : 0LL);
    const int64_t n = g->n;
    const int have_sr = g->scale && g->rot;
    if (!g->pos || !g->opacity || !g->rgb || (!have_sr && !g->cov3))
        return e3g_fail(err, "gaussians: expected pos, opacity, rgb and either scale + rot or "
                        "cov3 arrays");
    if (g->sh_rest_count && g->sh_rest_count != 9 && g->sh_rest_count != 24 &&
        g->sh_rest_count != 45)
        return e3g_fail(err, "gaussians: sh_rest_count %d: expected 0, 9, 24 or 45 (SH degree "
                        "0..3)", g->sh_rest_count);
    int64_t bad;
    if (!finite_all(g->pos, n, 3, &bad))
        return e3g_fail(err, "gaussians: position of Gaussian %lld is not finite", (long long)bad);
    if (!finite_all(g->opacity, n, 1, &bad))
        return e3g_fail(err, "gaussians: opacity of Gaussian %lld is not finite", (long long)bad);
    if (!finite_all(g->rgb, n, 3, &bad))
        return e3g_fail(err, "gaussians: colour of Gaussian %lld is not finite", (long long)bad);
    if (have_sr && !finite_all(g->scale, n, 3, &bad))
        return e3g_fail(err, "gaussians: scale of Gaussian %lld is not finite", (long long)bad);
    if (have_sr && !finite_all(g->rot, n, 4, &bad))
        return e3g_fail(err, "gaussians: rotation of Gaussian %lld is not finite", (long long)bad);
    if (!have_sr && !finite_all(g->cov3, n, 6, &bad))
        return e3g_fail(err, "gaussians: covariance of Gaussian %lld is not finite",
                        (long long)bad);
    if (g->sh_rest_count && (!g->sh_rest || !finite_all(g->sh_rest, n, g->sh_rest_count, &bad)))
        return e3g_fail(err, "gaussians: SH coefficients of Gaussian %lld are missing or not "
                        "finite", g->sh_rest ? (long long)bad : 0LL);
    for (int64_t i = 0; i < n; i++)
        if (g->opacity[i] < 0 || g->opacity[i] > 1)
            return e3g_fail(err, "gaussians: opacity of Gaussian %lld is %g: expected 0..1 "
                            "(linear, not logit)", (long long)i, (double)g->opacity[i]);

    s->n = n;
    s->pos = e3g_malloc((size_t)n * 3 * sizeof(float));
    s->quat = e3g_malloc((size_t)n * 4 * sizeof(float));
    s->scale = e3g_malloc((size_t)n * 3 * sizeof(float));
    s->opacity = e3g_malloc((size_t)n * sizeof(float));
    s->sh0 = e3g_malloc((size_t)n * 3 * sizeof(float));
    s->color = e3g_malloc((size_t)n * 4 * sizeof(float));
    memcpy(s->pos, g->pos, (size_t)n * 3 * sizeof(float));
    memcpy(s->opacity, g->opacity, (size_t)n * sizeof(float));
    for (int64_t i = 0; i < n; i++) {
        float q[4], sc[3];
        if (have_sr) {
            memcpy(q, g->rot + i * 4, sizeof q);
            memcpy(sc, g->scale + i * 3, sizeof sc);
        } else {
            cov_to_scale_rot(g->cov3 + i * 6, sc, q);
        }
        for (int k = 0; k < 3; k++)
            if (sc[k] < 0) {
                splats_free(s);
                return e3g_fail(err, "gaussians: scale of Gaussian %lld is %g: expected >= 0 "
                                "(linear, not log)", (long long)i, (double)sc[k]);
            }
        const double nq = sqrt((double)q[0] * q[0] + (double)q[1] * q[1] + (double)q[2] * q[2] +
                               (double)q[3] * q[3]);
        if (!(nq > 1e-12)) {
            splats_free(s);
            return e3g_fail(err, "gaussians: rotation of Gaussian %lld is a zero quaternion",
                            (long long)i);
        }
        /* w, x, y, z -> x, y, z, w; q and -q are the same rotation: keep w >= 0 */
        const double sg = q[0] < 0 ? -1 / nq : 1 / nq;
        s->quat[i * 4 + 0] = (float)(q[1] * sg);
        s->quat[i * 4 + 1] = (float)(q[2] * sg);
        s->quat[i * 4 + 2] = (float)(q[3] * sg);
        s->quat[i * 4 + 3] = (float)(q[0] * sg);
        memcpy(s->scale + i * 3, sc, sizeof sc);
        for (int k = 0; k < 3; k++) {
            const float c = g->rgb[i * 3 + k];
            s->sh0[i * 3 + k] = e3g_rgb_to_sh0(c);
            s->color[i * 4 + k] = c < 0 ? 0 : c > 1 ? 1 : c;
        }
        s->color[i * 4 + 3] = g->opacity[i];
    }
    if (g->sh_rest_count) {
        /* PLY order: f_rest[c * K + k] for channel c, coefficient k -> one VEC3 array per k */
        const int K = g->sh_rest_count / 3;
        s->sh_coefs = K;
        s->sh_rest = e3g_malloc((size_t)K * n * 3 * sizeof(float));
        for (int k = 0; k < K; k++)
            for (int64_t i = 0; i < n; i++)
                for (int c = 0; c < 3; c++)
                    s->sh_rest[((size_t)k * n + i) * 3 + c] =
                        g->sh_rest[i * g->sh_rest_count + c * K + k];
    }
    if (o->skin) {
        const e3g_glb_skin *sk = o->skin;
        if (check_skin(sk, n, err) < 0) {
            splats_free(s);
            return -1;
        }
        s->joints = e3g_malloc((size_t)n * 4 * sizeof(uint16_t));
        s->weights = e3g_malloc((size_t)n * 4 * sizeof(float));
        if (skin_rows("Gaussian", sk->joints, sk->weights, n, sk->n_joints, s->joints, s->weights,
                      err) < 0) {
            splats_free(s);
            return -1;
        }
    }
    return 0;
}

/* ---- the document being built ---- */

typedef struct doc {
    uint8_t *bin;                 /* buffer 0: the GLB BIN chunk */
    size_t nbin, cap;
    int meshopt;                  /* vertex views go through EXT_meshopt_compression */
    int spz_view;                 /* spz: the bufferView of the SPZ stream, else -1 */
    size_t fallback_len;          /* buffer 1 (meshopt): the uncompressed layout, no data */
    e3g_gltf_view views[MAX_ITEMS];
    int nviews;
    e3g_gltf_accessor acc[MAX_ITEMS];
    int nacc;
    e3g_gltf_attr attrs[2][MAX_ITEMS];  /* per mesh */
    int nattrs[2];
    char *attr_names[2][MAX_ITEMS];
    e3g_gltf_patch patches[MAX_ITEMS];
    int npatches;
} doc;

static void doc_free(doc *d)
{
    free(d->bin);
    for (int m = 0; m < 2; m++)
        for (int i = 0; i < d->nattrs[m]; i++) free(d->attr_names[m][i]);
    for (int i = 0; i < d->npatches; i++) {
        free((char *)d->patches[i].pointer);
        free((char *)d->patches[i].json);
    }
}

static size_t doc_append(doc *d, const void *data, size_t n)
{
    const size_t at = (d->nbin + 3) & ~(size_t)3;
    if (at + n > d->cap) {
        d->cap = (at + n) * 2 + 1024;
        d->bin = e3g_realloc(d->bin, d->cap);
    }
    memset(d->bin + d->nbin, 0, at - d->nbin);
    memcpy(d->bin + at, data, n);
    d->nbin = at + n;
    return at;
}

static void doc_patch(doc *d, const char *pointer, const char *json)
{
    d->patches[d->npatches].pointer = e3g_strdup(pointer);
    d->patches[d->npatches].json = e3g_strdup(json);
    d->npatches++;
}

static int doc_view(doc *d, size_t offset, size_t len, int stride, int target)
{
    d->views[d->nviews] = (e3g_gltf_view){.buffer = 0, .offset = offset, .length = len,
                                          .stride = stride, .target = target};
    return d->nviews++;
}

static int doc_accessor(doc *d, int view, int comp, int normalized, int64_t count,
                        const char *type)
{
    d->acc[d->nacc] = (e3g_gltf_accessor){.view = view, .component_type = comp,
                                          .normalized = normalized, .count = count, .type = type};
    return d->nacc++;
}

static void doc_attr(doc *d, int mesh, const char *name, int accessor)
{
    const int k = d->nattrs[mesh]++;
    d->attr_names[mesh][k] = e3g_strdup(name);
    d->attrs[mesh][k] = (e3g_gltf_attr){.name = d->attr_names[mesh][k], .accessor = accessor};
}

/* One vertex stream (n elements of stride bytes, already in its stored form) as a bufferView and
 * an accessor; with meshopt the view is compressed (filter: NULL, "QUATERNION", "EXPONENTIAL"). */
static int add_stream(doc *d, int mesh, const char *name, const void *data, int64_t n, int stride,
                      int comp, int normalized, const char *type, const char *filter)
{
    const size_t len = (size_t)n * (size_t)stride;
    int view;
    if (d->meshopt) {
        const size_t bound = meshopt_encodeVertexBufferBound((size_t)n, (size_t)stride);
        unsigned char *enc = e3g_malloc(bound);
        const size_t elen = meshopt_encodeVertexBuffer(enc, bound, data, (size_t)n,
                                                       (size_t)stride);
        const size_t at = doc_append(d, enc, elen);
        free(enc);
        const size_t fat = (d->fallback_len + 3) & ~(size_t)3;
        d->fallback_len = fat + len;
        view = doc_view(d, fat, len, stride, E3G_GLTF_ARRAY_BUFFER);
        d->views[view].buffer = 1;
        char ptr[64], js[512];
        snprintf(ptr, sizeof ptr, "/bufferViews/%d/extensions", view);
        snprintf(js, sizeof js,
                 "{\"EXT_meshopt_compression\":{\"buffer\":0,\"byteOffset\":%zu,\"byteLength\":%zu,"
                 "\"byteStride\":%d,\"count\":%lld,\"mode\":\"ATTRIBUTES\"%s%s%s}}",
                 at, elen, stride, (long long)n, filter ? ",\"filter\":\"" : "",
                 filter ? filter : "", filter ? "\"" : "");
        doc_patch(d, ptr, js);
    } else {
        view = doc_view(d, doc_append(d, data, len), len, stride, E3G_GLTF_ARRAY_BUFFER);
    }
    const int a = doc_accessor(d, view, comp, normalized, n, type);
    doc_attr(d, mesh, name, a);
    return a;
}

/* ---- quantisation ---- */

typedef struct quant {
    int on;             /* positions are integers with a dequantisation transform */
    double T[3], S;     /* world = T + S * (q / 65535), q the stored unsigned short */
    int bits;
} quant;

/* Positions on a b-bit grid over [T, T + E] (E: the largest bbox extent or Gaussian scale),
 * stored right-aligned, q in 0..2^b - 1, as unsigned short normalised: q / 65535 is what a reader
 * gets, so the node's scale S = E * 65535 / (2^b - 1) carries the difference. The high bytes of
 * small integers are constant, which is what meshopt's byte-delta codec needs (the top b bits of
 * 16, as before, left a noisy low byte that cost ~4 B per Gaussian whatever b). b = 16: S = E. */
static void quant_setup(const splats *s, int bits, quant *q)
{
    double lo[3] = {HUGE_VAL, HUGE_VAL, HUGE_VAL}, hi[3] = {-HUGE_VAL, -HUGE_VAL, -HUGE_VAL};
    double smax = 0;
    for (int64_t i = 0; i < s->n; i++)
        for (int k = 0; k < 3; k++) {
            const double v = s->pos[i * 3 + k];
            lo[k] = v < lo[k] ? v : lo[k];
            hi[k] = v > hi[k] ? v : hi[k];
            smax = s->scale[i * 3 + k] > smax ? s->scale[i * 3 + k] : smax;
        }
    double ext = 0;
    for (int k = 0; k < 3; k++) {
        q->T[k] = (float)lo[k];
        ext = hi[k] - q->T[k] > ext ? hi[k] - q->T[k] : ext;
    }
    double E = ext > smax ? ext : smax;
    if (!(E > 0)) E = 1;
    q->bits = bits;
    q->S = (float)(E * 65535.0 / (double)((1 << bits) - 1));
    q->on = 1;
}

static uint16_t quant_pos(const quant *q, double v, int k)
{
    long qb = lround((v - q->T[k]) / q->S * 65535.0);
    const long maxb = (1L << q->bits) - 1;
    qb = qb < 0 ? 0 : qb > maxb ? maxb : qb;
    return (uint16_t)qb;
}

static int16_t snorm16(double v)
{
    long r = lround(v * 32767.0);
    return (int16_t)(r < -32767 ? -32767 : r > 32767 ? 32767 : r);
}

static uint8_t unorm8(double v)
{
    long r = lround(v * 255.0);
    return (uint8_t)(r < 0 ? 0 : r > 255 ? 255 : r);
}

/* Weights as unsigned bytes summing to exactly 255 (the rounding residue goes to the largest). */
static void weights_u8(const float w[4], uint8_t out[4])
{
    int sum = 0, big = 0;
    for (int k = 0; k < 4; k++) {
        out[k] = unorm8(w[k]);
        sum += out[k];
        big = w[k] > w[big] ? k : big;
    }
    out[big] = (uint8_t)(out[big] + 255 - sum);
}

/* Weights as bytes (weights_u8) and the joints beside them, a zero byte weight naming joint 0 (the
 * validator flags non-zero joints under zero weights). jout: u16, or u8 when narrow. */
static void skin_bytes(const uint16_t *jin, const float *win, int64_t n, int narrow, uint8_t *w8,
                       void *jout)
{
    for (int64_t i = 0; i < n; i++) {
        weights_u8(win + i * 4, w8 + i * 4);
        for (int k = 0; k < 4; k++) {
            const uint16_t j = w8[i * 4 + k] ? jin[i * 4 + k] : 0;
            if (narrow) ((uint8_t *)jout)[i * 4 + k] = (uint8_t)j;
            else ((uint16_t *)jout)[i * 4 + k] = j;
        }
    }
}

/* ---- the splat primitive, per layout ---- */

static void sh_attr_name(int k, char *name, size_t cap)
{
    const int l = k < 3 ? 1 : k < 8 ? 2 : 3, m = k - (l * l - 1);
    snprintf(name, cap, "KHR_gaussian_splatting:SH_DEGREE_%d_COEF_%d", l, m);
}

/* POSITION's min / max (glTF requires them) from n float positions. */
static void position_bounds(e3g_gltf_accessor *A, const float *pos, int64_t n)
{
    A->nminmax = 3;
    for (int k = 0; k < 3; k++) {
        A->min[k] = HUGE_VAL;
        A->max[k] = -HUGE_VAL;
    }
    for (int64_t i = 0; i < n; i++)
        for (int k = 0; k < 3; k++) {
            const double v = pos[i * 3 + k];
            A->min[k] = v < A->min[k] ? v : A->min[k];
            A->max[k] = v > A->max[k] ? v : A->max[k];
        }
}

/* none: float accessors. */
static void splat_float(doc *d, const splats *s, const e3g_glb_options *o)
{
    const int64_t n = s->n;
    const int pa = add_stream(d, 0, "POSITION", s->pos, n, 12, E3G_GLTF_FLOAT, 0, "VEC3", NULL);
    position_bounds(&d->acc[pa], s->pos, n);
    add_stream(d, 0, "KHR_gaussian_splatting:ROTATION", s->quat, n, 16, E3G_GLTF_FLOAT, 0, "VEC4",
               NULL);
    add_stream(d, 0, "KHR_gaussian_splatting:SCALE", s->scale, n, 12, E3G_GLTF_FLOAT, 0, "VEC3",
               NULL);
    add_stream(d, 0, "KHR_gaussian_splatting:OPACITY", s->opacity, n, 4, E3G_GLTF_FLOAT, 0,
               "SCALAR", NULL);
    add_stream(d, 0, "KHR_gaussian_splatting:SH_DEGREE_0_COEF_0", s->sh0, n, 12, E3G_GLTF_FLOAT, 0,
               "VEC3", NULL);
    for (int k = 0; k < s->sh_coefs; k++) {
        char name[64];
        sh_attr_name(k, name, sizeof name);
        add_stream(d, 0, name, s->sh_rest + (size_t)k * n * 3, n, 12, E3G_GLTF_FLOAT, 0, "VEC3",
                   NULL);
    }
    if (o->color_fallback)
        add_stream(d, 0, "COLOR_0", s->color, n, 16, E3G_GLTF_FLOAT, 0, "VEC4", NULL);
    if (s->joints) {
        uint16_t *j16 = s->joints;
        uint8_t *j8 = NULL;
        if (o->skin->n_joints <= 256) {
            j8 = e3g_malloc((size_t)n * 4);
            for (int64_t i = 0; i < n * 4; i++) j8[i] = (uint8_t)j16[i];
            add_stream(d, 0, "JOINTS_0", j8, n, 4, E3G_GLTF_UNSIGNED_BYTE, 0, "VEC4", NULL);
            free(j8);
        } else {
            add_stream(d, 0, "JOINTS_0", j16, n, 8, E3G_GLTF_UNSIGNED_SHORT, 0, "VEC4", NULL);
        }
        add_stream(d, 0, "WEIGHTS_0", s->weights, n, 16, E3G_GLTF_FLOAT, 0, "VEC4", NULL);
    }
}

/* Float VEC3 arrays as meshopt's EXPONENTIAL filter stores them (exponent shared per vector). */
static void exp_stream(doc *d, const char *name, const float *v, int64_t n, int bits)
{
    int32_t *enc = e3g_malloc((size_t)n * 12);
    meshopt_encodeFilterExp(enc, (size_t)n, 12, bits, v);
    add_stream(d, 0, name, enc, n, 12, E3G_GLTF_FLOAT, 0, "VEC3", "EXPONENTIAL");
    free(enc);
}

/* quantized / meshopt: KHR_mesh_quantization integers (q: the position transform). */
static void splat_quantized(doc *d, const splats *s, const e3g_glb_options *o, const quant *q,
                            int rot_bits, int scale_bits, int sh_bits)
{
    const int64_t n = s->n;
    const double inv_s = 1.0 / q->S;
    /* POSITION: unsigned short normalised, stride 8, values 0..2^bits - 1 (quant_setup) */
    uint16_t *p16 = e3g_calloc((size_t)n * 4, sizeof(uint16_t));
    uint16_t lo[3] = {65535, 65535, 65535}, hi[3] = {0, 0, 0};
    for (int64_t i = 0; i < n; i++)
        for (int k = 0; k < 3; k++) {
            const uint16_t v = quant_pos(q, s->pos[i * 3 + k], k);
            p16[i * 4 + k] = v;
            lo[k] = v < lo[k] ? v : lo[k];
            hi[k] = v > hi[k] ? v : hi[k];
        }
    const int pa = add_stream(d, 0, "POSITION", p16, n, 8, E3G_GLTF_UNSIGNED_SHORT, 1, "VEC3",
                              NULL);
    free(p16);
    d->acc[pa].nminmax = 3;
    for (int k = 0; k < 3; k++) {
        d->acc[pa].min[k] = lo[k];
        d->acc[pa].max[k] = hi[k];
    }
    /* ROTATION: signed short normalised (meshopt: the QUATERNION filter) */
    int16_t *r16 = e3g_malloc((size_t)n * 8);
    if (d->meshopt) {
        meshopt_encodeFilterQuat(r16, (size_t)n, 8, rot_bits, s->quat);
    } else {
        for (int64_t i = 0; i < n * 4; i++) r16[i] = snorm16(s->quat[i]);
    }
    add_stream(d, 0, "KHR_gaussian_splatting:ROTATION", r16, n, 8, E3G_GLTF_SHORT, 1, "VEC4",
               d->meshopt ? "QUATERNION" : NULL);
    free(r16);
    /* SCALE, in units of S (the node's uniform scale applies to the Gaussians too) */
    float *sl = e3g_malloc((size_t)n * 12);
    for (int64_t i = 0; i < n * 3; i++) sl[i] = (float)(s->scale[i] * inv_s);
    if (d->meshopt) {
        exp_stream(d, "KHR_gaussian_splatting:SCALE", sl, n, scale_bits);
    } else {
        int16_t *s16 = e3g_calloc((size_t)n * 4, sizeof(int16_t));
        for (int64_t i = 0; i < n; i++)
            for (int k = 0; k < 3; k++) s16[i * 4 + k] = snorm16(sl[i * 3 + k]);
        add_stream(d, 0, "KHR_gaussian_splatting:SCALE", s16, n, 8, E3G_GLTF_SHORT, 1, "VEC3",
                   NULL);
        free(s16);
    }
    free(sl);
    /* OPACITY: unsigned byte normalised, stride 4 */
    uint8_t *o8 = e3g_calloc((size_t)n * 4, 1);
    for (int64_t i = 0; i < n; i++) o8[i * 4] = unorm8(s->opacity[i]);
    add_stream(d, 0, "KHR_gaussian_splatting:OPACITY", o8, n, 4, E3G_GLTF_UNSIGNED_BYTE, 1,
               "SCALAR", NULL);
    free(o8);
    /* SH: float (the only type the extension allows); meshopt: the EXPONENTIAL filter */
    for (int k = -1; k < s->sh_coefs; k++) {
        char name[64] = "KHR_gaussian_splatting:SH_DEGREE_0_COEF_0";
        const float *v = k < 0 ? s->sh0 : s->sh_rest + (size_t)k * n * 3;
        if (k >= 0) sh_attr_name(k, name, sizeof name);
        if (d->meshopt) exp_stream(d, name, v, n, sh_bits);
        else add_stream(d, 0, name, v, n, 12, E3G_GLTF_FLOAT, 0, "VEC3", NULL);
    }
    if (o->color_fallback) {
        uint8_t *c8 = e3g_malloc((size_t)n * 4);
        for (int64_t i = 0; i < n * 4; i++) c8[i] = unorm8(s->color[i]);
        add_stream(d, 0, "COLOR_0", c8, n, 4, E3G_GLTF_UNSIGNED_BYTE, 1, "VEC4", NULL);
        free(c8);
    }
    if (s->joints) {
        const int wide = o->skin->n_joints > 256;
        uint8_t *w8 = e3g_malloc((size_t)n * 4);
        void *jb = e3g_malloc((size_t)n * (wide ? 8 : 4));
        skin_bytes(s->joints, s->weights, n, !wide, w8, jb);
        add_stream(d, 0, "JOINTS_0", jb, n, wide ? 8 : 4,
                   wide ? E3G_GLTF_UNSIGNED_SHORT : E3G_GLTF_UNSIGNED_BYTE, 0, "VEC4", NULL);
        free(jb);
        add_stream(d, 0, "WEIGHTS_0", w8, n, 4, E3G_GLTF_UNSIGNED_BYTE, 1, "VEC4", NULL);
        free(w8);
    }
}

/* Adds the Draco blob of one primitive: the bufferView, accessors without views and the
 * primitive's KHR_draco_mesh_compression object. names[k] belongs to attrs[k]; comp/norm/type
 * describe the decoded accessor. */
typedef struct draco_item {
    const char *name;
    const char *type;
    int comp, normalized;
    int minmax;
} draco_item;

static int add_draco(doc *d, int mesh, int64_t n, const uint32_t *faces, int64_t nf,
                     e3g_draco_attr *attrs, const draco_item *items, int nattr, int *indices,
                     e3g_err *err)
{
    void *blob;
    size_t blen;
    int64_t dn, dnf;
    if (e3g_draco_encode(n, faces, nf, attrs, nattr, &blob, &blen, &dn, &dnf, err) < 0)
        return -1;
    const int view = doc_view(d, doc_append(d, blob, blen), blen, 0, 0);
    free(blob);
    char js[2048];
    int w = snprintf(js, sizeof js, "{\"bufferView\":%d,\"attributes\":{", view);
    for (int k = 0; k < nattr; k++) {
        const int a = doc_accessor(d, -1, items[k].comp, items[k].normalized, dn, items[k].type);
        if (items[k].minmax) {
            d->acc[a].nminmax = attrs[k].ncomp;
            for (int c = 0; c < attrs[k].ncomp; c++) {
                d->acc[a].min[c] = (float)attrs[k].min[c];
                d->acc[a].max[c] = (float)attrs[k].max[c];
            }
        }
        doc_attr(d, mesh, items[k].name, a);
        w += snprintf(js + w, sizeof js - (size_t)w, "%s\"%s\":%d", k ? "," : "", items[k].name,
                      attrs[k].id);
    }
    snprintf(js + w, sizeof js - (size_t)w, "}}");
    char ptr[96];
    snprintf(ptr, sizeof ptr, "/meshes/%d/primitives/0/extensions/KHR_draco_mesh_compression",
             mesh);
    doc_patch(d, ptr, js);
    *indices = faces ? doc_accessor(d, -1, E3G_GLTF_UNSIGNED_INT, 0, dnf * 3, "SCALAR") : -1;
    return 0;
}

/* draco: one point cloud, every float attribute quantised by Draco. */
static int splat_draco(doc *d, const splats *s, const e3g_glb_options *o, e3g_err *err)
{
    const int64_t n = s->n;
    const int pb = o->draco_position_bits ? o->draco_position_bits : 16;
    const int gb = o->draco_generic_bits ? o->draco_generic_bits : 10;
    e3g_draco_attr at[MAX_ITEMS];
    draco_item it[MAX_ITEMS];
    char names[16][64];
    int na = 0;
#define ADD(kind_, dt_, nc_, norm_, data_, bits_, name_, type_, comp_, mm_)                        \
    do {                                                                                     \
        at[na] = (e3g_draco_attr){.kind = (kind_), .dtype = (dt_), .ncomp = (nc_),            \
                                  .normalized = (norm_), .data = (data_), .bits = (bits_)};   \
        it[na] = (draco_item){.name = (name_), .type = (type_), .comp = (comp_),              \
                              .normalized = (norm_), .minmax = (mm_)};                        \
        na++;                                                                                \
    } while (0)
    ADD(E3G_DRACO_POSITION, E3G_DRACO_F32, 3, 0, s->pos, pb, "POSITION", "VEC3", E3G_GLTF_FLOAT, 1);
    ADD(E3G_DRACO_GENERIC, E3G_DRACO_F32, 4, 0, s->quat, gb, "KHR_gaussian_splatting:ROTATION",
        "VEC4", E3G_GLTF_FLOAT, 0);
    ADD(E3G_DRACO_GENERIC, E3G_DRACO_F32, 3, 0, s->scale, gb, "KHR_gaussian_splatting:SCALE",
        "VEC3", E3G_GLTF_FLOAT, 0);
    ADD(E3G_DRACO_GENERIC, E3G_DRACO_F32, 1, 0, s->opacity, gb, "KHR_gaussian_splatting:OPACITY",
        "SCALAR", E3G_GLTF_FLOAT, 0);
    ADD(E3G_DRACO_GENERIC, E3G_DRACO_F32, 3, 0, s->sh0, gb,
        "KHR_gaussian_splatting:SH_DEGREE_0_COEF_0", "VEC3", E3G_GLTF_FLOAT, 0);
    for (int k = 0; k < s->sh_coefs; k++) {
        sh_attr_name(k, names[k], sizeof names[k]);
        ADD(E3G_DRACO_GENERIC, E3G_DRACO_F32, 3, 0, s->sh_rest + (size_t)k * n * 3, gb, names[k],
            "VEC3", E3G_GLTF_FLOAT, 0);
    }
    uint8_t *c8 = NULL, *j8 = NULL, *w8 = NULL;
    if (o->color_fallback) {
        c8 = e3g_malloc((size_t)n * 4);
        for (int64_t i = 0; i < n * 4; i++) c8[i] = unorm8(s->color[i]);
        ADD(E3G_DRACO_COLOR, E3G_DRACO_U8, 4, 1, c8, 0, "COLOR_0", "VEC4",
            E3G_GLTF_UNSIGNED_BYTE, 0);
    }
    if (s->joints) {
        const int narrow = o->skin->n_joints <= 256;
        w8 = e3g_malloc((size_t)n * 4);
        j8 = e3g_malloc((size_t)n * (narrow ? 4 : 8));
        skin_bytes(s->joints, s->weights, n, narrow, w8, j8);
        ADD(E3G_DRACO_GENERIC, narrow ? E3G_DRACO_U8 : E3G_DRACO_U16, 4, 0, j8, 0, "JOINTS_0", "VEC4",
            narrow ? E3G_GLTF_UNSIGNED_BYTE : E3G_GLTF_UNSIGNED_SHORT, 0);
        ADD(E3G_DRACO_GENERIC, E3G_DRACO_U8, 4, 1, w8, 0, "WEIGHTS_0", "VEC4",
            E3G_GLTF_UNSIGNED_BYTE, 0);
    }
#undef ADD
    int indices;
    const int rc = add_draco(d, 0, n, NULL, 0, at, it, na, &indices, err);
    free(c8); free(j8); free(w8);
    return rc;
}

/* spz: one SPZ stream (version 2, the one KHR_gaussian_splatting_compression_spz_2 names; glTF's
 * LUF axes stored as SPZ's RUB, as the extension asks) in a bufferView the splat extension points
 * to; the attributes are accessors without bufferView, typed as decoded (float) with count n.
 * POSITION's min / max are those of the decoded positions (what a reader gets back). Skin
 * attributes, which SPZ cannot hold, stay plain byte accessors. */
static int splat_spz(doc *d, const e3g_gaussians *g, const splats *s, const e3g_glb_options *o,
                     e3g_err *err)
{
    const int64_t n = s->n;
    float *rot = e3g_malloc((size_t)n * 4 * sizeof(float));
    for (int64_t i = 0; i < n; i++) {  /* x y z w (w >= 0) -> w x y z */
        rot[i * 4] = s->quat[i * 4 + 3];
        memcpy(rot + i * 4 + 1, s->quat + i * 4, 3 * sizeof(float));
    }
    const e3g_gaussians v = {.n = n, .pos = s->pos, .scale = s->scale, .rot = rot,
                             .opacity = s->opacity, .rgb = g->rgb,
                             .sh_rest_count = g->sh_rest_count, .sh_rest = g->sh_rest};
    const e3g_spz_opts so = {.version = 2, .gltf_axes = 1};
    void *blob = NULL;
    size_t blen = 0;
    e3g_gaussians *dec = NULL;
    int rc = e3g_spz_encode_opts(&v, &so, &blob, &blen, err);
    free(rot);
    if (rc == 0)
        rc = e3g_spz_decode_opts(blob, blen, "the SPZ stream just encoded", 1, &dec, NULL, err);
    if (rc < 0) {
        free(blob);
        return e3g_failwrap(err, "spz");
    }
    d->spz_view = doc_view(d, doc_append(d, blob, blen), blen, 0, 0);
    free(blob);
    const int pa = doc_accessor(d, -1, E3G_GLTF_FLOAT, 0, n, "VEC3");
    doc_attr(d, 0, "POSITION", pa);
    position_bounds(&d->acc[pa], dec->pos, n);
    e3g_gaussians_free(dec);
    doc_attr(d, 0, "KHR_gaussian_splatting:ROTATION",
             doc_accessor(d, -1, E3G_GLTF_FLOAT, 0, n, "VEC4"));
    doc_attr(d, 0, "KHR_gaussian_splatting:SCALE",
             doc_accessor(d, -1, E3G_GLTF_FLOAT, 0, n, "VEC3"));
    doc_attr(d, 0, "KHR_gaussian_splatting:OPACITY",
             doc_accessor(d, -1, E3G_GLTF_FLOAT, 0, n, "SCALAR"));
    doc_attr(d, 0, "KHR_gaussian_splatting:SH_DEGREE_0_COEF_0",
             doc_accessor(d, -1, E3G_GLTF_FLOAT, 0, n, "VEC3"));
    for (int k = 0; k < s->sh_coefs; k++) {
        char name[64];
        sh_attr_name(k, name, sizeof name);
        doc_attr(d, 0, name, doc_accessor(d, -1, E3G_GLTF_FLOAT, 0, n, "VEC3"));
    }
    if (o->color_fallback)
        doc_attr(d, 0, "COLOR_0", doc_accessor(d, -1, E3G_GLTF_FLOAT, 0, n, "VEC4"));
    if (s->joints) {
        const int wide = o->skin->n_joints > 256;
        uint8_t *w8 = e3g_malloc((size_t)n * 4);
        void *jb = e3g_malloc((size_t)n * (wide ? 8 : 4));
        skin_bytes(s->joints, s->weights, n, !wide, w8, jb);
        add_stream(d, 0, "JOINTS_0", jb, n, wide ? 8 : 4,
                   wide ? E3G_GLTF_UNSIGNED_SHORT : E3G_GLTF_UNSIGNED_BYTE, 0, "VEC4", NULL);
        add_stream(d, 0, "WEIGHTS_0", w8, n, 4, E3G_GLTF_UNSIGNED_BYTE, 1, "VEC4", NULL);
        free(jb);
        free(w8);
    }
    return 0;
}

/* The dense body: mesh 1, a Draco-compressed skinned triangle mesh. */
static int body_draco(doc *d, const e3g_glb_skin *sk, const e3g_glb_options *o, int *indices,
                      e3g_err *err)
{
    const int64_t nv = sk->body_nv;
    uint16_t *jj = e3g_malloc((size_t)nv * 8);
    float *ww = e3g_malloc((size_t)nv * 16);
    if (skin_rows("body", sk->body_joints, sk->body_weights, nv, sk->n_joints, jj, ww, err) < 0) {
        free(jj); free(ww);
        return -1;
    }
    const int wide = sk->n_joints > 256;
    uint8_t *w8 = e3g_malloc((size_t)nv * 4);
    void *jb = e3g_malloc((size_t)nv * (wide ? 8 : 4));
    skin_bytes(jj, ww, nv, !wide, w8, jb);
    e3g_draco_attr at[3] = {
        {.kind = E3G_DRACO_POSITION, .dtype = E3G_DRACO_F32, .ncomp = 3, .data = sk->body_pos,
         .bits = o->draco_position_bits ? o->draco_position_bits : 16},
        {.kind = E3G_DRACO_GENERIC, .dtype = wide ? E3G_DRACO_U16 : E3G_DRACO_U8, .ncomp = 4,
         .data = jb},
        {.kind = E3G_DRACO_GENERIC, .dtype = E3G_DRACO_U8, .ncomp = 4, .normalized = 1,
         .data = w8}};
    const draco_item it[3] = {
        {.name = "POSITION", .type = "VEC3", .comp = E3G_GLTF_FLOAT, .minmax = 1},
        {.name = "JOINTS_0", .type = "VEC4",
         .comp = wide ? E3G_GLTF_UNSIGNED_SHORT : E3G_GLTF_UNSIGNED_BYTE},
        {.name = "WEIGHTS_0", .type = "VEC4", .comp = E3G_GLTF_UNSIGNED_BYTE, .normalized = 1}};
    const int rc = add_draco(d, 1, nv, sk->body_faces, sk->body_nf, at, it, 3, indices, err);
    free(jj); free(ww); free(jb); free(w8);
    return rc;
}

/* ---- skin: joint nodes and inverse bind matrices ---- */

/* Row-major 4x4 inverse of a rigid transform. */
static void rigid_inverse(const double G[16], double out[16])
{
    memset(out, 0, 16 * sizeof(double));
    for (int r = 0; r < 3; r++) {
        for (int c = 0; c < 3; c++) out[r * 4 + c] = G[c * 4 + r];
        out[r * 4 + 3] = -(G[0 * 4 + r] * G[3] + G[1 * 4 + r] * G[7] + G[2 * 4 + r] * G[11]);
    }
    out[15] = 1;
}

static void mat4_mul(const double a[16], const double b[16], double out[16])
{
    for (int r = 0; r < 4; r++)
        for (int c = 0; c < 4; c++) {
            double v = 0;
            for (int k = 0; k < 4; k++) v += a[r * 4 + k] * b[k * 4 + c];
            out[r * 4 + c] = v;
        }
}

/* Inverse binds (column-major floats, as glTF stores MAT4) of every joint, times D (the position
 * dequantisation; NULL = identity). Returns the accessor. */
static int add_inverse_binds(doc *d, const e3g_glb_skin *sk, const quant *q)
{
    const int nj = sk->n_joints;
    float *ibm = e3g_malloc((size_t)nj * 16 * sizeof(float));
    double D[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
    if (q && q->on) {
        for (int k = 0; k < 3; k++) {
            D[k * 5] = q->S;
            D[k * 4 + 3] = q->T[k];
        }
    }
    for (int j = 0; j < nj; j++) {
        double G[16], Gi[16], M[16];
        for (int i = 0; i < 16; i++) G[i] = sk->bind_world[(size_t)j * 16 + i];
        rigid_inverse(G, Gi);
        mat4_mul(Gi, D, M);
        for (int r = 0; r < 4; r++)
            for (int c = 0; c < 4; c++) ibm[(size_t)j * 16 + c * 4 + r] = (float)M[r * 4 + c];
    }
    const size_t len = (size_t)nj * 64;
    const int view = doc_view(d, doc_append(d, ibm, len), len, 0, 0);
    free(ibm);
    return doc_accessor(d, view, E3G_GLTF_FLOAT, 0, nj, "MAT4");
}

/* Joint node j's local TRS (relative to its parent) from the bind transforms. */
static void joint_local(const e3g_glb_skin *sk, int j, e3g_gltf_node *node)
{
    double G[16], L[16];
    for (int i = 0; i < 16; i++) G[i] = sk->bind_world[(size_t)j * 16 + i];
    if (sk->parents[j] >= 0) {
        double P[16], Pi[16];
        for (int i = 0; i < 16; i++) P[i] = sk->bind_world[(size_t)sk->parents[j] * 16 + i];
        rigid_inverse(P, Pi);
        mat4_mul(Pi, G, L);
    } else {
        memcpy(L, G, sizeof L);
    }
    float R[9], q[4];
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++) R[r * 3 + c] = (float)L[r * 4 + c];
    e3g_quat_from_matrix(R, q);
    const double nq = sqrt((double)q[0] * q[0] + (double)q[1] * q[1] + (double)q[2] * q[2] +
                           (double)q[3] * q[3]);
    node->has_t = node->has_r = 1;
    for (int k = 0; k < 3; k++) {
        node->t[k] = (float)L[k * 4 + 3];
        node->r[k] = (float)(q[k + 1] / nq);
    }
    node->r[3] = (float)(q[0] / nq);
}

/* ---- the document ---- */

static int valid_token(const char *s)
{
    if (!*s) return 0;
    for (; *s; s++)
        if (!((*s >= 'a' && *s <= 'z') || (*s >= 'A' && *s <= 'Z') || (*s >= '0' && *s <= '9') ||
              *s == '_' || *s == '-' || *s == '.'))
            return 0;
    return 1;
}

static int range_ok(int v, int lo, int hi) { return v == 0 || (v >= lo && v <= hi); }

static int check_options(const e3g_glb_options *o, e3g_err *err)
{
    if ((unsigned)o->compression > E3G_GLB_SPZ)
        return e3g_fail(err, "options: compression %d unknown", (int)o->compression);
    if (!range_ok(o->draco_position_bits, 1, 30) || !range_ok(o->draco_generic_bits, 1, 30))
        return e3g_fail(err, "options: draco bits %d / %d: expected 1..30 (0 = default)",
                        o->draco_position_bits, o->draco_generic_bits);
    if (!range_ok(o->position_bits, 8, 16) || !range_ok(o->rotation_bits, 4, 16) ||
        !range_ok(o->scale_bits, 1, 24) || !range_ok(o->sh_bits, 1, 24))
        return e3g_fail(err, "options: meshopt bits position %d (8..16), rotation %d (4..16), "
                        "scale %d / sh %d (1..24): out of range (0 = default)", o->position_bits,
                        o->rotation_bits, o->scale_bits, o->sh_bits);
    if (o->color_space && !valid_token(o->color_space))
        return e3g_fail(err, "options: colorSpace '%s': expected letters, digits, '_', '-', '.'",
                        o->color_space);
    return 0;
}

/* GLB container: header, JSON chunk (space padded), BIN chunk (zero padded). */
static void pack_glb(const char *json, size_t jlen, const uint8_t *bin, size_t blen, void **out,
                     size_t *n)
{
    const size_t jpad = (jlen + 3) & ~(size_t)3, bpad = (blen + 3) & ~(size_t)3;
    const size_t total = 12 + 8 + jpad + (blen ? 8 + bpad : 0);
    uint8_t *b = e3g_calloc(total, 1);
    const uint32_t head[5] = {0x46546C67u, 2, (uint32_t)total, (uint32_t)jpad, 0x4E4F534Au};
    memcpy(b, head, sizeof head);  /* little-endian hosts only, as the rest of e3gen */
    memcpy(b + 20, json, jlen);
    memset(b + 20 + jlen, ' ', jpad - jlen);
    if (blen) {
        const uint32_t bh[2] = {(uint32_t)bpad, 0x004E4942u};
        memcpy(b + 20 + jpad, bh, sizeof bh);
        memcpy(b + 28 + jpad, bin, blen);
    }
    *out = b;
    *n = total;
}

static int build(const e3g_gaussians *g, const splats *s, const e3g_glb_options *o, doc *d,
                 quant *q, e3g_err *err)
{
    switch (o->compression) {
    case E3G_GLB_NONE:
        splat_float(d, s, o);
        return 0;
    case E3G_GLB_QUANTIZED:
        quant_setup(s, 16, q);
        splat_quantized(d, s, o, q, 0, 0, 0);
        return 0;
    case E3G_GLB_MESHOPT:
        d->meshopt = 1;
        quant_setup(s, o->position_bits ? o->position_bits : 16, q);
        splat_quantized(d, s, o, q, o->rotation_bits ? o->rotation_bits : 10,
                        o->scale_bits ? o->scale_bits : 8, o->sh_bits ? o->sh_bits : 8);
        return 0;
    case E3G_GLB_DRACO:
        return splat_draco(d, s, o, err);
    case E3G_GLB_SPZ:
        return splat_spz(d, g, s, o, err);
    default:
        return e3g_fail(err, "options: compression %d unknown", (int)o->compression);
    }
}

int e3g_glb_serialize(const e3g_gaussians *g, const e3g_glb_options *o_in, void **buf, size_t *n,
                      e3g_err *err)
{
    *buf = NULL;
    *n = 0;
    e3g_glb_options o;
    if (o_in) o = *o_in;
    else e3g_glb_options_default(&o);
    if (check_options(&o, err) < 0)
        return -1;
    splats s;
    if (prepare(g, &o, &s, err) < 0)
        return -1;
    doc *d = e3g_calloc(1, sizeof *d);
    d->spz_view = -1;
    quant q = {0};
    const e3g_glb_skin *sk = o.skin;
    int rc = build(g, &s, &o, d, &q, err);
    int body_indices = -1;
    if (rc == 0 && sk && sk->body_nv > 0)
        rc = body_draco(d, sk, &o, &body_indices, err);
    if (rc < 0) {
        splats_free(&s);
        doc_free(d);
        free(d);
        return -1;
    }

    const char *name = o.name ? o.name : "avatar";
    char extras[384], spz_ext[128] = "";
    if (d->spz_view >= 0)  /* the SPZ stream, nested in the splat extension as its text says */
        snprintf(spz_ext, sizeof spz_ext, ",\"extensions\":{\"KHR_gaussian_splatting_"
                 "compression_spz_2\":{\"bufferView\":%d}}", d->spz_view);
    snprintf(extras, sizeof extras, "{\"kernel\":\"ellipse\",\"colorSpace\":\"%s\"%s}",
             o.color_space ? o.color_space : "srgb_rec709_display", spz_ext);
    doc_patch(d, "/meshes/0/primitives/0/extensions/KHR_gaussian_splatting", extras);

    /* meshes, nodes, skins */
    const int has_body = sk && sk->body_nv > 0;
    e3g_gltf_mesh meshes[2] = {
        {.name = name, .mode = E3G_GLTF_POINTS, .indices = -1, .nattr = d->nattrs[0],
         .attrs = d->attrs[0]},
        {.name = "body", .mode = E3G_GLTF_TRIANGLES, .indices = body_indices,
         .nattr = d->nattrs[1], .attrs = d->attrs[1]}};
    const int nj = sk ? sk->n_joints : 0;
    const int nnodes = 1 + nj + has_body;
    e3g_gltf_node *nodes = e3g_calloc((size_t)nnodes, sizeof *nodes);
    int *children = e3g_calloc((size_t)(nj ? nj : 1), sizeof(int));
    int *joint_nodes = e3g_calloc((size_t)(nj ? nj : 1), sizeof(int));
    char **joint_names = e3g_calloc((size_t)(nj ? nj : 1), sizeof(char *));
    int scene_nodes[3], nscene = 0;
    e3g_gltf_skin skins[2];
    int nskins = 0;
    nodes[0] = (e3g_gltf_node){.name = name, .mesh = 0, .skin = -1};
    scene_nodes[nscene++] = 0;
    if (!sk && q.on) {  /* KHR_mesh_quantization: the node dequantises */
        nodes[0].has_t = nodes[0].has_s = 1;
        for (int k = 0; k < 3; k++) {
            nodes[0].t[k] = q.T[k];
            nodes[0].s[k] = q.S;
        }
    }
    if (sk) {
        /* children lists: joint j's children are contiguous in a counting-sorted array */
        int *first = e3g_calloc((size_t)nj + 1, sizeof(int));
        for (int j = 1; j < nj; j++) first[sk->parents[j] + 1]++;
        for (int j = 0; j < nj; j++) first[j + 1] += first[j];
        int *fill = e3g_calloc((size_t)nj, sizeof(int));
        for (int j = 1; j < nj; j++) {
            const int p = sk->parents[j];
            children[first[p] + fill[p]++] = 1 + j;
        }
        for (int j = 0; j < nj; j++) {
            e3g_gltf_node *nd = &nodes[1 + j];
            if (sk->joint_names && sk->joint_names[j]) {
                joint_names[j] = e3g_strdup(sk->joint_names[j]);
            } else {
                joint_names[j] = e3g_malloc(24);
                snprintf(joint_names[j], 24, "joint_%d", j);
            }
            *nd = (e3g_gltf_node){.name = joint_names[j], .mesh = -1, .skin = -1,
                                  .nchildren = first[j + 1] - first[j],
                                  .children = children + first[j]};
            joint_local(sk, j, nd);
            joint_nodes[j] = 1 + j;
        }
        free(first);
        free(fill);
        scene_nodes[nscene++] = 1;
        skins[nskins++] = (e3g_gltf_skin){.name = name, .inverse_bind_matrices =
                                          add_inverse_binds(d, sk, &q), .skeleton = 1,
                                          .njoints = nj, .joints = joint_nodes};
        nodes[0].skin = 0;
        if (has_body) {
            int bskin = 0;
            if (q.on) {  /* the body's positions are floats: its own inverse binds */
                skins[nskins] = skins[0];
                skins[nskins].name = "body";
                skins[nskins].inverse_bind_matrices = add_inverse_binds(d, sk, NULL);
                bskin = nskins++;
            }
            nodes[1 + nj] = (e3g_gltf_node){.name = "body", .mesh = 1, .skin = bskin};
            scene_nodes[nscene++] = 1 + nj;
        }
    }

    /* buffers: 0 = the BIN chunk; 1 = meshopt's fallback (no data) */
    char bufjs[256];
    if (d->meshopt)
        snprintf(bufjs, sizeof bufjs, "[{\"byteLength\":%zu},{\"byteLength\":%zu,\"extensions\":"
                 "{\"EXT_meshopt_compression\":{\"fallback\":true}}}]", d->nbin, d->fallback_len);
    else
        snprintf(bufjs, sizeof bufjs, "[{\"byteLength\":%zu}]", d->nbin);
    doc_patch(d, "/buffers", bufjs);

    const char *used[6], *required[5];
    int nused = 0, nreq = 0;
    used[nused++] = "KHR_gaussian_splatting";
    /* required: the accessors carry no data, a reader without the extension would get zeros */
    if (d->spz_view >= 0)
        used[nused++] = required[nreq++] = "KHR_gaussian_splatting_compression_spz_2";
    if (q.on) used[nused++] = required[nreq++] = "KHR_mesh_quantization";
    if (d->meshopt) used[nused++] = required[nreq++] = "EXT_meshopt_compression";
    if (o.compression == E3G_GLB_DRACO || has_body)
        used[nused++] = required[nreq++] = "KHR_draco_mesh_compression";

    char gen[64];
    snprintf(gen, sizeof gen, "e3gen %s", E3G_VERSION);
    const e3g_gltf_doc gd = {
        .generator = o.generator ? o.generator : gen,
        .nviews = d->nviews, .views = d->views,
        .naccessors = d->nacc, .accessors = d->acc,
        .nmeshes = 1 + has_body, .meshes = meshes,
        .nnodes = nnodes, .nodes = nodes,
        .nskins = nskins, .skins = skins,
        .nscene_nodes = nscene, .scene_nodes = scene_nodes,
        .nused = nused, .extensions_used = used,
        .nrequired = nreq, .extensions_required = required,
        .npatches = d->npatches, .patches = d->patches};
    char *json = NULL;
    size_t jlen = 0;
    rc = e3g_gltf_json(&gd, &json, &jlen, err);
    if (rc == 0)
        pack_glb(json, jlen, d->bin, d->nbin, buf, n);
    free(json);
    for (int j = 0; j < nj; j++) free(joint_names[j]);
    free(joint_names);
    free(joint_nodes);
    free(children);
    free(nodes);
    splats_free(&s);
    doc_free(d);
    free(d);
    return rc;
}

int e3g_glb_save(const char *path, const e3g_gaussians *g, const e3g_glb_options *o, e3g_err *err)
{
    void *buf;
    size_t n;
    if (e3g_glb_serialize(g, o, &buf, &n, err) < 0)
        return e3g_failwrap(err, "%s", path);
    const int rc = e3g_write_file_atomic(path, buf, n, err);
    free(buf);
    return rc;
}

int e3g_glb_top4(const float *w, int64_t n, int nj, uint16_t *joints, float *weights, e3g_err *err)
{
    if (nj < 1 || nj > 65535)
        return e3g_fail(err, "top4: %d joints: expected 1..65535", nj);
    for (int64_t i = 0; i < n; i++) {
        const float *row = w + i * nj;
        int best[4] = {-1, -1, -1, -1};
        for (int j = 0; j < nj; j++) {
            if (!isfinite(row[j]))
                return e3g_fail(err, "top4: weight [%lld][%d] is not finite", (long long)i, j);
            if (!(row[j] > 0)) continue;
            /* insertion into the 4 largest; strict '>' keeps the lower joint first on ties */
            int k = 4;
            while (k > 0 && (best[k - 1] < 0 || row[j] > row[best[k - 1]])) k--;
            if (k < 4) {
                for (int m = 3; m > k; m--) best[m] = best[m - 1];
                best[k] = j;
            }
        }
        if (best[0] < 0)
            return e3g_fail(err, "top4: row %lld has no positive weight", (long long)i);
        double sum = 0;
        for (int k = 0; k < 4; k++) sum += best[k] >= 0 ? row[best[k]] : 0;
        for (int k = 0; k < 4; k++) {
            joints[i * 4 + k] = (uint16_t)(best[k] >= 0 ? best[k] : 0);
            weights[i * 4 + k] = best[k] >= 0 ? (float)(row[best[k]] / sum) : 0.0f;
        }
    }
    return 0;
}

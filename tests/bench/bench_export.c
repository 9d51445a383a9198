/* bench_export.c — what the export formats cost and lose on real avatars: fitted avatars of a
 * finished default run (train/fit/<id>.npz with body/model.npz, subdiv/dense.npz,
 * bake/skin_volume.npz, bake/anchors.npz) posed as e3g-export poses them, written as PLY, .glb
 * (none, quantized, meshopt, draco) and SPZ, then read back by a decoder of each format (ours for
 * PLY and SPZ; for .glb the accessors read by hand, meshoptimizer's decode functions, Draco's
 * decoder) and rendered by the core rasterizer beside the render of the uncompressed Gaussians.
 * Per variant: bytes per Gaussian, export (encode + write) time, PSNR over whole frames and over
 * the avatar's pixels, and of a close-up of the head. Anchor: PlayCanvas splat-transform (npm,
 * run with node) writing .spz and .compressed.ply from our PLY of the same avatar.
 *
 * Usage: bench_export [WORK]   (WORK, or $E3G_BENCH_WORK, or ./work: the run's work folder)
 * Env: E3G_BENCH_AVATARS (how many fitted avatars, default 2), E3G_BENCH_POSE (a pose file,
 * default configs/poses/walk.json of the sources), E3G_BENCH_EXPORT_VARIANTS (extra variants,
 * e.g. "glb-meshopt:pos=12,rot=8,scale=6,sh=6,color=0 spz:version=3,frac=10"),
 * E3G_NPM_MODULES (default <build>/npm/node_modules), E3G_BENCH_EXPORT_KEEP=DIR (write the
 * files there and keep them). Prints `name: value unit` lines; without the work folder's files
 * one `skipped` line. Not part of the test suite. It does not check engines (tests/export does). */
#include "avatar.h"
#include "body.h"
#include "config.h"
#include "deform.h"
#include "dense.h"
#include "draco_decode_bridge.h"
#include "fsutil.h"
#include "gaussians_ply.h"
#include "glb.h"
#include "hash.h"
#include "log.h"
#include "pose.h"
#include "preview.h"
#include "skin_volume.h"
#include "spz.h"
#include "threads.h"

#include <dirent.h>
#include <jansson.h>
#include <math.h>
#include <meshoptimizer.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#define SIZE 512          /* render size of every view */
#define NVIEWS 3          /* full-body views around the avatar */
#define BG_EPS (0.5 / 255) /* a pixel differing from the white background by more is the avatar's */
#define PATH_CAP 4096
#define MAX_VARIANTS 48

static int b_keep; /* E3G_BENCH_EXPORT_KEEP: the files stay (the first avatar's are overwritten) */

/* ---- variants: a format and its settings; the figures summed over avatars ----------------- */

typedef enum { FMT_PLY, FMT_GLB, FMT_SPZ } fmt_kind;

typedef struct variant {
    char name[96];
    fmt_kind kind;
    e3g_glb_options glb;
    e3g_spz_opts spz;
    /* results over all avatars */
    double bytes, seconds;
    int64_t gaussians;
    double se, px, se_body, px_body, se_close, px_close;
    int runs, failed;
} variant;

typedef struct bench {
    variant v[MAX_VARIANTS];
    int n;
    char tmp[PATH_CAP - 256];
} bench;

static variant *variant_add(bench *b, const char *name, fmt_kind kind)
{
    if (b->n == MAX_VARIANTS) {
        fprintf(stderr, "bench_export: more than %d variants\n", MAX_VARIANTS);
        exit(2);
    }
    variant *v = &b->v[b->n++];
    memset(v, 0, sizeof *v);
    snprintf(v->name, sizeof v->name, "%s", name);
    v->kind = kind;
    return v;
}

/* The .glb options of the [export] defaults (the schema's, as e3g-export takes them). */
static void glb_defaults(e3g_glb_options *o, e3g_glb_compression c)
{
    e3g_glb_options_default(o);
    o->compression = c;
    o->position_bits = (int)e3g_config_int(NULL, "export", "meshopt_position_bits");
    o->rotation_bits = (int)e3g_config_int(NULL, "export", "meshopt_rotation_bits");
    o->scale_bits = (int)e3g_config_int(NULL, "export", "meshopt_scale_bits");
    o->sh_bits = (int)e3g_config_int(NULL, "export", "meshopt_sh_bits");
    o->draco_position_bits = (int)e3g_config_int(NULL, "export", "draco_position_bits");
    o->draco_generic_bits = (int)e3g_config_int(NULL, "export", "draco_generic_bits");
    o->color_fallback = e3g_config_bool(NULL, "export", "color_fallback");
}

/* One settings word "key=value" applied to v; -1 when unknown. */
static int variant_set(variant *v, const char *key, int val)
{
    e3g_glb_options *o = &v->glb;
    if (v->kind == FMT_GLB) {
        if (!strcmp(key, "pos")) o->position_bits = val;
        else if (!strcmp(key, "rot")) o->rotation_bits = val;
        else if (!strcmp(key, "scale")) o->scale_bits = val;
        else if (!strcmp(key, "sh")) o->sh_bits = val;
        else if (!strcmp(key, "dpos")) o->draco_position_bits = val;
        else if (!strcmp(key, "dgen")) o->draco_generic_bits = val;
        else if (!strcmp(key, "color")) o->color_fallback = val;
        else return -1;
        return 0;
    }
    if (v->kind == FMT_SPZ) {
        if (!strcmp(key, "version")) v->spz.version = val;
        else if (!strcmp(key, "frac")) v->spz.fractional_bits = val;
        else return -1;
        return 0;
    }
    return -1;
}

/* "glb-meshopt:pos=12,color=0" -> a variant named glb_meshopt_pos12_color0. */
static int variant_parse(bench *b, const char *spec)
{
    char fmt[32];
    size_t len = strcspn(spec, ":");
    snprintf(fmt, sizeof fmt, "%.*s", (int)len, spec);
    fmt_kind kind;
    e3g_glb_compression c = E3G_GLB_NONE;
    if (!strcmp(fmt, "ply")) kind = FMT_PLY;
    else if (!strcmp(fmt, "spz")) kind = FMT_SPZ;
    else if (!strncmp(fmt, "glb-", 4) && e3g_glb_compression_from_name(fmt + 4, &c) == 0)
        kind = FMT_GLB;
    else {
        fprintf(stderr, "bench_export: E3G_BENCH_EXPORT_VARIANTS: '%s': unknown format '%s' "
                "(expected ply, spz or glb-<compression>)\n", spec, fmt);
        return -1;
    }
    char name[96];
    snprintf(name, sizeof name, "%s", fmt);
    for (char *p = name; *p; p++) *p = *p == '-' ? '_' : *p;
    variant *v = variant_add(b, name, kind);
    glb_defaults(&v->glb, c);
    for (const char *p = spec + len; *p;) {
        p += strspn(p, ":,");
        size_t wl = strcspn(p, ",");
        if (!wl) break;
        char key[32];
        int val;
        char word[64];
        snprintf(word, sizeof word, "%.*s", (int)wl, p);
        if (sscanf(word, "%31[a-z]=%d", key, &val) != 2 || variant_set(v, key, val) != 0) {
            fprintf(stderr, "bench_export: E3G_BENCH_EXPORT_VARIANTS: '%s': bad setting '%s' "
                    "(glb: pos rot scale sh dpos dgen color; spz: version frac)\n", spec, word);
            return -1;
        }
        size_t nl = strlen(v->name);
        snprintf(v->name + nl, sizeof v->name - nl, "_%s%d", key, val);
        p += wl;
    }
    return 0;
}

/* The variants every run measures: each format at the defaults, then the settings that reach
 * the goal (<= 11 B per Gaussian at >= 40 dB; found by sweeping with
 * E3G_BENCH_EXPORT_VARIANTS on the default run's avatars). */
static void variants_default(bench *b)
{
    variant_add(b, "ply", FMT_PLY);
    static const struct { const char *name; e3g_glb_compression c; } glb[] = {
        {"glb_none", E3G_GLB_NONE}, {"glb_quantized", E3G_GLB_QUANTIZED},
        {"glb_meshopt", E3G_GLB_MESHOPT}, {"glb_draco", E3G_GLB_DRACO}};
    for (size_t i = 0; i < E3G_ARRAY_LEN(glb); i++)
        glb_defaults(&variant_add(b, glb[i].name, FMT_GLB)->glb, glb[i].c);
    variant_add(b, "spz", FMT_SPZ);
    variant_add(b, "spz_v3", FMT_SPZ)->spz.version = 3;
    /* The smallest settings found that keep >= 40 dB on the avatar's pixels and in the head
     * close-up (2 fitted avatars of the default run, walk pose): meshopt misses 11 B even without
     * COLOR_0; draco without COLOR_0; SPZ with 9 fractional bits (2 mm positions). */
    static const char *const tuned[] = {"glb-meshopt:pos=10,rot=6,scale=5,sh=5,color=0",
                                        "glb-draco:dpos=12,dgen=7,color=0", "spz:frac=9"};
    for (size_t i = 0; i < E3G_ARRAY_LEN(tuned); i++)
        if (variant_parse(b, tuned[i]) != 0)
            exit(2);
}

/* ---- reading a .glb back: the JSON, the BIN chunk, accessors, meshopt and Draco views ----- */

typedef struct glb_file {
    json_t *doc;
    const uint8_t *bin;
    size_t nbin;
    json_t *prim;        /* meshes[0].primitives[0] */
    bench_draco *draco;  /* the primitive's Draco point cloud, or NULL */
} glb_file;

static void glb_close(glb_file *f)
{
    json_decref(f->doc);
    bench_draco_free(f->draco);
    memset(f, 0, sizeof *f);
}

static uint32_t le32(const uint8_t *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

static int glb_open(const uint8_t *buf, size_t n, glb_file *f, e3g_err *err)
{
    memset(f, 0, sizeof *f);
    if (n < 20 || le32(buf) != 0x46546C67u || le32(buf + 4) != 2 || le32(buf + 8) != n)
        return e3g_fail(err, "glb: not a version-2 GLB of %zu bytes", n);
    size_t jlen = le32(buf + 12);
    if (le32(buf + 16) != 0x4E4F534Au || 20 + jlen > n)
        return e3g_fail(err, "glb: the first chunk is not JSON");
    json_error_t je;
    f->doc = json_loadb((const char *)buf + 20, jlen, 0, &je);
    if (!f->doc)
        return e3g_fail(err, "glb: JSON: %s (line %d)", je.text, je.line);
    size_t at = 20 + jlen;
    if (at + 8 <= n && le32(buf + at + 4) == 0x004E4942u && at + 8 + le32(buf + at) <= n) {
        f->bin = buf + at + 8;
        f->nbin = le32(buf + at);
    }
    f->prim = json_array_get(json_object_get(json_array_get(json_object_get(f->doc, "meshes"), 0),
                                             "primitives"), 0);
    if (!json_is_object(f->prim))
        return e3g_fail(err, "glb: no meshes[0].primitives[0]");
    json_t *dr = json_object_get(json_object_get(f->prim, "extensions"),
                                 "KHR_draco_mesh_compression");
    if (dr) {
        json_t *view = json_array_get(json_object_get(f->doc, "bufferViews"),
                                      json_integer_value(json_object_get(dr, "bufferView")));
        size_t off = (size_t)json_integer_value(json_object_get(view, "byteOffset"));
        size_t len = (size_t)json_integer_value(json_object_get(view, "byteLength"));
        if (!view || off + len > f->nbin)
            return e3g_fail(err, "glb: the Draco bufferView is missing or outside the BIN chunk");
        if (!(f->draco = bench_draco_decode(f->bin + off, len, err)))
            return -1;
    }
    return 0;
}

static double component(const uint8_t *p, int type, int normalized)
{
    switch (type) {
    case 5120: { int8_t v; memcpy(&v, p, 1); return normalized ? fmax(v / 127.0, -1) : v; }
    case 5121: return normalized ? p[0] / 255.0 : p[0];
    case 5122: { int16_t v; memcpy(&v, p, 2); return normalized ? fmax(v / 32767.0, -1) : v; }
    case 5123: { uint16_t v; memcpy(&v, p, 2); return normalized ? v / 65535.0 : v; }
    case 5125: { uint32_t v; memcpy(&v, p, 4); return v; }
    default: { float v; memcpy(&v, p, 4); return v; }
    }
}

static int component_size(int type)
{
    return type == 5120 || type == 5121 ? 1 : type == 5122 || type == 5123 ? 2 : 4;
}

/* Attribute `name` of the primitive as n x ncomp floats (decoded through Draco, or through the
 * accessor's bufferView, decompressed first when it carries EXT_meshopt_compression). */
static int glb_attribute(const glb_file *f, const char *name, int ncomp, int64_t n, float *out,
                         e3g_err *err)
{
    json_t *ai = json_object_get(json_object_get(f->prim, "attributes"), name);
    json_t *acc = json_array_get(json_object_get(f->doc, "accessors"), json_integer_value(ai));
    if (!ai || !acc)
        return e3g_fail(err, "glb: no attribute %s", name);
    if (json_integer_value(json_object_get(acc, "count")) != n)
        return e3g_fail(err, "glb: %s: count %lld, expected %lld", name,
                        (long long)json_integer_value(json_object_get(acc, "count")),
                        (long long)n);
    if (f->draco) {
        json_t *id = json_object_get(json_object_get(json_object_get(json_object_get(f->prim,
                                     "extensions"), "KHR_draco_mesh_compression"), "attributes"),
                                     name);
        if (!id)
            return e3g_fail(err, "glb: %s is not in the Draco attributes", name);
        if (bench_draco_points(f->draco) != n)
            return e3g_fail(err, "glb: Draco decoded %lld points, expected %lld",
                            (long long)bench_draco_points(f->draco), (long long)n);
        return bench_draco_floats(f->draco, (int)json_integer_value(id), ncomp, out, err);
    }
    json_t *view = json_array_get(json_object_get(f->doc, "bufferViews"),
                                  json_integer_value(json_object_get(acc, "bufferView")));
    if (!view)
        return e3g_fail(err, "glb: %s has no bufferView", name);
    const int type = (int)json_integer_value(json_object_get(acc, "componentType"));
    const int norm = json_is_true(json_object_get(acc, "normalized"));
    size_t stride = (size_t)json_integer_value(json_object_get(view, "byteStride"));
    if (!stride)
        stride = (size_t)(component_size(type) * ncomp);
    const size_t aoff = (size_t)json_integer_value(json_object_get(acc, "byteOffset"));
    json_t *mo = json_object_get(json_object_get(view, "extensions"), "EXT_meshopt_compression");
    uint8_t *dec = NULL;
    const uint8_t *base;
    if (mo) {
        size_t off = (size_t)json_integer_value(json_object_get(mo, "byteOffset"));
        size_t len = (size_t)json_integer_value(json_object_get(mo, "byteLength"));
        size_t count = (size_t)json_integer_value(json_object_get(mo, "count"));
        size_t ms = (size_t)json_integer_value(json_object_get(mo, "byteStride"));
        const char *mode = json_string_value(json_object_get(mo, "mode"));
        const char *filter = json_string_value(json_object_get(mo, "filter"));
        if (json_integer_value(json_object_get(mo, "buffer")) != 0 || off + len > f->nbin ||
            !mode || strcmp(mode, "ATTRIBUTES") != 0 || ms != stride)
            return e3g_fail(err, "glb: %s: an EXT_meshopt_compression view this reader does not "
                            "take (buffer 0, mode ATTRIBUTES, the view's stride)", name);
        dec = e3g_malloc(count * ms);
        if (meshopt_decodeVertexBuffer(dec, count, ms, f->bin + off, len) != 0) {
            free(dec);
            return e3g_fail(err, "glb: %s: meshopt_decodeVertexBuffer failed", name);
        }
        if (filter && !strcmp(filter, "OCTAHEDRAL")) meshopt_decodeFilterOct(dec, count, ms);
        else if (filter && !strcmp(filter, "QUATERNION")) meshopt_decodeFilterQuat(dec, count, ms);
        else if (filter && !strcmp(filter, "EXPONENTIAL")) meshopt_decodeFilterExp(dec, count, ms);
        else if (filter && strcmp(filter, "NONE") != 0) {
            free(dec);
            return e3g_fail(err, "glb: %s: unknown meshopt filter '%s'", name, filter);
        }
        if ((size_t)n * stride > count * ms) {
            free(dec);
            return e3g_fail(err, "glb: %s: the meshopt view is shorter than the accessor", name);
        }
        base = dec + aoff;
    } else {
        size_t off = (size_t)json_integer_value(json_object_get(view, "byteOffset")) + aoff;
        if (off + (size_t)(n - 1) * stride + (size_t)(component_size(type) * ncomp) > f->nbin)
            return e3g_fail(err, "glb: %s runs past the BIN chunk", name);
        base = f->bin + off;
    }
    for (int64_t i = 0; i < n; i++)
        for (int c = 0; c < ncomp; c++)
            out[i * ncomp + c] = (float)component(base + (size_t)i * stride +
                                                  (size_t)(c * component_size(type)), type, norm);
    free(dec);
    return 0;
}

/* The Gaussians of a .glb: node 0's translation and uniform scale applied to POSITION and SCALE
 * (KHR_mesh_quantization's dequantisation), ROTATION x y z w -> w x y z, SH dc -> rgb. */
static int glb_decode(const uint8_t *buf, size_t len, int64_t n, e3g_gaussians **out,
                      e3g_err *err)
{
    *out = NULL;
    glb_file f;
    if (glb_open(buf, len, &f, err) != 0) {
        glb_close(&f);
        return -1;
    }
    e3g_gaussians *g = e3g_gaussians_alloc(n);
    float *q = e3g_malloc((size_t)n * 4 * sizeof *q), *sh = e3g_malloc((size_t)n * 3 * sizeof *sh);
    int rc = glb_attribute(&f, "POSITION", 3, n, g->pos, err);
    if (!rc) rc = glb_attribute(&f, "KHR_gaussian_splatting:ROTATION", 4, n, q, err);
    if (!rc) rc = glb_attribute(&f, "KHR_gaussian_splatting:SCALE", 3, n, g->scale, err);
    if (!rc) rc = glb_attribute(&f, "KHR_gaussian_splatting:OPACITY", 1, n, g->opacity, err);
    if (!rc) rc = glb_attribute(&f, "KHR_gaussian_splatting:SH_DEGREE_0_COEF_0", 3, n, sh, err);
    json_t *node = json_array_get(json_object_get(f.doc, "nodes"), 0);
    double T[3] = {0, 0, 0}, S = 1;
    json_t *t = json_object_get(node, "translation"), *s = json_object_get(node, "scale");
    for (int k = 0; t && k < 3; k++) T[k] = json_number_value(json_array_get(t, (size_t)k));
    if (s) {
        S = json_number_value(json_array_get(s, 0));
        if (S != json_number_value(json_array_get(s, 1)) ||
            S != json_number_value(json_array_get(s, 2)))
            rc = rc ? rc : e3g_fail(err, "glb: node 0 has a non-uniform scale");
    }
    if (!rc && (json_object_get(node, "rotation") || json_object_get(node, "matrix")))
        rc = e3g_fail(err, "glb: node 0 has a rotation or matrix (this reader takes T and S)");
    for (int64_t i = 0; !rc && i < n; i++) {
        for (int k = 0; k < 3; k++) {
            g->pos[i * 3 + k] = (float)(T[k] + S * g->pos[i * 3 + k]);
            g->scale[i * 3 + k] = (float)(S * g->scale[i * 3 + k]);
            g->rgb[i * 3 + k] = e3g_sh0_to_rgb(sh[i * 3 + k]);
        }
        const float *qi = q + i * 4;
        double nq = sqrt((double)qi[0] * qi[0] + (double)qi[1] * qi[1] + (double)qi[2] * qi[2] +
                         (double)qi[3] * qi[3]);
        if (!(nq > 0)) nq = 1;
        float *r = g->rot + i * 4;
        r[0] = (float)(qi[3] / nq), r[1] = (float)(qi[0] / nq);
        r[2] = (float)(qi[1] / nq), r[3] = (float)(qi[2] / nq);
    }
    free(q), free(sh);
    glb_close(&f);
    if (rc) {
        e3g_gaussians_free(g);
        return -1;
    }
    *out = g;
    return 0;
}

/* ---- views and errors ----------------------------------------------------------------------- */

typedef struct scene {
    e3g_camera cam[NVIEWS + 1];   /* NVIEWS around the body, then the head close-up */
    float *ref[NVIEWS + 1];       /* renders of the uncompressed Gaussians */
} scene;

static int render(e3g_previewer *pv, const e3g_camera *cam, const e3g_gaussians *g, float *rgb,
                  e3g_err *err)
{
    return e3g_preview_render(pv, cam, g, rgb, err);
}

/* Squared errors of rgb against ref: whole frame, and the avatar's pixels (either image off the
 * white background). */
static void accumulate(const float *ref, const float *rgb, double *se, double *px, double *se_b,
                       double *px_b)
{
    for (int64_t p = 0; p < (int64_t)SIZE * SIZE; p++) {
        double e = 0;
        int body = 0;
        for (int c = 0; c < 3; c++) {
            double d = (double)rgb[p * 3 + c] - ref[p * 3 + c];
            e += d * d;
            body |= ref[p * 3 + c] < 1 - BG_EPS || rgb[p * 3 + c] < 1 - BG_EPS;
        }
        *se += e, *px += 3;
        if (body) *se_b += e, *px_b += 3;
    }
}

static double psnr(double se, double px)
{
    return se > 0 ? 10 * log10(px / se) : INFINITY;
}

/* ---- one variant on one posed avatar -------------------------------------------------------- */

static int encode_write(const variant *v, const char *path, const e3g_gaussians *g, e3g_err *err)
{
    switch (v->kind) {
    case FMT_PLY: return e3g_gaussians_save_ply(path, g, err);
    case FMT_GLB: return e3g_glb_save(path, g, &v->glb, err);
    default: return e3g_spz_save_opts(path, g, &v->spz, err);
    }
}

static int read_decode(const variant *v, const char *path, int64_t n, e3g_gaussians **out,
                       e3g_err *err)
{
    if (v->kind == FMT_PLY)
        return e3g_gaussians_load_ply(path, out, err);
    if (v->kind == FMT_SPZ)
        return e3g_spz_load(path, out, err);
    char *buf;
    size_t len;
    if (e3g_read_file(path, &buf, &len, err) != 0)
        return -1;
    int rc = glb_decode((const uint8_t *)buf, len, n, out, err);
    free(buf);
    return rc;
}

/* Renders the decoded d in every view and adds its errors to v. */
static int score(variant *v, e3g_previewer *pv, const scene *sc, const e3g_gaussians *d,
                 e3g_err *err)
{
    float *rgb = e3g_malloc((size_t)SIZE * SIZE * 3 * sizeof *rgb);
    int rc = 0;
    for (int k = 0; k <= NVIEWS && rc == 0; k++) {
        if ((rc = render(pv, &sc->cam[k], d, rgb, err)) != 0)
            break;
        if (k < NVIEWS)
            accumulate(sc->ref[k], rgb, &v->se, &v->px, &v->se_body, &v->px_body);
        else
            accumulate(sc->ref[k], rgb, &(double){0}, &(double){0}, &v->se_close, &v->px_close);
    }
    free(rgb);
    return rc;
}

static int run_variant(variant *v, e3g_previewer *pv, const scene *sc, const e3g_gaussians *g,
                       const char *dir, e3g_err *err)
{
    char path[PATH_CAP];
    snprintf(path, sizeof path, "%s/%s.%s", dir, v->name,
             v->kind == FMT_PLY ? "ply" : v->kind == FMT_GLB ? "glb" : "spz");
    double t0 = e3g_now();
    if (encode_write(v, path, g, err) != 0)
        return -1;
    v->seconds += e3g_now() - t0;
    FILE *fp = fopen(path, "rb");
    if (fp) {
        fseek(fp, 0, SEEK_END);
        v->bytes += (double)ftell(fp);
        fclose(fp);
    }
    v->gaussians += g->n;
    e3g_gaussians *d = NULL;
    int rc = read_decode(v, path, g->n, &d, err);
    if (rc == 0 && d->n != g->n)
        rc = e3g_fail(err, "%s: decoded %lld Gaussians, wrote %lld", path, (long long)d->n,
                      (long long)g->n);
    if (rc == 0)
        rc = score(v, pv, sc, d, err);
    e3g_gaussians_free(d);
    if (!b_keep)
        remove(path);
    v->runs++;
    return rc;
}

/* ---- the anchor: PlayCanvas splat-transform ------------------------------------------------- */

typedef struct anchor_out {
    const char *name, *ext, *args;
    int ours_decodes;   /* our SPZ decoder reads it; else splat-transform converts it to .ply */
} anchor_out;

static const anchor_out anchor_outs[] = {
    {"splat_transform_spz_v3", "spz", "--spz-version 3", 1},
    {"splat_transform_spz_v4", "spz", "", 0},
    {"splat_transform_compressed_ply", "compressed.ply", "", 0},
};

static int run_cmd(const char *cmd)
{
    int rc = system(cmd);
    return rc == 0 ? 0 : -1;
}

/* splat-transform's outputs of our PLY of g, decoded and scored like our variants. */
static void run_anchor(bench *b, const char *cli, e3g_previewer *pv, const scene *sc,
                       const e3g_gaussians *g)
{
    e3g_err err = {{0}};
    char ply[PATH_CAP], out[PATH_CAP], dec[PATH_CAP], cmd[4 * PATH_CAP];
    snprintf(ply, sizeof ply, "%s/anchor_in.ply", b->tmp);
    if (e3g_gaussians_save_ply(ply, g, &err) != 0) {
        printf("splat_transform: skipped (writing the PLY: %s)\n", err.msg);
        return;
    }
    for (size_t i = 0; i < E3G_ARRAY_LEN(anchor_outs); i++) {
        const anchor_out *a = &anchor_outs[i];
        variant *v = variant_add(b, a->name, FMT_SPZ);
        snprintf(out, sizeof out, "%s/anchor.%s", b->tmp, a->ext);
        snprintf(cmd, sizeof cmd, "node '%s' -q -w '%s' '%s' %s >'%s/anchor.log' 2>&1", cli, ply,
                 out, a->args, b->tmp);
        double t0 = e3g_now();
        if (run_cmd(cmd) != 0) {
            printf("%s: skipped (splat-transform failed: see %s)\n", a->name, cmd);
            v->failed = 1;
            continue;
        }
        v->seconds += e3g_now() - t0;
        FILE *fp = fopen(out, "rb");
        if (fp) {
            fseek(fp, 0, SEEK_END);
            v->bytes += (double)ftell(fp);
            fclose(fp);
        }
        v->gaussians += g->n;
        v->runs++;
        e3g_gaussians *d = NULL;
        int rc;
        if (a->ours_decodes) {
            rc = e3g_spz_load(out, &d, &err);
        } else {
            snprintf(dec, sizeof dec, "%s/anchor_dec.ply", b->tmp);
            snprintf(cmd, sizeof cmd, "node '%s' -q -w '%s' '%s' >'%s/anchor.log' 2>&1", cli, out,
                     dec, b->tmp);
            rc = run_cmd(cmd) == 0 ? e3g_gaussians_load_ply(dec, &d, &err)
                                   : e3g_fail(&err, "splat-transform could not convert %s back "
                                              "to .ply", out);
            remove(dec);
        }
        if (rc == 0 && d->n != g->n)
            rc = e3g_fail(&err, "%s: %lld Gaussians, expected %lld", out, (long long)d->n,
                          (long long)g->n);
        if (rc == 0)
            rc = score(v, pv, sc, d, &err);
        if (rc != 0) {
            printf("%s_psnr: skipped (%s)\n", a->name, err.msg);
            v->px = v->px_body = v->px_close = 0;
        }
        e3g_gaussians_free(d);
        remove(out);
    }
    remove(ply);
}

/* ---- inputs --------------------------------------------------------------------------------- */

static int cmp_str(const void *a, const void *b)
{
    return strcmp(*(char *const *)a, *(char *const *)b);
}

/* Up to max of the .npz files in dir, sorted by name. */
static int list_avatars(const char *dir, int max, char ***out)
{
    *out = NULL;
    DIR *d = opendir(dir);
    if (!d)
        return 0;
    int n = 0;
    char **v = NULL;
    for (struct dirent *e; (e = readdir(d));) {
        size_t len = strlen(e->d_name);
        if (e->d_name[0] == '.' || len <= 4 || strcmp(e->d_name + len - 4, ".npz") != 0 ||
            strstr(e->d_name, ".tmp."))
            continue;
        v = e3g_realloc(v, (size_t)(n + 1) * sizeof *v);
        v[n] = e3g_malloc(strlen(dir) + len + 2);
        sprintf(v[n++], "%s/%s", dir, e->d_name);
    }
    closedir(d);
    if (n > 1)
        qsort(v, (size_t)n, sizeof *v, cmp_str);
    for (int i = max; i < n; i++)
        free(v[i]);
    *out = v;
    return n < max ? n : max;
}

/* The cameras of a pose: NVIEWS full-body views around the posed body's box and one close-up
 * of the head (the top 0.3 m of the box). */
static int cameras(const e3g_body *body, const e3g_pose_params *p, scene *sc, e3g_err *err)
{
    e3g_preview_box box;
    e3g_preview_box_empty(&box);
    if (e3g_preview_box_add_pose(&box, body, p, err) != 0)
        return -1;
    for (int k = 0; k < NVIEWS; k++)
        if (e3g_preview_camera(&box, SIZE, 2 * M_PI * k / NVIEWS, &sc->cam[k], err) != 0)
            return -1;
    e3g_preview_box head = box;
    head.lo[1] = box.hi[1] - 0.3;
    double cx = 0.5 * (box.lo[0] + box.hi[0]), cz = 0.5 * (box.lo[2] + box.hi[2]);
    head.lo[0] = cx - 0.15, head.hi[0] = cx + 0.15, head.lo[2] = cz - 0.15, head.hi[2] = cz + 0.15;
    return e3g_preview_camera(&head, SIZE, 0.0, &sc->cam[NVIEWS], err);
}

static void print_results(const bench *b)
{
    double ply_bpg = 0;
    for (int i = 0; i < b->n; i++)
        if (!strcmp(b->v[i].name, "ply") && b->v[i].gaussians)
            ply_bpg = b->v[i].bytes / (double)b->v[i].gaussians;
    for (int i = 0; i < b->n; i++) {
        const variant *v = &b->v[i];
        if (v->failed || !v->gaussians)
            continue;
        double bpg = v->bytes / (double)v->gaussians;
        printf("%s_bytes_per_gaussian: %.2f B\n", v->name, bpg);
        if (ply_bpg > 0)
            printf("%s_ply_ratio: %.2f x\n", v->name, ply_bpg / bpg);
        printf("%s_export_time: %.1f ms\n", v->name, 1e3 * v->seconds / v->runs);
        if (v->px > 0) {
            printf("%s_psnr: %.2f dB\n", v->name, psnr(v->se, v->px));
            printf("%s_psnr_avatar_pixels: %.2f dB\n", v->name, psnr(v->se_body, v->px_body));
            printf("%s_psnr_head_closeup: %.2f dB\n", v->name, psnr(v->se_close, v->px_close));
        }
    }
}

/* The npm folder: $E3G_NPM_MODULES, else <build>/npm/node_modules beside this program
 * (<build>/tests/bench/bench_export). */
static void npm_modules(char *out, size_t cap)
{
    const char *env = getenv("E3G_NPM_MODULES");
    if (env && *env) {
        snprintf(out, cap, "%s", env);
        return;
    }
    char exe[PATH_CAP - 32];
    ssize_t len = readlink("/proc/self/exe", exe, sizeof exe - 1);
    out[0] = '\0';
    if (len <= 0)
        return;
    exe[len] = '\0';
    for (int up = 0; up < 3; up++) {
        char *slash = strrchr(exe, '/');
        if (!slash)
            return;
        *slash = '\0';
    }
    snprintf(out, cap, "%s/npm/node_modules", exe);
}

int main(int argc, char **argv)
{
    e3g_log_set_level(E3G_LOG_WARN);
    const char *work = argc > 1 ? argv[1] : getenv("E3G_BENCH_WORK");
    if (!work || !*work)
        work = "work";
    char p[5][PATH_CAP];
    const char *rel[5] = {"body/model.npz", "subdiv/dense.npz", "bake/skin_volume.npz",
                          "bake/anchors.npz", "train/fit"};
    for (int i = 0; i < 5; i++) {
        snprintf(p[i], sizeof p[i], "%s/%s", work, rel[i]);
        if (!e3g_file_exists(p[i])) {
            printf("export: skipped (%s missing: give the work folder of a finished default run "
                   "as the argument or E3G_BENCH_WORK)\n", p[i]);
            return 0;
        }
    }
    int max_avatars = getenv("E3G_BENCH_AVATARS") ? atoi(getenv("E3G_BENCH_AVATARS")) : 2;
    if (max_avatars < 1) max_avatars = 1;
    char **files = NULL;
    int navatars = list_avatars(p[4], max_avatars, &files);
    if (navatars == 0) {
        printf("export: skipped (no avatar files in %s)\n", p[4]);
        return 0;
    }
    char pose_path[PATH_CAP];
    if (getenv("E3G_BENCH_POSE") && *getenv("E3G_BENCH_POSE"))
        snprintf(pose_path, sizeof pose_path, "%s", getenv("E3G_BENCH_POSE"));
    else
        snprintf(pose_path, sizeof pose_path, "%s/configs/poses/walk.json", E3G_BENCH_SOURCE_ROOT);

    bench *b = e3g_calloc(1, sizeof *b);
    variants_default(b);
    const char *extra = getenv("E3G_BENCH_EXPORT_VARIANTS");
    for (const char *s = extra ? extra : ""; *s;) {
        s += strspn(s, " \t");
        size_t len = strcspn(s, " \t");
        if (!len) break;
        char spec[256];
        snprintf(spec, sizeof spec, "%.*s", (int)len, s);
        if (variant_parse(b, spec) != 0)
            return 2;
        s += len;
    }

    e3g_err err = {{0}};
    e3g_body *body = NULL;
    e3g_dense *dense = NULL;
    e3g_skin_volume *vol = NULL;
    e3g_deformer *def = NULL;
    e3g_hash128 hash;
    e3g_pose_params pose;
    double t0 = e3g_now();
    if (e3g_pose_params_load_json(pose_path, &pose, &err) || e3g_hash_file(p[3], &hash, &err) ||
        e3g_body_load(p[0], &body, &err) || e3g_dense_load(p[1], &dense, &err) ||
        e3g_skin_volume_load(p[2], &vol, &err) ||
        !(def = e3g_deformer_new(body, dense, vol, NULL, &err))) {
        fprintf(stderr, "bench_export: %s\n", err.msg);
        return 1;
    }
    double t_load = e3g_now() - t0;
    e3g_deform_pose dp;
    scene sc;
    if (e3g_deform_pose_prepare(def, &pose, &dp, &err) || cameras(body, &pose, &sc, &err)) {
        fprintf(stderr, "bench_export: %s: %s\n", pose_path, err.msg);
        return 1;
    }
    const char *keep = getenv("E3G_BENCH_EXPORT_KEEP");
    b_keep = keep && *keep;
    if (b_keep) {
        snprintf(b->tmp, sizeof b->tmp, "%s", keep);
        if (e3g_mkdirs(b->tmp, &err) != 0) {
            fprintf(stderr, "bench_export: E3G_BENCH_EXPORT_KEEP: %s\n", err.msg);
            return 1;
        }
    } else if (snprintf(b->tmp, sizeof b->tmp, "/tmp/bench_export.XXXXXX"), !mkdtemp(b->tmp)) {
        fprintf(stderr, "bench_export: cannot make a temporary folder\n");
        return 1;
    }
    char npm[PATH_CAP], cli[PATH_CAP + 64];
    npm_modules(npm, sizeof npm);
    snprintf(cli, sizeof cli, "%s/@playcanvas/splat-transform/bin/cli.mjs", npm);
    int have_anchor = e3g_file_exists(cli) && run_cmd("node --version >/dev/null 2>&1") == 0;

    e3g_previewer *pv = e3g_previewer_new();
    for (int k = 0; k <= NVIEWS; k++)
        sc.ref[k] = e3g_malloc((size_t)SIZE * SIZE * 3 * sizeof(float));
    int nours = b->n, rc = 0;
    double t_pose = 0;
    int64_t ngauss = 0;
    for (int a = 0; a < navatars && rc == 0; a++) {
        e3g_avatar *av = NULL;
        e3g_gaussians *g = NULL;
        if (e3g_avatar_load(files[a], &hash, e3g_deformer_count(def), &av, &err) != 0) {
            rc = -1;
            break;
        }
        double tp = e3g_now();
        rc = e3g_pose_avatar_prepared(def, av, &dp, &g, &err);
        t_pose += e3g_now() - tp;
        e3g_avatar_free(av);
        if (rc != 0)
            break;
        /* The exports carry scale and rotation (train's covariance's eigendecomposition); the
         * reference is those, uncompressed. */
        free(g->cov3);
        g->cov3 = NULL;
        ngauss = g->n;
        for (int k = 0; k <= NVIEWS && rc == 0; k++)
            rc = render(pv, &sc.cam[k], g, sc.ref[k], &err);
        for (int i = 0; i < nours && rc == 0; i++)
            if ((rc = run_variant(&b->v[i], pv, &sc, g, b->tmp, &err)) != 0)
                e3g_failwrap(&err, "variant %s", b->v[i].name);
        if (rc == 0 && a == 0 && have_anchor)
            run_anchor(b, cli, pv, &sc, g);
        e3g_gaussians_free(g);
    }
    if (rc != 0) {
        fprintf(stderr, "bench_export: %s\n", err.msg);
    } else {
        int64_t renders;
        double rsec;
        e3g_preview_stats(pv, &renders, &rsec);
        printf("threads: %d threads\n", e3g_threads_get());
        printf("export_avatars: %d avatars\n", navatars);
        printf("export_gaussians: %lld Gaussians\n", (long long)ngauss);
        printf("export_views: %d views\n", NVIEWS);
        printf("export_load: %.2f s\n", t_load);
        printf("export_pose: %.1f ms\n", 1e3 * t_pose / navatars);
        printf("export_render: %.1f ms\n", renders ? 1e3 * rsec / (double)renders : 0.0);
        if (have_anchor)
            printf("splat_transform_avatars: 1 avatars\n");
        print_results(b);
        if (!have_anchor)
            printf("splat_transform: skipped (node or %s missing: `./e3gen test` installs the npm "
                   "tools into build/npm)\n", cli);
    }
    for (int k = 0; k <= NVIEWS; k++)
        free(sc.ref[k]);
    if (!keep || !*keep)
        e3g_rmtree(b->tmp, &(e3g_err){{0}});
    e3g_previewer_free(pv);
    e3g_deform_pose_release(&dp);
    for (int i = 0; i < navatars; i++)
        free(files[i]);
    free(files);
    free(b);
    e3g_deformer_free(def);
    e3g_skin_volume_free(vol);
    e3g_dense_free(dense);
    e3g_body_free(body);
    return rc ? 1 : 0;
}

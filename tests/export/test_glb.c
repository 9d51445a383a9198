/* test_glb.c — unit tests of export/glb.c that need no node: compression names and options, the
 * GLB container and its JSON (extensions used / required per compression), the float layout read
 * back by hand (x,y,z,w quaternion order, SH dc = (rgb - 0.5) / C0, clamped COLOR_0), cov3-only
 * sets converted to scale + rotation that rebuild the covariance, top-4 weights against a brute
 * force, determinism, and bad input: every kind gives an error naming what is wrong and leaves no
 * file; spz: the SPZ stream in its bufferView decodes (our decoder) to the input within the SPZ
 * bounds. The decoded values of every compression are checked by test_glb.sh (third-party code). */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "glb.h"
#include "spz.h"
#include "spz_bounds.h"
#include "testassert.h"
#include "testutil.h"

#include <jansson.h>
#include <meshoptimizer.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

static char g_dir[64];

static int group_setup(void **state)
{
    (void)state;
    return t_tmpdir(g_dir, sizeof g_dir, "test_glb");
}

static int group_teardown(void **state)
{
    (void)state;
    return t_rmtree(g_dir);
}

static e3g_gaussians *random_set(int64_t n, uint64_t seed)
{
    t_rng r;
    t_rng_seed(&r, seed);
    e3g_gaussians *g = e3g_gaussians_alloc(n);
    for (int64_t i = 0; i < n; i++) {
        for (int k = 0; k < 3; k++) {
            g->pos[i * 3 + k] = (float)t_urange(&r, -1, 1);
            g->scale[i * 3 + k] = (float)t_urange(&r, 0.001, 0.05);
            g->rgb[i * 3 + k] = (float)t_urand(&r);
        }
        float q[4];
        do t_random_quat(&r, q); while (t_qnorm(q) < 0.1);
        for (int k = 0; k < 4; k++) g->rot[i * 4 + k] = q[k];  /* not normalised on purpose */
        g->opacity[i] = (float)t_urand(&r);
    }
    return g;
}

/* ---- reading a .glb back by hand (no glTF library) ---- */

typedef struct glb {
    json_t *json;
    const uint8_t *bin;
    size_t nbin;
} glb;

static void parse_glb(const void *buf, size_t n, glb *out)
{
    const uint8_t *b = buf;
    uint32_t h[5];
    assert_true(n >= 28);
    memcpy(h, b, sizeof h);
    assert_int_equal(h[0], 0x46546C67u);  /* "glTF" */
    assert_int_equal(h[1], 2);
    assert_int_equal(h[2], n);
    assert_int_equal(h[3] % 4, 0);
    assert_int_equal(h[4], 0x4E4F534Au);  /* "JSON" */
    json_error_t je;
    out->json = json_loadb((const char *)b + 20, h[3], 0, &je);
    assert_non_null(out->json);
    uint32_t bh[2];
    memcpy(bh, b + 20 + h[3], sizeof bh);
    assert_int_equal(bh[1], 0x004E4942u);  /* "BIN\0" */
    assert_int_equal(bh[0] % 4, 0);
    assert_int_equal(20 + h[3] + 8 + bh[0], n);
    out->bin = b + 28 + h[3];
    out->nbin = bh[0];
}

static int has_string(json_t *arr, const char *s)
{
    size_t i;
    json_t *v;
    json_array_foreach(arr, i, v) if (strcmp(json_string_value(v), s) == 0) return 1;
    return 0;
}

/* Float data of an attribute of mesh 0's primitive (float accessors only). */
static const float *float_attr(const glb *g, const char *name, int64_t *count, int *ncomp)
{
    json_t *prim = json_array_get(json_object_get(json_array_get(json_object_get(g->json,
                                  "meshes"), 0), "primitives"), 0);
    json_t *ai = json_object_get(json_object_get(prim, "attributes"), name);
    assert_non_null(ai);
    json_t *acc = json_array_get(json_object_get(g->json, "accessors"),
                                 (size_t)json_integer_value(ai));
    assert_int_equal(json_integer_value(json_object_get(acc, "componentType")), 5126);
    json_t *view = json_array_get(json_object_get(g->json, "bufferViews"),
                                  (size_t)json_integer_value(json_object_get(acc, "bufferView")));
    const char *type = json_string_value(json_object_get(acc, "type"));
    *ncomp = strcmp(type, "SCALAR") == 0 ? 1 : strcmp(type, "VEC3") == 0 ? 3 : 4;
    *count = json_integer_value(json_object_get(acc, "count"));
    const size_t off = (size_t)json_integer_value(json_object_get(view, "byteOffset"));
    assert_int_equal(off % 4, 0);
    assert_true(off + (size_t)*count * (size_t)*ncomp * 4 <= g->nbin);
    return (const float *)(g->bin + off);
}

/* ---- names and options ---- */

static void test_names(void **state)
{
    (void)state;
    const char *names[] = {"meshopt", "quantized", "draco", "none", "spz"};
    for (int i = 0; i < 5; i++) {
        e3g_glb_compression c = E3G_GLB_NONE;
        assert_int_equal(e3g_glb_compression_from_name(names[i], &c), 0);
        assert_int_equal(c, i);
        assert_string_equal(e3g_glb_compression_name(c), names[i]);
    }
    e3g_glb_compression c = E3G_GLB_DRACO;
    assert_int_equal(e3g_glb_compression_from_name("Meshopt", &c), -1);
    assert_int_equal(e3g_glb_compression_from_name("", &c), -1);
    assert_int_equal(e3g_glb_compression_from_name(NULL, &c), -1);
    assert_int_equal(c, E3G_GLB_DRACO);
    assert_string_equal(e3g_glb_compression_name((e3g_glb_compression)9), "unknown");
    e3g_glb_options o;
    memset(&o, 0x5a, sizeof o);
    e3g_glb_options_default(&o);
    assert_int_equal(o.compression, E3G_GLB_MESHOPT);
    assert_int_equal(o.color_fallback, 1);
    assert_null(o.skin);
    assert_null(o.color_space);
}

/* ---- container and JSON per compression ---- */

static void test_container(void **state)
{
    (void)state;
    e3g_gaussians *g = random_set(300, 1);
    const struct { e3g_glb_compression c; const char *req[3]; } cases[] = {
        {E3G_GLB_NONE, {NULL}},
        {E3G_GLB_QUANTIZED, {"KHR_mesh_quantization", NULL}},
        {E3G_GLB_MESHOPT, {"KHR_mesh_quantization", "EXT_meshopt_compression", NULL}},
        {E3G_GLB_DRACO, {"KHR_draco_mesh_compression", NULL}},
        {E3G_GLB_SPZ, {"KHR_gaussian_splatting_compression_spz_2", NULL}}};
    size_t sizes[5];
    for (int t = 0; t < 5; t++) {
        e3g_glb_options o;
        e3g_glb_options_default(&o);
        o.compression = cases[t].c;
        void *buf;
        size_t n;
        e3g_err err;
        assert_int_equal(e3g_glb_serialize(g, &o, &buf, &n, &err), 0);
        sizes[t] = n;
        glb f;
        parse_glb(buf, n, &f);
        json_t *used = json_object_get(f.json, "extensionsUsed");
        json_t *req = json_object_get(f.json, "extensionsRequired");
        assert_true(has_string(used, "KHR_gaussian_splatting"));
        size_t nreq = 0;
        while (cases[t].req[nreq]) {
            assert_true(has_string(used, cases[t].req[nreq]));
            assert_true(has_string(req, cases[t].req[nreq]));
            nreq++;
        }
        assert_int_equal(req ? json_array_size(req) : 0, nreq);
        assert_false(req && has_string(req, "KHR_gaussian_splatting"));  /* points as fallback */
        json_t *prim = json_array_get(json_object_get(json_array_get(json_object_get(f.json,
                                      "meshes"), 0), "primitives"), 0);
        assert_int_equal(json_integer_value(json_object_get(prim, "mode")), 0);
        json_t *ext = json_object_get(json_object_get(prim, "extensions"),
                                      "KHR_gaussian_splatting");
        assert_string_equal(json_string_value(json_object_get(ext, "kernel")), "ellipse");
        assert_string_equal(json_string_value(json_object_get(ext, "colorSpace")),
                            "srgb_rec709_display");
        json_t *attrs = json_object_get(prim, "attributes");
        const char *need[] = {"POSITION", "COLOR_0", "KHR_gaussian_splatting:ROTATION",
                              "KHR_gaussian_splatting:SCALE", "KHR_gaussian_splatting:OPACITY",
                              "KHR_gaussian_splatting:SH_DEGREE_0_COEF_0"};
        for (size_t k = 0; k < E3G_ARRAY_LEN(need); k++)
            assert_non_null(json_object_get(attrs, need[k]));
        /* buffer 0 is the BIN chunk: its byteLength fits the chunk with at most 3 pad bytes */
        json_t *b0 = json_array_get(json_object_get(f.json, "buffers"), 0);
        const size_t bl = (size_t)json_integer_value(json_object_get(b0, "byteLength"));
        assert_null(json_object_get(b0, "uri"));
        assert_true(bl <= f.nbin && f.nbin - bl < 4);
        json_decref(f.json);
        free(buf);
    }
    /* none > quantized > meshopt, draco and spz, as the layouts promise */
    assert_true(sizes[0] > sizes[1] && sizes[1] > sizes[2] && sizes[1] > sizes[3] &&
                sizes[1] > sizes[4]);
    e3g_gaussians_free(g);
}

/* The float layout by hand: quaternion order and sign, SH dc, COLOR_0 clamped with opacity. */
static void test_float_values(void **state)
{
    (void)state;
    e3g_gaussians *g = e3g_gaussians_alloc(2);
    const float q0[4] = {-0.5f, 0.5f, -0.5f, 0.5f};  /* w < 0: written as -q */
    const float q1[4] = {0.0f, 0.0f, 0.0f, 2.0f};    /* not unit: written normalised */
    memcpy(g->rot, q0, sizeof q0);
    memcpy(g->rot + 4, q1, sizeof q1);
    const float rgb[6] = {0.5f, 1.25f, -0.2f, 0.1f, 0.2f, 0.3f};
    memcpy(g->rgb, rgb, sizeof rgb);
    for (int k = 0; k < 6; k++) {
        g->pos[k] = (float)k - 2.5f;
        g->scale[k] = 0.01f * (float)(k + 1);
    }
    g->opacity[0] = 0.25f;
    g->opacity[1] = 1.0f;
    e3g_glb_options o;
    e3g_glb_options_default(&o);
    o.compression = E3G_GLB_NONE;
    void *buf;
    size_t n;
    e3g_err err;
    assert_int_equal(e3g_glb_serialize(g, &o, &buf, &n, &err), 0);
    glb f;
    parse_glb(buf, n, &f);
    int64_t cnt;
    int nc;
    const float *rot = float_attr(&f, "KHR_gaussian_splatting:ROTATION", &cnt, &nc);
    assert_int_equal(cnt, 2);
    const float want_rot[8] = {-0.5f, 0.5f, -0.5f, 0.5f, 0, 0, 1, 0};  /* x y z w */
    for (int k = 0; k < 8; k++) assert_float_equal(rot[k], want_rot[k], 1e-7);
    const float *sh = float_attr(&f, "KHR_gaussian_splatting:SH_DEGREE_0_COEF_0", &cnt, &nc);
    for (int k = 0; k < 6; k++) assert_float_equal(sh[k], (rgb[k] - 0.5) / 0.28209479177387814, 1e-6);
    const float *col = float_attr(&f, "COLOR_0", &cnt, &nc);
    const float want_col[8] = {0.5f, 1.0f, 0.0f, 0.25f, 0.1f, 0.2f, 0.3f, 1.0f};
    for (int k = 0; k < 8; k++) assert_float_equal(col[k], want_col[k], 1e-7);
    const float *pos = float_attr(&f, "POSITION", &cnt, &nc);
    for (int k = 0; k < 6; k++) assert_float_equal(pos[k], g->pos[k], 0);
    const float *sc = float_attr(&f, "KHR_gaussian_splatting:SCALE", &cnt, &nc);
    for (int k = 0; k < 6; k++) assert_float_equal(sc[k], g->scale[k], 0);
    /* min / max of POSITION as the validator requires */
    json_t *acc = json_array_get(json_object_get(f.json, "accessors"), 0);
    assert_float_equal(json_real_value(json_array_get(json_object_get(acc, "min"), 0)), -2.5, 0);
    assert_float_equal(json_number_value(json_array_get(json_object_get(acc, "max"), 2)), 2.5, 0);
    json_decref(f.json);
    free(buf);
    e3g_gaussians_free(g);
}

/* spz: the stream the extension points to is an SPZ (version 2) that our decoder, undoing the
 * glTF axis change, reads back to the input within the bounds of spz_bounds.c; the attributes are
 * data-less float accessors with count n; no node transform. Also with SH degree 1, and a set
 * given only as covariances (converted to scale + rotation first). */
static void check_spz(const e3g_gaussians *g, const e3g_gaussians *ref)
{
    e3g_glb_options o;
    e3g_glb_options_default(&o);
    o.compression = E3G_GLB_SPZ;
    void *buf;
    size_t n;
    e3g_err err;
    assert_int_equal(e3g_glb_serialize(g, &o, &buf, &n, &err), 0);
    glb f;
    parse_glb(buf, n, &f);
    json_t *prim = json_array_get(json_object_get(json_array_get(json_object_get(f.json,
                                  "meshes"), 0), "primitives"), 0);
    json_t *se = json_object_get(json_object_get(json_object_get(json_object_get(
        prim, "extensions"), "KHR_gaussian_splatting"), "extensions"),
        "KHR_gaussian_splatting_compression_spz_2");
    assert_non_null(se);
    json_t *view = json_array_get(json_object_get(f.json, "bufferViews"),
                                  (size_t)json_integer_value(json_object_get(se, "bufferView")));
    const size_t off = (size_t)json_integer_value(json_object_get(view, "byteOffset"));
    const size_t len = (size_t)json_integer_value(json_object_get(view, "byteLength"));
    assert_true(off + len <= f.nbin);
    e3g_gaussians *dec = NULL;
    e3g_spz_info info;
    assert_int_equal(e3g_spz_decode_opts(f.bin + off, len, "glb", 1, &dec, &info, &err), 0);
    assert_int_equal(info.version, 2);
    spz_errors e;
    spz_compare(ref, dec, 2, info.fractional_bits, &e);
    if (e.failures) fprintf(stderr, "spz in glb: %s\n", e.first);
    assert_int_equal(e.failures, 0);
    /* every attribute: no bufferView, float, count n; POSITION min / max = decoded bounds */
    const char *key;
    json_t *ai;
    int nattr = 0;
    json_object_foreach(json_object_get(prim, "attributes"), key, ai) {
        json_t *acc = json_array_get(json_object_get(f.json, "accessors"),
                                     (size_t)json_integer_value(ai));
        assert_null(json_object_get(acc, "bufferView"));
        assert_int_equal(json_integer_value(json_object_get(acc, "componentType")), 5126);
        assert_int_equal(json_integer_value(json_object_get(acc, "count")), g->n);
        if (strcmp(key, "POSITION") == 0)
            for (int k = 0; k < 3; k++) {
                float lo = INFINITY, hi = -INFINITY;
                for (int64_t i = 0; i < dec->n; i++) {
                    lo = fminf(lo, dec->pos[i * 3 + k]);
                    hi = fmaxf(hi, dec->pos[i * 3 + k]);
                }
                assert_float_equal(json_number_value(json_array_get(json_object_get(acc, "min"),
                                                                    (size_t)k)), lo, 0);
                assert_float_equal(json_number_value(json_array_get(json_object_get(acc, "max"),
                                                                    (size_t)k)), hi, 0);
            }
        nattr++;
    }
    assert_int_equal(nattr, 6 + g->sh_rest_count / 3);
    json_t *node = json_array_get(json_object_get(f.json, "nodes"), 0);
    assert_null(json_object_get(node, "scale"));
    assert_null(json_object_get(node, "translation"));
    e3g_gaussians_free(dec);
    json_decref(f.json);
    free(buf);
}

static void test_spz(void **state)
{
    (void)state;
    e3g_gaussians *g = random_set(500, 11);
    for (int64_t i = 0; i < g->n; i++) {  /* the reference: unit quaternions (glb normalises) */
        const double nq = t_qnorm(g->rot + i * 4);
        for (int k = 0; k < 4; k++) g->rot[i * 4 + k] = (float)(g->rot[i * 4 + k] / nq);
    }
    check_spz(g, g);
    g->sh_rest_count = 9;
    g->sh_rest = e3g_malloc((size_t)g->n * 9 * sizeof(float));
    t_rng r;
    t_rng_seed(&r, 12);
    for (int64_t i = 0; i < g->n * 9; i++) g->sh_rest[i] = (float)t_urange(&r, -0.4, 0.4);
    check_spz(g, g);
    /* covariances only: converted to scale + rotation, which SPZ stores */
    e3g_gaussians *c = e3g_gaussians_alloc(g->n);
    memcpy(c->pos, g->pos, (size_t)g->n * 12);
    memcpy(c->opacity, g->opacity, (size_t)g->n * 4);
    memcpy(c->rgb, g->rgb, (size_t)g->n * 12);
    e3g_gaussians_alloc_cov3(c);
    for (int64_t i = 0; i < g->n; i++) {
        float R[9];
        e3g_quat_to_matrix(g->rot + i * 4, R);
        const float *s = g->scale + i * 3;
        const int idx[6][2] = {{0, 0}, {0, 1}, {0, 2}, {1, 1}, {1, 2}, {2, 2}};
        for (int e = 0; e < 6; e++) {
            double v = 0;
            for (int k = 0; k < 3; k++)
                v += (double)R[idx[e][0] * 3 + k] * R[idx[e][1] * 3 + k] * s[k] * s[k];
            c->cov3[i * 6 + e] = (float)v;
        }
    }
    free(c->scale);
    free(c->rot);
    c->scale = c->rot = NULL;
    /* the reference: the scale + rotation the writer derives, read from the float layout */
    e3g_glb_options o;
    e3g_glb_options_default(&o);
    o.compression = E3G_GLB_NONE;
    void *buf;
    size_t n;
    e3g_err err;
    assert_int_equal(e3g_glb_serialize(c, &o, &buf, &n, &err), 0);
    glb f;
    parse_glb(buf, n, &f);
    e3g_gaussians *ref = e3g_gaussians_alloc(g->n);
    memcpy(ref->pos, g->pos, (size_t)g->n * 12);
    memcpy(ref->opacity, g->opacity, (size_t)g->n * 4);
    memcpy(ref->rgb, g->rgb, (size_t)g->n * 12);
    int64_t cnt;
    int nc;
    memcpy(ref->scale, float_attr(&f, "KHR_gaussian_splatting:SCALE", &cnt, &nc),
           (size_t)g->n * 12);
    const float *q = float_attr(&f, "KHR_gaussian_splatting:ROTATION", &cnt, &nc);
    for (int64_t i = 0; i < g->n; i++) {
        ref->rot[i * 4] = q[i * 4 + 3];
        memcpy(ref->rot + i * 4 + 1, q + i * 4, 3 * sizeof(float));
    }
    check_spz(c, ref);
    json_decref(f.json);
    free(buf);
    e3g_gaussians_free(ref);
    e3g_gaussians_free(c);
    e3g_gaussians_free(g);
}

/* A set given only as covariances is written as scale + rotation rebuilding them. */
static void test_cov3_only(void **state)
{
    (void)state;
    e3g_gaussians *src = random_set(64, 3);
    e3g_gaussians *g = e3g_gaussians_alloc(64);
    e3g_gaussians_alloc_cov3(g);
    memcpy(g->pos, src->pos, 64 * 12);
    memcpy(g->opacity, src->opacity, 64 * 4);
    memcpy(g->rgb, src->rgb, 64 * 12);
    for (int i = 0; i < 64; i++) {
        float R[9];
        e3g_quat_to_matrix(src->rot + i * 4, R);
        const float *s = src->scale + i * 3;
        int m = 0;
        for (int a = 0; a < 3; a++)
            for (int b = a; b < 3; b++) {
                double v = 0;
                for (int k = 0; k < 3; k++) v += (double)R[a * 3 + k] * s[k] * s[k] * R[b * 3 + k];
                g->cov3[i * 6 + m++] = (float)v;
            }
    }
    free(g->scale);
    free(g->rot);
    g->scale = NULL;
    g->rot = NULL;
    e3g_glb_options o;
    e3g_glb_options_default(&o);
    o.compression = E3G_GLB_NONE;
    void *buf;
    size_t n;
    e3g_err err;
    assert_int_equal(e3g_glb_serialize(g, &o, &buf, &n, &err), 0);
    glb f;
    parse_glb(buf, n, &f);
    int64_t cnt;
    int nc;
    const float *rot = float_attr(&f, "KHR_gaussian_splatting:ROTATION", &cnt, &nc);
    const float *sc = float_attr(&f, "KHR_gaussian_splatting:SCALE", &cnt, &nc);
    for (int i = 0; i < 64; i++) {
        const float q[4] = {rot[i * 4 + 3], rot[i * 4], rot[i * 4 + 1], rot[i * 4 + 2]};
        t_assert_close_rel(t_qnorm(q), 1.0, 1e-6);
        float R[9];
        e3g_quat_to_matrix(q, R);
        int m = 0;
        for (int a = 0; a < 3; a++)
            for (int b = a; b < 3; b++) {
                double v = 0;
                for (int k = 0; k < 3; k++)
                    v += (double)R[a * 3 + k] * sc[i * 3 + k] * sc[i * 3 + k] * R[b * 3 + k];
                assert_float_equal(v, g->cov3[i * 6 + m], 1e-5 * 0.0025 + 1e-4 * fabs(g->cov3[i * 6 + m]));
                m++;
            }
    }
    json_decref(f.json);
    free(buf);
    e3g_gaussians_free(g);
    e3g_gaussians_free(src);
}

static void test_deterministic(void **state)
{
    (void)state;
    e3g_gaussians *g = random_set(500, 4);
    for (int c = 0; c < 4; c++) {
        e3g_glb_options o;
        e3g_glb_options_default(&o);
        o.compression = (e3g_glb_compression)c;
        void *a, *b;
        size_t na, nb;
        e3g_err err;
        assert_int_equal(e3g_glb_serialize(g, &o, &a, &na, &err), 0);
        assert_int_equal(e3g_glb_serialize(g, &o, &b, &nb, &err), 0);
        assert_int_equal(na, nb);
        assert_memory_equal(a, b, na);
        free(a);
        free(b);
    }
    e3g_gaussians_free(g);
}

/* ---- top-4 weights against a brute force ---- */

static void test_top4(void **state)
{
    (void)state;
    enum { N = 200, NJ = 55 };
    t_rng r = {7};
    float *w = malloc(N * NJ * sizeof(float));
    for (int i = 0; i < N * NJ; i++) w[i] = t_urand(&r) < 0.8 ? 0.0f : (float)t_urand(&r);
    for (int i = 0; i < N; i++) w[i * NJ + 3] += 1e-3f;
    w[5 * NJ + 10] = w[5 * NJ + 20] = 5.0f;  /* a tie: the lower joint first */
    uint16_t j[N * 4];
    float wt[N * 4];
    e3g_err err;
    assert_int_equal(e3g_glb_top4(w, N, NJ, j, wt, &err), 0);
    for (int i = 0; i < N; i++) {
        int used[NJ] = {0};
        double sum = 0, kept = 0;
        for (int k = 0; k < 4; k++) {
            int best = -1;  /* brute force: the k-th largest positive weight, lowest index on ties */
            for (int a = 0; a < NJ; a++)
                if (!used[a] && w[i * NJ + a] > 0 && (best < 0 || w[i * NJ + a] > w[i * NJ + best]))
                    best = a;
            if (best < 0) {
                assert_int_equal(j[i * 4 + k], 0);
                assert_float_equal(wt[i * 4 + k], 0, 0);
                continue;
            }
            used[best] = 1;
            kept += w[i * NJ + best];
            assert_int_equal(j[i * 4 + k], best);
        }
        for (int k = 0; k < 4; k++) sum += wt[i * 4 + k];
        assert_float_equal(sum, 1.0, 1e-6);
        for (int k = 0; k < 4; k++)
            if (wt[i * 4 + k] > 0) assert_float_equal(wt[i * 4 + k], w[i * NJ + j[i * 4 + k]] / kept, 1e-6);
    }
    assert_int_equal(j[5 * 4], 10);
    assert_int_equal(j[5 * 4 + 1], 20);
    w[7 * NJ + 3] = 0;
    for (int a = 0; a < NJ; a++) w[7 * NJ + a] = 0;
    assert_int_equal(e3g_glb_top4(w, N, NJ, j, wt, &err), -1);
    t_assert_msg(&err, "row 7", "no positive weight");
    free(w);
}

/* ---- bad input: an error naming the problem, and no file ---- */

static void expect_fail(const e3g_gaussians *g, const e3g_glb_options *o, const char *a,
                        const char *b)
{
    const char *path = t_path(g_dir, "bad.glb");
    e3g_err err = {{0}};
    assert_int_equal(e3g_glb_save(path, g, o, &err), -1);
    t_assert_msg(&err, a, b);
    t_assert_msg(&err, path, NULL);
    assert_int_equal(t_count_entries(g_dir), 0);  /* neither the file nor a temporary */
}

/* meshopt POSITION at b bits: unsigned short normalised holding right-aligned integers 0..2^b - 1
 * (the accessor's max reaches 2^b - 1 on the widest axis), the node scale carrying the grid, so
 * world = T + S q / 65535 is within E / (2 (2^b - 1)) of the input (E: largest bbox extent, here
 * above every Gaussian scale), and the compressed view shrinks with b on an ordered set: the
 * property the layout exists for (the top b bits of 16, the old layout, gave ~the same size at
 * every b). Decoded with meshoptimizer's own decoder. */
static void test_meshopt_positions(void **state)
{
    (void)state;
    const int64_t n = 4000;
    e3g_gaussians *g = random_set(n, 21);
    double lo[3] = {HUGE_VAL, HUGE_VAL, HUGE_VAL}, hi[3] = {-HUGE_VAL, -HUGE_VAL, -HUGE_VAL};
    for (int64_t i = 0; i < n; i++) {  /* a helix, in order: neighbours are close */
        const double t = 12.0 * (double)i / (double)n;
        const double p[3] = {0.4 * cos(t), 1.7 * (double)i / (double)n - 0.2, 0.3 * sin(t)};
        for (int k = 0; k < 3; k++) {
            g->pos[i * 3 + k] = (float)p[k];
            lo[k] = fmin(lo[k], g->pos[i * 3 + k]);
            hi[k] = fmax(hi[k], g->pos[i * 3 + k]);
        }
    }
    const double E = fmax(hi[0] - lo[0], fmax(hi[1] - lo[1], hi[2] - lo[2]));
    const int bits[] = {16, 12, 10, 8};
    size_t prev_len = 0, len16 = 0;
    for (size_t c = 0; c < E3G_ARRAY_LEN(bits); c++) {
        const int b = bits[c];
        e3g_glb_options o;
        e3g_glb_options_default(&o);
        o.position_bits = b;
        void *buf;
        size_t nb;
        e3g_err err;
        assert_int_equal(e3g_glb_serialize(g, &o, &buf, &nb, &err), 0);
        glb f;
        parse_glb(buf, nb, &f);
        json_t *prim = json_array_get(json_object_get(json_array_get(json_object_get(f.json,
                                      "meshes"), 0), "primitives"), 0);
        json_t *acc = json_array_get(json_object_get(f.json, "accessors"), (size_t)
                                     json_integer_value(json_object_get(json_object_get(prim,
                                     "attributes"), "POSITION")));
        assert_int_equal(json_integer_value(json_object_get(acc, "componentType")), 5123);
        assert_true(json_is_true(json_object_get(acc, "normalized")));
        double amax = 0;
        for (int k = 0; k < 3; k++)
            amax = fmax(amax, json_number_value(json_array_get(json_object_get(acc, "max"),
                                                               (size_t)k)));
        assert_true(amax == (double)((1 << b) - 1));
        json_t *mo = json_object_get(json_object_get(json_array_get(json_object_get(f.json,
                                     "bufferViews"), (size_t)json_integer_value(json_object_get(
                                     acc, "bufferView"))), "extensions"), "EXT_meshopt_compression");
        assert_non_null(mo);
        const size_t off = (size_t)json_integer_value(json_object_get(mo, "byteOffset"));
        const size_t len = (size_t)json_integer_value(json_object_get(mo, "byteLength"));
        assert_int_equal(json_integer_value(json_object_get(mo, "byteStride")), 8);
        assert_true(off + len <= f.nbin);
        uint16_t *q = malloc((size_t)n * 8);
        assert_int_equal(meshopt_decodeVertexBuffer(q, (size_t)n, 8, f.bin + off, len), 0);
        json_t *node = json_array_get(json_object_get(f.json, "nodes"), 0);
        double T[3], S = json_number_value(json_array_get(json_object_get(node, "scale"), 0));
        for (int k = 0; k < 3; k++)
            T[k] = json_number_value(json_array_get(json_object_get(node, "translation"),
                                                    (size_t)k));
        const double bound = E / (2.0 * ((1 << b) - 1)) + 1e-6;
        double worst = 0;
        int top = 0;
        for (int64_t i = 0; i < n; i++)
            for (int k = 0; k < 3; k++) {
                const uint16_t v = q[i * 4 + k];
                assert_true(v < (1 << b));
                top = top > v ? top : v;
                worst = fmax(worst, fabs(T[k] + S * v / 65535.0 - g->pos[i * 3 + k]));
            }
        assert_int_equal(top, (1 << b) - 1);
        if (worst > bound)
            fail_msg("%d bits: position error %.3g > %.3g", b, worst, bound);
        /* fewer bits, a smaller stream, and 10 bits under 40 % of 16 (the old layout, the top
         * b bits of 16, gave 71 % on this helix: its low byte stayed noisy) */
        if (prev_len && !(len < prev_len))
            fail_msg("%d bits: POSITION stream %zu B, not below %d bits' %zu B", b, len,
                     bits[c - 1], prev_len);
        if (b == 16) len16 = len;
        if (b == 10 && !(len <= 0.4 * (double)len16))
            fail_msg("10 bits: POSITION stream %zu B, above 40 %% of 16 bits' %zu B", len, len16);
        print_message("meshopt POSITION %2d bits: %.2f B per Gaussian, error %.3g <= %.3g\n", b,
                      (double)len / (double)n, worst, bound);
        prev_len = len;
        free(q);
        json_decref(f.json);
        free(buf);
    }
    e3g_gaussians_free(g);
}

static void test_bad_gaussians(void **state)
{
    (void)state;
    e3g_glb_options o;
    e3g_glb_options_default(&o);
    e3g_gaussians *g = random_set(20, 5);
    e3g_gaussians empty = {0};
    expect_fail(&empty, &o, "expected 1..", "got 0");
    expect_fail(NULL, &o, "expected 1..", NULL);
    struct { float *p; int idx; float v; const char *a, *b; } cases[] = {
        {g->pos, 3 * 7 + 1, NAN, "position of Gaussian 7", "not finite"},
        {g->rot, 4 * 2, INFINITY, "rotation of Gaussian 2", "not finite"},
        {g->scale, 3 * 4, NAN, "scale of Gaussian 4", "not finite"},
        {g->scale, 3 * 5 + 2, -0.01f, "scale of Gaussian 5", ">= 0"},
        {g->opacity, 9, NAN, "opacity of Gaussian 9", "not finite"},
        {g->opacity, 11, 1.5f, "opacity of Gaussian 11", "0..1"},
        {g->rgb, 3 * 13, -INFINITY, "colour of Gaussian 13", "not finite"}};
    for (int c = 0; c < 4; c++) {  /* every compression checks the same way */
        o.compression = (e3g_glb_compression)c;
        for (size_t k = 0; k < E3G_ARRAY_LEN(cases); k++) {
            const float keep = cases[k].p[cases[k].idx];
            cases[k].p[cases[k].idx] = cases[k].v;
            expect_fail(g, &o, cases[k].a, cases[k].b);
            cases[k].p[cases[k].idx] = keep;
        }
    }
    o.compression = E3G_GLB_MESHOPT;
    float keep[4];
    memcpy(keep, g->rot + 4 * 6, sizeof keep);
    memset(g->rot + 4 * 6, 0, sizeof keep);
    expect_fail(g, &o, "rotation of Gaussian 6", "zero quaternion");
    memcpy(g->rot + 4 * 6, keep, sizeof keep);
    g->sh_rest_count = 7;
    expect_fail(g, &o, "sh_rest_count 7", "0, 9, 24 or 45");
    g->sh_rest_count = 0;
    e3g_gaussians_free(g);
}

static void test_bad_options_and_paths(void **state)
{
    (void)state;
    e3g_gaussians *g = random_set(20, 6);
    e3g_glb_options o;
    e3g_glb_options_default(&o);
    o.rotation_bits = 3;
    expect_fail(g, &o, "rotation 3", "out of range");
    e3g_glb_options_default(&o);
    o.draco_generic_bits = 31;
    expect_fail(g, &o, "draco bits", "1..30");
    e3g_glb_options_default(&o);
    o.color_space = "srgb\"}";
    expect_fail(g, &o, "colorSpace", "letters");

    /* unwritable: a parent that is a regular file; the message names the path */
    e3g_glb_options_default(&o);
    char file[128], path[160];
    snprintf(file, sizeof file, "%s/plainfile", g_dir);
    FILE *fp = fopen(file, "w");
    assert_non_null(fp);
    fclose(fp);
    snprintf(path, sizeof path, "%s/sub/x.glb", file);
    e3g_err err;
    assert_int_equal(e3g_glb_save(path, g, &o, &err), -1);
    t_assert_msg(&err, file, NULL);
    assert_int_equal(t_count_entries(g_dir), 1);
    remove(file);
    assert_int_equal(t_count_entries(g_dir), 0);
    e3g_gaussians_free(g);
}

static void test_bad_skin(void **state)
{
    (void)state;
    e3g_gaussians *g = random_set(10, 8);
    int parents[3] = {-1, 0, 1};
    float bind[48] = {0};
    for (int j = 0; j < 3; j++)
        for (int k = 0; k < 4; k++) bind[j * 16 + k * 5] = 1;
    uint16_t joints[40] = {0};
    float weights[40];
    for (int i = 0; i < 40; i++) weights[i] = i % 4 == 0 ? 1.0f : 0.0f;
    e3g_glb_skin sk = {.n_joints = 3, .parents = parents, .bind_world = bind, .joints = joints,
                       .weights = weights};
    e3g_glb_options o;
    e3g_glb_options_default(&o);
    o.skin = &sk;
    const char *path = t_path(g_dir, "ok.glb");
    e3g_err err;
    assert_int_equal(e3g_glb_save(path, g, &o, &err), 0);  /* the baseline is valid */
    remove(path);
    parents[2] = 2;
    expect_fail(g, &o, "parents[2] = 2", "earlier joint");
    parents[2] = 1;
    bind[16 + 1] = 0.5f;  /* joint 1 sheared */
    expect_fail(g, &o, "bind_world[1]", "rigid");
    bind[16 + 1] = 0;
    joints[4 * 3 + 0] = 3;
    expect_fail(g, &o, "joints[3][0] = 3", "< 3 joints");
    joints[4 * 3 + 0] = 0;
    weights[4 * 5] = 0;
    expect_fail(g, &o, "weights[5]", "all four are 0");
    weights[4 * 5] = -1;
    expect_fail(g, &o, "weights[5][0] = -1", ">= 0");
    weights[4 * 5] = 1;
    sk.body_nv = 3;
    expect_fail(g, &o, "body mesh", "both 0 or both > 0");
    e3g_gaussians_free(g);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_names),
        cmocka_unit_test(test_container),
        cmocka_unit_test(test_float_values),
        cmocka_unit_test(test_cov3_only),
        cmocka_unit_test(test_spz),
        cmocka_unit_test(test_deterministic),
        cmocka_unit_test(test_top4),
        cmocka_unit_test(test_meshopt_positions),
        cmocka_unit_test(test_bad_gaussians),
        cmocka_unit_test(test_bad_options_and_paths),
        cmocka_unit_test(test_bad_skin),
    };
    return cmocka_run_group_tests(tests, group_setup, group_teardown);
}

/* glb_fixture.c — writes the .glb files that test_glb.sh hands to third-party code (the Khronos
 * validator, three.js's meshopt decoder, npm draco3d, npm spz-js and Niantic's SPZ library):
 * random Gaussians (seeded), every compression, plain and skinned (a small joint chain, top-4
 * weights, a Draco body mesh), plus the inputs as raw float32 arrays and a manifest the checker
 * reads.
 *   glb_fixture OUTDIR [N]       files + OUTDIR/manifest.json
 *   glb_fixture --sizes N [coherent]  prints "glb_<compression>_bytes_per_gaussian: X B" lines
 *                                (random Gaussians, or ordered ones on a cylinder)
 * Test code: not part of the pipeline. */
#include "glb.h"
#include "testutil.h"
#include "fsutil.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define NJ 5

static e3g_gaussians *random_gaussians(int64_t n, int sh_rest, uint64_t seed)
{
    t_rng r;
    t_rng_seed(&r, seed);
    e3g_gaussians *g = e3g_gaussians_alloc(n);
    for (int64_t i = 0; i < n; i++) {
        g->pos[i * 3 + 0] = (float)t_urange(&r, -0.5, 0.5);
        g->pos[i * 3 + 1] = (float)t_urange(&r, 0.0, 1.8);
        g->pos[i * 3 + 2] = (float)t_urange(&r, -0.3, 0.3);
        for (int k = 0; k < 3; k++) g->scale[i * 3 + k] = (float)exp(t_urange(&r, log(1e-3), log(3e-2)));
        float q[4];
        do t_random_quat(&r, q); while (t_qnorm(q) < 0.1);
        const double nq = t_qnorm(q);
        for (int k = 0; k < 4; k++) g->rot[i * 4 + k] = (float)(q[k] / nq);
        g->opacity[i] = (float)t_urand(&r);
        /* a few colours outside 0..1: SH keeps them, COLOR_0 clamps */
        for (int k = 0; k < 3; k++) g->rgb[i * 3 + k] = (float)t_urange(&r, -0.05, 1.05);
    }
    if (sh_rest) {
        g->sh_rest_count = sh_rest;
        g->sh_rest = e3g_malloc((size_t)n * sh_rest * sizeof(float));
        for (int64_t i = 0; i < n * sh_rest; i++) g->sh_rest[i] = (float)t_urange(&r, -0.3, 0.3);
    }
    return g;
}

/* A 5-joint chain up the y axis, each joint turned a little about z (so the bind pose is not
 * the identity), dense random weights reduced with e3g_glb_top4, and a small body: a strip of
 * triangles. */
typedef struct skin_data {
    int parents[NJ];
    float bind[NJ * 16];
    uint16_t *joints;
    float *weights;
    float body_pos[40 * 3];
    uint32_t body_faces[38 * 3];
    uint16_t body_joints[40 * 4];
    float body_weights[40 * 4];
} skin_data;

static void make_skin(skin_data *sd, int64_t n, e3g_glb_skin *sk)
{
    t_rng r;
    t_rng_seed(&r, 99);
    double G[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
    for (int j = 0; j < NJ; j++) {
        sd->parents[j] = j - 1;
        const double a = 0.1 * (j + 1), c = cos(a), s = sin(a);
        const double L[16] = {c, -s, 0, 0.05 * j, s, c, 0, j ? 0.4 : 0.1, 0, 0, 1, 0, 0, 0, 0, 1};
        double W[16];
        for (int i = 0; i < 4; i++)
            for (int k = 0; k < 4; k++) {
                double v = 0;
                for (int m = 0; m < 4; m++) v += G[i * 4 + m] * L[m * 4 + k];
                W[i * 4 + k] = v;
            }
        memcpy(G, W, sizeof G);
        for (int i = 0; i < 16; i++) sd->bind[j * 16 + i] = (float)G[i];
    }
    float *dense = e3g_malloc((size_t)n * NJ * sizeof(float));
    for (int64_t i = 0; i < n * NJ; i++) dense[i] = t_urand(&r) < 0.3 ? 0.0f : (float)t_urand(&r);
    for (int64_t i = 0; i < n; i++) dense[i * NJ + (i % NJ)] += 0.01f;  /* no all-zero row */
    sd->joints = e3g_malloc((size_t)n * 4 * sizeof(uint16_t));
    sd->weights = e3g_malloc((size_t)n * 4 * sizeof(float));
    e3g_err err;
    if (e3g_glb_top4(dense, n, NJ, sd->joints, sd->weights, &err) < 0) {
        fprintf(stderr, "glb_fixture: %s\n", err.msg);
        exit(1);
    }
    free(dense);
    for (int v = 0; v < 40; v++) {
        sd->body_pos[v * 3 + 0] = (float)((v % 2) * 0.2 - 0.1);
        sd->body_pos[v * 3 + 1] = (float)((v / 2) * 0.09);
        sd->body_pos[v * 3 + 2] = (float)(0.05 * sin(v));
        const int j = (v / 2) * NJ / 20;
        for (int k = 0; k < 4; k++) {
            sd->body_joints[v * 4 + k] = (uint16_t)((j + k) % NJ);
            sd->body_weights[v * 4 + k] = k == 0 ? 0.7f : 0.1f;
        }
    }
    for (int f = 0; f < 38; f++) {
        const uint32_t a = (uint32_t)f;
        sd->body_faces[f * 3 + 0] = a;
        sd->body_faces[f * 3 + 1] = f % 2 ? a + 2 : a + 1;
        sd->body_faces[f * 3 + 2] = f % 2 ? a + 1 : a + 2;
    }
    *sk = (e3g_glb_skin){.n_joints = NJ, .parents = sd->parents, .bind_world = sd->bind,
                         .joints = sd->joints, .weights = sd->weights, .body_nv = 40,
                         .body_nf = 38, .body_pos = sd->body_pos, .body_faces = sd->body_faces,
                         .body_joints = sd->body_joints, .body_weights = sd->body_weights};
}

static void write_raw(const char *dir, const char *name, const void *p, size_t n)
{
    e3g_err err;
    if (e3g_write_file_atomic(t_path(dir, name), p, n, &err) < 0) {
        fprintf(stderr, "glb_fixture: %s\n", err.msg);
        exit(1);
    }
}

/* Gaussians in scan order on a cylinder (an avatar-sized surface), with smoothly varying
 * attributes and small noise: what spatially coherent data does to the compressed sizes. */
static e3g_gaussians *coherent_gaussians(int64_t n)
{
    t_rng r;
    t_rng_seed(&r, 5);
    e3g_gaussians *g = e3g_gaussians_alloc(n);
    const int64_t ring = (int64_t)sqrt((double)n) + 1;
    for (int64_t i = 0; i < n; i++) {
        const double a = 2 * M_PI * (double)(i % ring) / (double)ring, y = 1.8 * (double)(i / ring) / (double)ring;
        g->pos[i * 3 + 0] = (float)(0.2 * cos(a) + t_urange(&r, -1e-3, 1e-3));
        g->pos[i * 3 + 1] = (float)y;
        g->pos[i * 3 + 2] = (float)(0.2 * sin(a) + t_urange(&r, -1e-3, 1e-3));
        for (int k = 0; k < 3; k++)
            g->scale[i * 3 + k] = (float)((k == 2 ? 0.001 : 0.006) * (1 + 0.1 * sin(3 * a + y)) * (1 + t_urange(&r, -0.05, 0.05)));
        const float q[4] = {(float)cos(a / 2), 0, (float)sin(a / 2), 0};  /* facing outwards */
        memcpy(g->rot + i * 4, q, sizeof q);
        g->opacity[i] = (float)(0.95 + t_urange(&r, -0.04, 0.04));
        for (int k = 0; k < 3; k++)
            g->rgb[i * 3 + k] = (float)(0.5 + 0.3 * sin(2 * a + k + 4 * y) + t_urange(&r, -0.01, 0.01));
    }
    return g;
}

static int sizes(int64_t n, int coherent)
{
    e3g_gaussians *g = coherent ? coherent_gaussians(n) : random_gaussians(n, 0, 1);
    for (int c = 0; c <= E3G_GLB_SPZ; c++) {
        for (int fb = 1; fb >= 0; fb--) {
            e3g_glb_options o;
            e3g_glb_options_default(&o);
            o.compression = (e3g_glb_compression)c;
            o.color_fallback = fb;
            void *buf;
            size_t len;
            e3g_err err;
            if (e3g_glb_serialize(g, &o, &buf, &len, &err) < 0) {
                fprintf(stderr, "glb_fixture: %s\n", err.msg);
                return 1;
            }
            printf("glb_%s%s%s_bytes_per_gaussian: %.2f B\n", coherent ? "coherent_" : "",
                   e3g_glb_compression_name(o.compression), fb ? "" : "_no_color0",
                   (double)len / (double)n);
            free(buf);
        }
    }
    e3g_gaussians_free(g);
    return 0;
}

int main(int argc, char **argv)
{
    if (argc >= 3 && strcmp(argv[1], "--sizes") == 0)
        return sizes(atoll(argv[2]), argc > 3 && strcmp(argv[3], "coherent") == 0);
    if (argc < 2) {
        fprintf(stderr, "usage: glb_fixture OUTDIR [N] | --sizes N\n");
        return 2;
    }
    const char *dir = argv[1];
    const int64_t n = argc > 2 ? atoll(argv[2]) : 2000;
    e3g_gaussians *g = random_gaussians(n, 0, 1);
    e3g_gaussians *g3 = random_gaussians(n, 9, 2);
    skin_data sd;
    e3g_glb_skin sk;
    make_skin(&sd, n, &sk);

    write_raw(dir, "pos.f32", g->pos, (size_t)n * 12);
    write_raw(dir, "rot.f32", g->rot, (size_t)n * 16);
    write_raw(dir, "scale.f32", g->scale, (size_t)n * 12);
    write_raw(dir, "opacity.f32", g->opacity, (size_t)n * 4);
    write_raw(dir, "rgb.f32", g->rgb, (size_t)n * 12);
    write_raw(dir, "sh_rest.f32", g3->sh_rest, (size_t)n * 9 * 4);
    write_raw(dir, "pos3.f32", g3->pos, (size_t)n * 12);
    write_raw(dir, "rot3.f32", g3->rot, (size_t)n * 16);
    write_raw(dir, "scale3.f32", g3->scale, (size_t)n * 12);
    write_raw(dir, "opacity3.f32", g3->opacity, (size_t)n * 4);
    write_raw(dir, "rgb3.f32", g3->rgb, (size_t)n * 12);
    write_raw(dir, "joints.u16", sd.joints, (size_t)n * 8);
    write_raw(dir, "weights.f32", sd.weights, (size_t)n * 16);
    write_raw(dir, "bind.f32", sd.bind, sizeof sd.bind);
    write_raw(dir, "body_pos.f32", sd.body_pos, sizeof sd.body_pos);

    char manifest[8192];
    int w = snprintf(manifest, sizeof manifest, "{\"n\":%lld,\"joints\":%d,\"body_nv\":40,"
                     "\"body_nf\":38,\"files\":[", (long long)n, NJ);
    int first = 1;
    for (int c = 0; c <= E3G_GLB_SPZ; c++)
        for (int variant = 0; variant < 3; variant++) {
            e3g_glb_options o;
            e3g_glb_options_default(&o);
            o.compression = (e3g_glb_compression)c;
            const char *vname = variant == 0 ? "plain" : variant == 1 ? "skinned" : "sh1";
            /* plain and sh1: the documented defaults; skinned: explicit, coarser bits */
            int pb = 16, rb = 10, sb = 8, hb = 8, dpb = 16, dgb = 10;
            if (variant == 1) {
                o.skin = &sk;
                o.position_bits = pb = 11;
                o.rotation_bits = rb = 9;
                o.scale_bits = sb = 7;
                o.sh_bits = hb = 7;
                o.draco_position_bits = dpb = 14;
                o.draco_generic_bits = dgb = 9;
            }
            char name[64];
            snprintf(name, sizeof name, "%s_%s.glb", e3g_glb_compression_name(o.compression),
                     vname);
            e3g_err err;
            if (e3g_glb_save(t_path(dir, name), variant == 2 ? g3 : g, &o, &err) < 0) {
                fprintf(stderr, "glb_fixture: %s\n", err.msg);
                return 1;
            }
            w += snprintf(manifest + w, sizeof manifest - (size_t)w,
                          "%s{\"file\":\"%s\",\"compression\":\"%s\",\"variant\":\"%s\","
                          "\"position_bits\":%d,\"rotation_bits\":%d,\"scale_bits\":%d,"
                          "\"sh_bits\":%d,\"draco_position_bits\":%d,\"draco_generic_bits\":%d}",
                          first ? "" : ",", name, e3g_glb_compression_name(o.compression), vname,
                          pb, rb, sb, hb, dpb, dgb);
            first = 0;
        }
    snprintf(manifest + w, sizeof manifest - (size_t)w, "]}\n");
    write_raw(dir, "manifest.json", manifest, strlen(manifest));
    free(sd.joints);
    free(sd.weights);
    e3g_gaussians_free(g);
    e3g_gaussians_free(g3);
    return 0;
}

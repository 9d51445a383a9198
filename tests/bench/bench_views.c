/* bench_views.c — the views stage on one textured identity of >= 100k triangles: the synthetic
 * body subdivided twice (subdiv/dense.h, linear) and centred on the origin, with a procedural
 * 1024^2 texture. Times the 54 views (18 x 3) at 512^2 with 2x2 antialiasing (4 rays per pixel)
 * on all threads, and, as the baseline in the same process, the same renderer on one thread over
 * a subset of the views (the ratio is the parallel speedup). Also one whole identity (OBJ + PNG
 * load, renders, PNG + cameras.json writes) through e3g_views_identity, with its loading and
 * PNG-writing parts timed on their own.
 * Prints `name: value unit` lines. E3G_BENCH_VIEWS overrides the number of views timed. */
#include "views.h"
#include "image.h"
#include "log.h"
#include "dense_build.h"
#include "synth_body.h"
#include "threads.h"

#include <ftw.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

enum { RES = 512, TEX = 1024 };

static int die(const e3g_err *err)
{
    fprintf(stderr, "bench_views: %s\n", err->msg);
    return 1;
}

/* The dense body as a textured mesh, moved so its bounding box is centred on the origin. */
static e3g_mesh *body_mesh(e3g_err *err)
{
    e3g_synth_opts so;
    e3g_synth_opts_default(&so);
    e3g_body *b = NULL;
    if (e3g_synth_body_build(&so, &b, err) != 0)
        return NULL;
    e3g_dense_opts o;
    e3g_dense_opts_default(&o);
    o.level = 2;
    o.posedirs = 0;
    o.num_betas = o.num_expression = 0;
    e3g_dense *d = NULL;
    int rc = e3g_dense_build(b, &o, &d, err);
    e3g_body_free(b);
    if (rc != 0)
        return NULL;
    e3g_mesh *m = e3g_mesh_alloc(d->nv, d->nf, d->nuv);
    double lo[3] = {1e30, 1e30, 1e30}, hi[3] = {-1e30, -1e30, -1e30};
    for (int v = 0; v < d->nv; v++)
        for (int k = 0; k < 3; k++) {
            lo[k] = fmin(lo[k], d->vertices[3 * v + k]);
            hi[k] = fmax(hi[k], d->vertices[3 * v + k]);
        }
    for (int v = 0; v < d->nv; v++)
        for (int k = 0; k < 3; k++)
            m->verts[3 * v + k] = d->vertices[3 * v + k] - 0.5 * (lo[k] + hi[k]);
    memcpy(m->faces, d->faces, sizeof(int32_t) * 3 * d->nf);
    memcpy(m->uv, d->uv, sizeof(double) * 2 * d->nuv);
    memcpy(m->uv_faces, d->uv_faces, sizeof(int32_t) * 3 * d->nf);
    e3g_dense_free(d);
    return m;
}

/* Stripes and a checker of smooth colours: every texel differs, as a real scan texture does. */
static float *procedural_texture(void)
{
    float *rgb = malloc(sizeof(float) * TEX * TEX * 3);
    for (int j = 0; j < TEX; j++)
        for (int i = 0; i < TEX; i++) {
            float *p = rgb + 3 * ((size_t)j * TEX + i);
            int check = ((i / 32) + (j / 32)) & 1;
            p[0] = 0.5f + 0.4f * sinf(i * 0.05f);
            p[1] = check ? 0.8f : 0.3f;
            p[2] = 0.5f + 0.4f * cosf(j * 0.07f);
        }
    return rgb;
}

/* Renders views [0, nviews) of the 54 and returns rays per second. */
static double time_views(e3g_views_renderer *r, const e3g_views_opts *o, int nviews, float *rgba,
                         double *seconds, e3g_err *err)
{
    int64_t rays = 0;
    double t = e3g_now();
    for (int k = 0; k < nviews; k++) {
        e3g_camera cam;
        int a = k % o->azimuths, e = (k / o->azimuths) % o->elevations;
        if (e3g_views_camera(o, a, e, &cam, err) != 0 ||
            e3g_views_render(r, &cam, o->shading, o->antialias, rgba, &rays, err) != 0)
            return -1;
    }
    *seconds = e3g_now() - t;
    return (double)rays / *seconds;
}

/* OBJ + MTL + PNG + smplx.json of the body under dir/body/, written plainly. */
static int write_scan(const char *dir, const e3g_mesh *m, const float *tex, e3g_err *err)
{
    char path[512];
    snprintf(path, sizeof path, "%s/body", dir);
    mkdir(path, 0777);
    snprintf(path, sizeof path, "%s/body/mesh.obj", dir);
    FILE *f = fopen(path, "w");
    if (!f)
        return e3g_fail(err, "%s: cannot write", path);
    fprintf(f, "mtllib mesh.mtl\nusemtl m0\n");
    for (int v = 0; v < m->nv; v++)
        fprintf(f, "v %.9g %.9g %.9g\n", m->verts[3 * v], m->verts[3 * v + 1], m->verts[3 * v + 2]);
    for (int t = 0; t < m->nuv; t++)
        fprintf(f, "vt %.9g %.9g\n", m->uv[2 * t], m->uv[2 * t + 1]);
    for (int q = 0; q < m->nf; q++) {
        const int32_t *c = m->faces + 3 * q, *u = m->uv_faces + 3 * q;
        fprintf(f, "f %d/%d %d/%d %d/%d\n", c[0] + 1, u[0] + 1, c[1] + 1, u[1] + 1, c[2] + 1,
                u[2] + 1);
    }
    fclose(f);
    snprintf(path, sizeof path, "%s/body/mesh.mtl", dir);
    f = fopen(path, "w");
    if (!f)
        return e3g_fail(err, "%s: cannot write", path);
    fprintf(f, "newmtl m0\nmap_Kd texture.png\n");
    fclose(f);
    snprintf(path, sizeof path, "%s/body/smplx.json", dir);
    f = fopen(path, "w");
    if (!f)
        return e3g_fail(err, "%s: cannot write", path);
    fprintf(f, "{\"params_123\": [");
    for (int i = 0; i < 123; i++)
        fprintf(f, "%s0", i ? ", " : "");
    fprintf(f, "]}\n");
    fclose(f);
    snprintf(path, sizeof path, "%s/body/texture.png", dir);
    return e3g_image_write(path, tex, TEX, TEX, 3, err);
}

static int rm_entry(const char *path, const struct stat *st, int flag, struct FTW *ftw)
{
    (void)st, (void)flag, (void)ftw;
    return remove(path);
}

int main(void)
{
    e3g_err err = {{0}};
    e3g_mesh *m = body_mesh(&err);
    if (!m)
        return die(&err);
    float *texrgb = procedural_texture();
    e3g_views_texture *tex = e3g_views_texture_new(TEX, TEX, texrgb);
    e3g_views_renderer *r = e3g_views_renderer_new(&err);
    if (!r || e3g_views_renderer_set(r, m, tex, &err) != 0)
        return die(&err);
    e3g_views_opts o;
    e3g_views_opts_default(&o);
    o.resolution = RES;
    int nviews = o.azimuths * o.elevations;
    const char *env = getenv("E3G_BENCH_VIEWS");
    if (env && atoi(env) > 0)
        nviews = atoi(env);
    int nbase = nviews < 6 ? nviews : 6;
    printf("views_mesh_triangles: %d\n", m->nf);
    printf("views_threads: %d\n", e3g_threads_get());
    float *rgba = malloc(sizeof(float) * RES * RES * 4);
    double secs, secs1;
    double rate = time_views(r, &o, nviews, rgba, &secs, &err);
    if (rate < 0)
        return die(&err);
    int threads = e3g_threads_get();
    e3g_threads_set(1);
    double rate1 = time_views(r, &o, nbase, rgba, &secs1, &err);
    e3g_threads_set(threads);
    if (rate1 < 0)
        return die(&err);
    printf("views_rays_per_s: %.2f Mrays/s\n", rate / 1e6);
    printf("views_render_s_per_identity: %.2f s\n", secs * (o.azimuths * o.elevations) / nviews);
    printf("views_rays_per_s_1thread: %.2f Mrays/s\n", rate1 / 1e6);
    printf("views_parallel_speedup: %.2f x\n", rate / rate1);

    /* One whole identity from files, as the stage runs it. */
    char dir[] = "/tmp/e3g-bench-views.XXXXXX";
    if (!mkdtemp(dir))
        return 1;
    char scan[600], out[600];
    snprintf(scan, sizeof scan, "%s/body", dir);
    snprintf(out, sizeof out, "%s/views", dir);
    mkdir(out, 0777);
    if (write_scan(dir, m, texrgb, &err) != 0)
        return die(&err);
    /* Loading alone, to split the identity's time. */
    char path[700];
    snprintf(path, sizeof path, "%s/mesh.obj", scan);
    e3g_mesh *loaded = NULL;
    double t = e3g_now();
    if (e3g_mesh_load(path, &loaded, &err) != 0)
        return die(&err);
    printf("views_obj_load_s: %.2f s\n", e3g_now() - t);
    e3g_mesh_free(loaded);
    snprintf(path, sizeof path, "%s/texture.png", scan);
    e3g_views_texture *t2 = NULL;
    t = e3g_now();
    if (e3g_views_texture_load(path, &t2, &err) != 0)
        return die(&err);
    printf("views_texture_load_s: %.2f s\n", e3g_now() - t);
    e3g_views_texture_free(t2);
    t = e3g_now();
    for (int k = 0; k < 6; k++) {
        snprintf(path, sizeof path, "%s/png%d.png", dir, k);
        if (e3g_image_write(path, rgba, RES, RES, 4, &err) != 0)
            return die(&err);
    }
    printf("views_png_write_s: %.3f s\n", (e3g_now() - t) / 6);
    t = e3g_now();
    if (e3g_views_identity(r, scan, "body", out, &o, NULL, &err) != 0)
        return die(&err);
    printf("views_s_per_identity: %.2f s\n", e3g_now() - t);
    nftw(dir, rm_entry, 16, FTW_DEPTH | FTW_PHYS);
    free(rgba);
    e3g_views_renderer_free(r);
    e3g_views_texture_free(tex);
    free(texrgb);
    e3g_mesh_free(m);
    return 0;
}

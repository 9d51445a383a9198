/* views.c — multi-view rendering of one textured scan: the fixed camera rig, bilinear texture
 * lookup, unlit or Lambert shading of Embree hits (core/geom/meshrender.h e3g_meshrender_trace; the
 * shading is ours because meshrender's clay look is not the dataset's), 2x2 antialiasing, and
 * one identity's PNGs + cameras.json (through core/image/viewset.h, which owns that file's
 * layout) written through a temporary folder. Does not load meshes
 * (core/mesh/mesh.h) or split identities across processes (views_shard.c). Output is identical for any
 * thread count: every pixel depends only on its own samples, summed in a fixed order. */
#include "views.h"

#include "fsutil.h"
#include "image.h"
#include "json_util.h"
#include "meshrender.h"
#include "normals.h"
#include "threads.h"
#include "viewset.h"

#include <errno.h>
#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

/* Lambert: a world-fixed light, so a surface point shades the same in every view (what a
 * multi-view dataset of a static scan needs). Direction towards the light: above, in front. */
static const double LIGHT_DIR[3] = {0.3, 0.8, 0.6};
static const float AMBIENT = 0.45f, DIFFUSE = 0.55f;
static const float UNTEXTURED[3] = {0.8f, 0.8f, 0.8f};
static const float WHITE[3] = {1.0f, 1.0f, 1.0f};

enum { ROW_CHUNK = 4, AA = 2 };

/* ---- options and cameras ------------------------------------------------------------------ */

void e3g_views_opts_default(e3g_views_opts *o)
{
    e3g_views_opts_from_config(NULL, o); /* the schema's defaults */
}

void e3g_views_opts_from_config(const e3g_config *cfg, e3g_views_opts *o)
{
    o->azimuths = (int)e3g_config_int(cfg, "views", "azimuths");
    o->elevations = (int)e3g_config_int(cfg, "views", "elevations");
    o->resolution = (int)e3g_config_int(cfg, "views", "resolution");
    o->shading = strcmp(e3g_config_str(cfg, "views", "shading"), "lambert") == 0
                     ? E3G_VIEWS_LAMBERT : E3G_VIEWS_UNLIT;
    o->antialias = e3g_config_bool(cfg, "views", "antialias");
}

int e3g_views_opts_check(const e3g_views_opts *o, e3g_err *err)
{
    if (o->azimuths < 1 || o->azimuths > E3G_VIEWS_MAX_AZIMUTHS)
        return e3g_fail(err, "views: azimuths %d, expected 1..%d", o->azimuths,
                        E3G_VIEWS_MAX_AZIMUTHS);
    if (o->elevations < 1 || o->elevations > E3G_VIEWS_MAX_ELEVATIONS)
        return e3g_fail(err, "views: elevations %d, expected 1..%d", o->elevations,
                        E3G_VIEWS_MAX_ELEVATIONS);
    if (o->resolution < 1 || o->resolution > 8192)
        return e3g_fail(err, "views: resolution %d, expected 1..8192", o->resolution);
    return 0;
}

void e3g_views_angles(const e3g_views_opts *o, int a, int e, double *azimuth, double *polar)
{
    *azimuth = 2.0 * M_PI * a / o->azimuths;
    if (o->elevations == 1)
        *polar = 0.5 * M_PI;
    else
        *polar = 0.5 * M_PI - E3G_VIEWS_POLAR_SPREAD +
                 2.0 * E3G_VIEWS_POLAR_SPREAD * e / (o->elevations - 1);
}

int e3g_views_camera(const e3g_views_opts *o, int a, int e, e3g_camera *cam, e3g_err *err)
{
    double az, polar;
    e3g_views_angles(o, a, e, &az, &polar);
    double d = E3G_VIEWS_DISTANCE;
    double eye[3] = {d * sin(polar) * sin(az), d * cos(polar), d * sin(polar) * cos(az)};
    double target[3] = {0, 0, 0}, up[3] = {0, 1, 0};
    int res = o->resolution;
    cam->width = cam->height = res;
    cam->fx = cam->fy = E3G_VIEWS_FOCAL_AT_1024 * res / 1024.0;
    cam->cx = cam->cy = 0.5 * res;
    return e3g_camera_look_at(cam, eye, target, up, err);
}

void e3g_views_file_name(int a, int e, char *name, size_t cap)
{
    snprintf(name, cap, "%02d_%d.png", a, e);
}

/* ---- texture ------------------------------------------------------------------------------ */

e3g_views_texture *e3g_views_texture_new(int width, int height, const float *rgb)
{
    e3g_views_texture *t = e3g_malloc(sizeof *t);
    t->width = width;
    t->height = height;
    size_t n = (size_t)width * height * 3;
    t->rgb = e3g_malloc(n * sizeof *t->rgb);
    memcpy(t->rgb, rgb, n * sizeof *t->rgb);
    return t;
}

void e3g_views_texture_free(e3g_views_texture *t)
{
    if (!t)
        return;
    free(t->rgb);
    free(t);
}

int e3g_views_texture_load(const char *path, e3g_views_texture **out, e3g_err *err)
{
    float *px = NULL;
    int w, h, c;
    if (e3g_image_read(path, &px, &w, &h, &c, err) != 0)
        return e3g_failwrap(err, "texture %s", path);
    if (w <= 0 || h <= 0 || (c != 1 && c != 3 && c != 4)) {
        free(px);
        return e3g_fail(err, "texture %s: %dx%d with %d channels, expected 1, 3 or 4 channels",
                        path, w, h, c);
    }
    e3g_views_texture *t = e3g_malloc(sizeof *t);
    t->width = w;
    t->height = h;
    t->rgb = e3g_malloc((size_t)w * h * 3 * sizeof *t->rgb);
    for (size_t i = 0; i < (size_t)w * h; i++)
        for (int k = 0; k < 3; k++) {
            float v = px[i * c + (c == 1 ? 0 : k)];
            t->rgb[3 * i + k] = isfinite(v) ? v : 0.0f;
        }
    free(px);
    *out = t;
    return 0;
}

static int clampi(int x, int lo, int hi)
{
    return x < lo ? lo : x > hi ? hi : x;
}

void e3g_views_texture_sample(const e3g_views_texture *t, double u, double v, float rgb[3])
{
    double x = u * t->width - 0.5, y = (1.0 - v) * t->height - 0.5;
    if (!isfinite(x) || !isfinite(y))
        x = y = 0.0;
    /* Clamp far outside first so the int conversion is defined. */
    x = fmin(fmax(x, -1.0), (double)t->width);
    y = fmin(fmax(y, -1.0), (double)t->height);
    double fx0 = floor(x), fy0 = floor(y);
    float ax = (float)(x - fx0), ay = (float)(y - fy0);
    int x0 = (int)fx0, y0 = (int)fy0;
    int i0 = clampi(x0, 0, t->width - 1), i1 = clampi(x0 + 1, 0, t->width - 1);
    int j0 = clampi(y0, 0, t->height - 1), j1 = clampi(y0 + 1, 0, t->height - 1);
    const float *p00 = t->rgb + 3 * ((size_t)j0 * t->width + i0);
    const float *p10 = t->rgb + 3 * ((size_t)j0 * t->width + i1);
    const float *p01 = t->rgb + 3 * ((size_t)j1 * t->width + i0);
    const float *p11 = t->rgb + 3 * ((size_t)j1 * t->width + i1);
    for (int k = 0; k < 3; k++) {
        float top = p00[k] + ax * (p10[k] - p00[k]);
        float bot = p01[k] + ax * (p11[k] - p01[k]);
        rgb[k] = top + ay * (bot - top);
    }
}

/* ---- renderer ----------------------------------------------------------------------------- */

struct e3g_views_renderer {
    e3g_meshrender *mr;
    const e3g_mesh *mesh;          /* borrowed */
    const e3g_views_texture *tex;  /* borrowed, may be NULL */
    float *vnormals;               /* nv x 3, area-weighted, for Lambert */
    e3g_hitbuf hb;                 /* reused across views */
    float *big;                    /* supersampled rgba, reused */
    size_t big_cap;
};

e3g_views_renderer *e3g_views_renderer_new(e3g_err *err)
{
    e3g_meshrender *mr = e3g_meshrender_new(err);
    if (!mr)
        return NULL;
    e3g_views_renderer *r = e3g_calloc(1, sizeof *r);
    r->mr = mr;
    return r;
}

void e3g_views_renderer_free(e3g_views_renderer *r)
{
    if (!r)
        return;
    e3g_meshrender_free(r->mr);
    e3g_hitbuf_free(&r->hb);
    free(r->vnormals);
    free(r->big);
    free(r);
}

int e3g_views_renderer_set(e3g_views_renderer *r, const e3g_mesh *m, const e3g_views_texture *t,
                           e3g_err *err)
{
    r->mesh = NULL;
    r->tex = NULL;
    free(r->vnormals);
    r->vnormals = NULL;
    if (m->uv_faces)
        for (int64_t i = 0; i < 3 * (int64_t)m->nf; i++)
            if (m->uv_faces[i] < 0 || m->uv_faces[i] >= m->nuv)
                return e3g_fail(err, "views: mesh: face %lld corner %d has UV index %d, "
                                "expected 0..%d", (long long)(i / 3), (int)(i % 3),
                                m->uv_faces[i], m->nuv - 1);
    if (e3g_meshrender_set_mesh(r->mr, m->verts, m->nv, m->faces, m->nf, err) != 0)
        return e3g_failwrap(err, "views: mesh");
    r->mesh = m;
    r->tex = t;
    r->vnormals = e3g_malloc((size_t)m->nv * 3 * sizeof *r->vnormals);
    e3g_vertex_normals_f(m->verts, m->nv, m->faces, m->nf, r->vnormals);
    return 0;
}

typedef struct shade_job {
    const e3g_views_renderer *r;
    const e3g_camera *cam;
    e3g_views_shading shading;
    float light[3];
    float *rgba;
} shade_job;

static void albedo_at(const e3g_views_renderer *r, int32_t prim, float bu, float bv, float rgb[3])
{
    const e3g_mesh *m = r->mesh;
    if (!r->tex || !m->uv_faces) {
        memcpy(rgb, UNTEXTURED, sizeof UNTEXTURED);
        return;
    }
    const int32_t *c = m->uv_faces + 3 * (size_t)prim;
    double w = 1.0 - (double)bu - (double)bv;
    const double *t0 = m->uv + 2 * c[0], *t1 = m->uv + 2 * c[1], *t2 = m->uv + 2 * c[2];
    double u = w * t0[0] + bu * t1[0] + bv * t2[0];
    double v = w * t0[1] + bu * t1[1] + bv * t2[1];
    e3g_views_texture_sample(r->tex, u, v, rgb);
}

/* ambient + diffuse * max(0, n . l) with the smooth normal turned to the viewer's side. */
static float lambert_factor(const shade_job *job, size_t s, int i, int j)
{
    const e3g_views_renderer *r = job->r;
    const e3g_hitbuf *hb = &r->hb;
    const int32_t *f = r->mesh->faces + 3 * (size_t)hb->prim[s];
    float bu = hb->bary[2 * s], bv = hb->bary[2 * s + 1], w = 1.0f - bu - bv;
    const float *ng = hb->normal + 3 * s;
    float n[3];
    for (int q = 0; q < 3; q++)
        n[q] = w * r->vnormals[3 * f[0] + q] + bu * r->vnormals[3 * f[1] + q] +
               bv * r->vnormals[3 * f[2] + q];
    float len = sqrtf(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    if (!(len > 1e-6f)) {
        memcpy(n, ng, sizeof n);
        len = 1.0f;
    }
    double org[3], dir[3];
    e3g_camera_pixel_ray(job->cam, i + 0.5, j + 0.5, org, dir);
    float side = (float)(ng[0] * dir[0] + ng[1] * dir[1] + ng[2] * dir[2]) > 0 ? -1.0f : 1.0f;
    float dot = side * (n[0] * job->light[0] + n[1] * job->light[1] + n[2] * job->light[2]) / len;
    return AMBIENT + DIFFUSE * fmaxf(dot, 0.0f);
}

static void shade_rows(void *vjob, int64_t begin, int64_t end, int64_t chunk_index)
{
    (void)chunk_index;
    const shade_job *job = vjob;
    const e3g_hitbuf *hb = &job->r->hb;
    for (int64_t j = begin; j < end; j++)
        for (int i = 0; i < hb->width; i++) {
            size_t s = (size_t)j * hb->width + i;
            float *out = job->rgba + 4 * s;
            if (hb->prim[s] < 0) {
                memcpy(out, WHITE, sizeof WHITE);
                out[3] = 0.0f;
                continue;
            }
            float rgb[3];
            albedo_at(job->r, hb->prim[s], hb->bary[2 * s], hb->bary[2 * s + 1], rgb);
            float k = job->shading == E3G_VIEWS_LAMBERT ? lambert_factor(job, s, i, (int)j) : 1.0f;
            for (int c = 0; c < 3; c++) {
                float x = rgb[c] * k;
                out[c] = x > 0.0f ? (x < 1.0f ? x : 1.0f) : 0.0f;
            }
            out[3] = 1.0f;
        }
}

int e3g_views_render(e3g_views_renderer *r, const e3g_camera *cam, e3g_views_shading shading,
                     int antialias, float *rgba, int64_t *rays, e3g_err *err)
{
    if (!r->mesh)
        return e3g_fail(err, "views: render: no mesh set");
    e3g_camera big;
    if (antialias)
        e3g_camera_scaled(cam, AA, &big); /* samples at i + 0.25 and i + 0.75 of cam's pixels */
    else
        big = *cam;
    if (e3g_meshrender_trace(r->mr, &big, &r->hb, err) != 0)
        return -1;
    if (rays)
        *rays += (int64_t)big.width * big.height;
    float *dst = rgba;
    if (antialias) {
        size_t need = (size_t)big.width * big.height * 4;
        if (need > r->big_cap) {
            free(r->big);
            r->big = e3g_malloc(need * sizeof *r->big);
            r->big_cap = need;
        }
        dst = r->big;
    }
    shade_job job = {r, &big, shading, {0, 0, 0}, dst};
    double ln = sqrt(LIGHT_DIR[0] * LIGHT_DIR[0] + LIGHT_DIR[1] * LIGHT_DIR[1] +
                     LIGHT_DIR[2] * LIGHT_DIR[2]);
    for (int q = 0; q < 3; q++)
        job.light[q] = (float)(LIGHT_DIR[q] / ln);
    e3g_parallel_for(big.height, ROW_CHUNK, shade_rows, &job);
    if (antialias)
        e3g_meshrender_downsample(r->big, cam->width, cam->height, AA, rgba);
    return 0;
}

/* ---- one identity ------------------------------------------------------------------------- */

/* smplx.json, checked for the 123 numbers of the paper's code (params_123). */
static int load_smplx(const char *path, json_t **out, e3g_err *err)
{
    json_error_t je;
    json_t *root = json_load_file(path, 0, &je);
    if (!root)
        return e3g_fail(err, "%s: cannot read SMPL-X parameters: %s (line %d)", path, je.text,
                        je.line);
    json_t *p = json_object_get(root, "params_123");
    int ok = json_is_object(root) && json_is_array(p) && json_array_size(p) == 123;
    for (size_t i = 0; ok && i < 123; i++) {
        json_t *x = json_array_get(p, i);
        ok = json_is_number(x) && isfinite(json_number_value(x));
    }
    if (!ok) {
        json_decref(root);
        return e3g_fail(err, "%s: field 'params_123': expected an array of 123 finite numbers",
                        path);
    }
    *out = root;
    return 0;
}

/* The set's entry for view (a, e) of the rig. */
static void rig_view(const e3g_views_opts *o, const e3g_camera *cam, int a, int e, e3g_view *v)
{
    memset(v, 0, sizeof *v);
    e3g_views_file_name(a, e, v->file, sizeof v->file);
    v->azimuth_index = a;
    v->elevation_index = e;
    e3g_views_angles(o, a, e, &v->azimuth, &v->polar);
    v->camera = *cam;
}

/* All views of the loaded scan into dir, then cameras.json. */
static int render_all(e3g_views_renderer *r, const e3g_views_opts *o, const char *id,
                      const char *dir, json_t *smplx, int64_t *rays, e3g_err *err)
{
    int res = o->resolution;
    float *rgba = e3g_malloc((size_t)res * res * 4 * sizeof *rgba);
    e3g_viewset *vs = e3g_viewset_new(id, smplx);
    int rc = 0;
    for (int e = 0; e < o->elevations && rc == 0; e++)
        for (int a = 0; a < o->azimuths && rc == 0; a++) {
            e3g_camera cam;
            char name[32], path[4400];
            e3g_views_file_name(a, e, name, sizeof name);
            snprintf(path, sizeof path, "%s/%s", dir, name);
            rc = e3g_views_camera(o, a, e, &cam, err);
            if (rc == 0)
                rc = e3g_views_render(r, &cam, o->shading, o->antialias, rgba, rays, err);
            if (rc == 0)
                rc = e3g_image_write(path, rgba, res, res, 4, err);
            if (rc == 0) {
                e3g_view v;
                rig_view(o, &cam, a, e, &v);
                e3g_viewset_add(vs, &v);
            }
        }
    if (rc == 0)
        rc = e3g_viewset_save(vs, dir, err);
    e3g_viewset_free(vs);
    free(rgba);
    return rc;
}

/* Loads the scan's mesh, texture and parameters; all three are required. */
static int load_scan(const char *scan_dir, e3g_mesh **mesh, e3g_views_texture **tex,
                     json_t **smplx, e3g_err *err)
{
    char path[4200];
    snprintf(path, sizeof path, "%s/mesh.obj", scan_dir);
    if (e3g_mesh_load(path, mesh, err) != 0)
        return -1;
    if (!(*mesh)->uv_faces || !(*mesh)->texture[0]) {
        e3g_fail(err, "%s: %s, expected per-corner UVs (vt) and a texture (map_Kd in its .mtl)",
                 path, !(*mesh)->uv_faces ? "no texture coordinates" : "no texture named");
        goto fail;
    }
    if (e3g_views_texture_load((*mesh)->texture, tex, err) != 0)
        goto fail;
    snprintf(path, sizeof path, "%s/smplx.json", scan_dir);
    if (load_smplx(path, smplx, err) != 0)
        goto fail;
    return 0;
fail:
    e3g_views_texture_free(*tex);
    *tex = NULL;
    e3g_mesh_free(*mesh);
    *mesh = NULL;
    return -1;
}

int e3g_views_identity(e3g_views_renderer *r, const char *scan_dir, const char *id,
                       const char *out_dir, const e3g_views_opts *o, int64_t *rays,
                       e3g_err *err)
{
    if (e3g_views_opts_check(o, err) != 0)
        return -1;
    if (strlen(out_dir) + strlen(id) > 4000 || strlen(scan_dir) > 4000)
        return e3g_fail(err, "identity %s: path too long (over 4000 bytes)", id);
    if (access(scan_dir, F_OK) != 0)
        return e3g_fail(err, "identity %s: %s: no such scan folder", id, scan_dir);
    e3g_mesh *mesh = NULL;
    e3g_views_texture *tex = NULL;
    json_t *smplx = NULL;
    if (load_scan(scan_dir, &mesh, &tex, &smplx, err) != 0)
        return e3g_failwrap(err, "identity %s", id);
    char final[4200], tmp[4300];
    snprintf(final, sizeof final, "%s/%s", out_dir, id);
    snprintf(tmp, sizeof tmp, "%s.tmp.%ld", final, (long)getpid());
    int rc = e3g_rmtree(tmp, err) < 0 ? -1 : 0;
    if (rc == 0)
        rc = e3g_mkdirs(tmp, err);
    if (rc == 0)
        rc = e3g_views_renderer_set(r, mesh, tex, err);
    if (rc == 0)
        rc = render_all(r, o, id, tmp, smplx, rays, err);
    if (rc == 0)
        rc = e3g_rmtree(final, err) < 0 ? -1 : 0;
    if (rc == 0 && rename(tmp, final) != 0)
        rc = e3g_fail(err, "%s: cannot rename to %s: %s", tmp, final, strerror(errno));
    if (rc != 0) {
        e3g_err ignored;
        e3g_rmtree(tmp, &ignored);
        e3g_failwrap(err, "identity %s", id);
    }
    r->mesh = NULL; /* the borrowed mesh dies here */
    r->tex = NULL;
    json_decref(smplx);
    e3g_views_texture_free(tex);
    e3g_mesh_free(mesh);
    return rc;
}

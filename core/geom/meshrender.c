/* meshrender.c — triangle-mesh ray casting through Embree 3's C API, and simple clay shading.
 * Owns one Embree device and at most one scene (rebuilt by set_mesh); Embree errors arrive in a
 * callback that records the message, so every call returns an e3g_err instead of crashing.
 * Rows are traced and shaded in parallel chunks (core/base/threads.h); each sample depends only on its
 * own pixel, so output is identical for any thread count. */
#include "meshrender.h"

#include "normals.h"

#include "embree_device.h"

#include "threads.h"

#include <embree3/rtcore.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Lighting, in one place. Directions towards the lights are in camera coordinates (x right,
 * y down, z forward): the key light sits above, to the left and in front of the subject. */
static const double KEY_DIR_CAM[3] = {-0.45, -0.75, -0.50};
static const float AMBIENT = 0.16f, HEADLIGHT = 0.40f, KEY = 0.62f;
static const float SPECULAR = 0.05f, SHININESS = 24.0f;
static const float DEFAULT_ALBEDO[3] = {0.80f, 0.80f, 0.80f};
static const float GAMMA = 2.2f;

enum { ROW_CHUNK = 4 };

struct e3g_meshrender {
    e3g_embree *embree; /* the device and its error record (core/geom/embree_device.h) */
    RTCDevice device;   /* e3g_embree_device(embree) */
    RTCScene scene; /* NULL while no mesh is set */
    int nv, nf;
    double *verts;    /* nv x 3, a copy */
    int32_t *faces;   /* nf x 3, a copy */
    float *vnormals;  /* nv x 3, unit (or zero where undefined) */
};

/* ---- Embree errors: core/geom/embree_device.c keeps the first message; these name our step ---- */

static void clear_rtc_error(e3g_meshrender *r)
{
    e3g_embree_clear(r->embree);
}

/* -1 with "meshrender: <what>: Embree: <message>" if Embree reported anything since the last
 * clear, else 0. */
static int check_rtc_error(e3g_meshrender *r, const char *what, e3g_err *err)
{
    char step[256];
    snprintf(step, sizeof step, "meshrender: %s", what);
    return e3g_embree_check(r->embree, step, err);
}

/* ---- lifetime ----------------------------------------------------------------------------- */

e3g_meshrender *e3g_meshrender_new(e3g_err *err)
{
    /* The device runs Embree's BVH builds on one thread (embree_device.h): the tree, hence which
     * of two triangles at exactly equal distance wins, does not depend on how many cores the
     * machine has. Our own threads do the (much larger) tracing work. */
    e3g_embree *e = e3g_embree_new(err);
    if (!e)
        return NULL;
    e3g_meshrender *r = e3g_calloc(1, sizeof *r);
    r->embree = e;
    r->device = e3g_embree_device(e);
    return r;
}

static void drop_mesh(e3g_meshrender *r)
{
    if (r->scene)
        rtcReleaseScene(r->scene);
    r->scene = NULL;
    free(r->verts);
    free(r->faces);
    free(r->vnormals);
    r->verts = NULL;
    r->faces = NULL;
    r->vnormals = NULL;
    r->nv = r->nf = 0;
}

void e3g_meshrender_free(e3g_meshrender *r)
{
    if (!r)
        return;
    drop_mesh(r);
    e3g_embree_free(r->embree);
    free(r);
}

int e3g_meshrender_nv(const e3g_meshrender *r) { return r->nv; }
int e3g_meshrender_nf(const e3g_meshrender *r) { return r->nf; }

void e3g_hitbuf_free(e3g_hitbuf *hb)
{
    free(hb->prim);
    free(hb->bary);
    free(hb->depth);
    free(hb->normal);
    memset(hb, 0, sizeof *hb);
}

/* ---- mesh --------------------------------------------------------------------------------- */

static int validate_mesh(const double *verts, int nv, const int32_t *faces, int nf, e3g_err *err)
{
    if (nv <= 0 || nf <= 0 || !verts || !faces)
        return e3g_fail(err, "meshrender: mesh has %d vertices and %d triangles, expected at "
                             "least one of each", nv, nf);
    for (int64_t i = 0; i < 3 * (int64_t)nv; i++)
        if (!isfinite(verts[i]))
            return e3g_fail(err, "meshrender: vertex %lld coordinate %d is not finite",
                            (long long)(i / 3), (int)(i % 3));
    for (int64_t i = 0; i < 3 * (int64_t)nf; i++)
        if (faces[i] < 0 || faces[i] >= nv)
            return e3g_fail(err, "meshrender: face %lld corner %d is vertex %d, expected 0..%d",
                            (long long)(i / 3), (int)(i % 3), faces[i], nv - 1);
    return 0;
}

static void face_cross(const double *verts, const int32_t *f, double n[3])
{
    const double *a = verts + 3 * f[0], *b = verts + 3 * f[1], *c = verts + 3 * f[2];
    double e1[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
    double e2[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
    n[0] = e1[1] * e2[2] - e1[2] * e2[1];
    n[1] = e1[2] * e2[0] - e1[0] * e2[2];
    n[2] = e1[0] * e2[1] - e1[1] * e2[0];
}

static RTCScene build_scene(e3g_meshrender *r, e3g_err *err)
{
    RTCScene scene = rtcNewScene(r->device);
    RTCGeometry geom = rtcNewGeometry(r->device, RTC_GEOMETRY_TYPE_TRIANGLE);
    if (check_rtc_error(r, "creating the scene", err) != 0)
        goto fail;
    float *vb = rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                        3 * sizeof(float), (size_t)r->nv);
    uint32_t *ib = rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                           3 * sizeof(uint32_t), (size_t)r->nf);
    if (!vb || !ib || check_rtc_error(r, "allocating geometry buffers", err) != 0)
        goto fail;
    for (int64_t i = 0; i < 3 * (int64_t)r->nv; i++)
        vb[i] = (float)r->verts[i];
    for (int64_t i = 0; i < 3 * (int64_t)r->nf; i++)
        ib[i] = (uint32_t)r->faces[i];
    rtcCommitGeometry(geom);
    rtcAttachGeometryByID(scene, geom, 0);
    rtcReleaseGeometry(geom);
    geom = NULL;
    /* Robust traversal: no cracks along shared edges, which a silhouette test would notice. */
    rtcSetSceneFlags(scene, RTC_SCENE_FLAG_ROBUST);
    rtcSetSceneBuildQuality(scene, RTC_BUILD_QUALITY_MEDIUM);
    rtcCommitScene(scene);
    if (check_rtc_error(r, "building the BVH", err) != 0)
        goto fail;
    return scene;
fail:
    if (geom)
        rtcReleaseGeometry(geom);
    if (scene)
        rtcReleaseScene(scene);
    return NULL;
}

int e3g_meshrender_set_mesh(e3g_meshrender *r, const double *verts, int nv, const int32_t *faces,
                            int nf, e3g_err *err)
{
    drop_mesh(r);
    if (validate_mesh(verts, nv, faces, nf, err) != 0)
        return -1;
    r->nv = nv;
    r->nf = nf;
    r->verts = e3g_malloc((size_t)nv * 3 * sizeof *r->verts);
    memcpy(r->verts, verts, (size_t)nv * 3 * sizeof *r->verts);
    r->faces = e3g_malloc((size_t)nf * 3 * sizeof *r->faces);
    memcpy(r->faces, faces, (size_t)nf * 3 * sizeof *r->faces);
    r->vnormals = e3g_malloc((size_t)nv * 3 * sizeof *r->vnormals);
    e3g_vertex_normals_f(r->verts, nv, r->faces, nf, r->vnormals);
    clear_rtc_error(r);
    r->scene = build_scene(r, err);
    if (!r->scene) {
        drop_mesh(r);
        return -1;
    }
    return 0;
}

/* ---- tracing ------------------------------------------------------------------------------ */

typedef struct trace_job {
    RTCScene scene;
    const e3g_meshrender *r;
    const e3g_camera *cam;
    e3g_hitbuf *hb;
} trace_job;

static void trace_sample(const trace_job *job, struct RTCIntersectContext *ctx, int i, int j)
{
    const e3g_camera *cam = job->cam;
    double org[3], dir[3];
    e3g_camera_pixel_ray(cam, i + 0.5, j + 0.5, org, dir);
    struct RTCRayHit rh;
    memset(&rh, 0, sizeof rh);
    rh.ray.org_x = (float)org[0];
    rh.ray.org_y = (float)org[1];
    rh.ray.org_z = (float)org[2];
    rh.ray.dir_x = (float)dir[0];
    rh.ray.dir_y = (float)dir[1];
    rh.ray.dir_z = (float)dir[2];
    rh.ray.tnear = 0.0f;
    rh.ray.tfar = INFINITY;
    rh.ray.mask = 0xFFFFFFFFu;
    rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
    rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
    rtcIntersect1(job->scene, ctx, &rh);

    e3g_hitbuf *hb = job->hb;
    size_t s = (size_t)j * hb->width + i;
    if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) {
        hb->prim[s] = -1;
        return;
    }
    int32_t prim = (int32_t)rh.hit.primID;
    hb->prim[s] = prim;
    hb->bary[2 * s] = rh.hit.u;
    hb->bary[2 * s + 1] = rh.hit.v;
    /* Camera z = ray length times the cosine to the optical axis (rows of R are camera axes). */
    const double *zax = cam->R + 6;
    double cosz = rh.ray.dir_x * zax[0] + rh.ray.dir_y * zax[1] + (double)rh.ray.dir_z * zax[2];
    hb->depth[s] = (float)(rh.ray.tfar * cosz);
    double n[3];
    face_cross(job->r->verts, job->r->faces + 3 * (size_t)prim, n);
    double len = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    for (int d = 0; d < 3; d++)
        hb->normal[3 * s + d] = len > 0 ? (float)(n[d] / len) : 0.0f;
}

static void trace_rows(void *vjob, int64_t begin, int64_t end, int64_t chunk_index)
{
    (void)chunk_index;
    const trace_job *job = vjob;
    struct RTCIntersectContext ctx;
    rtcInitIntersectContext(&ctx);
    ctx.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
    for (int64_t j = begin; j < end; j++)
        for (int i = 0; i < job->hb->width; i++)
            trace_sample(job, &ctx, i, (int)j);
}

static void hitbuf_alloc(e3g_hitbuf *hb, int w, int h)
{
    size_t n = (size_t)w * h;
    if (hb->width != w || hb->height != h || !hb->prim) {
        e3g_hitbuf_free(hb);
        hb->width = w;
        hb->height = h;
        hb->prim = e3g_malloc(n * sizeof *hb->prim);
        hb->bary = e3g_malloc(n * 2 * sizeof *hb->bary);
        hb->depth = e3g_malloc(n * sizeof *hb->depth);
        hb->normal = e3g_malloc(n * 3 * sizeof *hb->normal);
    }
    /* Misses leave their slots alone in trace_sample: zero them all first. */
    memset(hb->bary, 0, n * 2 * sizeof *hb->bary);
    memset(hb->depth, 0, n * sizeof *hb->depth);
    memset(hb->normal, 0, n * 3 * sizeof *hb->normal);
}

int e3g_meshrender_trace(e3g_meshrender *r, const e3g_camera *cam, e3g_hitbuf *out, e3g_err *err)
{
    if (!r->scene)
        return e3g_fail(err, "meshrender: trace: no mesh set (call e3g_meshrender_set_mesh first)");
    if (e3g_camera_validate(cam, "meshrender: trace: camera", err) != 0)
        return -1;
    if ((int64_t)cam->width * cam->height > (int64_t)1 << 30)
        return e3g_fail(err, "meshrender: trace: %dx%d samples, expected at most 2^30",
                        cam->width, cam->height);
    hitbuf_alloc(out, cam->width, cam->height);
    clear_rtc_error(r);
    trace_job job = {r->scene, r, cam, out};
    e3g_parallel_for(cam->height, ROW_CHUNK, trace_rows, &job);
    return check_rtc_error(r, "trace", err);
}

/* ---- shading ------------------------------------------------------------------------------ */

typedef struct shade_job {
    const e3g_meshrender *r;
    const e3g_camera *cam;
    const e3g_hitbuf *hb;
    e3g_albedo_fn albedo;
    void *ctx;
    float bg[3];
    float key[3];  /* towards the key light, world coordinates */
    float *rgba;
} shade_job;

static float clamp01(float x)
{
    return x > 0.0f ? (x < 1.0f ? x : 1.0f) : 0.0f; /* NaN -> 0 */
}

static float dot3f(const float a[3], const float b[3])
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

static void normalize3f(float v[3])
{
    float n = sqrtf(dot3f(v, v));
    if (n > 0) {
        v[0] /= n;
        v[1] /= n;
        v[2] /= n;
    }
}

/* Smooth normal at the hit, turned towards the viewer (meshes of either winding shade alike). */
static void shading_normal(const shade_job *job, size_t s, const float view[3], float n[3])
{
    const e3g_meshrender *r = job->r;
    const int32_t *f = r->faces + 3 * (size_t)job->hb->prim[s];
    float u = job->hb->bary[2 * s], v = job->hb->bary[2 * s + 1], w = 1.0f - u - v;
    const float *n0 = r->vnormals + 3 * f[0], *n1 = r->vnormals + 3 * f[1],
                *n2 = r->vnormals + 3 * f[2];
    for (int d = 0; d < 3; d++)
        n[d] = w * n0[d] + u * n1[d] + v * n2[d];
    if (dot3f(n, n) < 1e-12f)
        memcpy(n, job->hb->normal + 3 * s, 3 * sizeof *n);
    normalize3f(n);
    if (dot3f(n, view) < 0) {
        n[0] = -n[0];
        n[1] = -n[1];
        n[2] = -n[2];
    }
}

static void shade_sample(const shade_job *job, int i, int j)
{
    const e3g_hitbuf *hb = job->hb;
    size_t s = (size_t)j * hb->width + i;
    float *out = job->rgba + 4 * s;
    if (hb->prim[s] < 0) {
        out[0] = job->bg[0];
        out[1] = job->bg[1];
        out[2] = job->bg[2];
        out[3] = 0.0f;
        return;
    }
    double org[3], dir[3];
    e3g_camera_pixel_ray(job->cam, i + 0.5, j + 0.5, org, dir);
    float view[3] = {(float)-dir[0], (float)-dir[1], (float)-dir[2]};
    float n[3];
    shading_normal(job, s, view, n);
    float half[3] = {view[0] + job->key[0], view[1] + job->key[1], view[2] + job->key[2]};
    normalize3f(half);
    float head = fmaxf(dot3f(n, view), 0.0f), key = fmaxf(dot3f(n, job->key), 0.0f);
    float spec = SPECULAR * powf(fmaxf(dot3f(n, half), 0.0f), SHININESS);
    float light = AMBIENT + HEADLIGHT * head + KEY * key;
    float albedo[3];
    job->albedo(job->ctx, hb->prim[s], hb->bary[2 * s], hb->bary[2 * s + 1], albedo);
    /* Light in linear space, then back to display encoding. */
    for (int c = 0; c < 3; c++) {
        float lin = powf(clamp01(albedo[c]), GAMMA) * light + spec;
        out[c] = powf(clamp01(lin), 1.0f / GAMMA);
    }
    out[3] = 1.0f;
}

static void shade_rows(void *vjob, int64_t begin, int64_t end, int64_t chunk_index)
{
    (void)chunk_index;
    const shade_job *job = vjob;
    for (int64_t j = begin; j < end; j++)
        for (int i = 0; i < job->hb->width; i++)
            shade_sample(job, i, (int)j);
}

typedef struct vertex_albedo {
    const int32_t *faces;
    const float *rgb; /* nv x 3, or NULL */
} vertex_albedo;

static void vertex_albedo_fn(void *vctx, int32_t prim, float u, float v, float rgb[3])
{
    const vertex_albedo *va = vctx;
    if (!va->rgb) {
        memcpy(rgb, DEFAULT_ALBEDO, sizeof DEFAULT_ALBEDO);
        return;
    }
    const int32_t *f = va->faces + 3 * (size_t)prim;
    float w = 1.0f - u - v;
    for (int c = 0; c < 3; c++)
        rgb[c] = w * va->rgb[3 * f[0] + c] + u * va->rgb[3 * f[1] + c] + v * va->rgb[3 * f[2] + c];
}

static int check_hitbuf(const e3g_meshrender *r, const e3g_camera *cam, const e3g_hitbuf *hb,
                        e3g_err *err)
{
    if (!r->scene)
        return e3g_fail(err, "meshrender: shade: no mesh set");
    if (!hb->prim || hb->width != cam->width || hb->height != cam->height)
        return e3g_fail(err, "meshrender: shade: hit buffer is %dx%d, expected the camera's %dx%d "
                             "(trace with the same camera first)",
                        hb->width, hb->height, cam->width, cam->height);
    size_t n = (size_t)hb->width * hb->height;
    for (size_t s = 0; s < n; s++)
        if (hb->prim[s] >= r->nf)
            return e3g_fail(err, "meshrender: shade: hit buffer sample %zu names triangle %d, "
                                 "but the mesh has %d (traced with another mesh?)",
                            s, hb->prim[s], r->nf);
    return 0;
}

int e3g_meshrender_shade_with(const e3g_meshrender *r, const e3g_camera *cam,
                              const e3g_hitbuf *hb, e3g_albedo_fn albedo, void *ctx,
                              const float bg[3], float *rgba, e3g_err *err)
{
    if (e3g_camera_validate(cam, "meshrender: shade: camera", err) != 0 ||
        check_hitbuf(r, cam, hb, err) != 0)
        return -1;
    if (!albedo)
        return e3g_fail(err, "meshrender: shade: no albedo function given");
    shade_job job = {r, cam, hb, albedo, ctx, {bg[0], bg[1], bg[2]}, {0, 0, 0}, rgba};
    double kc[3] = {KEY_DIR_CAM[0], KEY_DIR_CAM[1], KEY_DIR_CAM[2]};
    double kn = sqrt(kc[0] * kc[0] + kc[1] * kc[1] + kc[2] * kc[2]);
    for (int d = 0; d < 3; d++) /* world = R^T camera */
        job.key[d] = (float)((cam->R[d] * kc[0] + cam->R[3 + d] * kc[1] + cam->R[6 + d] * kc[2]) / kn);
    e3g_parallel_for(hb->height, ROW_CHUNK, shade_rows, &job);
    return 0;
}

int e3g_meshrender_shade(const e3g_meshrender *r, const e3g_camera *cam, const e3g_hitbuf *hb,
                         const float *vertex_rgb, const float bg[3], float *rgba, e3g_err *err)
{
    vertex_albedo va = {r->faces, vertex_rgb};
    return e3g_meshrender_shade_with(r, cam, hb, vertex_albedo_fn, &va, bg, rgba, err);
}

/* ---- supersampled rendering --------------------------------------------------------------- */

typedef struct resolve_job {
    const float *big; /* (w s) x (h s) x 4 */
    float *out;       /* w x h x 4 */
    int w, s;
} resolve_job;

/* Box filter, samples summed in a fixed order. */
static void resolve_rows(void *vjob, int64_t begin, int64_t end, int64_t chunk_index)
{
    (void)chunk_index;
    const resolve_job *job = vjob;
    int s = job->s, bw = job->w * s;
    float inv = 1.0f / (float)(s * s);
    for (int64_t j = begin; j < end; j++)
        for (int i = 0; i < job->w; i++) {
            float acc[4] = {0, 0, 0, 0};
            for (int dy = 0; dy < s; dy++)
                for (int dx = 0; dx < s; dx++) {
                    const float *p = job->big + 4 * ((size_t)(j * s + dy) * bw + (size_t)i * s + dx);
                    for (int c = 0; c < 4; c++)
                        acc[c] += p[c];
                }
            float *o = job->out + 4 * ((size_t)j * job->w + i);
            for (int c = 0; c < 4; c++)
                o[c] = acc[c] * inv;
        }
}

void e3g_meshrender_downsample(const float *big, int w, int h, int s, float *out)
{
    resolve_job job = {big, out, w, s};
    e3g_parallel_for(h, ROW_CHUNK, resolve_rows, &job);
}

int e3g_meshrender_render_with(e3g_meshrender *r, const e3g_camera *cam, int supersample,
                               e3g_albedo_fn albedo, void *ctx, const float bg[3], float *rgba,
                               e3g_err *err)
{
    if (supersample < 1 || supersample > 4)
        return e3g_fail(err, "meshrender: render: supersample %d, expected 1..4", supersample);
    if (e3g_camera_validate(cam, "meshrender: render: camera", err) != 0)
        return -1;
    e3g_camera big;
    e3g_camera_scaled(cam, supersample, &big);
    e3g_hitbuf hb = {0};
    float *buf = supersample == 1 ? rgba
                                  : e3g_malloc((size_t)big.width * big.height * 4 * sizeof *buf);
    int rc = e3g_meshrender_trace(r, &big, &hb, err);
    if (rc == 0)
        rc = e3g_meshrender_shade_with(r, &big, &hb, albedo, ctx, bg, buf, err);
    if (rc == 0 && supersample > 1)
        e3g_meshrender_downsample(buf, cam->width, cam->height, supersample, rgba);
    if (buf != rgba)
        free(buf);
    e3g_hitbuf_free(&hb);
    return rc;
}

int e3g_meshrender_render(e3g_meshrender *r, const e3g_camera *cam, int supersample,
                          const float *vertex_rgb, const float bg[3], float *rgba, e3g_err *err)
{
    vertex_albedo va = {r->faces, vertex_rgb};
    return e3g_meshrender_render_with(r, cam, supersample, vertex_albedo_fn, &va, bg, rgba, err);
}

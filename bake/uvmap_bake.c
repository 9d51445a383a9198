/* uvmap_bake.c — texel centres to dense triangles (uvmap_bake.h): Embree rays against the flat UV
 * layout with an intersection filter that keeps the lowest triangle index among all hits,
 * barycentrics recomputed in double; padding of uncovered texels by the closest-point query of
 * core/geom/knn.h. Not here: the struct and its file (core/body/uvmap.c), how train uses the map. */
#include "uvmap_bake.h"
#include "knn.h"
#include "log.h"
#include "threads.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define ROW_CHUNK 4

/* The ray's context with room for the answer: Embree hands the filter the context pointer. */
typedef struct hit_ctx {
    struct RTCIntersectContext rtc;
    int32_t best;
} hit_ctx;

/* Records every hit's triangle and rejects it, so traversal visits all triangles containing the
 * point and the answer (the lowest index) does not depend on the BVH. */
static void keep_lowest(const struct RTCFilterFunctionNArguments *args)
{
    hit_ctx *c = (hit_ctx *)args->context;
    for (unsigned r = 0; r < args->N; r++) {
        if (!args->valid[r]) continue;
        /* RTCHitN is structure-of-arrays; primID is the sixth field (RTCHitN_primID is C++). */
        int32_t prim = (int32_t)((const unsigned *)args->hit)[5 * args->N + r];
        if (c->best < 0 || prim < c->best) c->best = prim;
        args->valid[r] = 0;
    }
}

static RTCScene flat_scene(e3g_embree *dev, const e3g_dense *d, e3g_err *err)
{
    RTCDevice dv = e3g_embree_device(dev);
    e3g_embree_clear(dev);
    RTCScene scene = rtcNewScene(dv);
    RTCGeometry g = rtcNewGeometry(dv, RTC_GEOMETRY_TYPE_TRIANGLE);
    float *vb = g ? rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                            3 * sizeof(float), (size_t)d->nuv) : NULL;
    uint32_t *ib = g ? rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                               3 * sizeof(uint32_t), (size_t)d->nf) : NULL;
    if (!vb || !ib || e3g_embree_check(dev, "uv map: creating the flat UV scene", err)) {
        if (g) rtcReleaseGeometry(g);
        if (scene) rtcReleaseScene(scene);
        return NULL;
    }
    for (int t = 0; t < d->nuv; t++) {
        vb[3 * t] = (float)d->uv[2 * t];
        vb[3 * t + 1] = (float)d->uv[2 * t + 1];
        vb[3 * t + 2] = 0.0f;
    }
    for (int64_t f = 0; f < 3 * (int64_t)d->nf; f++)
        ib[f] = (uint32_t)d->uv_faces[f];
    rtcSetGeometryIntersectFilterFunction(g, keep_lowest);
    rtcCommitGeometry(g);
    rtcAttachGeometryByID(scene, g, 0);
    rtcReleaseGeometry(g);
    rtcSetSceneFlags(scene, RTC_SCENE_FLAG_ROBUST);
    rtcSetSceneBuildQuality(scene, RTC_BUILD_QUALITY_HIGH);
    rtcCommitScene(scene);
    if (e3g_embree_check(dev, "uv map: building the flat UV BVH", err)) {
        rtcReleaseScene(scene);
        return NULL;
    }
    return scene;
}

/* Lowest-index triangle whose flat UV image contains uv, or -1. */
static int32_t cast(RTCScene scene, const double uv[2])
{
    hit_ctx c;
    rtcInitIntersectContext(&c.rtc);
    c.best = -1;
    struct RTCRayHit rh;
    memset(&rh, 0, sizeof rh);
    rh.ray.org_x = (float)uv[0];
    rh.ray.org_y = (float)uv[1];
    rh.ray.org_z = 1.0f;
    rh.ray.dir_z = -1.0f;
    rh.ray.tnear = 0.0f;
    rh.ray.tfar = INFINITY;
    rh.ray.mask = 0xFFFFFFFFu;
    rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
    rtcIntersect1(scene, &c.rtc, &rh);
    return c.best;
}

/* Barycentrics of uv in UV triangle t, in double; clamped to the triangle (the ray test is in
 * float, so a centre on an edge can come out a rounding error outside). */
static void uv_bary(const e3g_dense *d, int32_t t, const double uv[2], double b[3])
{
    const double *a = d->uv + 2 * d->uv_faces[3 * t], *p = d->uv + 2 * d->uv_faces[3 * t + 1],
                 *q = d->uv + 2 * d->uv_faces[3 * t + 2];
    double e1[2] = {p[0] - a[0], p[1] - a[1]}, e2[2] = {q[0] - a[0], q[1] - a[1]};
    double r[2] = {uv[0] - a[0], uv[1] - a[1]};
    double det = e1[0] * e2[1] - e1[1] * e2[0];
    double v = (r[0] * e2[1] - r[1] * e2[0]) / det, w = (e1[0] * r[1] - e1[1] * r[0]) / det;
    b[0] = 1 - v - w;
    b[1] = v;
    b[2] = w;
    double s = 0;
    for (int c = 0; c < 3; c++) {
        if (!(b[c] > 0)) b[c] = 0;
        s += b[c];
    }
    for (int c = 0; c < 3; c++)
        b[c] = s > 0 ? b[c] / s : 1.0 / 3;
}

typedef struct uv_job {
    const e3g_dense *d;
    RTCScene scene;
    const e3g_closest *flat; /* the UV triangles as (u, v, 0) */
    e3g_uvmap *m;
    e3g_progress *prog;
} uv_job;

static void texel(const uv_job *J, int32_t *prev_pad, int j, int i)
{
    const e3g_dense *d = J->d;
    e3g_uvmap *m = J->m;
    int64_t px = (int64_t)j * m->w + i;
    double uv[2], *b = m->bary + 3 * px, *pos = m->position + 3 * px;
    e3g_uvmap_texel_uv(m->h, m->w, j, i, uv);
    int32_t t = cast(J->scene, uv);
    m->covered[px] = t >= 0;
    if (t >= 0) {
        uv_bary(d, t, uv, b);
    } else {
        e3g_closest_hit h;
        double q[3] = {uv[0], uv[1], 0.0};
        e3g_closest_query_near(J->flat, prev_pad, q, &h);
        t = h.face;
        memcpy(b, h.bary, 3 * sizeof *b);
    }
    m->face[px] = t;
    for (int c = 0; c < 3; c++) {
        pos[c] = 0;
        for (int k = 0; k < 3; k++)
            pos[c] += b[k] * d->vertices[3 * d->faces[3 * t + k] + c];
    }
}

static void rows_chunk(void *ctx, int64_t begin, int64_t end, int64_t chunk)
{
    (void)chunk;
    uv_job *J = ctx;
    int32_t prev_pad = -1; /* neighbouring padded texels have nearby nearest triangles */
    for (int64_t j = begin; j < end; j++)
        for (int i = 0; i < J->m->w; i++)
            texel(J, &prev_pad, (int)j, i);
    if (J->prog)
        e3g_progress_add(J->prog, (end - begin) * J->m->w);
}

static e3g_closest *flat_closest(e3g_embree *dev, const e3g_dense *d, e3g_err *err)
{
    double *flat = e3g_malloc((size_t)d->nuv * 3 * sizeof *flat);
    for (int t = 0; t < d->nuv; t++) {
        flat[3 * t] = d->uv[2 * t];
        flat[3 * t + 1] = d->uv[2 * t + 1];
        flat[3 * t + 2] = 0.0;
    }
    e3g_closest *c = e3g_closest_new(dev, flat, d->nuv, d->uv_faces, d->nf, err);
    free(flat);
    return c;
}

int e3g_uvmap_bake(e3g_embree *dev, const e3g_dense *d, int h, int w, int progress,
                   e3g_uvmap **out, e3g_err *err)
{
    if (h < 1 || w < 1 || h > 8192 || w > 8192)
        return e3g_fail(err, "uv map: size %dx%d: expected 1..8192 per side", h, w);
    e3g_embree *own = dev ? NULL : e3g_embree_new(err);
    if (!dev && !own)
        return -1;
    e3g_embree *dv = dev ? dev : own;
    RTCScene scene = flat_scene(dv, d, err);
    e3g_closest *flat = scene ? flat_closest(dv, d, err) : NULL;
    if (!flat) {
        if (scene) rtcReleaseScene(scene);
        e3g_embree_free(own);
        return e3g_failwrap(err, "uv map");
    }
    e3g_uvmap *m = e3g_uvmap_alloc(h, w);
    size_t n = (size_t)h * w;
    uv_job J = {d, scene, flat, m, progress ? e3g_progress_begin("texels", (int64_t)n) : NULL};
    e3g_parallel_for(h, ROW_CHUNK, rows_chunk, &J);
    if (J.prog)
        e3g_progress_end(J.prog);
    e3g_closest_free(flat);
    rtcReleaseScene(scene);
    int rc = e3g_embree_check(dv, "uv map: tracing", err);
    e3g_embree_free(own);
    if (rc) {
        e3g_uvmap_free(m);
        return -1;
    }
    *out = m;
    return 0;
}

/* volume_bake.c — the skinning volume bake (volume_bake.h): voxel positions, exact K nearest
 * dense vertices by core/geom/knn.h, clamped inverse-distance weights. Sampling the volume and its
 * file are core/body/skinning.c's job. */
#include "volume_bake.h"
#include "config.h"
#include "knn.h"
#include "log.h"
#include "threads.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define VOXEL_CHUNK 512

void e3g_volume_opts_default(e3g_volume_opts *o)
{
    /* The [bake] section's schema defaults (config_schema.c). */
    o->d = (int)e3g_config_int(NULL, "bake", "volume_d");
    o->h = (int)e3g_config_int(NULL, "bake", "volume_h");
    o->w = (int)e3g_config_int(NULL, "bake", "volume_w");
    o->k = (int)e3g_config_int(NULL, "bake", "knn");
    o->dist_min = e3g_config_float(NULL, "bake", "dist_min");
    o->dist_max = e3g_config_float(NULL, "bake", "dist_max");
    o->bbox_scale = e3g_config_float(NULL, "bake", "bbox_scale");
    o->progress = 0;
}

void e3g_volume_bbox(const double *verts, int64_t nv, double scale, double lo[3], double hi[3])
{
    for (int a = 0; a < 3; a++) {
        double mn = verts[a], mx = verts[a];
        for (int64_t i = 1; i < nv; i++) {
            mn = fmin(mn, verts[3 * i + a]);
            mx = fmax(mx, verts[3 * i + a]);
        }
        double c = 0.5 * (mn + mx), h = 0.5 * (mx - mn) * scale;
        lo[a] = c - h;
        hi[a] = c + h;
    }
}

static int check_opts(const e3g_volume_opts *o, e3g_err *err)
{
    if (o->d < 2 || o->h < 2 || o->w < 2 || o->d > 1024 || o->h > 1024 || o->w > 1024)
        return e3g_fail(err, "skinning volume: grid %dx%dx%d: expected extents 2..1024", o->d,
                        o->h, o->w);
    if (o->k < 1 || o->k >= E3G_KNN_MAX_K)
        return e3g_fail(err, "skinning volume: knn = %d: expected 1..%d", o->k,
                        E3G_KNN_MAX_K - 1);
    if (!(o->dist_min > 0) || !(o->dist_max >= o->dist_min) || !isfinite(o->dist_max))
        return e3g_fail(err, "skinning volume: distance clamp [%g, %g]: expected 0 < min <= max",
                        o->dist_min, o->dist_max);
    if (!(o->bbox_scale >= 1) || !isfinite(o->bbox_scale))
        return e3g_fail(err, "skinning volume: bbox_scale %g: expected >= 1", o->bbox_scale);
    return 0;
}

typedef struct bake_job {
    const e3g_knn *knn;
    const double *weights;
    const e3g_volume_opts *o;
    e3g_skin_volume *v;
    e3g_progress *prog;
} bake_job;

/* One voxel: the IDW average in double, in neighbour order, then rounded to float. */
static void bake_voxel(const bake_job *J, e3g_knn_cursor *cur, int64_t lin)
{
    const e3g_volume_opts *o = J->o;
    int k = (int)(lin % o->w), j = (int)(lin / o->w % o->h), i = (int)(lin / o->w / o->h);
    double p[3], acc[E3G_SKIN_JOINTS] = {0}, wsum = 0;
    e3g_skin_volume_voxel(J->v, i, j, k, p);
    int32_t idx[E3G_KNN_MAX_K];
    double d2[E3G_KNN_MAX_K];
    int got = e3g_knn_query_from(J->knn, cur, p, o->k, idx, d2);
    for (int n = 0; n < got; n++) {
        double d = sqrt(d2[n]);
        d = d < o->dist_min ? o->dist_min : d > o->dist_max ? o->dist_max : d;
        double w = 1.0 / d;
        const double *row = J->weights + (int64_t)idx[n] * E3G_SKIN_JOINTS;
        for (int c = 0; c < E3G_SKIN_JOINTS; c++)
            acc[c] += w * row[c];
        wsum += w;
    }
    float *out = J->v->weights + lin * E3G_SKIN_JOINTS;
    for (int c = 0; c < E3G_SKIN_JOINTS; c++)
        out[c] = (float)(acc[c] / wsum);
}

static void bake_chunk(void *ctx, int64_t begin, int64_t end, int64_t chunk)
{
    (void)chunk;
    bake_job *J = ctx;
    e3g_knn_cursor cur = {0, {0}}; /* consecutive voxels are neighbours */
    for (int64_t lin = begin; lin < end; lin++)
        bake_voxel(J, &cur, lin);
    if (J->prog)
        e3g_progress_add(J->prog, end - begin);
}

int e3g_volume_bake(e3g_embree *dev, const double *verts, const double *weights, int64_t nv,
                    const e3g_volume_opts *o, e3g_skin_volume **out, e3g_err *err)
{
    if (check_opts(o, err))
        return -1;
    e3g_knn *knn = e3g_knn_new(dev, verts, nv, err);
    if (!knn)
        return e3g_failwrap(err, "skinning volume");
    e3g_skin_volume *v = e3g_skin_volume_alloc(o->d, o->h, o->w);
    e3g_volume_bbox(verts, nv, o->bbox_scale, v->bbox_min, v->bbox_max);
    int64_t nvox = (int64_t)o->d * o->h * o->w;
    bake_job J = {knn, weights, o, v, o->progress ? e3g_progress_begin("voxels", nvox) : NULL};
    e3g_parallel_for(nvox, VOXEL_CHUNK, bake_chunk, &J);
    if (J.prog)
        e3g_progress_end(J.prog);
    e3g_knn_free(knn);
    *out = v;
    return 0;
}

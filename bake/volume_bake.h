/* volume_bake.h — baking the skinning volume (layout and sampling in core/body/skin_volume.h)
 * from the dense template: over the canonical bounding box of the dense vertices (centred,
 * half-extent x bbox_scale, 1.2 as the paper), each voxel the inverse-distance-weighted average
 * of the K nearest dense vertices' weights, w_n = 1 / clamp(|p - v_n|, dist_min, dist_max) with the
 * Euclidean distance (not its square), normalised to sum 1. Neighbours are the exact K nearest
 * under (distance, vertex index), accumulated in that order, so the volume is bit-identical for
 * any thread count. */
#ifndef E3G_VOLUME_BAKE_H
#define E3G_VOLUME_BAKE_H

#include "embree_device.h"
#include "skin_volume.h"

typedef struct e3g_volume_opts {
    int d, h, w;         /* grid extents along z, y, x (default 16, 64, 64), each 2..1024 */
    int k;               /* neighbours (default 10) */
    double dist_min, dist_max; /* distance clamp (default 3e-5, 0.1) */
    double bbox_scale;   /* half-extent factor (default 1.2) */
    int progress;        /* progress lines (default 0) */
} e3g_volume_opts;

/* The [bake] keys' schema defaults (config_schema.c); progress off. */
void e3g_volume_opts_default(e3g_volume_opts *o);

/* The canonical box of nv vertices: centre +- half-extent * scale per axis. */
void e3g_volume_bbox(const double *verts, int64_t nv, double scale, double lo[3], double hi[3]);

/* Bakes the volume from nv vertices (nv x 3) and their weights (nv x 55). dev may be NULL. */
int e3g_volume_bake(e3g_embree *dev, const double *verts, const double *weights, int64_t nv,
                    const e3g_volume_opts *o, e3g_skin_volume **out, e3g_err *err);

#endif

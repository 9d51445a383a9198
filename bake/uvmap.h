/* uvmap.h — the UV-to-surface map: for each texel centre of an H x W map of the dense UV layout
 * (convention in core/skinning.h: texel (j, i) centre at uv ((i+0.5)/W, (j+0.5)/H), row 0 is
 * v near 0) the dense triangle, barycentric weights and surface point. Covered texels are found
 * by rays along -z against the UV triangles laid flat at z = 0 in an Embree scene (where the
 * centre lies in several triangles, on a shared edge or in overlapping charts, the lowest
 * triangle index wins); uncovered texels take the nearest UV triangle (closest point in 2D by
 * rtcPointQuery, ties to the lowest index) for padding and are marked covered = 0.
 *
 * bake/uvmap.npz: face (H,W) <i4, bary (H,W,3) <f8 (weights of faces[face][0..2], also of
 * uv_faces[face][0..2]), position (H,W,3) <f8 (canonical surface point), covered (H,W) |u1. */
#ifndef E3G_BAKE_UVMAP_H
#define E3G_BAKE_UVMAP_H

#include "embree_device.h"
#include "npy.h"
#include "dense.h"

typedef struct e3g_uvmap {
    int h, w;
    int32_t *face;     /* h x w */
    double *bary;      /* h x w x 3 */
    double *position;  /* h x w x 3 */
    uint8_t *covered;  /* h x w */
} e3g_uvmap;

/* Texel centre in UV. */
void e3g_uvmap_texel_uv(int h, int w, int j, int i, double uv[2]);

/* Bakes an h x w map (each 1..8192) of dense template d. dev may be NULL. */
int e3g_uvmap_bake(e3g_embree *dev, const e3g_dense *d, int h, int w, int progress,
                   e3g_uvmap **out, e3g_err *err);
void e3g_uvmap_free(e3g_uvmap *m);
int e3g_uvmap_to_npz(const e3g_uvmap *m, e3g_npz **out, e3g_err *err);

#endif

/* uvmap_bake.h — baking the UV-to-surface map (struct, texel convention and file layout in
 * core/body/uvmap.h) of the dense template. Covered texels are found by rays along -z against the
 * UV triangles laid flat at z = 0 in an Embree scene (where the centre lies in several triangles,
 * on a shared edge or in overlapping charts, the lowest triangle index wins); uncovered texels
 * take the nearest UV triangle (closest point in 2D by rtcPointQuery, ties to the lowest index)
 * for padding and are marked covered = 0. */
#ifndef E3G_UVMAP_BAKE_H
#define E3G_UVMAP_BAKE_H

#include "dense.h"
#include "embree_device.h"
#include "uvmap.h"

/* Bakes an h x w map (each 1..8192) of dense template d. dev may be NULL. */
int e3g_uvmap_bake(e3g_embree *dev, const e3g_dense *d, int h, int w, int progress,
                   e3g_uvmap **out, e3g_err *err);

#endif

/* uvmap.h — the UV-to-surface map: for each texel centre of an H x W map of the dense UV layout,
 * the dense triangle under it, its barycentric weights and the canonical surface point. Baked by
 * e3g-bake (bake/uvmap_bake.h says how) into bake/uvmap.npz, read by training. This header is the
 * one place the layout is written; the struct and its file need no Embree.
 *
 * The UV convention (this map and the decoders' UV features plane): an H x W plane, texel (row j,
 * column i) has its centre at uv = ((i + 0.5)/W, (j + 0.5)/H), so row 0 is v near 0 (with
 * SMPL-X's v-up UVs the plane is the texture image flipped vertically). Bilinear sampling at a UV
 * is PyTorch grid_sample with grid = 2 uv - 1 and align_corners=False: the plane covers [0,1]^2
 * exactly and texel centres sit at half-texel offsets.
 *
 * bake/uvmap.npz (deflated, keys in this order):
 *   face (H,W) <i4        dense triangle id, 0..M-1 (M given to the loader when known)
 *   bary (H,W,3) <f8      weights of faces[face][0..2] (also of uv_faces[face][0..2]): each in
 *                         [0,1] within 1e-9, summing to 1 within 1e-6
 *   position (H,W,3) <f8  canonical surface point, finite
 *   covered (H,W) |u1     1 where the texel centre lies in a UV triangle; 0 for padding texels,
 *                         which take the nearest UV triangle
 * H and W are 1..8192. Loading checks exactly these keys and dtypes, one (H,W) across the arrays
 * and the ranges above; errors name the file and the key. */
#ifndef E3G_UVMAP_H
#define E3G_UVMAP_H

#include "e3g.h"
#include "npy.h"

#include <stdint.h>

#define E3G_UVMAP_MAX_SIDE 8192

typedef struct e3g_uvmap {
    int h, w;
    int32_t *face;     /* h x w */
    double *bary;      /* h x w x 3 */
    double *position;  /* h x w x 3 */
    uint8_t *covered;  /* h x w */
} e3g_uvmap;

/* Texel centre in UV. */
void e3g_uvmap_texel_uv(int h, int w, int j, int i, double uv[2]);

/* Uninitialised arrays of an h x w map (each 1..8192, the caller's to ensure). */
e3g_uvmap *e3g_uvmap_alloc(int h, int w);
void e3g_uvmap_free(e3g_uvmap *m);

/* The checks of the layout above; nfaces > 0 bounds face by nfaces - 1, else face >= 0 only. */
int e3g_uvmap_check(const e3g_uvmap *m, int64_t nfaces, const char *path, e3g_err *err);

/* The npz layout above, checked first (faces >= 0 only). Save writes atomically and deflated, and
 * nothing when the check fails. */
int e3g_uvmap_to_npz(const e3g_uvmap *m, e3g_npz **out, e3g_err *err);
int e3g_uvmap_save(const e3g_uvmap *m, const char *path, e3g_err *err);
/* nfaces as for e3g_uvmap_check (the dense template's triangle count, or 0). */
int e3g_uvmap_from_npz(const e3g_npz *z, int64_t nfaces, e3g_uvmap **out, e3g_err *err);
int e3g_uvmap_load(const char *path, int64_t nfaces, e3g_uvmap **out, e3g_err *err);

#endif

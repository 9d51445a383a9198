/* skinning.h — per-Gaussian skinning weights, shared by bake, train and export: body Gaussians
 * take the skinning volume's weights at their canonical position (trilinear), face and hand
 * Gaussians keep their triangle's weights (the anchor's barycentre weights from subdiv). Also the
 * skinning volume itself (bake/skin_volume.npz) and its loader.
 *
 * bake/skin_volume.npz: weights (D,H,W,55) <f4, bbox_min (3) <f8, bbox_max (3) <f8.
 *   Axes (D,H,W) are (z,y,x): voxel (i,j,k) sits at
 *   bbox_min + (bbox_max - bbox_min) * (k/(W-1), j/(H-1), i/(D-1)),
 *   PyTorch's align_corners=True convention (the paper's code samples it with grid_sample). A
 *   point outside the box takes the weights of the nearest point of the box (border padding).
 *
 * The UV convention (bake/uvmap.npz and the decoders' UV features plane): an H x W plane, texel
 * (row j, column i) has its centre at uv = ((i + 0.5)/W, (j + 0.5)/H), so row 0 is v near 0
 * (with SMPL-X's v-up UVs the plane is the texture image flipped vertically). Bilinear sampling at
 * a UV is PyTorch grid_sample with grid = 2 uv - 1 and align_corners=False: the plane covers
 * [0,1]^2 exactly and texel centres sit at half-texel offsets. */
#ifndef E3G_SKINNING_H
#define E3G_SKINNING_H

#include "e3g.h"
#include "npy.h"

#define E3G_SKIN_JOINTS 55

typedef struct e3g_skin_volume {
    int d, h, w;            /* extents along z, y, x; each >= 2 */
    double bbox_min[3], bbox_max[3];
    float *weights;         /* d x h x w x 55, C order; rows sum to 1 up to float rounding */
} e3g_skin_volume;

/* Zeroed weights; extents must be >= 2 (checked by callers that take user input). */
e3g_skin_volume *e3g_skin_volume_alloc(int d, int h, int w);
void e3g_skin_volume_free(e3g_skin_volume *v);

/* Position of voxel (i, j, k) (axes z, y, x) as documented above. */
void e3g_skin_volume_voxel(const e3g_skin_volume *v, int i, int j, int k, double p[3]);

/* Trilinear weights at p (border padding), accumulated in double. */
void e3g_skin_volume_sample(const e3g_skin_volume *v, const double p[3], double out[55]);

/* The npz layout above. Loading checks shapes, a box with max > min on every axis, and finite
 * non-negative weights. */
int e3g_skin_volume_to_npz(const e3g_skin_volume *v, e3g_npz **out, e3g_err *err);
int e3g_skin_volume_from_npz(const e3g_npz *z, e3g_skin_volume **out, e3g_err *err);
int e3g_skin_volume_load(const char *path, e3g_skin_volume **out, e3g_err *err);

/* Skinning weights of n Gaussians (out n x 55): for part E3G_PART_BODY the volume's trilinear
 * weights at the canonical position pos[g]; for face and hand parts the triangle weights
 * tri_weights[g] (n x 55). Parallel, deterministic. Errors: a part label outside 0..3. */
int e3g_skin_weights(const e3g_skin_volume *v, const double *pos, const int32_t *part,
                     const double *tri_weights, int64_t n, double *out, e3g_err *err);

#endif

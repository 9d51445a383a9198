/* skin_volume.h — the skinning volume: LBS weights on a regular grid over the canonical box, for
 * the skinning of body Gaussians (core/body/skinning.h). Baked by e3g-bake (bake/volume_bake.h
 * says how) into bake/skin_volume.npz, read by training. This header is the one place the layout
 * is written.
 *
 * bake/skin_volume.npz (deflated, keys in this order):
 *   weights (D,H,W,55) <f4   finite, >= 0, each voxel's row summing to 1 within 1e-4
 *   bbox_min (3) <f8, bbox_max (3) <f8   the canonical box: finite, max > min on every axis
 *   D, H and W are 2..4096. Axes (D,H,W) are (z,y,x): voxel (i,j,k) sits at
 *   bbox_min + (bbox_max - bbox_min) * (k/(W-1), j/(H-1), i/(D-1)),
 *   PyTorch's align_corners=True convention (the paper's code samples it with grid_sample). A
 *   point outside the box takes the weights of the nearest point of the box (border padding).
 * Loading checks exactly these keys and dtypes, the shapes and the ranges above; errors name the
 * file and the key. */
#ifndef E3G_SKIN_VOLUME_H
#define E3G_SKIN_VOLUME_H

#include "e3g.h"
#include "npy.h"

#define E3G_SKIN_JOINTS 55
#define E3G_SKIN_VOLUME_MAX_SIDE 4096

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

/* The same weights (bit-identical) and their Jacobian wrt p: jac[a * 55 + j] = d out[j] / d p[a]
 * (a = x, y, z). Along an axis where the border clamps (p at or beyond a face of the box) that
 * axis's partials are 0. */
void e3g_skin_volume_sample_grad(const e3g_skin_volume *v, const double p[3], double out[55],
                                 double jac[3 * 55]);

/* The checks of the layout above; `path` names the file in messages. */
int e3g_skin_volume_check(const e3g_skin_volume *v, const char *path, e3g_err *err);

/* The npz layout above, checked first. Save writes atomically and deflated, and nothing when the
 * check fails. */
int e3g_skin_volume_to_npz(const e3g_skin_volume *v, e3g_npz **out, e3g_err *err);
int e3g_skin_volume_save(const e3g_skin_volume *v, const char *path, e3g_err *err);
int e3g_skin_volume_from_npz(const e3g_npz *z, e3g_skin_volume **out, e3g_err *err);
int e3g_skin_volume_load(const char *path, e3g_skin_volume **out, e3g_err *err);

#endif

/* scales.h — Gaussian scales from nearest neighbours. Initial scales: per Gaussian the RMS
 * distance to its 3 nearest OTHER anchors, sqrt(mean of the 3 squared distances) (as 3DGS
 * initialises from its point cloud), for any anchor set: bake writes the canonical one. Posed
 * base scales: the same from the posed centres with the reference's floor, for train and export
 * at every render. Exact and deterministic (knn.h): ties among equal distances go to the lower
 * index. */
#ifndef E3G_SCALES_H
#define E3G_SCALES_H

#include "e3g.h"
#include "embree_device.h"

#define E3G_SCALE_NEIGHBOURS 3

/* scale[g] for n anchors pos (n x 3), n >= 2 (with fewer than 4 anchors, all others are used).
 * dev: a device to share, or NULL. */
int e3g_initial_scales(e3g_embree *dev, const double *pos, int64_t n, double *scale,
                       e3g_err *err);

/* The reference's base scales of posed Gaussians (simple_knn distCUDA2, recomputed at every
 * render): per centre d2 = max(mean squared distance to its 3 nearest OTHER centres,
 * E3G_POSED_SCALE_MIN_D2), scale[g] = sqrt(d2) (a constant: no gradient flows through it).
 * Positions are taken to double and searched with the grid KNN (e3g_knn_self_grid_wsf: exact,
 * ties to the lower index, bit-identical for any thread count), whose workspace and rows are kept
 * per calling thread for the next call. n >= 4. Errors: n, non-finite positions (naming the
 * Gaussian). */
#define E3G_POSED_SCALE_MIN_D2 1e-7
int e3g_posed_scales(const float *pos, int64_t n, float *scale, e3g_err *err);

#endif

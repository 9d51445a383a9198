/* scales.h — initial Gaussian scales: per Gaussian the RMS distance to its 3 nearest OTHER
 * anchors, sqrt(mean of the 3 squared distances) (as 3DGS initialises from its point cloud), for
 * any anchor set: bake writes the canonical one, train and export call it in each posed set.
 * Exact and deterministic (knn.h): ties among equal distances go to the lower index. */
#ifndef E3G_SCALES_H
#define E3G_SCALES_H

#include "e3g.h"
#include "embree_device.h"

#define E3G_SCALE_NEIGHBOURS 3

/* scale[g] for n anchors pos (n x 3), n >= 2 (with fewer than 4 anchors, all others are used).
 * dev: a device to share, or NULL. */
int e3g_initial_scales(e3g_embree *dev, const double *pos, int64_t n, double *scale,
                       e3g_err *err);

#endif

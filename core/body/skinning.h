/* skinning.h — per-Gaussian skinning weights, shared by bake, train and export: body Gaussians
 * take the skinning volume's weights (skin_volume.h) at their canonical position (trilinear), face
 * and hand Gaussians keep their triangle's weights (the anchor's barycentre weights from subdiv).
 */
#ifndef E3G_SKINNING_H
#define E3G_SKINNING_H

#include "e3g.h"
#include "skin_volume.h"

/* Skinning weights of n Gaussians (out n x 55): for part E3G_PART_BODY the volume's trilinear
 * weights at the canonical position pos[g]; for face and hand parts the triangle weights
 * tri_weights[g] (n x 55). Parallel, deterministic. Errors: a part label outside 0..3. */
int e3g_skin_weights(const e3g_skin_volume *v, const double *pos, const int32_t *part,
                     const double *tri_weights, int64_t n, double *out, e3g_err *err);

#endif

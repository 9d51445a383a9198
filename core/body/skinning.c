/* skinning.c — per-Gaussian skinning weights (skinning.h): volume trilinear for body, triangle
 * weights for face and hands. The volume itself and its file are skin_volume.c; baking it is
 * bake/volume_bake.c. */
#include "skinning.h"
#include "body.h"
#include "threads.h"

#include <stdlib.h>
#include <string.h>

typedef struct weights_job {
    const e3g_skin_volume *v;
    const double *pos, *tri;
    const int32_t *part;
    double *out;
} weights_job;

static void weights_chunk(void *ctx, int64_t begin, int64_t end, int64_t chunk)
{
    (void)chunk;
    weights_job *J = ctx;
    for (int64_t g = begin; g < end; g++) {
        double *o = J->out + g * E3G_SKIN_JOINTS;
        if (J->part[g] == E3G_PART_BODY)
            e3g_skin_volume_sample(J->v, J->pos + 3 * g, o);
        else
            memcpy(o, J->tri + g * E3G_SKIN_JOINTS, E3G_SKIN_JOINTS * sizeof *o);
    }
}

int e3g_skin_weights(const e3g_skin_volume *v, const double *pos, const int32_t *part,
                     const double *tri_weights, int64_t n, double *out, e3g_err *err)
{
    for (int64_t g = 0; g < n; g++)
        if (part[g] < E3G_PART_BODY || part[g] > E3G_PART_RHAND)
            return e3g_fail(err, "skinning weights: Gaussian %lld: part label %d, expected 0..3",
                            (long long)g, part[g]);
    weights_job J = {v, pos, tri_weights, part, out};
    e3g_parallel_for(n, 1024, weights_chunk, &J);
    return 0;
}

/* scales.c — initial scales from the 3 nearest other anchors (scales.h), by the exact KNN of
 * knn.h. Not here: what train/export do with them (scale = 2 sigma x this). */
#include "scales.h"
#include "knn.h"

#include <math.h>
#include <stdlib.h>

int e3g_initial_scales(e3g_embree *dev, const double *pos, int64_t n, double *scale,
                       e3g_err *err)
{
    if (n < 2)
        return e3g_fail(err, "initial scales: expected at least 2 anchors, got %lld",
                        (long long)n);
    int k = n - 1 < E3G_SCALE_NEIGHBOURS ? (int)(n - 1) : E3G_SCALE_NEIGHBOURS;
    e3g_knn *t = e3g_knn_new(dev, pos, n, err);
    if (!t)
        return e3g_failwrap(err, "initial scales");
    int32_t *idx = e3g_malloc((size_t)n * k * sizeof *idx);
    double *d2 = e3g_malloc((size_t)n * k * sizeof *d2);
    int rc = e3g_knn_query_self(t, k, idx, d2, err);
    for (int64_t g = 0; rc == 0 && g < n; g++) {
        double s = 0;
        for (int j = 0; j < k; j++)
            s += d2[g * k + j];
        scale[g] = sqrt(s / k);
    }
    free(idx);
    free(d2);
    e3g_knn_free(t);
    return rc;
}

/* scales.c — scales from the 3 nearest other anchors (scales.h): the initial ones by knn.h's
 * Embree KNN, the posed base scales (reference distCUDA2 with its 1e-7 floor) by its grid KNN.
 * Not here: what train/export do with them (s = (rho + 1) x base, deform.h). */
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

int e3g_posed_scales(const float *pos, int64_t n, float *scale, e3g_err *err)
{
    if (n < E3G_SCALE_NEIGHBOURS + 1)
        return e3g_fail(err, "posed scales: expected at least %d Gaussians, got %lld",
                        E3G_SCALE_NEIGHBOURS + 1, (long long)n);
    const int k = E3G_SCALE_NEIGHBOURS;
    double *p = e3g_malloc((size_t)n * 3 * sizeof *p);
    for (int64_t i = 0; i < 3 * n; i++) p[i] = pos[i];
    int32_t *idx = e3g_malloc((size_t)n * k * sizeof *idx);
    double *d2 = e3g_malloc((size_t)n * k * sizeof *d2);
    int rc = e3g_knn_self_grid(p, n, k, idx, d2, err);
    if (rc != 0) {
        /* the grid names the point; here it is a Gaussian's posed centre */
        e3g_failwrap(err, "posed scales");
    }
    for (int64_t g = 0; rc == 0 && g < n; g++) {
        double s = 0;
        for (int j = 0; j < k; j++) s += d2[g * k + j];
        scale[g] = (float)sqrt(fmax(s / k, E3G_POSED_SCALE_MIN_D2));
    }
    free(p);
    free(idx);
    free(d2);
    return rc;
}

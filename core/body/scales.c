/* scales.c — scales from the 3 nearest other anchors (scales.h): the initial ones by knn.h's
 * Embree KNN, the posed base scales (reference distCUDA2 with its 1e-7 floor) by its grid KNN
 * (float positions taken to double exactly, a workspace kept per thread between calls).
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

/* Per calling thread: the grid's workspace and the rows' buffer, kept for the next call (train
 * recomputes the base scales at every render: fresh pages each time would cost more than the
 * search). Never freed: about 90 bytes per Gaussian of the largest call. */
static _Thread_local struct {
    e3g_knn_grid_ws *ws;
    double *d2;
    int64_t cap;
} tls;

int e3g_posed_scales(const float *pos, int64_t n, float *scale, e3g_err *err)
{
    if (n < E3G_SCALE_NEIGHBOURS + 1)
        return e3g_fail(err, "posed scales: expected at least %d Gaussians, got %lld",
                        E3G_SCALE_NEIGHBOURS + 1, (long long)n);
    const int k = E3G_SCALE_NEIGHBOURS;
    if (!tls.ws) tls.ws = e3g_knn_grid_ws_new();
    if (n > tls.cap) {
        free(tls.d2);
        tls.cap = n + n / 8;
        tls.d2 = e3g_malloc((size_t)tls.cap * k * sizeof *tls.d2);
    }
    double *d2 = tls.d2;
    if (e3g_knn_self_grid_wsf(tls.ws, pos, n, k, NULL, d2, err) != 0) {
        /* the grid names the point; here it is a Gaussian's posed centre */
        return e3g_failwrap(err, "posed scales");
    }
    for (int64_t g = 0; g < n; g++) {
        double s = 0;
        for (int j = 0; j < k; j++) s += d2[g * k + j];
        scale[g] = (float)sqrt(fmax(s / k, E3G_POSED_SCALE_MIN_D2));
    }
    return 0;
}

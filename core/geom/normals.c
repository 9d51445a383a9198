/* normals.c — area-weighted vertex normals (normals.h): face cross products summed per vertex in
 * double, serially in face order, then normalised. Validates nothing: indices must be in range. */
#include "normals.h"

#include "e3g.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* acc (nv x 3, zeroed here) = per vertex, the sum of its faces' unnormalised normals. */
static void accumulate(const double *verts, int nv, const int32_t *faces, int nf, double *acc)
{
    memset(acc, 0, (size_t)nv * 3 * sizeof *acc);
    for (int f = 0; f < nf; f++) {
        const int32_t *c = faces + 3 * (size_t)f;
        const double *a = verts + 3 * c[0], *b = verts + 3 * c[1], *d = verts + 3 * c[2];
        double e1[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
        double e2[3] = {d[0] - a[0], d[1] - a[1], d[2] - a[2]};
        double n[3] = {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2],
                       e1[0] * e2[1] - e1[1] * e2[0]};
        for (int k = 0; k < 3; k++)
            for (int q = 0; q < 3; q++)
                acc[3 * c[k] + q] += n[q];
    }
}

void e3g_vertex_normals(const double *verts, int nv, const int32_t *faces, int nf, double *out)
{
    accumulate(verts, nv, faces, nf, out);
    for (int v = 0; v < nv; v++) {
        double *p = out + 3 * (size_t)v;
        double len = sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
        for (int q = 0; q < 3; q++)
            p[q] = len > 0 ? p[q] / len : 0.0;
    }
}

void e3g_vertex_normals_f(const double *verts, int nv, const int32_t *faces, int nf, float *out)
{
    double *n = e3g_malloc((size_t)nv * 3 * sizeof *n + 1);
    e3g_vertex_normals(verts, nv, faces, nf, n);
    for (size_t i = 0; i < (size_t)nv * 3; i++)
        out[i] = (float)n[i];
    free(n);
}

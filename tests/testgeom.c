/* testgeom.c — brute-force references the geometry tests compare against (k nearest points,
 * closest triangle) and random point sets with many exact ties. Test code only. */
#include "testgeom.h"

#include "knn.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef struct pair { double d2; int32_t i; } pair;

static int pair_cmp(const void *a, const void *b)
{
    const pair *x = a, *y = b;
    if (x->d2 != y->d2) return x->d2 < y->d2 ? -1 : 1;
    return (x->i > y->i) - (x->i < y->i);
}

/* Brute-force k nearest (same distance formula as knn.c), skipping index `skip` (-1: none). */
int t_brute_knn(const double *p, int64_t n, const double q[3], int k, int32_t skip, int32_t *idx,
                double *d2)
{
    pair *all = malloc(sizeof(pair) * n);
    int m = 0;
    for (int64_t i = 0; i < n; i++) {
        if (i == skip) continue;
        double dx = p[3 * i] - q[0], dy = p[3 * i + 1] - q[1], dz = p[3 * i + 2] - q[2];
        all[m].d2 = dx * dx + dy * dy + dz * dz;
        all[m++].i = (int32_t)i;
    }
    qsort(all, m, sizeof *all, pair_cmp);
    int got = m < k ? m : k;
    for (int j = 0; j < got; j++) {
        idx[j] = all[j].i;
        d2[j] = all[j].d2;
    }
    free(all);
    return got;
}

/* Brute-force closest triangle: min (d2, face). */
void t_brute_closest(const double *v, const int32_t *f, int64_t nf, const double q[3],
                     int32_t *face, double *best)
{
    *face = -1;
    *best = INFINITY;
    for (int64_t t = 0; t < nf; t++) {
        double pt[3], b[3];
        double d2 = e3g_closest_on_triangle(q, v + 3 * f[3 * t], v + 3 * f[3 * t + 1],
                                            v + 3 * f[3 * t + 2], pt, b);
        if (d2 < *best) {
            *best = d2;
            *face = (int32_t)t;
        }
    }
}

/* Random points on a coarse lattice (many exactly equal distances) plus duplicates. */
double *t_lattice_points(t_rng *rng, int n)
{
    double *p = malloc(sizeof(double) * 3 * n);
    for (int i = 0; i < n; i++) {
        if (i > 10 && t_urand(rng) < 0.05) {
            int j = (int)(t_urand(rng) * i);
            memcpy(p + 3 * i, p + 3 * j, 3 * sizeof(double));
            continue;
        }
        for (int c = 0; c < 3; c++)
            p[3 * i + c] = t_urand(rng) < 0.5 ? floor(t_urange(rng, 0, 12)) * 0.25
                                                 : t_urange(rng, -0.3, 3.3);
    }
    return p;
}

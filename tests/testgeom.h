/* testgeom.h — brute-force geometry references shared by the unit tests of core/geom/knn,
 * core/body/scales and bake/ (never linked into the programs). */
#ifndef E3G_TESTGEOM_H
#define E3G_TESTGEOM_H

#include "testutil.h"

#include <stdint.h>

/* Brute-force k nearest of q among the n points p (same distance formula as knn.c, ties by lower
 * index), skipping index skip (-1: none). Fills idx/d2 with min(k, candidates) entries and
 * returns that count. */
int t_brute_knn(const double *p, int64_t n, const double q[3], int k, int32_t skip, int32_t *idx,
                double *d2);

/* Brute-force closest of the nf triangles (vertices v, faces f) to q: the lowest face of least
 * squared distance in *face (-1 when nf is 0) and that distance in *best. */
void t_brute_closest(const double *v, const int32_t *f, int64_t nf, const double q[3],
                     int32_t *face, double *best);

/* n random points (malloc'd, n x 3) on a coarse lattice (many exactly equal distances) plus
 * duplicates, drawn from rng. */
double *t_lattice_points(t_rng *rng, int n);

#endif

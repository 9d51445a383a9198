/* normals.h — area-weighted vertex normals of a triangle mesh given as plain arrays: the one
 * implementation behind the mesh renderer's shading, e3g-views' Lambert shading and the scan
 * synthesiser's clothing offsets. Sums in double, serially in face order (the same bits for any
 * thread count); written as double or float. */
#ifndef E3G_NORMALS_H
#define E3G_NORMALS_H

#include <stdint.h>

/* Unit normals of verts (nv x 3) into out (nv x 3): for each vertex the sum of the unnormalised
 * cross products (b - a) x (c - a) of its faces (faces: nf x 3 indices, already validated),
 * divided by its length; (0, 0, 0) where that length is 0. */
void e3g_vertex_normals(const double *verts, int nv, const int32_t *faces, int nf, double *out);

/* The same normals, each rounded once from the double division to float. */
void e3g_vertex_normals_f(const double *verts, int nv, const int32_t *faces, int nf, float *out);

#endif

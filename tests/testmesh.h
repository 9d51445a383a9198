/* testmesh.h — a hand-built textured mesh shared by the core/mesh and dataset/thuman unit tests
 * (never linked into the programs). */
#ifndef E3G_TESTMESH_H
#define E3G_TESTMESH_H

#include "mesh.h"

/* A cube of 8 corners, 12 triangles, every face its own UV square: 24 UVs, seams on every edge.
 * The caller frees it with e3g_mesh_free. */
e3g_mesh *t_mesh_cube(void);

#endif

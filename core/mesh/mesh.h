/* mesh.h — a textured triangle mesh as plain arrays, as scans, views and export exchange it:
 * positions, triangles, per-corner UVs (uv_faces index uv, so seams are explicit) and the path of
 * one texture image. Loaded and saved through OpenMesh (core/mesh/openmesh_bridge.cpp: OBJ with
 * per-corner texture coordinates; polygons are triangulated on load). */
#ifndef E3G_MESH_H
#define E3G_MESH_H

#include "e3g.h"

typedef struct e3g_mesh {
    int nv, nf, nuv;
    double *verts;      /* nv x 3 */
    int32_t *faces;     /* nf x 3, counter-clockwise seen from outside */
    double *uv;         /* nuv x 2, OBJ convention: v up (row 0 of the texture image is v = 1) */
    int32_t *uv_faces;  /* nf x 3 indices into uv, or NULL when the mesh has no UVs */
    char texture[4096]; /* texture image path ("" if none), resolved relative to the OBJ */
} e3g_mesh;

e3g_mesh *e3g_mesh_alloc(int nv, int nf, int nuv);
void e3g_mesh_free(e3g_mesh *m);
/* OBJ (+ its .mtl's map_Kd for the texture path). Errors name the file and the line/field. */
int e3g_mesh_load(const char *path, e3g_mesh **out, e3g_err *err);
/* Writes OBJ (+ .mtl naming `texture_name` as map_Kd when non-NULL), atomically. */
int e3g_mesh_save(const char *path, const e3g_mesh *m, const char *texture_name, e3g_err *err);

#endif

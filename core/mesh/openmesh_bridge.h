/* openmesh_bridge.h — the C face of core/mesh/openmesh_bridge.cpp: OBJ text <-> triangle arrays through
 * OpenMesh 9 (TriMesh with per-halfedge texture coordinates, Options::FaceTexCoord). The bridge
 * sees only pre-validated text (core/mesh/mesh.c checks indices and numbers and names file:line, and
 * triangulates polygons, before OpenMesh parses it); it knows nothing of files or materials.
 * No C++ type crosses this header; every array it returns is malloc'd and owned by the caller. */
#ifndef E3G_OPENMESH_BRIDGE_H
#define E3G_OPENMESH_BRIDGE_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef struct e3g_om_tri {
    int nv, nf, nuv;
    double *verts;     /* nv x 3 */
    int32_t *faces;    /* nf x 3 */
    double *uv;        /* nuv x 2 */
    int32_t *uv_faces; /* nf x 3, or NULL */
} e3g_om_tri;

/* Frees the arrays (not the struct) and zeroes it. */
void e3g_om_tri_clear(e3g_om_tri *t);

/* Parses OBJ text (v / vt / triangular f lines) with OpenMesh. with_uv: read per-corner texture
 * coordinates; equal coordinates become one uv entry, in order of first use, so seams (one vertex,
 * several coordinates) stay seams. Returns 0, or -1 with a message in msg. Thread-safe. */
int e3g_om_read_obj_text(const char *text, size_t n, int with_uv, e3g_om_tri *out, char *msg,
                         size_t msg_cap);

/* Writes t as OBJ text with OpenMesh (`precision` significant digits; per-corner vt when
 * t->uv_faces). *text is malloc'd and NUL-terminated. A face OpenMesh cannot add to a manifold
 * mesh gets its own copies of its vertices, so no face is lost. Thread-safe. */
int e3g_om_write_obj_text(const e3g_om_tri *t, int precision, char **text, size_t *n, char *msg,
                          size_t msg_cap);

#ifdef __cplusplus
}
#endif

#endif

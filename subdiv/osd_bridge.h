/* osd_bridge.h — OpenSubdiv 3.5 Far behind a plain C API (implemented in osd_bridge.cpp; no C++
 * type crosses). One opaque e3g_osd holds a uniformly refined triangle mesh with one face-varying
 * (UV) channel; the data riding on it are plain arrays of doubles of any width k, refined with
 * the refiner's own stencils.
 *
 * Schemes. Both use Far's Loop topology (every triangle splits 1 -> 4; Far's bilinear scheme
 * would split a triangle into three quads, so it is not used):
 *   E3G_OSD_LINEAR  vertex data by InterpolateVarying: a new edge vertex is exactly
 *                   0.5 a + 0.5 b, an old vertex is copied (the paper's midpoint split);
 *                   UVs face-varying with FVAR_LINEAR_ALL (also exact midpoints).
 *   E3G_OSD_LOOP    vertex data by Interpolate (smooth Loop masks, boundary edges kept as
 *                   crease curves: VTX_BOUNDARY_EDGE_ONLY); UVs face-varying with
 *                   FVAR_LINEAR_BOUNDARIES: chart boundaries (seams) stay piecewise linear on the
 *                   original UV edges, so charts neither shrink nor grow into each other, while
 *                   chart interiors are smoothed like the geometry.
 * Seams stay seams in both: a vertex on a seam keeps one UV value per side.
 * VTX_BOUNDARY_EDGE_ONLY is set for both (Far's default, VTX_BOUNDARY_NONE, would tag faces on a
 * boundary as holes and drop them); refinement is RefineUniform(level) with
 * fullTopologyInLastLevel. Vertex order of the last level is Far's default: at level 1 the first
 * nv vertices are the base vertices in order, then one vertex per base edge.
 *
 * Errors: functions return 0 or a negative E3G_OSD_E* code and fill err (if non-NULL); no
 * exception leaves the bridge. Far's own error and warning messages are captured into err
 * instead of being printed. */
#ifndef E3G_OSD_BRIDGE_H
#define E3G_OSD_BRIDGE_H

#ifdef __cplusplus
extern "C" { /* e3g.h has no guards of its own: its functions must get C linkage here too */
#endif

#include "e3g.h"

typedef enum { E3G_OSD_LINEAR = 0, E3G_OSD_LOOP = 1 } e3g_osd_scheme;

enum {
    E3G_OSD_OK = 0,
    E3G_OSD_EINVAL = -1,     /* bad arguments: counts, level, index out of range, degenerate face */
    E3G_OSD_ETOPOLOGY = -2,  /* Far rejected the topology */
    E3G_OSD_ENOMEM = -3,
    E3G_OSD_EINTERNAL = -4   /* any other exception inside OpenSubdiv */
};

#define E3G_OSD_MAX_LEVEL 6

/* Parses "linear" / "loop"; returns 0, or -1 for anything else. */
int e3g_osd_scheme_parse(const char *name, e3g_osd_scheme *out);
const char *e3g_osd_scheme_name(e3g_osd_scheme s);

typedef struct e3g_osd e3g_osd;

/* Builds and refines. faces: nf x 3 vertex indices (CCW), ft: nf x 3 indices into nvt UV values.
 * level in [0, E3G_OSD_MAX_LEVEL]; 0 keeps the base mesh. The arrays are copied; *out is owned
 * by the caller (e3g_osd_free). */
int e3g_osd_create(int nv, int nf, const int32_t *faces, int nvt, const int32_t *ft,
                   e3g_osd_scheme scheme, int level, e3g_osd **out, e3g_err *err);
void e3g_osd_free(e3g_osd *h);

int e3g_osd_level(const e3g_osd *h);
e3g_osd_scheme e3g_osd_get_scheme(const e3g_osd *h);
int e3g_osd_base_vertices(const e3g_osd *h);
int e3g_osd_base_fvar_values(const e3g_osd *h);
/* Counts of the last level. Faces are triangles: nf * 4^level of them, none dropped. */
int e3g_osd_num_vertices(const e3g_osd *h);
int e3g_osd_num_faces(const e3g_osd *h);
int e3g_osd_num_fvar_values(const e3g_osd *h);

/* Last-level faces (num_faces x 3) and their face-varying value indices (num_faces x 3). */
int e3g_osd_faces(const e3g_osd *h, int32_t *faces, e3g_err *err);
int e3g_osd_fvar_faces(const e3g_osd *h, int32_t *ft, e3g_err *err);

/* Refines per-vertex data: src is base_vertices x k (row-major), dst is num_vertices x k.
 * Level by level through Far::PrimvarRefinerReal<double> (Interpolate for loop,
 * InterpolateVarying for linear), with a runtime-width primvar view; two scratch buffers of the
 * largest intermediate level are the only extra memory. */
int e3g_osd_refine_vertex(const e3g_osd *h, const double *src, int k, double *dst, e3g_err *err);
/* Refines face-varying data (InterpolateFaceVarying):
 * base_fvar_values x k -> num_fvar_values x k. */
int e3g_osd_refine_fvar(const e3g_osd *h, const double *src, int k, double *dst, e3g_err *err);

/* Stencils from the base vertices straight to the last level (Far::StencilTableFactoryReal<double>,
 * varying mode for linear, vertex mode for loop): last-level vertex i is
 *   sum_{j < size[i]} weight[offset[i] + j] * base[index[offset[i] + j]].
 * They let the caller refine arbitrarily wide data (posedirs) row by row, in parallel, straight
 * into its own output type. The arrays belong to h and live until e3g_osd_free. */
typedef struct e3g_osd_stencils {
    int count;              /* = num_vertices */
    const int32_t *offset;  /* count */
    const int32_t *size;    /* count */
    const int32_t *index;   /* offset[count-1] + size[count-1] */
    const double *weight;   /* same length as index */
} e3g_osd_stencils;

/* Builds the table on first call and caches it in h (so h is not const here; not thread-safe
 * against concurrent first calls on the same h). */
int e3g_osd_get_stencils(e3g_osd *h, e3g_osd_stencils *out, e3g_err *err);

#ifdef __cplusplus
}
#endif

#endif

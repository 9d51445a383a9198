/* dense.h — the dense template and its anchors: the body model subdivided (by e3g-subdiv,
 * subdiv/dense_build.h), every per-vertex quantity refined with the same stencils, plus one anchor
 * per dense triangle. Written to subdiv/dense.npz, read by bake (and later stages). This header
 * is the one place the layout is written; loading it needs no OpenSubdiv.
 *
 * subdiv/dense.npz (deflated), N dense vertices, M dense triangles (= anchors), T dense UVs,
 * K = num_betas + num_expression kept blendshape columns (shape first, then expression):
 *   vertices (N,3) <f8            refined v_template
 *   faces (M,3) <i4               CCW-outward triangles; triangle id = row index
 *   uv (T,2) <f8, uv_faces (M,3) <i4   face-varying UVs: seams stay seams
 *   weights (N,55) <f8            refined skinning weights (rows sum to 1, entries >= 0)
 *   parts (N) <i4                 part label: argmax of the refined one-hot labels, a tie going
 *                                 to the lower label (E3G_PART_BODY < FACE < LHAND < RHAND)
 *   shapedirs (N,3,K) <f4         kept shape + expression columns, refined
 *   posedirs (N,3,486) <f4        refined pose correctives (absent with posedirs off)
 *   joints_template (55,3) <f8    base J_regressor . base v_template (joints come from the base)
 *   kintree_parents (55) <i4      parents, -1 for the root
 *   num_betas () <i4, num_expression () <i4   the K split
 *   level () <i4, scheme () <i4     refinement levels; 0 linear, 1 loop
 *   anchor_position (M,3) <f8     triangle centroid
 *   anchor_uv (M,2) <f8           centroid of the triangle's three UVs
 *   anchor_frame (M,3,3) <f8      rows = tangent, bitangent, normal (orthonormal, right-handed):
 *                                 normal = normalised (p1-p0)x(p2-p0); tangent = dP/du from the
 *                                 triangle's UV edges, made perpendicular to the normal and
 *                                 normalised (the edge p1-p0 if the UV mapping is degenerate);
 *                                 bitangent = normal x tangent. Where the UVs are mirrored the
 *                                 bitangent points along -dP/dv.
 *   anchor_part (M) <i4           majority label of the three vertices; all three different: the
 *                                 label of the vertex with the lowest index
 *   anchor_face (M) <i4           triangle id (0..M-1)
 *   anchor_weights (M,55) <f8     mean of the three vertex rows (also the barycentre weights)
 *   anchor_shapedirs (M,3,K) <f4, anchor_posedirs (M,3,486) <f4 (with posedirs)  vertex means
 * Precision-bearing arrays are f8 so tests and downstream geometry can be tight; the two big
 * blendshape arrays are f4 (posedirs alone are 1458 values per vertex). */
#ifndef E3G_DENSE_H
#define E3G_DENSE_H

#include "body.h"

#define E3G_NPARTS 4

/* Refinement schemes (the values of the "scheme" key) and the deepest level a file may hold. */
enum { E3G_DENSE_LINEAR = 0, E3G_DENSE_LOOP = 1 };
#define E3G_DENSE_MAX_LEVEL 6

typedef struct e3g_dense {
    int level;
    int scheme;              /* E3G_DENSE_LINEAR or E3G_DENSE_LOOP */
    int nv, nf, nuv;         /* N, M, T */
    int num_betas, num_expression; /* K = their sum */
    int has_posedirs;
    double *vertices;        /* N x 3 */
    int32_t *faces;          /* M x 3 */
    double *uv;              /* T x 2 */
    int32_t *uv_faces;       /* M x 3 */
    double *weights;         /* N x 55 */
    int32_t *parts;          /* N */
    float *shapedirs;        /* N x 3 x K */
    float *posedirs;         /* N x 3 x 486, or NULL */
    double joints_template[E3G_NJOINTS * 3];
    int32_t parents[E3G_NJOINTS];
    double *anchor_position; /* M x 3 */
    double *anchor_uv;       /* M x 2 */
    double *anchor_frame;    /* M x 9: rows tangent, bitangent, normal */
    int32_t *anchor_part;    /* M */
    int32_t *anchor_face;    /* M */
    double *anchor_weights;  /* M x 55 */
    float *anchor_shapedirs; /* M x 3 x K */
    float *anchor_posedirs;  /* M x 3 x 486, or NULL */
} e3g_dense;

void e3g_dense_free(e3g_dense *d);

/* The anchors (anchor_* arrays) from vertices/faces/uv/uv_faces/weights/parts/shapedirs/
 * posedirs already in d; (re)allocates the anchor arrays. Exposed for tests and the benchmark. */
int e3g_dense_compute_anchors(e3g_dense *d, int progress, e3g_err *err);

/* The tangent frame of one triangle (rows tangent, bitangent, normal) as documented above.
 * Returns 0, 1 when the UV mapping was degenerate (edge fallback), 2 when the triangle itself is
 * (zero area: an arbitrary orthonormal frame). */
int e3g_dense_triangle_frame(const double p0[3], const double p1[3], const double p2[3],
                             const double t0[2], const double t1[2], const double t2[2],
                             double frame[9]);

/* The npz layout above; save writes atomically and deflated. */
int e3g_dense_to_npz(const e3g_dense *d, e3g_npz **out, e3g_err *err);
int e3g_dense_save(const e3g_dense *d, const char *path, e3g_err *err);
/* Loads and validates: exactly the keys above with exactly their dtypes (posedirs and
 * anchor_posedirs both or neither), one N, M, T and K across the arrays, index ranges (faces < N,
 * uv_faces < T, parts and anchor_part 0..3, anchor_face < M, parents before their joint), the K
 * split and level/scheme ranges, finite values, weights >= 0 with rows summing to 1 within 1e-6,
 * orthonormal right-handed anchor frames within 1e-6, and anchor_part agreeing with the parts of
 * its triangle's vertices. Errors name the file and the key. */
int e3g_dense_load(const char *path, e3g_dense **out, e3g_err *err);
int e3g_dense_from_npz(const e3g_npz *z, e3g_dense **out, e3g_err *err);

#endif

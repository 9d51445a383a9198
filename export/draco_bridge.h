/* draco_bridge.h — Google Draco 1.5 behind a plain C API (implemented in draco_bridge.cpp; no C++
 * type crosses). Encodes one point cloud (faces == NULL) or one triangle mesh whose attributes are
 * plain arrays, for glTF's KHR_draco_mesh_compression, and decodes the result again so the caller
 * learns what a reader will get: the decoded point count, each attribute's decoded min / max and,
 * for point clouds, the largest decoded-minus-input error.
 *
 * Point clouds use Draco's sequential encoding (POINT_CLOUD_SEQUENTIAL_ENCODING), which keeps the
 * points in input order (the KD-tree method would reorder them) and never deduplicates. Meshes use
 * edgebreaker, which may reorder and split vertices: the decoded count is reported, not assumed.
 *
 * Quantisation (Draco's own): a float attribute with bits > 0 is quantised over its bounding box,
 * one range for all components (the largest component extent), 2^bits - 1 steps: the decoded
 * error is at most range / (2 * (2^bits - 1)). bits = 0 stores floats losslessly. Integer
 * attributes (u8 / u16) are always lossless.
 *
 * Errors: functions return 0 or -1 and fill err; no exception leaves the bridge. */
#ifndef E3G_DRACO_BRIDGE_H
#define E3G_DRACO_BRIDGE_H

#ifdef __cplusplus
extern "C" {
#endif

#include "e3g.h"

typedef enum { E3G_DRACO_POSITION = 0, E3G_DRACO_GENERIC = 1, E3G_DRACO_COLOR = 2 } e3g_draco_kind;
typedef enum { E3G_DRACO_F32 = 0, E3G_DRACO_U8 = 1, E3G_DRACO_U16 = 2 } e3g_draco_dtype;

typedef struct e3g_draco_attr {
    /* in */
    e3g_draco_kind kind;
    e3g_draco_dtype dtype;
    int ncomp;              /* 1..4 */
    int normalized;         /* integer data read as 0..1 (a glTF "normalized" accessor) */
    const void *data;       /* n x ncomp values of dtype, row-major */
    int bits;               /* float quantisation bits (1..30), 0 = lossless */
    /* out (after a successful encode) */
    int id;                 /* Draco unique id: the value KHR_draco_mesh_compression.attributes names */
    double min[4], max[4];  /* per component, of the decoded values */
    double max_err;         /* point clouds: max |decoded - input| over all values; meshes: -1 */
} e3g_draco_attr;

/* Encodes n points with nattr attributes; with faces (nf x 3 point indices) a mesh. *buf is
 * malloc'd (free()); *decoded_points / *decoded_faces (either may be NULL) are the counts a decoder
 * returns (n and 0 for point clouds). */
int e3g_draco_encode(int64_t n, const uint32_t *faces, int64_t nf, e3g_draco_attr *attrs,
                     int nattr, void **buf, size_t *len, int64_t *decoded_points,
                     int64_t *decoded_faces, e3g_err *err);

#ifdef __cplusplus
}
#endif

#endif

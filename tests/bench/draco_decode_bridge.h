/* draco_decode_bridge.h — Google Draco's decoder behind a plain C API, for the export benchmark
 * (bench_export.c): decodes the point cloud of a KHR_draco_mesh_compression blob and hands out
 * each attribute, found by its unique id (the number the glTF extension's "attributes" map
 * names), as floats (Draco dequantises; integers are converted, normalised ones to 0..1 when
 * asked). Only point clouds and meshes' points; no faces. No exception leaves the bridge. */
#ifndef E3G_BENCH_DRACO_DECODE_BRIDGE_H
#define E3G_BENCH_DRACO_DECODE_BRIDGE_H

#ifdef __cplusplus
extern "C" {
#endif

#include "e3g.h"

typedef struct bench_draco bench_draco;

/* Decodes buf (len bytes); NULL with err filled on failure. */
bench_draco *bench_draco_decode(const void *buf, size_t len, e3g_err *err);
void bench_draco_free(bench_draco *d);
int64_t bench_draco_points(const bench_draco *d);
/* Attribute `unique_id` as points x ncomp floats into out (the attribute must have ncomp
 * components). */
int bench_draco_floats(const bench_draco *d, int unique_id, int ncomp, float *out, e3g_err *err);

#ifdef __cplusplus
}
#endif

#endif

/* dense_build.h — refining a body model into the dense template (core/body/dense.h) with one
 * OpenSubdiv Far refiner (osd_bridge.h). The template's layout, loader and writer are in
 * core/body/dense.h; only building it needs OpenSubdiv. */
#ifndef E3G_DENSE_BUILD_H
#define E3G_DENSE_BUILD_H

#include "dense.h"
#include "osd_bridge.h"

typedef struct e3g_dense_opts {
    int level;              /* refinement levels, 0..E3G_DENSE_MAX_LEVEL (default 1) */
    e3g_osd_scheme scheme;  /* default linear */
    int num_betas;          /* shape columns kept (default 10), clamped to the model's */
    int num_expression;     /* expression columns kept (default 10), clamped to the model's */
    int posedirs;           /* 1 (default): refine and keep posedirs */
    int progress;           /* 1: progress lines on the long loops (default 0) */
} e3g_dense_opts;

/* The [subdiv] keys' schema defaults (config_schema.c); progress off. */
void e3g_dense_opts_default(e3g_dense_opts *o);

/* Refines body b. Errors (bad options, topology Far rejects) name the field. */
int e3g_dense_build(const e3g_body *b, const e3g_dense_opts *o, e3g_dense **out, e3g_err *err);

/* Refines one per-vertex array with the stencils: output row i (k values) is
 * sum_j weight_ij * (columns cols[0..k) of base row index_ij, at src + index_ij * stride), or
 * columns 0..k-1 when cols is NULL; accumulated in double, written to exactly one of dst_d /
 * dst_f (N x k). Parallel over rows in fixed chunks: the result ignores the thread count.
 * `what` names a progress line when progress is set. */
void e3g_dense_apply_stencils(const e3g_osd_stencils *st, const double *src, int64_t stride,
                              const int32_t *cols, int k, double *dst_d, float *dst_f,
                              const char *what, int progress);

#endif

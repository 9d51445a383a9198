/* anchors.h — the anchors: one per dense triangle (= one Gaussian), with everything the later
 * stages need to place and skin it. Written by e3g-bake (bake/bake_main.c) to bake/anchors.npz,
 * read by training and export. This header is the one place the layout is written.
 *
 * bake/anchors.npz (deflated, keys in this order), M anchors:
 *   position (M,3) <f8     canonical triangle centroid (dense.h anchor_position)
 *   uv (M,2) <f8           centroid of the triangle's UVs (dense.h anchor_uv), finite
 *   frame (M,3,3) <f8      rows tangent, bitangent, normal: orthonormal within 1e-6, det +1
 *   part (M) <i4           E3G_PART_BODY..E3G_PART_RHAND (0..3)
 *   face (M) <i4           dense triangle id, 0..M-1
 *   weights (M,55) <f8     skinning weights (skinning.h: the volume for body anchors, the
 *                          triangle's weights for face and hands): finite, >= 0, rows sum to 1
 *                          within 1e-4 (the volume is float)
 *   scale (M) <f8          initial scale (core/body/scales.h): finite, > 0
 * Loading checks that exactly these keys are present with exactly these dtypes, the shapes (one
 * M across the arrays) and the value ranges above; errors name the file and the key. */
#ifndef E3G_ANCHORS_H
#define E3G_ANCHORS_H

#include "e3g.h"
#include "npy.h"

#include <stdint.h>

typedef struct e3g_anchors {
    int m;             /* M >= 1 */
    double *position;  /* M x 3 */
    double *uv;        /* M x 2 */
    double *frame;     /* M x 9, rows tangent, bitangent, normal */
    int32_t *part;     /* M */
    int32_t *face;     /* M */
    double *weights;   /* M x 55 */
    double *scale;     /* M */
} e3g_anchors;

/* Uninitialised arrays for m anchors (m >= 1); free with e3g_anchors_free. */
e3g_anchors *e3g_anchors_alloc(int m);
void e3g_anchors_free(e3g_anchors *a);

/* The value checks of the layout above; `path` names the file in messages. */
int e3g_anchors_check(const e3g_anchors *a, const char *path, e3g_err *err);

/* The npz layout above (checked first: invalid anchors are an error, nothing is built). */
int e3g_anchors_to_npz(const e3g_anchors *a, e3g_npz **out, e3g_err *err);
/* Checks, then writes atomically and deflated: nothing is written when the check fails. */
int e3g_anchors_save(const e3g_anchors *a, const char *path, e3g_err *err);
int e3g_anchors_from_npz(const e3g_npz *z, e3g_anchors **out, e3g_err *err);
int e3g_anchors_load(const char *path, e3g_anchors **out, e3g_err *err);

#endif

/* gaussians_ply.h — the Inria 3DGS PLY layout (what the reference "gaussian-splatting" code and
 * most viewers read and write): one `vertex` element with float properties
 *   x y z nx ny nz f_dc_0 f_dc_1 f_dc_2 [f_rest_0 .. f_rest_K-1] opacity scale_0 scale_1 scale_2
 *   rot_0 rot_1 rot_2 rot_3
 * where opacity is stored as a logit, scales as natural logs, rot as a quaternion w x y z (not
 * necessarily unit) and colour as the SH degree-0 coefficient (rgb = 0.5 + C0 * f_dc).
 *
 * Reading accepts `format binary_little_endian 1.0` and `format ascii 1.0` (big-endian files are
 * refused with a message), the properties in any order, any PLY scalar type for them (converted
 * to float), extra properties of any type including lists (skipped), and other elements before
 * or after the vertex element (skipped). Normals are not needed. Loaded values are activated:
 * e3g_gaussians holds sigmoid(opacity), exp(scale), the normalised quaternion and rgb; f_rest_*
 * go to sh_rest as stored. Errors name the file and what is wrong (missing property, truncated
 * data, NaN/Inf at vertex k in property p, zero quaternion at vertex k, count mismatch, ...).
 *
 * Writing produces exactly the layout above, binary little-endian, with nx ny nz = 0, no
 * comments, so the same Gaussians give a byte-identical file; written atomically. */
#ifndef E3G_GAUSSIANS_PLY_H
#define E3G_GAUSSIANS_PLY_H

#include "gaussians.h"

/* Loads path into a fresh set (*out, free with e3g_gaussians_free); *out is NULL on failure. */
int e3g_gaussians_load_ply(const char *path, e3g_gaussians **out, e3g_err *err);
/* The same from bytes in memory; `path` only names the source in messages. */
int e3g_gaussians_parse_ply(const void *buf, size_t n, const char *path, e3g_gaussians **out,
                            e3g_err *err);

/* Serialises to PLY bytes (*buf malloc'd). Stored values are logit(opacity), log(scale),
 * (rgb - 0.5) / C0 and rot as given, computed in double and rounded to float. Opacity 0 and 1
 * are stored as the logits of the nearest floats inside (0, 1) (FLT_MIN and 1 - 2^-24), scale 0
 * as log(FLT_MIN). Fails, naming the Gaussian and field, on non-finite values, opacity outside
 * [0, 1], negative scales, a zero quaternion or non-finite sh_rest. */
int e3g_gaussians_serialize_ply(const e3g_gaussians *g, void **buf, size_t *n, e3g_err *err);
/* Serialises and writes atomically (temporary name, then rename). */
int e3g_gaussians_save_ply(const char *path, const e3g_gaussians *g, e3g_err *err);

#endif

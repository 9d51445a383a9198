/* glb.h — 3D Gaussians as binary glTF (.glb) with KHR_gaussian_splatting: one POINTS primitive
 * whose attributes are POSITION, KHR_gaussian_splatting:ROTATION (x, y, z, w unit quaternion),
 * :SCALE (linear standard deviations), :OPACITY (linear 0..1), :SH_DEGREE_0_COEF_0 (and degrees
 * 1..3 when g carries f_rest coefficients), and a COLOR_0 fallback for viewers without splats;
 * extension object {"kernel": "ellipse", "colorSpace": options.color_space}. Optionally skinned
 * (a skin over the joint nodes, JOINTS_0 / WEIGHTS_0 per Gaussian, and a Draco body mesh).
 *
 * Colour. g->rgb is the 3DGS colour 0.5 + C0 * sh_dc (display-referred sRGB, the space the
 * rasteriser blends in). SH_DEGREE_0_COEF_0 holds sh_dc = (rgb - 0.5) / C0, unclamped, so a splat
 * renderer reproduces rgb exactly as ours does. COLOR_0 holds (clamp(rgb, 0, 1), opacity), the
 * extension's "derived from the zeroth-order SH" fallback, without any transfer-function change.
 *
 * Compressions and their decoded error (q = quantisation; S = the uniform dequantisation scale,
 * the largest extent of the positions' bounding box or the largest Gaussian scale, whichever is
 * bigger; errors are per component, absolute, and exclude float32 rounding):
 *   none       float accessors for everything, COLOR_0 float. Exact.
 *   quantized  KHR_mesh_quantization, no decoder needed: POSITION unsigned short normalised with
 *              the node transform (translation = bbox min, uniform scale S), error <= S/131070;
 *              ROTATION signed short normalised, error <= 1/65534 (+ renormalisation); SCALE signed
 *              short normalised in units of S, error <= S/65534; OPACITY unsigned byte normalised,
 *              error <= 1/510; SH float (the extension allows only float); COLOR_0 unsigned byte
 *              normalised (<= 1/510). Every stride a multiple of 4.
 *   meshopt    (default) the quantized layout, each bufferView compressed by EXT_meshopt_compression
 *              (meshoptimizer's vertex codec, version 0), with filters: ROTATION by the QUATERNION
 *              filter at rotation_bits (the three smaller components to 1/(2 sqrt(2) (2^(bits-1)
 *              - 1)), the largest rebuilt from them; the test holds the unit quaternion to 3x that
 *              + 2/32767), SCALE and SH by the EXPONENTIAL filter (exponent shared by the
 *              three components of a vector) at scale_bits / sh_bits mantissa bits: error <=
 *              max_component * 2^(1 - bits). POSITION: a position_bits grid over the positions'
 *              extent E (the largest bbox extent or Gaussian scale), stored right-aligned (values
 *              0..2^b - 1, still unsigned short normalised, so the high byte is constant for the
 *              codec below 9 bits and nearly so above) with the node scale S = E 65535 / (2^b - 1)
 *              carrying the grid: error <= E / (2 (2^b - 1)) = S/131070 (at 16 bits S = E, the
 *              quantized layout's). SCALE is in units of this S.
 *              The uncompressed layout sits in a fallback buffer without data, as the extension
 *              requires; EXT_meshopt_compression and KHR_mesh_quantization are required.
 *   draco      one Draco point cloud (sequential encoding: Gaussian order kept) through
 *              KHR_draco_mesh_compression; POSITION at draco_position_bits, ROTATION / SCALE /
 *              OPACITY / SH at draco_generic_bits, COLOR_0 8-bit lossless. Draco's error for an
 *              attribute is <= range / (2 (2^bits - 1)), range = its largest component extent
 *              (the decoded quaternion is then not exactly unit; readers normalise it).
 *              Only three.js decodes Draco on a splat primitive (the extension's text names
 *              triangles); Babylon.js and PlayCanvas draw nothing.
 *   spz        KHR_gaussian_splatting_compression_spz_2: one SPZ stream (export/spz.h, version 2,
 *              the version the extension names) in a bufferView that the splat extension's own
 *              "extensions" object points to; glTF's LUF axes stored as SPZ's RUB (x and z
 *              negated, rotations and SH turned to match), as the extension asks. The attributes
 *              are accessors without bufferView (float, count n; POSITION's min / max are those
 *              of the decoded positions); the extension is used and required (the accessors hold
 *              no data a reader could fall back to). SPZ's errors (export/spz.h): position
 *              2^-13, opacity 1/510, colour 0.0037, scale a factor exp(+-1/32), rotation mean
 *              0.7 / worst ~8 degrees, SH 0.035 / 0.066. Skin weights and joints, which SPZ
 *              cannot hold, are plain byte accessors beside it. No engine we test loads it
 *              (Babylon.js 9.33, three.js r187, PlayCanvas 2.24: none implements the extension).
 * Gaussians are written in input order whatever the compression.
 *
 * Sizes (glb_fixture --sizes 10000): random i.i.d. Gaussians, about the entropy of the kept bits,
 * meshopt 26.7 B, draco 24.1 B per Gaussian; ordered Gaussians on a smooth surface 16.0 / 14.9 B,
 * of which COLOR_0 costs 3.5 / 2.4 B (color_fallback = 0 drops it).
 *
 * What it does not do: spatial reordering (order is kept, so skin weights and any per-Gaussian
 * data stay aligned), SH beyond degree 3. */
#ifndef E3G_GLB_H
#define E3G_GLB_H

#include "e3g.h"
#include "gaussians.h"

typedef enum e3g_glb_compression {
    E3G_GLB_MESHOPT = 0,
    E3G_GLB_QUANTIZED,
    E3G_GLB_DRACO,
    E3G_GLB_NONE,
    E3G_GLB_SPZ
} e3g_glb_compression;

/* "meshopt", "quantized", "draco", "none", "spz" -> *out; -1 (out untouched) for anything else. */
int e3g_glb_compression_from_name(const char *name, e3g_glb_compression *out);
/* The name above, or "unknown". */
const char *e3g_glb_compression_name(e3g_glb_compression c);

/* A skin for the canonical (bind-pose) export. The Gaussians of g are in the bind pose: the pose
 * in which joint j has the rigid world transform bind_world[j]. Arrays are borrowed. */
typedef struct e3g_glb_skin {
    int n_joints;                   /* 1..65535 (55 for SMPL-X) */
    const int *parents;             /* n_joints; -1 for a root, else an index < j */
    const float *bind_world;        /* n_joints x 16, row-major 4x4, rotation part orthonormal */
    const char *const *joint_names; /* n_joints names, or NULL ("joint_<j>") */
    /* Per Gaussian (g->n rows): the 4 most influential joints and their weights (>= 0, renormalised
     * on write; rows summing to 0 are an error). e3g_glb_top4 makes them from dense weights. */
    const uint16_t *joints;         /* n x 4 */
    const float *weights;           /* n x 4 */
    /* Optional dense body as a Draco-compressed skinned triangle mesh (body_nv == 0: none). */
    int64_t body_nv, body_nf;
    const float *body_pos;          /* body_nv x 3, bind pose */
    const uint32_t *body_faces;     /* body_nf x 3 */
    const uint16_t *body_joints;    /* body_nv x 4 */
    const float *body_weights;      /* body_nv x 4 */
} e3g_glb_skin;

typedef struct e3g_glb_options {
    e3g_glb_compression compression;
    int draco_position_bits;   /* 0 = 16 */
    int draco_generic_bits;    /* 0 = 10 */
    int position_bits;         /* meshopt: bits of the POSITION grid, 0 = 16 (range 8..16) */
    int rotation_bits;         /* meshopt QUATERNION filter bits, 0 = 10 (range 4..16) */
    int scale_bits;            /* meshopt EXPONENTIAL filter mantissa bits for SCALE, 0 = 8 */
    int sh_bits;               /* ... for the SH coefficients, 0 = 8 (range 1..24) */
    int color_fallback;        /* write COLOR_0 (1, the default) or not (0) */
    const char *color_space;   /* NULL = "srgb_rec709_display" */
    const char *generator;     /* asset.generator; NULL = "e3gen <version>" */
    const char *name;          /* mesh / node name; NULL = "avatar" */
    const e3g_glb_skin *skin;  /* NULL: a plain posed export */
} e3g_glb_options;

void e3g_glb_options_default(e3g_glb_options *o);

/* The whole .glb in memory; *buf is malloc'd (free()). Checks g (n >= 1, finite values, scale
 * >= 0, opacity in [0, 1], non-zero quaternions) and the skin, with messages naming the field and
 * the first bad Gaussian. Sets with cov3 but no scale / rot are converted (eigen-decomposition
 * of each covariance). Deterministic: the same input gives the same bytes. */
int e3g_glb_serialize(const e3g_gaussians *g, const e3g_glb_options *o, void **buf, size_t *n,
                      e3g_err *err);
/* Serialises and writes path atomically (temp + rename); errors name the path and what failed,
 * and leave no file. */
int e3g_glb_save(const char *path, const e3g_gaussians *g, const e3g_glb_options *o, e3g_err *err);

/* Top-4 of dense weights w (n x nj, row-major): joints[i*4..] the 4 largest (ties: lower joint
 * first; unused slots joint 0 with weight 0), weights renormalised to sum 1. Rows with no positive
 * weight are an error naming the row. */
int e3g_glb_top4(const float *w, int64_t n, int nj, uint16_t *joints, float *weights, e3g_err *err);

#endif

/* spz.h — Niantic's SPZ Gaussian-splat format (https://github.com/nianticlabs/spz), our own encoder
 * and decoder (no Niantic code). An SPZ file is one gzip stream holding a 16-byte header
 *   uint32 magic 0x5053474e ("NGSP"), uint32 version, uint32 numPoints,
 *   uint8 shDegree, uint8 fractionalBits, uint8 flags (0x1: antialiased), uint8 reserved (0)
 * (little-endian) followed by the attributes, each for all points in turn:
 *   positions  3 x 24-bit signed fixed point, value = int24 / 2^fractionalBits (version 1:
 *              3 x float16)
 *   alphas     uint8, opacity * 255
 *   colours    3 x uint8, sh_dc * 0.15 * 255 + 127.5 (sh_dc = (rgb - 0.5) / C0)
 *   scales     3 x uint8, (ln(scale) + 10) * 16
 *   rotations  version 1-2: 3 x uint8 x, y, z of the unit quaternion with w >= 0, q * 127.5 +
 *              127.5 (w = sqrt(1 - x^2 - y^2 - z^2)); version 3: one uint32, the index of the
 *              largest |component| (x y z w order) in the top 2 bits and the other three as
 *              sign + 9-bit magnitude of |q| / sqrt(1/2), the largest made positive
 *   sh         (degree 1..3) 3, 8 or 15 coefficients x 3 channels, coefficient-major, uint8
 *              q * 128 + 128, quantised to 5 bits (degree 1) and 4 bits (degrees 2-3)
 * Version 4 (a 32-byte header and per-attribute ZSTD streams) is neither written nor read.
 *
 * Which version we write: 2. Of the readers here, npm spz-js 1.2.5 reads versions 1-2 only,
 * Babylon.js 9.33 versions 2-4 (its built-in parser: 2-3 gzip), three.js r187 1-4,
 * splat-transform 3.7 2-4; version 2 is the one every one of them loads. Version 3 (smallest-three
 * rotations, 4 bytes, about 6x finer) is an option for readers that take it.
 *
 * Coordinates are stored as given, no axis conversion: e3gen's world (y up, the body facing +z)
 * is what SPZ calls RUB, and every reader above loads .spz exactly like .ply (raw). The option
 * gltf_axes converts glTF's frame (LUF) to SPZ's RUB as KHR_gaussian_splatting_compression_spz_2
 * asks (x and z negated, quaternions and SH coefficients rotated to match); decode undoes it.
 *
 * Quantisation (round to nearest; the worst-case errors of a round trip, derived in
 * tests/export/spz_bounds.c): position 2^-(fractionalBits+1) per axis; opacity 1/510; colour
 * C0 / (2 * 0.15 * 255) = 0.0037 per channel inside the representable rgb range
 * 0.5 +- C0 * 127.5 / 38.25 = [-0.440, 1.440] (clamped outside); scale a factor exp(+-1/32)
 * inside [e^-10, e^5.94] (clamped outside: 4.54e-5 .. 379); sh 4.5/128 (degree 1), 8.5/128
 * above; rotation: version 2 derives w from 8-bit x y z, coarse where w is near 0 (measured on
 * 10,000 random rotations: mean 0.68, worst 7.6 degrees; the encoder picks, among the nearby byte
 * triples, the one that decodes closest), version 3 mean 0.09, worst 0.21 degrees. */
#ifndef E3G_SPZ_H
#define E3G_SPZ_H

#include "gaussians.h"

#define E3G_SPZ_MAGIC 0x5053474eu
/* The most points the decoder accepts (and the encoder writes): 2^25 = 33,554,432. */
#define E3G_SPZ_MAX_POINTS (1 << 25)

typedef struct e3g_spz_opts {
    int version;         /* 2 or 3; 0 means 2 */
    int fractional_bits; /* 1..23; 0 means 12 (0.24 mm), or fewer where a position needs the
                          * range (|x| < 2^(23 - bits)) */
    int antialiased;     /* sets flag 0x1 (the splats were trained with mip antialiasing) */
    int gltf_axes;       /* the Gaussians are in glTF axes (LUF): store them as RUB */
} e3g_spz_opts;

/* What a file's header says. */
typedef struct e3g_spz_info {
    int version, sh_degree, fractional_bits, antialiased;
    int64_t n;
} e3g_spz_info;

/* Gzipped SPZ bytes of g (*buf malloc'd), with the default options. SH degree from
 * g->sh_rest_count: 0, 9, 24 or 45 (degree 0..3; channel-major as the PLY stores it). Fails,
 * naming the Gaussian and field, on non-finite values, opacity outside [0, 1], a negative scale,
 * a zero quaternion, a position out of the fixed-point range, more than E3G_SPZ_MAX_POINTS
 * Gaussians, another sh_rest_count, or a set with only precomputed covariances (SPZ stores
 * scale and rotation). Deterministic: the same Gaussians give byte-identical output. */
int e3g_spz_encode(const e3g_gaussians *g, void **buf, size_t *n, e3g_err *err);
/* The same with options (NULL: defaults). */
int e3g_spz_encode_opts(const e3g_gaussians *g, const e3g_spz_opts *opts, void **buf, size_t *n,
                        e3g_err *err);

/* Decodes gzipped SPZ bytes (versions 1-3) into a fresh set (*out; NULL on failure): opacity =
 * alpha / 255, linear scales, unit quaternions w x y z, rgb = 0.5 + C0 * sh_dc, SH (degree > 0)
 * into sh_rest channel-major. Every count is checked against the bytes and E3G_SPZ_MAX_POINTS
 * before anything is allocated; errors name `path` and the field (bad magic, version,
 * numPoints, shDegree, fractionalBits, flags, reserved byte, truncated or corrupt gzip, data
 * shorter or longer than the header declares). */
int e3g_spz_decode(const void *buf, size_t n, const char *path, e3g_gaussians **out, e3g_err *err);
/* The same, also filling *info (may be NULL) and undoing gltf_axes when `gltf_axes` is set. */
int e3g_spz_decode_opts(const void *buf, size_t n, const char *path, int gltf_axes,
                        e3g_gaussians **out, e3g_spz_info *info, e3g_err *err);

/* Encodes and writes atomically (temporary name, then rename); nothing is written on failure. */
int e3g_spz_save(const char *path, const e3g_gaussians *g, e3g_err *err);
int e3g_spz_save_opts(const char *path, const e3g_gaussians *g, const e3g_spz_opts *opts,
                      e3g_err *err);
/* Reads and decodes a file. */
int e3g_spz_load(const char *path, e3g_gaussians **out, e3g_err *err);

#endif

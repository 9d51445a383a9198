/* spz_bounds.h — the worst-case quantisation errors of an SPZ round trip, per attribute and per
 * Gaussian, derived from the format's encoding (test code: shared by test_spz.c and spz_tool.c,
 * which checks files other encoders wrote). Each bound follows from round-to-nearest of one
 * attribute (derivations in spz_bounds.c); a small float slack is added where values pass
 * through float32. */
#ifndef E3G_SPZ_BOUNDS_H
#define E3G_SPZ_BOUNDS_H

#include "gaussians.h"

#include <stddef.h>

/* The largest error seen per attribute (positions in world units, opacity and rgb in their own
 * units, scale as |ln s' - ln s|, rotation as the angle in degrees between the rotations, SH in
 * coefficient units), and how many values broke their bound. */
typedef struct spz_errors {
    double pos, opacity, rgb, log_scale, rot_deg, sh;
    double rot_deg_mean;
    int64_t failures;
    char first[512]; /* the first failure, for the message */
} spz_errors;

/* Compares dec (decoded from SPZ of the given version and fractional bits) with ref, the
 * Gaussians that were encoded: counts, and each attribute within its bound. Values outside the
 * representable ranges (rgb, scale, SH) are compared with their clamped value. */
void spz_compare(const e3g_gaussians *ref, const e3g_gaussians *dec, int version, int frac_bits,
                 spz_errors *e);

/* The bound on 1 - |q . q'| for a unit quaternion q (w x y z) stored as version 2 (or 1) bytes
 * or as version 3 smallest-three. */
double spz_rot_bound(const float q[4], int version);

#endif

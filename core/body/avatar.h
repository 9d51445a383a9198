/* avatar.h — the avatar file: one avatar as its UV features plane (the code) and the decoded
 * canonical Gaussians, with the content hash of the template it was decoded on. Written by
 * e3g-train (train/fit/<id>.npz, fitted subjects), e3g-sample (sample/<k>.npz) and e3g-edit; read
 * by export and edit, which need no neural network: posing uses deform.h on these attributes.
 * This header is the one place the layout is written.
 *
 * <name>.npz (deflated, keys in this order), N Gaussians (= anchors), code C x H x W:
 *   code (C,H,W) <f4           the activated code (after the normalised tanh): |x| <= clip (2)
 *                              within 1e-6; channels [0, C/2) geometry, [C/2, C) appearance
 *   position (N,3) <f4         canonical centre x_c = anchor position + decoded offset
 *   opacity (N) <f4            0..1
 *   rgb (N,3) <f4              decoded colour rgb * 1.002 - 0.001: -0.001..1.001 (used as is)
 *   scale_factor (N,3) <f4     rho in [-1, 1]; the scale in a pose is (rho + 1) * base scale
 *   rotation (N,3) <f4         axis-angle r in [-pi/2, pi/2] composed on the anchor frame
 *   template_hash (16) |u1     XXH3-128 of the bake/anchors.npz file the Gaussians belong to
 *                              (hi then lo, big-endian bytes: the hex string's byte order)
 * All values finite. Loading checks exactly these keys and dtypes, the shapes (one N), C even and
 * the ranges above, and — when the caller gives the expected template hash and count — that they
 * match; errors name the file and the key. The bounds that float32 activations reach only up to
 * rounding (code, rgb, rotation) are checked with the same 1e-6 slack. */
#ifndef E3G_AVATAR_H
#define E3G_AVATAR_H

#include "e3g.h"
#include "hash.h"
#include "npy.h"

#include <stdint.h>

typedef struct e3g_avatar {
    int c, h, w;              /* code extents */
    int64_t n;                /* Gaussians */
    float *code;              /* c x h x w */
    float *position;          /* n x 3 */
    float *opacity;           /* n */
    float *rgb;               /* n x 3 */
    float *scale_factor;      /* n x 3 */
    float *rotation;          /* n x 3 */
    e3g_hash128 template_hash;
} e3g_avatar;

e3g_avatar *e3g_avatar_alloc(int c, int h, int w, int64_t n);   /* zeroed arrays */
void e3g_avatar_free(e3g_avatar *a);

/* The checks of the layout above; path names the file in messages. */
int e3g_avatar_check(const e3g_avatar *a, const char *path, e3g_err *err);
int e3g_avatar_to_npz(const e3g_avatar *a, e3g_npz **out, e3g_err *err);
/* Checks, then writes atomically and deflated: nothing is written when the check fails. */
int e3g_avatar_save(const e3g_avatar *a, const char *path, e3g_err *err);
/* expect_hash / expect_n: NULL / 0 to skip those checks. */
int e3g_avatar_from_npz(const e3g_npz *z, const char *path, const e3g_hash128 *expect_hash,
                        int64_t expect_n, e3g_avatar **out, e3g_err *err);
int e3g_avatar_load(const char *path, const e3g_hash128 *expect_hash, int64_t expect_n,
                    e3g_avatar **out, e3g_err *err);

#endif

/* edit.h — editing avatar files (core/body/avatar.h): the decoders of a training run that turn an
 * edited code back into Gaussians, attribute transfer between avatars (code channels copied
 * inside a texel mask, reference tools/transfer.py) and direct attribute edits of the decoded
 * Gaussians inside a region. The texture optimisation to a target image is texture.h.
 *
 * Re-decoding is local: the decoders are convolutional with a 3 x 3 receptive field (one 3 x 3
 * convolution, then 1 x 1 ones) and each Gaussian reads its maps bilinearly at its UV, so a
 * Gaussian's decoded attributes depend on the code texels within one texel of its 2 x 2 taps.
 * After an edit only the Gaussians whose taps touch a changed texel (dilated by one) take the new
 * decoding, and only the attributes of the half that changed: the geometry half decodes opacity
 * and offset (position), the appearance half colour, scale factor and rotation (reference §3).
 * The other Gaussians keep their stored bits. With the decoder that made the file this equals
 * decoding everything again; with another it keeps the unedited avatar exactly as it was.
 *
 * Decoders: train/model.npz holds the EMA decoders (what e3g-sample decodes samples with),
 * train/checkpoint.npz the trained ones (what e3g-train decodes train/fit/<id>.npz with); both in
 * BatchNorm eval mode with the stored running statistics, decoding as e3g-sample does
 * (train/render_eval.h). "auto" picks, per avatar, the one whose decoding of the avatar's own
 * code is closest to its stored Gaussians. No [train] section is needed: the code's shape comes
 * from the avatar files and every parameter's shape is checked against the file. */
#ifndef E3G_EDIT_EDIT_H
#define E3G_EDIT_EDIT_H

#include "avatar.h"
#include "hash.h"
#include "render_eval.h"

#include <stdint.h>

/* ------------------------------------------------------------------ decoders */

typedef struct e3g_edit_decoder {
    const char *name;          /* "ema" or "trained" */
    char path[4200];           /* the file it was read from */
    e3g_am *am;
    e3g_render_eval *r;
} e3g_edit_decoder;

typedef struct e3g_edit_decoders {
    e3g_edit_decoder d[2];     /* [0] ema (always), [1] trained (when checkpoint.npz exists) */
    int n;
} e3g_edit_decoders;

/* Loads train_dir/model.npz (required; its model.template_hash must be template_hash) and
 * train_dir/checkpoint.npz when present, for codes c x h x w, over the body, dense template and
 * skinning volume (which must outlive them). Errors name the file and key. */
int e3g_edit_decoders_load(const char *train_dir, const e3g_body *body, const e3g_dense *dense,
                           const e3g_skin_volume *vol, e3g_hash128 template_hash, int c, int h,
                           int w, e3g_edit_decoders *out, e3g_err *err);
void e3g_edit_decoders_release(e3g_edit_decoders *D);

/* The largest absolute difference between a's stored Gaussians and the decoding of a's code by
 * dec (also leaves that decoding in dec->r->attrs). NaN on error. */
double e3g_edit_decoder_mismatch(e3g_edit_decoder *dec, const e3g_avatar *a, e3g_err *err);
/* The decoder for avatar a (what: its file, for messages): kind "ema", "trained" or "auto" (the
 * smaller mismatch, ema on ties); *mismatch gets the chosen one's. */
int e3g_edit_decoder_pick(e3g_edit_decoders *D, const char *kind, const e3g_avatar *a,
                          const char *what, e3g_edit_decoder **out, double *mismatch,
                          e3g_err *err);

/* ------------------------------------------------------------------ re-decoding */

typedef struct e3g_edit_stats {
    int64_t texels_geo, texels_app;          /* code texels changed, per half */
    int64_t gaussians_geo, gaussians_app;    /* Gaussians re-decoded, per half */
} e3g_edit_stats;

/* a->code has been edited from old_code (same shape): the Gaussians it changes take dec's
 * decoding of a->code (the rule at the top). */
int e3g_edit_redecode(e3g_edit_decoder *dec, const e3g_dense *dense, const float *old_code,
                      e3g_avatar *a, e3g_edit_stats *st, e3g_err *err);

/* ------------------------------------------------------------------ transfer */

enum { E3G_EDIT_GEOMETRY = 1, E3G_EDIT_APPEARANCE = 2, E3G_EDIT_BOTH = 3 };

/* "geometry", "appearance" or "both"; -1 with "what: unknown ... " otherwise. */
int e3g_edit_what_find(const char *s, const char *what, e3g_err *err);

/* 0 when the two codes have one shape, else -1 with a message naming both files. */
int e3g_edit_check_shapes(const e3g_avatar *from, const char *from_path, const e3g_avatar *to,
                          const char *to_path, e3g_err *err);
/* to->code[c, j, i] = from->code[c, j, i] for the texels of mask (h x w) and the channels of
 * `what` (geometry [0, C/2), appearance [C/2, C)). The codes must have one shape (error naming
 * both files otherwise). Returns the number of texels copied, or -1. */
int64_t e3g_edit_copy_code(const e3g_avatar *from, const char *from_path, e3g_avatar *to,
                           const char *to_path, const uint8_t *mask, int what, e3g_err *err);

/* ------------------------------------------------------------------ direct attribute edits */

typedef struct e3g_edit_attr_ops {
    double offset_scale;   /* position = anchor + k (position - anchor): 0 flattens onto the body */
    double size;           /* scale x k: scale factor rho' = (rho + 1) k - 1, within [-1, 1] */
    double opacity;        /* opacity x k, within [0, 1] */
    int set_color;         /* colour' = (1 - mix) colour + mix target */
    double color[3], mix;
} e3g_edit_attr_ops;

void e3g_edit_attr_ops_default(e3g_edit_attr_ops *o);   /* identity: 1, 1, 1, no colour */
/* Applies o to the Gaussians with sel[i] != 0 (a's code is left as it is: after a direct edit
 * the Gaussians are no longer the decoding of the code). Returns how many Gaussians changed;
 * *clamped (may be NULL) counts values held at a bound of the file's ranges. */
int64_t e3g_edit_apply_attrs(const e3g_dense *dense, const uint8_t *sel,
                             const e3g_edit_attr_ops *o, e3g_avatar *a, int64_t *clamped);

#endif

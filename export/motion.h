/* motion.h — SMPL-X motions in the AMASS layout (.npz), read as outside data, and the choice of
 * frames to export.
 *
 * Keys read (others are ignored: AMASS files hold many more):
 *   poses (N,165) <f4|<f8     per frame the 55 joints' axis-angle in SMPL-X order: global
 *                             orient, 21 body joints, jaw, left eye, right eye, 15 left-hand and
 *                             15 right-hand joints (full axis-angle, relative to flat hands, as
 *                             AMASS fits them)
 *   trans (N,3) <f4|<f8       per-frame translation
 *   betas (B) <f4|<f8         the subject's shape, any B (AMASS: 16); optional (zeros)
 *   expression (N,E) <f4|<f8  optional per-frame expression coefficients
 *   mocap_frame_rate ()       optional frames per second (> 0)
 * Loading checks presence, dtype (float), shape (N >= 1 in every per-frame key) and that every
 * value read is finite; errors name the file and the key ("walk.npz: array 'trans': expected
 * shape (120,3), got (119,3)"). Not supported: SMPL/SMPL-H layouts (156 columns), PCA hands,
 * per-frame betas. */
#ifndef E3G_EXPORT_MOTION_H
#define E3G_EXPORT_MOTION_H

#include "body.h"
#include "e3g.h"

#include <stdint.h>

#define E3G_MOTION_POSE_DIM 165

typedef struct e3g_motion {
    int64_t frames;            /* N */
    double *poses;             /* N x 165 */
    double *trans;             /* N x 3 */
    double *expression;        /* N x n_expression, or NULL */
    int n_expression;
    double *betas;             /* n_betas, or NULL */
    int n_betas;
    double fps;                /* 0 when the file does not say */
} e3g_motion;

int e3g_motion_load(const char *path, e3g_motion **out, e3g_err *err);
void e3g_motion_free(e3g_motion *m);

/* Frame i's SMPL-X parameters: hand_pca 0 and flat_hand_mean 1 (AMASS's convention), betas and
 * expression truncated to the first max_betas / max_expression (the body model's components;
 * pass the model's shape_space and expression count). */
void e3g_motion_frame(const e3g_motion *m, int64_t i, int max_betas, int max_expression,
                      e3g_pose_params *p);

/* Frames start, start + step, ... below end (end -1: the last frame included). */
typedef struct e3g_frame_range {
    int64_t start, end, step;
} e3g_frame_range;

/* "START[:END[:STEP]]" (END empty or -1: to the end; STEP >= 1, default 1), e.g. "0::4",
 * "10:40". 0, or -1 with a message naming the text. */
int e3g_frame_range_parse(const char *text, e3g_frame_range *r, e3g_err *err);
/* The frame indices the range picks from a motion of `frames` frames (*idx malloc'd, *n >= 1).
 * Fails, naming `what` (the motion file), when the range picks no frame or reaches past the
 * end. */
int e3g_frame_range_select(const e3g_frame_range *r, int64_t frames, const char *what,
                           int64_t **idx, int64_t *n, e3g_err *err);

#endif

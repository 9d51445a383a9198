/* synth_blend.h — blendshapes of the synthetic body as displacement fields on its fixed mesh:
 * 10 shape components (synth_shape.c) and 10 expression components (synth_expr.c). A unit
 * coefficient is about one standard deviation of the trait. Internal to subdiv/synth_*.c. */
#ifndef E3G_SYNTH_BLEND_H
#define E3G_SYNTH_BLEND_H

#include "synth_parts.h"

#define E3G_SYNTH_NSHAPE 10
#define E3G_SYNTH_NEXPR 10

/* Shape components, in order. */
enum { E3G_SHAPE_HEIGHT, E3G_SHAPE_GIRTH, E3G_SHAPE_SHOULDERS, E3G_SHAPE_HIPS, E3G_SHAPE_ARMS,
       E3G_SHAPE_LEGS, E3G_SHAPE_TORSO, E3G_SHAPE_HEAD, E3G_SHAPE_CHEST, E3G_SHAPE_BELLY };
/* Expression components, in order. */
enum { E3G_EXPR_JAW_OPEN, E3G_EXPR_SMILE, E3G_EXPR_BROWS_UP, E3G_EXPR_FROWN, E3G_EXPR_PUCKER,
       E3G_EXPR_PUFF, E3G_EXPR_EYES_CLOSED, E3G_EXPR_MOUTH_WIDE, E3G_EXPR_SMIRK,
       E3G_EXPR_NOSE_WRINKLE };

/* dirs: nv x 3 x ncols (SMPL-X shapedirs layout); component c is written to column col0 + c. */
void e3g_synth_shape_dirs(const e3g_smesh *m, const e3g_synth_skel *sk, double *dirs, int ncols,
                          int col0);
void e3g_synth_expr_dirs(const e3g_smesh *m, const e3g_synth_skel *sk, const e3g_synth_face *face,
                         double *dirs, int ncols, int col0);

#endif

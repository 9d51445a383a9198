/* synth_parts.h — the shells of the synthetic body: torso, neck, arms, legs, feet, palms and
 * fingers as swept tubes (synth_parts.c), the head as a ray-cast implicit surface with facial
 * features (synth_head.c). Internal to subdiv/synth_*.c. */
#ifndef E3G_SYNTH_PARTS_H
#define E3G_SYNTH_PARTS_H

#include "synth_mesh.h"
#include "synth_skeleton.h"

/* Adds every shell except the head. */
void e3g_synth_add_limbs(e3g_smesh *m, const e3g_synth_skel *sk);

/* The head shell, seamed along the back. Also reports where the mouth is, which the jaw's
 * skinning and the expressions are built around (body coordinates). */
typedef struct e3g_synth_face {
    int shell;            /* shell id of the head */
    int ring_mouth;       /* ring of the mouth line (bottom of the lip crease) */
    double mouth[3];      /* centre of the mouth line */
    double mouth_halfw;   /* half width of the mouth */
} e3g_synth_face;

void e3g_synth_add_head(e3g_smesh *m, const e3g_synth_skel *sk, e3g_synth_face *face);

/* How much head vertex v belongs to the lower jaw, 0..1: 1 below the mouth line and inside the
 * jawline, 1/2 on the mouth line itself, 0 above and behind; smooth except across the lips. */
double e3g_synth_jaw_factor(const e3g_smesh *m, const e3g_synth_skel *sk,
                            const e3g_synth_face *face, int v);

#endif

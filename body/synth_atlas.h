/* synth_atlas.h — packs the shells' UV charts into [0,1]^2: shelf packing by height into the
 * smallest square found, with a margin between charts and around the border.
 * Internal to subdiv/synth_*.c. */
#ifndef E3G_SYNTH_ATLAS_H
#define E3G_SYNTH_ATLAS_H

#include "synth_mesh.h"

/* Normalised gap kept between any two charts (and twice the gap to the border). */
#define E3G_SYNTH_UV_MARGIN 0.008
/* Most charts the packer takes (the body has 21). */
#define E3G_SYNTH_MAX_CHARTS 64

/* Rewrites m->vt in place from chart-local units to atlas coordinates. */
void e3g_synth_pack_atlas(e3g_smesh *m);

#endif

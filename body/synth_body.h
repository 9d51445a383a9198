/* synth_body.h — the project's synthetic human body (the embedded default, because SMPL-X is
 * licence-restricted): procedurally built, openly licensed, written in exactly the SMPL-X key
 * layout (55 joints with the SMPL-X parents, shapedirs 10 shape + 10 expression in the v1.0
 * convention (V,3,20), zero posedirs (V,3,486): the synthetic body has no learned pose correctives),
 * about 10k vertices, a UV atlas of non-overlapping charts, and per-vertex part labels. */
#ifndef E3G_SYNTH_BODY_H
#define E3G_SYNTH_BODY_H

#include "body.h"

typedef struct e3g_synth_opts {
    double height;   /* stature in metres (default 1.70) */
} e3g_synth_opts;

/* The [body] keys' schema defaults (config_schema.c): height. */
void e3g_synth_opts_default(e3g_synth_opts *o);
/* Deterministic: same options give a bit-identical body. */
int e3g_synth_body_build(const e3g_synth_opts *o, e3g_body **out, e3g_err *err);

#endif

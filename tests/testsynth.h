/* testsynth.h — the synthetic body fixture shared by the knn, skinning, uvmap and volume unit
 * tests (never linked into the programs). */
#ifndef E3G_TESTSYNTH_H
#define E3G_TESTSYNTH_H

#include "body.h"
#include "dense.h"

/* Builds the synthetic body (default options) and its level-0 dense template without posedirs,
 * with the log level set to warnings. Returns 0, or -1 with a message on stderr. The caller
 * frees both (e3g_dense_free, e3g_body_free). */
int t_synth_dense(e3g_body **body, e3g_dense **dense);

/* cmocka group setup / teardown around t_synth_dense: one body and template per test program,
 * read through the accessors below between the two (NULL outside). */
int t_synth_group_setup(void **state);
int t_synth_group_teardown(void **state);
const e3g_body *t_synth_body(void);
const e3g_dense *t_synth_template(void);

#endif

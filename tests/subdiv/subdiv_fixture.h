/* subdiv_fixture.h — the test body of the subdiv unit tests (never linked into the programs): a
 * cube with n x n cells per face (optionally projected to the unit sphere), one UV chart per cube
 * face so every cube edge is a UV seam, optionally with one face removed (an open surface); the
 * deterministic generator that fills its random blendshapes, weights and labels; a refinement
 * that must succeed; and a scratch folder per test program. */
#ifndef E3G_SUBDIV_FIXTURE_H
#define E3G_SUBDIV_FIXTURE_H

#include "dense_build.h"
#include "osd_bridge.h"

#define NSD 20 /* shapedirs columns of the test body: 10 shape + 10 expression (v1.0 layout) */

/* The scratch folder of t_subdiv_setup (a cmocka group setup), removed by t_subdiv_teardown. */
extern char t_subdiv_dir[64];
int t_subdiv_setup(void **state);
int t_subdiv_teardown(void **state);

/* The file-wide xorshift generator the cube body draws from: [0, 1). */
double t_cube_urand(void);

/* Builds the body; skip_face >= 0 leaves that cube face out (an open surface). Random shapedirs,
 * posedirs, skinning weights (rows summing to 1), part labels and joint regressor. */
e3g_body *t_cube_body(int n, int skip_face, int sphere);

/* e3g_dense_build with scheme s, level and posedirs; fails the test when it fails. */
e3g_dense *t_dense_build(const e3g_body *b, e3g_osd_scheme s, int level, int posedirs);

#endif

/* body_fixture.h — the fixture of the body-model unit tests (never linked into the programs): a
 * scratch folder filled by tests/fixtures/make_body_fixture.py (random SMPL-X-layout models,
 * parameter sets and numpy's independent LBS answers, expected.npz), the loaded model.npz, and
 * the cmocka helpers that read them. Include after <cmocka.h>. */
#ifndef E3G_BODY_FIXTURE_H
#define E3G_BODY_FIXTURE_H

#include "body.h"
#include "npy.h"

#include <stddef.h>
#include <stdint.h>

#define T_BODY_TOL 1e-9 /* LBS against numpy */

extern char t_body_dir[64];
extern e3g_body *t_body_model; /* model.npz, loaded by t_body_setup */

/* cmocka group setups: t_body_setup_dir makes the scratch folder only; t_body_setup also runs the
 * fixture script into it and loads expected.npz and model.npz. t_body_teardown frees what was
 * loaded and removes the folder. */
int t_body_setup_dir(void **state);
int t_body_setup(void **state);
int t_body_teardown(void **state);

/* "<t_body_dir>/<name>" (t_path's rotating buffers). */
const char *t_body_file(const char *name);

/* expected.npz's (rows, 3) array `key` as f64 (the caller frees); fails the test if absent. */
double *t_body_expected(const char *key, int64_t rows);

/* Fails unless max |a - b| <= tol, naming `what`, the worst index and both values. */
void t_assert_close(const double *a, const double *b, size_t n, double tol, const char *what);

/* Parameter set "<name>.json" and model file `name` from the scratch folder; fail on error. */
void t_body_load_params(const char *name, e3g_pose_params *p);
e3g_body *t_body_load_model(const char *name);

/* Writes text to path; fails the test if it cannot be opened. */
void t_write_text(const char *path, const char *text);

#endif

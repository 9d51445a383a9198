/* testartifact.h — helpers the artifact tests share (core/body's anchors, uvmap and skin volume,
 * core/image's viewset): an npz copied with one key dropped, replaced or one entry changed, a
 * loader run on it that must fail naming the file and the key, a save that must fail and write
 * nothing, and byte comparisons of files. Test code only; failures are cmocka assertions. */
#ifndef E3G_TESTARTIFACT_H
#define E3G_TESTARTIFACT_H

#include "e3g.h"
#include "npy.h"

#include <stdint.h>

/* A copy of z without key `drop` (NULL: none), then with `put` added (replacing its name). The
 * caller frees it with e3g_npz_free. */
e3g_npz *t_npz_variant(const e3g_npz *z, const char *drop, const e3g_array *put);

/* A copy of z whose array `key` has entry i (flat index) set to value, converted to the array's
 * dtype (f8, f4, i4 or u1). */
e3g_npz *t_npz_with_entry(const e3g_npz *z, const char *key, int64_t i, double value);

/* Entry i of z's array `key` as a double (f8, f4, i4 or u1). */
double t_npz_entry(const e3g_npz *z, const char *key, int64_t i);

/* An f64 array of name and shape filled with `value`; free with e3g_array_free. */
e3g_array t_f64_array(const char *name, int ndim, const int64_t *shape, double value);

/* A copy of z's array `name` (data copied); free with e3g_array_free. */
e3g_array t_array_copy(const e3g_npz *z, const char *name);

/* Fails the test, printing the message, unless it holds both strings. */
void t_assert_msg2(const e3g_err *err, const char *a, const char *b);

int t_file_exists(const char *path);

/* Whether two files hold the same bytes (0 when either cannot be opened). */
int t_same_bytes(const char *p, const char *q);

/* Saves z deflated at `old` (the bytes a writer produced before the artifact had its own save)
 * and asserts they equal the file at path; frees z. */
void t_assert_npz_bytes(e3g_npz *z, const char *old, const char *path);

/* A loader under test: loads path (ctx: what else it takes), frees what it loaded, asserts the
 * output stays NULL when it fails, and returns the loader's status. */
typedef int (*t_load_fn)(const char *path, const void *ctx, e3g_err *err);

/* Saves z (stored) as bad.npz in the scratch folder (t_scratch), runs load on it and asserts it
 * fails with a message naming that file and key, and key with `also`. Frees z, so a variant can
 * be passed as it is made. */
void t_expect_load_error(e3g_npz *z, t_load_fn load, const void *ctx, const char *key,
                         const char *also);

/* For every key of z: z without it must fail to load with "'key'" and "missing" named. */
void t_expect_each_key_missing(const e3g_npz *z, t_load_fn load, const void *ctx);

/* Asserts a save returned -1 with a message naming path and key, and left no file at path. */
void t_expect_save_failed(int rc, const e3g_err *err, const char *path, const char *key);

#endif

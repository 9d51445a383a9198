/* json_util.h — the small pieces every JSON reader and writer of the project shares (jansson): the
 * kind of a value in words for error messages, the check that an object holds only known keys,
 * with the nearest known key suggested for a misspelt one, and the one atomic JSON file writer. */
#ifndef E3G_JSON_UTIL_H
#define E3G_JSON_UTIL_H

#include "e3g.h"

#include <jansson.h>

/* "an object", "an array", "a string", "a number", "a boolean" or "null". */
const char *e3g_json_kind(const json_t *v);

/* 0 when every key of obj is one of known[0..n). Otherwise -1 with
 * "WHAT: unknown key 'K' (did you mean 'X'?)" when a known key is a near miss (suggest.h), else
 * "WHAT: unknown key 'K' (expected EXPECTED)". */
int e3g_json_check_keys(const json_t *obj, const char *const *known, size_t n, const char *what,
                        const char *expected, e3g_err *err);

/* Extra flag for e3g_json_write_atomic, outside jansson's bits: each outermost array written on
 * one line, nested arrays included ("[[1, 0], [0, 1]]"); objects outside arrays stay indented as
 * JSON_INDENT asks. Meant for arrays of numbers, such as matrices. */
#define E3G_JSON_FLAT_ARRAYS ((size_t)1 << 30)

/* Writes root as json_dumps(root, flags) plus a final newline to path, atomically (fsutil.h).
 * flags: jansson's (JSON_INDENT(n), JSON_PRESERVE_ORDER, JSON_REAL_PRECISION(p), ...), plus
 * E3G_JSON_FLAT_ARRAYS. Errors: "PATH: cannot format JSON" or the write's. */
int e3g_json_write_atomic(const char *path, const json_t *root, size_t flags, e3g_err *err);

#endif

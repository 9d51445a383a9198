/* json_util.h — the small pieces every JSON reader of the project shares (jansson): the kind of a
 * value in words for error messages, and the check that an object holds only known keys, with the
 * nearest known key suggested for a misspelt one. */
#ifndef E3G_JSON_UTIL_H
#define E3G_JSON_UTIL_H

#include "e3g.h"

#include <jansson.h>

/* "an object", "an array", "a string", "a number", "a boolean" or "null". */
const char *e3g_json_kind(const json_t *v);

/* 0 when every key of obj is one of known[0..n). Otherwise -1 with
 * "WHAT: unknown key 'K' (did you mean 'X'?)" when a known key is within edit distance 3, else
 * "WHAT: unknown key 'K' (expected EXPECTED)". */
int e3g_json_check_keys(const json_t *obj, const char *const *known, size_t n, const char *what,
                        const char *expected, e3g_err *err);

#endif

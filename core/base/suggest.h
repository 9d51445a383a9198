/* suggest.h — "did you mean" for every unknown name the project reports (config sections and
 * keys, command-line options, JSON keys, stage names, driver commands): the Levenshtein distance
 * and one rule for when a near miss is worth suggesting. Prints nothing; callers word the
 * message. */
#ifndef E3G_SUGGEST_H
#define E3G_SUGGEST_H

#include <stddef.h>

/* Levenshtein distance (insertions, deletions, substitutions; case-sensitive). */
int e3g_edit_distance(const char *a, const char *b);

/* The candidate nearest to `typed` when a few edits fix it, else NULL; the first wins on ties.
 * "A few": up to a third of typed's length, but at least 2 (at least 1 for names of up to 3
 * characters), so "levle" -> "level", "fxx" -> "fx" and "x" -> nothing. NULL entries are
 * skipped. */
const char *e3g_suggest(const char *typed, const char *const *candidates, size_t n);

#endif

/* suggest.c — edit distance and the one near-miss rule (suggest.h). No messages, no state. */
#include "suggest.h"

#include "e3g.h"

#include <stdlib.h>
#include <string.h>

int e3g_edit_distance(const char *a, const char *b)
{
    size_t na = strlen(a), nb = strlen(b);
    int *row = e3g_malloc((nb + 1) * sizeof *row);
    for (size_t j = 0; j <= nb; j++)
        row[j] = (int)j;
    for (size_t i = 1; i <= na; i++) {
        int diag = row[0]; /* row[i-1][j-1] */
        row[0] = (int)i;
        for (size_t j = 1; j <= nb; j++) {
            int up = row[j];
            int best = diag + (a[i - 1] != b[j - 1]);
            if (up + 1 < best)
                best = up + 1;
            if (row[j - 1] + 1 < best)
                best = row[j - 1] + 1;
            row[j] = best;
            diag = up;
        }
    }
    int d = row[nb];
    free(row);
    return d;
}

/* The most edits a suggestion may need: a third of the typed length, at least 2 (1 for very
 * short names, where 2 edits would turn anything into anything). */
static int edit_limit(const char *typed)
{
    int len = (int)strlen(typed), limit = len / 3;
    if (limit < 2)
        limit = len > 3 ? 2 : 1;
    return limit;
}

const char *e3g_suggest(const char *typed, const char *const *candidates, size_t n)
{
    const char *best = NULL;
    int best_d = edit_limit(typed) + 1;
    for (size_t i = 0; i < n; i++) {
        if (!candidates[i])
            continue;
        int d = e3g_edit_distance(typed, candidates[i]);
        if (d < best_d) {
            best = candidates[i];
            best_d = d;
        }
    }
    return best;
}

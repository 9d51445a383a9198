/* json_util.c — value kinds in words and the known-keys check with a near-miss suggestion, for
 * the JSON readers (body_params.c, camera_json.c). Reads nothing itself. */
#include "json_util.h"

#include "config.h"

#include <string.h>

const char *e3g_json_kind(const json_t *v)
{
    switch (json_typeof(v)) {
    case JSON_OBJECT: return "an object";
    case JSON_ARRAY: return "an array";
    case JSON_STRING: return "a string";
    case JSON_INTEGER:
    case JSON_REAL: return "a number";
    case JSON_TRUE:
    case JSON_FALSE: return "a boolean";
    default: return "null";
    }
}

int e3g_json_check_keys(const json_t *obj, const char *const *known, size_t n, const char *what,
                        const char *expected, e3g_err *err)
{
    const char *key;
    json_t *val;
    json_object_foreach((json_t *)obj, key, val) {
        const char *best = NULL;
        int best_d = 1 << 30;
        for (size_t i = 0; i < n && best_d > 0; i++) {
            int d = e3g_edit_distance(key, known[i]);
            if (d < best_d)
                best_d = d, best = known[i];
        }
        if (best_d == 0)
            continue;
        if (best && best_d <= 3)
            return e3g_fail(err, "%s: unknown key '%s' (did you mean '%s'?)", what, key, best);
        return e3g_fail(err, "%s: unknown key '%s' (expected %s)", what, key, expected);
    }
    return 0;
}

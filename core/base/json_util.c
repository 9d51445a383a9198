/* json_util.c — value kinds in words and the known-keys check with a near-miss suggestion, for
 * the JSON readers (body_params.c, camera_json.c), and the atomic JSON writer every JSON artifact
 * goes through (stamps, cameras, smplx.json, cameras.json). Reads no file itself. */
#include "json_util.h"

#include "fsutil.h"
#include "suggest.h"

#include <stdlib.h>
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
        int known_key = 0;
        for (size_t i = 0; i < n && !known_key; i++)
            known_key = strcmp(key, known[i]) == 0;
        if (known_key)
            continue;
        const char *best = e3g_suggest(key, (const char *const *)known, n);
        if (best)
            return e3g_fail(err, "%s: unknown key '%s' (did you mean '%s'?)", what, key, best);
        return e3g_fail(err, "%s: unknown key '%s' (expected %s)", what, key, expected);
    }
    return 0;
}

/* Joins the lines of each outermost array of indented JSON text into one: inside an array, a
 * newline and its indentation become one space (none after '[' or before ']'). Brackets inside
 * strings are not structure; newlines never are inside strings (jansson escapes them). n bytes
 * of text into out (room for n); returns the length written. */
static size_t flatten_arrays(const char *text, size_t n, char *out)
{
    size_t m = 0;
    int depth = 0, in_string = 0;
    for (size_t i = 0; i < n; i++) {
        char ch = text[i];
        if (in_string) {
            if (ch == '\\' && i + 1 < n)
                out[m++] = text[i++];
            else if (ch == '"')
                in_string = 0;
            out[m++] = text[i];
            continue;
        }
        if (ch == '"')
            in_string = 1;
        depth += (ch == '[') - (ch == ']');
        if (depth > 0 && ch == '\n') {
            while (text[i + 1] == ' ')
                i++;
            if (text[i + 1] != ']' && out[m - 1] != '[')
                out[m++] = ' ';
            continue;
        }
        if (ch == ']' && m > 0 && out[m - 1] == ' ')
            m--;
        out[m++] = ch;
    }
    return m;
}

int e3g_json_write_atomic(const char *path, const json_t *root, size_t flags, e3g_err *err)
{
    char *text = json_dumps(root, flags & ~E3G_JSON_FLAT_ARRAYS);
    if (!text)
        return e3g_fail(err, "%s: cannot format JSON", path);
    size_t n = strlen(text);
    char *buf = e3g_malloc(n + 1);
    if (flags & E3G_JSON_FLAT_ARRAYS)
        n = flatten_arrays(text, n, buf);
    else
        memcpy(buf, text, n);
    free(text);
    buf[n++] = '\n';
    int rc = e3g_write_file_atomic(path, buf, n, err);
    free(buf);
    return rc;
}

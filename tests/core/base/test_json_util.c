/* test_json_util.c — unit tests of core/base/json_util.c: e3g_json_write_atomic (bytes on disk,
 * E3G_JSON_FLAT_ARRAYS). */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include <stdlib.h>
#include <string.h>

#include "fsutil.h"
#include "json_util.h"
#include "testutil.h"

static char *read_all(const char *path)
{
    char *data;
    size_t n;
    e3g_err err;
    assert_int_equal(e3g_read_file(path, &data, &n, &err), 0);
    return data;
}

static void test_json_write(void **state)
{
    (void)state;
    char dir[256];
    assert_int_equal(t_tmpdir(dir, sizeof dir, "helpers"), 0);
    e3g_err err;
    json_t *root = json_pack("{s:s, s:[[i,i],[i,i]], s:{s:f}}", "name", "a[b]", "m", 1, 0, 0, 1,
                             "o", "x", 0.5);
    const char *p = t_path(dir, "plain.json");
    assert_int_equal(e3g_json_write_atomic(p, root, JSON_INDENT(1) | JSON_PRESERVE_ORDER, &err), 0);
    char *text = read_all(p);
    char *want = json_dumps(root, JSON_INDENT(1) | JSON_PRESERVE_ORDER);
    assert_int_equal(strlen(text), strlen(want) + 1);
    assert_memory_equal(text, want, strlen(want));
    assert_int_equal(text[strlen(want)], '\n');
    free(want);
    free(text);
    p = t_path(dir, "flat.json");
    assert_int_equal(e3g_json_write_atomic(p, root, JSON_INDENT(2) | JSON_PRESERVE_ORDER |
                                           E3G_JSON_FLAT_ARRAYS, &err), 0);
    text = read_all(p);
    assert_string_equal(text, "{\n  \"name\": \"a[b]\",\n  \"m\": [[1, 0], [0, 1]],\n"
                              "  \"o\": {\n    \"x\": 0.5\n  }\n}\n");
    free(text);
    json_decref(root);
    assert_int_equal(t_rmtree(dir), 0);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_json_write),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}

/* test_helpers.c — the helpers that once had several copies: e3g_suggest's one near-miss rule
 * (the cases each former copy relied on), e3g_rmtree, e3g_json_write_atomic (bytes on disk,
 * E3G_JSON_FLAT_ARRAYS), e3g_splitmix64 and e3g_smoothstep. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "e3g_math.h"
#include "fsutil.h"
#include "json_util.h"
#include "suggest.h"
#include "testutil.h"

#define N(a) (sizeof(a) / sizeof *(a))

static void test_suggest_rule(void **state)
{
    (void)state;
    const char *const keys[] = {"level", "scheme", "num_betas", "num_expression", "posedirs"};
    assert_string_equal(e3g_suggest("levle", keys, N(keys)), "level");      /* 2 edits, len 5 */
    assert_string_equal(e3g_suggest("num_betaz", keys, N(keys)), "num_betas");
    assert_null(e3g_suggest("frobnicate", keys, N(keys)));
    assert_null(e3g_suggest("x", keys, N(keys)));
    /* short names: one edit at most */
    const char *const cam[] = {"width", "height", "fx", "fy", "cx", "cy"};
    assert_string_equal(e3g_suggest("fxx", cam, N(cam)), "fx");
    assert_null(e3g_suggest("zz", (const char *const[]){"fx"}, 1));
    /* a third of the length for long names: 4 edits for 12 characters */
    assert_string_equal(e3g_suggest("preview_szie", (const char *const[]){"preview_size"}, 1),
                        "preview_size");
    assert_string_equal(e3g_suggest("--no-posedir", (const char *const[]){"--posedirs",
                                    "--no-posedirs"}, 2), "--no-posedirs");
    /* first wins on ties; NULL entries skipped; nothing to choose from */
    assert_string_equal(e3g_suggest("ab", (const char *const[]){NULL, "ac", "bb"}, 3), "ac");
    assert_null(e3g_suggest("run", NULL, 0));
    /* the driver's commands and stages */
    const char *const cmds[] = {"run", "status", "clean"};
    assert_string_equal(e3g_suggest("rn", cmds, 3), "run");
    assert_string_equal(e3g_suggest("stauts", cmds, 3), "status");
    assert_null(e3g_suggest("xyz", cmds, 3));
    const char *const stages[] = {"body", "subdiv", "bake", "scans", "views"};
    assert_string_equal(e3g_suggest("sbdiv", stages, N(stages)), "subdiv");
    assert_string_equal(e3g_suggest("veiws", stages, N(stages)), "views");
}

static void test_rmtree(void **state)
{
    (void)state;
    char dir[256];
    assert_int_equal(t_tmpdir(dir, sizeof dir, "helpers"), 0);
    e3g_err err;
    const char *tree = t_path(dir, "tree");
    assert_int_equal(e3g_mkdirs(t_path(tree, "a/b"), &err), 0);
    assert_int_equal(e3g_write_file_atomic(t_path(tree, "a/b/f"), "x", 1, &err), 0);
    assert_int_equal(e3g_write_file_atomic(t_path(dir, "keep"), "k", 1, &err), 0);
    assert_int_equal(symlink(t_path(dir, "keep"), t_path(tree, "link")), 0);
    assert_int_equal(e3g_rmtree(tree, &err), 0);
    assert_int_equal(access(tree, F_OK), -1);
    assert_int_equal(access(t_path(dir, "keep"), F_OK), 0); /* the link's target stays */
    assert_int_equal(e3g_rmtree(tree, &err), 1);             /* nothing there */
    assert_int_equal(e3g_rmtree(t_path(dir, "keep"), &err), 0); /* a plain file */
    assert_int_equal(t_rmtree(dir), 0);
}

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

static void test_math(void **state)
{
    (void)state;
    /* splitmix64 from state 0: the reference sequence (Vigna's splitmix64.c). */
    uint64_t s = 0;
    assert_true(e3g_splitmix64(&s) == 0xE220A8397B1DCDAFull);
    assert_true(e3g_splitmix64(&s) == 0x6E789E6AA1B965F4ull);
    assert_true(s == 2 * 0x9E3779B97F4A7C15ull);
    assert_true(e3g_smoothstep(0, 1, -1) == 0.0);
    assert_true(e3g_smoothstep(0, 1, 2) == 1.0);
    assert_true(e3g_smoothstep(0, 1, 0.5) == 0.5);
    assert_true(e3g_smoothstep(1, 0, 0.25) == e3g_smoothstep(0, 1, 0.75)); /* falling step */
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_suggest_rule),
        cmocka_unit_test(test_rmtree),
        cmocka_unit_test(test_json_write),
        cmocka_unit_test(test_math),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}

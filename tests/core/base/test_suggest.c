/* test_suggest.c — unit tests of core/base/suggest.c: e3g_edit_distance against the recursive
 * definition, and e3g_suggest's one near-miss rule (the cases each of its former copies relied
 * on). */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include <stdint.h>
#include <string.h>

#include "suggest.h"

#define N(a) (sizeof(a) / sizeof *(a))

/* Levenshtein by its recursive definition, for short strings. */
static int lev_naive(const char *a, const char *b)
{
    if (!*a)
        return (int)strlen(b);
    if (!*b)
        return (int)strlen(a);
    int sub = lev_naive(a + 1, b + 1) + (*a != *b);
    int del = lev_naive(a + 1, b) + 1;
    int ins = lev_naive(a, b + 1) + 1;
    int m = sub < del ? sub : del;
    return m < ins ? m : ins;
}

static void test_edit_distance(void **state)
{
    (void)state;
    assert_int_equal(e3g_edit_distance("", ""), 0);
    assert_int_equal(e3g_edit_distance("abc", ""), 3);
    assert_int_equal(e3g_edit_distance("", "abcd"), 4);
    assert_int_equal(e3g_edit_distance("level", "level"), 0);
    assert_int_equal(e3g_edit_distance("kitten", "sitting"), 3);
    assert_int_equal(e3g_edit_distance("flaw", "lawn"), 2);
    assert_int_equal(e3g_edit_distance("levle", "level"), 2);
    assert_int_equal(e3g_edit_distance("saturday", "sunday"), 3);
    assert_int_equal(e3g_edit_distance("subdivv", "subdiv"), 1);
    uint32_t s = 12345;
    for (int t = 0; t < 300; t++) {
        char a[8], b[8];
        for (char *p = a; p < a + 8; p++) {
            s = s * 1103515245u + 12345u;
            *p = (char)('a' + (s >> 16) % 3);
        }
        for (char *p = b; p < b + 8; p++) {
            s = s * 1103515245u + 12345u;
            *p = (char)('a' + (s >> 16) % 3);
        }
        a[(s >> 8) % 7] = '\0';
        b[(s >> 20) % 7] = '\0';
        assert_int_equal(e3g_edit_distance(a, b), lev_naive(a, b));
        assert_int_equal(e3g_edit_distance(b, a), lev_naive(a, b));
    }
}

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

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_edit_distance),
        cmocka_unit_test(test_suggest_rule),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}

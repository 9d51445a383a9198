/* test_config.c — unit tests of core/base/config.c: parsing, every error kind with its file:line
 * and suggestion, loading from a file, getters that abort on a key the schema lacks, and canonical
 * section text. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "config.h"
#include "fsutil.h"
#include "testutil.h"

#include <fcntl.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

static char tmpdir[256];

static int group_setup(void **state)
{
    (void)state;
    return t_tmpdir(tmpdir, sizeof tmpdir, "test_config");
}

static int group_teardown(void **state)
{
    (void)state;
    return t_rmtree(tmpdir);
}

static void tmp_path(char *buf, size_t cap, const char *name)
{
    snprintf(buf, cap, "%s/%s", tmpdir, name);
}

/* ======================= config ======================= */

static e3g_config *parse_ok(const char *text)
{
    e3g_config *c = NULL;
    e3g_err err = {{0}};
    int r = e3g_config_parse(text, "t.ini", &c, &err);
    if (r != 0)
        print_error("unexpected config error: %s\n", err.msg);
    assert_int_equal(r, 0);
    assert_non_null(c);
    return c;
}

/* Parses text expecting failure; checks that each of the NULL-terminated substrings occurs. */
static void parse_fails(const char *text, ...)
{
    e3g_config *c = (e3g_config *)1;
    e3g_err err = {{0}};
    int r = e3g_config_parse(text, "t.ini", &c, &err);
    if (r == 0)
        print_error("config unexpectedly parsed:\n%s\n", text);
    assert_int_equal(r, -1);
    assert_null(c);
    va_list ap;
    va_start(ap, text);
    for (const char *want; (want = va_arg(ap, const char *));) {
        if (!strstr(err.msg, want))
            print_error("message: %s\nwanted:  %s\n", err.msg, want);
        assert_non_null(strstr(err.msg, want));
    }
    va_end(ap);
}

static void test_config_defaults(void **state)
{
    (void)state;
    e3g_config *c = parse_ok("");
    /* The defaults the issue lists, written out independently of the schema table. */
    assert_string_equal(e3g_config_str(c, "pipeline", "work_dir"), "work");
    assert_int_equal(e3g_config_int(c, "pipeline", "seed"), 0);
    assert_string_equal(e3g_config_str(c, "body", "model"), "");
    assert_true(e3g_config_float(c, "body", "height") == 1.70);
    assert_int_equal(e3g_config_bool(c, "body", "preview"), 1);
    assert_int_equal(e3g_config_int(c, "body", "preview_size"), 768);
    assert_int_equal(e3g_config_int(c, "subdiv", "level"), 1);
    assert_string_equal(e3g_config_str(c, "subdiv", "scheme"), "linear");
    assert_int_equal(e3g_config_int(c, "subdiv", "num_betas"), 10);
    assert_int_equal(e3g_config_int(c, "subdiv", "num_expression"), 10);
    assert_int_equal(e3g_config_bool(c, "subdiv", "posedirs"), 1);
    assert_int_equal(e3g_config_line(c, "subdiv", "level"), 0);
    assert_string_equal(e3g_config_path(c), "t.ini");
    e3g_config_free(c);
}

static void test_config_good_file(void **state)
{
    (void)state;
    const char *text =
        "; a comment\n"
        "# another comment\n"
        "[pipeline]\n"
        "work_dir = out dir;with semicolon ; trailing comment\n"
        "   seed=42   \n"
        "\n"
        "[ subdiv ]\r\n"
        "level = 2 ; two levels\r\n"
        "\tscheme = loop\n"
        "[body]\n"
        "model =\n"
        "height: 1.85\n"
        "preview = Off\n"
        "[subdiv]\n"
        "posedirs = no\n"
        "num_betas = +300\n";
    e3g_config *c = parse_ok(text);
    assert_string_equal(e3g_config_str(c, "pipeline", "work_dir"), "out dir;with semicolon");
    assert_int_equal(e3g_config_int(c, "pipeline", "seed"), 42);
    assert_int_equal(e3g_config_line(c, "pipeline", "seed"), 5);
    assert_int_equal(e3g_config_int(c, "subdiv", "level"), 2);
    assert_int_equal(e3g_config_line(c, "subdiv", "level"), 8);
    assert_string_equal(e3g_config_str(c, "subdiv", "scheme"), "loop");
    assert_string_equal(e3g_config_str(c, "body", "model"), "");
    assert_int_equal(e3g_config_line(c, "body", "model"), 11);
    assert_true(e3g_config_float(c, "body", "height") == 1.85);
    assert_int_equal(e3g_config_bool(c, "body", "preview"), 0);
    assert_int_equal(e3g_config_bool(c, "subdiv", "posedirs"), 0);   /* merged second [subdiv] */
    assert_int_equal(e3g_config_int(c, "subdiv", "num_betas"), 300); /* inclusive upper bound */
    assert_int_equal(e3g_config_int(c, "subdiv", "num_expression"), 10);
    assert_int_equal(e3g_config_line(c, "subdiv", "num_expression"), 0);
    e3g_config_free(c);

    static const char *bools[][2] = {{"true", "1"}, {"YES", "1"}, {"on", "1"}, {"1", "1"},
                                     {"false", "0"}, {"no", "0"}, {"OFF", "0"}, {"0", "0"}};
    for (size_t i = 0; i < E3G_ARRAY_LEN(bools); i++) {
        char t[64];
        snprintf(t, sizeof t, "[body]\npreview = %s\n", bools[i][0]);
        c = parse_ok(t);
        assert_int_equal(e3g_config_bool(c, "body", "preview"), bools[i][1][0] - '0');
        e3g_config_free(c);
    }

    /* A long value (a deep model path) is fine. */
    char *big = malloc(3000);
    memcpy(big, "[body]\nmodel = ", 15);
    memset(big + 15, 'p', 2900);
    strcpy(big + 2915, "\n");
    c = parse_ok(big);
    assert_int_equal(strlen(e3g_config_str(c, "body", "model")), 2900);
    e3g_config_free(c);
    free(big);
}

static void test_config_errors(void **state)
{
    (void)state;
    parse_fails("[pipeline]\nseed = 1\n[subdivv]\nlevel = 1\n",
                "t.ini:3: unknown section [subdivv]; did you mean [subdiv]?", NULL);
    parse_fails("[Body]\n", "t.ini:1: unknown section [Body]; did you mean [body]?", NULL);
    parse_fails("[zzqqxxyy]\n", "t.ini:1: unknown section [zzqqxxyy]; known sections: ",
                "[pipeline]", "[body]", "[subdiv]", NULL);
    parse_fails("[subdiv]\nlevle = 2\n",
                "t.ini:2: [subdiv] unknown key 'levle'; did you mean 'level'?", NULL);
    parse_fails("[body]\n\npreview_szie = 64\n",
                "t.ini:3: [body] unknown key 'preview_szie'; did you mean 'preview_size'?", NULL);
    parse_fails("[subdiv]\nfrobnicate = 1\n", "t.ini:2: [subdiv] unknown key 'frobnicate'; known keys: ",
                "level, scheme, num_betas, num_expression, posedirs", NULL);
    /* 'level' exists, but in [subdiv], not [body]. */
    parse_fails("[body]\nlevel = 1\n", "t.ini:2: [body] unknown key 'level'", NULL);

    parse_fails("[subdiv]\n\nlevel = abc\n", "t.ini:3: [subdiv] level = 'abc': expected an integer",
                NULL);
    parse_fails("[subdiv]\nlevel = 1.5\n", "t.ini:2: [subdiv] level = '1.5': expected an integer",
                NULL);
    parse_fails("[subdiv]\nlevel =\n", "t.ini:2: [subdiv] level = '': expected an integer", NULL);
    parse_fails("[subdiv]\nlevel = 9\n", "t.ini:2: [subdiv] level = 9: expected an integer in [0, 4]",
                NULL);
    parse_fails("[subdiv]\nlevel = -1\n", "level = -1: expected an integer in [0, 4]", NULL);
    parse_fails("[pipeline]\nseed = 2147483648\n",
                "t.ini:2: [pipeline] seed = 2147483648: expected an integer in [0, 2147483647]", NULL);
    parse_fails("[pipeline]\nseed = 99999999999999999999999\n", "expected an integer in [0, 2147483647]",
                NULL);
    parse_fails("[body]\nheight = tall\n", "t.ini:2: [body] height = 'tall': expected a number", NULL);
    parse_fails("[body]\nheight = nan\n", "[body] height = 'nan': expected a number", NULL);
    parse_fails("[body]\nheight = 2.6\n", "t.ini:2: [body] height = 2.6: expected a number in [1, 2.5]",
                NULL);
    parse_fails("[body]\npreview = maybe\n",
                "t.ini:2: [body] preview = 'maybe': expected a boolean (true/false, yes/no, on/off, 1/0)",
                NULL);
    parse_fails("[subdiv]\nscheme = catmark\n",
                "t.ini:2: [subdiv] scheme = 'catmark': expected one of linear|loop", NULL);
    parse_fails("[subdiv]\nscheme = lin\n", "expected one of linear|loop", NULL);

    parse_fails("[subdiv]\nlevel = 1\n[body]\n[subdiv]\nlevel = 2\n",
                "t.ini:5: [subdiv] duplicate key 'level' (first set on line 2)", NULL);
    parse_fails("level = 1\n", "t.ini:1: key 'level' is outside any [section]", NULL);
    parse_fails("[subdiv]\nlevel\n", "t.ini:2: expected '[section]' or 'key = value', got 'level'",
                NULL);
    parse_fails("[subdiv\nlevel = 1\n", "t.ini:1: section header '[subdiv' has no closing ']'", NULL);
    parse_fails("[subdiv] level = 1\n", "t.ini:1: unexpected text after [subdiv]", NULL);
    /* The first error in the file is the one reported, whoever found it. */
    parse_fails("[subdiv]\njunk\nlevel = 9\n", "t.ini:2: expected", NULL);
    parse_fails("[subdiv]\nlevel = 9\njunk\n", "t.ini:2: [subdiv] level = 9", NULL);
    parse_fails("[subdiv]\nlevel = 1\nlevle = 1\nlevel = 2\n", "t.ini:3:", "did you mean 'level'",
                NULL);

    char *big = malloc(6000);
    memcpy(big, "[body]\nmodel = ", 15);
    memset(big + 15, 'p', 5000);
    strcpy(big + 5015, "\n");
    parse_fails(big, "t.ini:2: line longer than", NULL);
    free(big);
}

static void test_config_load(void **state)
{
    (void)state;
    char path[512];
    e3g_err err = {{0}};
    e3g_config *c;
    tmp_path(path, sizeof path, "cfg.ini");
    const char *text = "[subdiv]\nlevel = 3\n";
    assert_int_equal(e3g_write_file_atomic(path, text, strlen(text), &err), 0);
    assert_int_equal(e3g_config_load(path, &c, &err), 0);
    assert_int_equal(e3g_config_int(c, "subdiv", "level"), 3);
    assert_string_equal(e3g_config_path(c), path);
    e3g_config_free(c);

    text = "[subdiv]\nlevel = 7\n";
    assert_int_equal(e3g_write_file_atomic(path, text, strlen(text), &err), 0);
    assert_int_equal(e3g_config_load(path, &c, &err), -1);
    char want[600];
    snprintf(want, sizeof want, "%s:2: [subdiv] level = 7", path);
    assert_non_null(strstr(err.msg, want));

    assert_int_equal(e3g_write_file_atomic(path, "[subdiv]\0x", 10, &err), 0);
    assert_int_equal(e3g_config_load(path, &c, &err), -1);
    assert_non_null(strstr(err.msg, "NUL"));

    tmp_path(path, sizeof path, "missing.ini");
    assert_int_equal(e3g_config_load(path, &c, &err), -1);
    assert_non_null(strstr(err.msg, path));
}

/* A getter asking for a key the schema lacks, or with the wrong type, aborts. */
static void expect_abort(int which)
{
    e3g_config *c = parse_ok("");
    pid_t pid = fork();
    assert_true(pid >= 0);
    if (pid == 0) {
        int devnull = open("/dev/null", O_WRONLY);
        dup2(devnull, STDERR_FILENO);
        if (which == 0)
            e3g_config_int(c, "subdiv", "nope");
        else if (which == 1)
            e3g_config_float(c, "subdiv", "level");
        else
            e3g_config_str(c, "body", "preview");
        _exit(0);
    }
    int status;
    assert_int_equal(waitpid(pid, &status, 0), pid);
    assert_true(WIFSIGNALED(status) && WTERMSIG(status) == SIGABRT);
    e3g_config_free(c);
}

static void test_config_getter_abort(void **state)
{
    (void)state;
    for (int i = 0; i < 3; i++)
        expect_abort(i);
}

static char *canon(const char *text, const char *section)
{
    e3g_config *c = parse_ok(text);
    char *s = e3g_config_section_canonical(c, section);
    e3g_config_free(c);
    return s;
}

static void test_config_canonical(void **state)
{
    (void)state;
    char *base = canon("", "subdiv");
    assert_string_equal(base, "level=1\nscheme=linear\nnum_betas=10\nnum_expression=10\nposedirs=true\n");
    free(base);

    const char *ref = "[subdiv]\nlevel = 2\nscheme = loop\n[body]\nheight = 1.8\npreview = no\n";
    static const char *same[] = {
        "[body]\npreview = off\nheight = 1.80\n[subdiv]\nscheme = loop\nlevel = 2\n",
        "; comment\n[subdiv]\n  level=2 ; c\n\nscheme=loop\n[body]\nheight=18e-1\npreview=0\n",
        ("[subdiv]\nlevel = 2\nscheme = loop\nnum_betas = 10\nposedirs = true\n"
         "[body]\nheight = 1.8\npreview = false\nmodel =\npreview_size = 768\n[pipeline]\nseed = 0\n"),
        "[subdiv]\nlevel = +2\n[body]\nheight = 1.8\n[subdiv]\nscheme = loop\n[body]\npreview = NO\n",
        /* other sections do not enter this section's text */
        "[subdiv]\nlevel = 2\nscheme = loop\n[body]\nheight = 1.8\npreview = no\n[pipeline]\nseed = 9\n",
    };
    static const char *diff_subdiv[] = {
        "[subdiv]\nlevel = 3\nscheme = loop\n",
        "[subdiv]\nlevel = 2\nscheme = linear\n",
        "[subdiv]\nlevel = 2\nscheme = loop\nnum_betas = 11\n",
        "[subdiv]\nlevel = 2\nscheme = loop\nnum_expression = 0\n",
        "[subdiv]\nlevel = 2\nscheme = loop\nposedirs = false\n",
    };
    static const char *diff_body[] = {
        "[body]\nheight = 1.8000001\npreview = no\n",
        "[body]\nheight = 1.8\npreview = yes\n",
        "[body]\nheight = 1.8\npreview = no\nmodel = m.npz\n",
        "[body]\nheight = 1.8\npreview = no\nmodel = m.npz \n",  /* trimmed: same as above */
        "[body]\nheight = 1.8\npreview = no\npreview_size = 64\n",
    };
    char *rs = canon(ref, "subdiv"), *rb = canon(ref, "body");
    for (size_t i = 0; i < E3G_ARRAY_LEN(same); i++) {
        char *s = canon(same[i], "subdiv"), *b = canon(same[i], "body");
        assert_string_equal(s, rs);
        assert_string_equal(b, rb);
        free(s);
        free(b);
    }
    for (size_t i = 0; i < E3G_ARRAY_LEN(diff_subdiv); i++) {
        char *s = canon(diff_subdiv[i], "subdiv");
        assert_string_not_equal(s, rs);
        free(s);
    }
    for (size_t i = 0; i < E3G_ARRAY_LEN(diff_body); i++) {
        char *b = canon(diff_body[i], "body");
        assert_string_not_equal(b, rb);
        free(b);
    }
    char *m1 = canon(diff_body[2], "body"), *m2 = canon(diff_body[3], "body");
    assert_string_equal(m1, m2);
    assert_non_null(strstr(m1, "model=m.npz\n"));
    assert_non_null(strstr(rb, "height=1.8\n"));
    free(m1);
    free(m2);
    free(rs);
    free(rb);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_config_defaults),
        cmocka_unit_test(test_config_good_file),
        cmocka_unit_test(test_config_errors),
        cmocka_unit_test(test_config_load),
        cmocka_unit_test(test_config_getter_abort),
        cmocka_unit_test(test_config_canonical),
    };
    return cmocka_run_group_tests(tests, group_setup, group_teardown);
}

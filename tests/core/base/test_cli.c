/* test_cli.c — unit tests of core/cli.h, the stage programs' shared argument parser: both value
 * forms, flags, a later repeat winning, unknown arguments with and without a suggestion, a
 * missing value, a flag given a value, --help / -h / --version (exit 0, stdout), both kinds of
 * error tail, a subcommand's argv + 1, and the integer / number checks at and past their ranges.
 * stdout and stderr are captured through temporary files to check the exact texts. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "cli.h"

typedef struct args {
    const char *level, *out;
    int posedirs, quiet;
} args;

static void usage(FILE *fp)
{
    fputs("usage: prog [--level N] [--out F] [--posedirs | --no-posedirs] [--quiet]\n", fp);
}

static const e3g_cli_info info_full = {"prog", "prog 1.0 (t-1)", usage, 0};
static const e3g_cli_info info_short = {"prog", "prog 1.0 (t-1)", usage, 1};

typedef struct result {
    int rc;
    char out[1024], err[1024];
} result;

static void slurp(FILE *f, char *buf, size_t cap)
{
    rewind(f);
    size_t n = fread(buf, 1, cap - 1, f);
    buf[n] = '\0';
    fclose(f);
}

/* Runs the parser on argv (NULL-terminated, argv[0] = program) with stdout and stderr captured. */
static result parse(args *a, const e3g_cli_info *info, char **argv)
{
    int argc = 0;
    while (argv[argc])
        argc++;
    memset(a, 0, sizeof *a);
    a->posedirs = -1;
    const e3g_cli_opt opts[] = {
        {"--level", E3G_CLI_VALUE, .value = &a->level},
        {"--out", E3G_CLI_VALUE, .value = &a->out},
        {"--posedirs", E3G_CLI_FLAG, .flag = &a->posedirs, .set = 1},
        {"--no-posedirs", E3G_CLI_FLAG, .flag = &a->posedirs, .set = 0},
        {"--quiet", E3G_CLI_FLAG, .flag = &a->quiet, .set = 1},
        {0},
    };
    FILE *fo = tmpfile(), *fe = tmpfile();
    assert_non_null(fo);
    assert_non_null(fe);
    fflush(stdout);
    fflush(stderr);
    int so = dup(1), se = dup(2);
    dup2(fileno(fo), 1);
    dup2(fileno(fe), 2);
    result r;
    r.rc = e3g_cli_parse(argc, argv, opts, info);
    fflush(stdout);
    fflush(stderr);
    dup2(so, 1);
    dup2(se, 2);
    close(so);
    close(se);
    slurp(fo, r.out, sizeof r.out);
    slurp(fe, r.err, sizeof r.err);
    return r;
}

#define ARGV(...) ((char *[]){"prog", __VA_ARGS__, NULL})

static void test_value_forms(void **state)
{
    (void)state;
    args a;
    result r = parse(&a, &info_full, ARGV("--level", "3", "--out=x=y.npz"));
    assert_int_equal(r.rc, -1);
    assert_string_equal(a.level, "3");
    assert_string_equal(a.out, "x=y.npz"); /* only the first '=' splits */
    assert_string_equal(r.out, "");
    assert_string_equal(r.err, "");
    r = parse(&a, &info_full, ARGV("--level=1", "--level", "2", "--out="));
    assert_int_equal(r.rc, -1);
    assert_string_equal(a.level, "2"); /* a later repeat wins */
    assert_string_equal(a.out, "");    /* an empty value is a value */
    r = parse(&a, &info_full, ARGV("--out", "--level")); /* the next word is the value */
    assert_int_equal(r.rc, -1);
    assert_string_equal(a.out, "--level");
    assert_null(a.level);
    char *none[] = {"prog", NULL};
    r = parse(&a, &info_full, none);
    assert_int_equal(r.rc, -1);
    assert_null(a.level);
    assert_int_equal(a.posedirs, -1);
}

static void test_flags(void **state)
{
    (void)state;
    args a;
    result r = parse(&a, &info_full, ARGV("--posedirs", "--quiet"));
    assert_int_equal(r.rc, -1);
    assert_int_equal(a.posedirs, 1);
    assert_int_equal(a.quiet, 1);
    r = parse(&a, &info_full, ARGV("--posedirs", "--no-posedirs"));
    assert_int_equal(r.rc, -1);
    assert_int_equal(a.posedirs, 0);
    assert_int_equal(a.quiet, 0);
    r = parse(&a, &info_full, ARGV("--quiet=1"));
    assert_int_equal(r.rc, E3G_CLI_EXIT_USAGE);
    assert_non_null(strstr(r.err, "prog: option '--quiet' takes no value\n"));
}

static void test_unknown(void **state)
{
    (void)state;
    args a;
    result r = parse(&a, &info_full, ARGV("--levle", "3"));
    assert_int_equal(r.rc, 2);
    assert_string_equal(r.out, "");
    assert_string_equal(r.err, "prog: unknown argument '--levle'; did you mean '--level'?\n"
                               "usage: prog [--level N] [--out F] [--posedirs | --no-posedirs] "
                               "[--quiet]\n");
    r = parse(&a, &info_full, ARGV("--no-posedir=1"));
    assert_int_equal(r.rc, 2);
    assert_non_null(strstr(r.err, "unknown argument '--no-posedir=1'; did you mean "
                                  "'--no-posedirs'?\n"));
    r = parse(&a, &info_full, ARGV("--frobnicate"));
    assert_int_equal(r.rc, 2);
    assert_non_null(strstr(r.err, "prog: unknown argument '--frobnicate'\n"));
    assert_null(strstr(r.err, "did you mean"));
    r = parse(&a, &info_short, ARGV("--level", "1", "model.npz"));
    assert_int_equal(r.rc, 2);
    assert_string_equal(r.err, "prog: unknown argument 'model.npz'\n(prog --help for usage)\n");
}

static void test_missing_value(void **state)
{
    (void)state;
    args a;
    result r = parse(&a, &info_short, ARGV("--quiet", "--level"));
    assert_int_equal(r.rc, 2);
    assert_string_equal(r.err, "prog: option '--level' needs a value\n(prog --help for usage)\n");
}

static void test_help_version(void **state)
{
    (void)state;
    args a;
    result r = parse(&a, &info_full, ARGV("--level", "2", "--help", "--bogus"));
    assert_int_equal(r.rc, 0);
    assert_non_null(strstr(r.out, "usage: prog [--level N]"));
    assert_string_equal(r.err, "");
    r = parse(&a, &info_full, ARGV("-h"));
    assert_int_equal(r.rc, 0);
    assert_non_null(strstr(r.out, "usage: prog"));
    r = parse(&a, &info_short, ARGV("--version"));
    assert_int_equal(r.rc, 0);
    assert_string_equal(r.out, "prog 1.0 (t-1)\n");
    assert_string_equal(r.err, "");
    /* An error before --help stops the parse there. */
    r = parse(&a, &info_short, ARGV("--bogus", "--help"));
    assert_int_equal(r.rc, 2);
    assert_string_equal(r.out, "");
}

static void test_subcommand(void **state)
{
    (void)state;
    args a;
    char **argv = ARGV("pose", "--out", "o.npz");
    /* The subcommand's words start after its name: argv + 1 makes "pose" the program slot. */
    memset(&a, 0, sizeof a);
    const e3g_cli_opt opts[] = {{"--out", E3G_CLI_VALUE, .value = &a.out}, {0}};
    assert_int_equal(e3g_cli_parse(3, argv + 1, opts, &info_full), -1);
    assert_string_equal(a.out, "o.npz");
}

static void test_usage_error_format(void **state)
{
    (void)state;
    FILE *fe = tmpfile();
    fflush(stderr);
    int se = dup(2);
    dup2(fileno(fe), 2);
    int rc = e3g_cli_usage_error(&info_short, "--level '%s': expected an integer %d..%d", "9", 0,
                                 4);
    fflush(stderr);
    dup2(se, 2);
    close(se);
    char buf[256];
    slurp(fe, buf, sizeof buf);
    assert_int_equal(rc, 2);
    assert_string_equal(buf, "prog: --level '9': expected an integer 0..4\n"
                             "(prog --help for usage)\n");
}

/* A flag that is not --no-... and sets 0 (a forgotten .set = 1: the flag would do nothing) is an
 * internal error at every parse, whatever the arguments. */
static void test_bad_table(void **state)
{
    (void)state;
    int restart = 0;
    const e3g_cli_opt opts[] = {{"--restart", E3G_CLI_FLAG, .flag = &restart}, {0}};
    char *argv[] = {"prog", NULL};
    const e3g_cli_info info = {"prog", "prog 1", NULL, 1};
    FILE *fe = tmpfile();
    assert_non_null(fe);
    fflush(stderr);
    int se = dup(2);
    dup2(fileno(fe), 2);
    int rc = e3g_cli_parse(1, argv, opts, &info);
    fflush(stderr);
    dup2(se, 2);
    close(se);
    char msg[512] = {0};
    rewind(fe);
    size_t n = fread(msg, 1, sizeof msg - 1, fe);
    fclose(fe);
    assert_int_equal(rc, E3G_CLI_EXIT_INTERNAL);
    assert_true(n > 0 && strstr(msg, "'--restart' sets 0") != NULL);
    assert_int_equal(restart, 0);
}

static void test_int(void **state)
{
    (void)state;
    int v = 77;
    assert_int_equal(e3g_cli_int("0", 0, 4, &v), 0);
    assert_int_equal(v, 0);
    assert_int_equal(e3g_cli_int("4", 0, 4, &v), 0);
    assert_int_equal(v, 4);
    assert_int_equal(e3g_cli_int("-3", -5, 5, &v), 0);
    assert_int_equal(v, -3);
    v = 77;
    const char *bad[] = {"5", "-1", "", "3x", "x3", "2.0", "-", "99999999999999999999999"};
    for (size_t i = 0; i < sizeof bad / sizeof *bad; i++) {
        assert_int_equal(e3g_cli_int(bad[i], 0, 4, &v), -1);
        assert_int_equal(v, 77); /* untouched */
    }
    assert_int_equal(e3g_cli_int("2147483647", 0, 2147483647L, &v), 0);
    assert_int_equal(v, 2147483647);
}

static void test_float(void **state)
{
    (void)state;
    double v = 7;
    assert_int_equal(e3g_cli_float("1.75", 1.0, 2.5, &v), 0);
    assert_true(v == 1.75);
    assert_int_equal(e3g_cli_float("2.5", 1.0, 2.5, &v), 0);
    assert_true(v == 2.5);
    assert_int_equal(e3g_cli_float("64", 64, 4096, &v), 0);
    assert_true(v == 64);
    v = 7;
    const char *bad[] = {"0.999", "2.5001", "", "1.5m", "nan", "inf", "-inf", "1e400", "abc"};
    for (size_t i = 0; i < sizeof bad / sizeof *bad; i++) {
        assert_int_equal(e3g_cli_float(bad[i], 1.0, 2.5, &v), -1);
        assert_true(v == 7);
    }
    assert_int_equal(e3g_cli_float("1e400", -1e308, 1e308, &v), -1); /* overflow is not finite */
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_value_forms),   cmocka_unit_test(test_flags),
        cmocka_unit_test(test_unknown),       cmocka_unit_test(test_missing_value),
        cmocka_unit_test(test_help_version),  cmocka_unit_test(test_subcommand),
        cmocka_unit_test(test_usage_error_format), cmocka_unit_test(test_int),
        cmocka_unit_test(test_float),         cmocka_unit_test(test_bad_table),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}

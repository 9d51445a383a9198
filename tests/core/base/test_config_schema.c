/* test_config_schema.c — the schema as the one source of defaults and ranges: e3g_schema_key and
 * the NULL-config getters, e3g_cli_key_int / _float, and every stage program's option that
 * mirrors a config key run with values just outside and at the schema's bounds (rejected with
 * exit 2 and the schema's bounds in the message; accepted); and the README's config table, which
 * documents every key with the schema's default and range. Needs the built programs
 * ($E3G_BUILD_ROOT) and the sources ($E3G_SOURCE_ROOT). */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>

#include "cli.h"
#include "config.h"
#include "fsutil.h"

static void test_schema_api(void **state)
{
    (void)state;
    const e3g_cfg_key *k = e3g_schema_key("bake", "uv_size");
    assert_int_equal(k->type, E3G_CFG_INT);
    assert_true(k->min == 8 && k->max == 4096);
    assert_string_equal(k->def, "128");
    assert_int_equal(e3g_config_int(NULL, "bake", "uv_size"), 128);
    /* every key's NULL-config value is its default, as a parsed empty file has it */
    e3g_config *c;
    e3g_err err;
    assert_int_equal(e3g_config_parse("", "t.ini", &c, &err), 0);
    for (size_t i = 0; e3g_config_schema[i].section; i++) {
        const e3g_cfg_key *s = &e3g_config_schema[i];
        assert_ptr_equal(e3g_schema_key(s->section, s->key), s);
        assert_int_equal(e3g_config_line(NULL, s->section, s->key), 0);
        switch (s->type) {
        case E3G_CFG_INT:
            assert_true(e3g_config_int(NULL, s->section, s->key) ==
                        e3g_config_int(c, s->section, s->key));
            break;
        case E3G_CFG_FLOAT:
            assert_true(e3g_config_float(NULL, s->section, s->key) ==
                        e3g_config_float(c, s->section, s->key));
            break;
        case E3G_CFG_BOOL:
            assert_int_equal(e3g_config_bool(NULL, s->section, s->key),
                             e3g_config_bool(c, s->section, s->key));
            break;
        default:
            assert_string_equal(e3g_config_str(NULL, s->section, s->key), s->def);
        }
    }
    e3g_config_free(c);
}

static void usage(FILE *fp) { fputs("usage: prog\n", fp); }
static const e3g_cli_info info = {"prog", "prog 1", usage, 1};

/* e3g_cli_key_int's message, captured from stderr. */
static int key_int(const char *text, char *msg, size_t cap, int *out)
{
    fflush(stderr);
    FILE *f = tmpfile();
    FILE *saved = stderr;
    stderr = f;
    int rc = e3g_cli_key_int(&info, "--uv-size", text, "bake", "uv_size", out);
    stderr = saved;
    rewind(f);
    size_t n = fread(msg, 1, cap - 1, f);
    msg[n] = '\0';
    fclose(f);
    return rc;
}

static void test_cli_key(void **state)
{
    (void)state;
    char msg[256];
    int v = -1;
    assert_int_equal(key_int("8", msg, sizeof msg, &v), 0);
    assert_int_equal(v, 8);
    assert_int_equal(key_int("4096", msg, sizeof msg, &v), 0);
    assert_int_equal(v, 4096);
    assert_int_equal(key_int("4097", msg, sizeof msg, &v), E3G_CLI_EXIT_USAGE);
    assert_string_equal(msg, "prog: --uv-size '4097': expected an integer 8..4096\n"
                             "(prog --help for usage)\n");
    assert_int_equal(key_int("7", msg, sizeof msg, &v), E3G_CLI_EXIT_USAGE);
    assert_int_equal(key_int("1x", msg, sizeof msg, &v), E3G_CLI_EXIT_USAGE);
    assert_int_equal(v, 4096); /* untouched by a failure */
    double h = 0;
    assert_int_equal(e3g_cli_key_float(&info, "--height", "2.5", "body", "height", &h), 0);
    assert_true(h == 2.5);
}

/* One program option that mirrors a config key, with the other arguments it needs to get as far
 * as checking its values (inputs that do not exist: a value in range then fails at run time). */
typedef struct mirror {
    const char *prog, *opt, *section, *key, *args;
} mirror;

static const mirror mirrors[] = {
    {"body/e3g-body", "--height", "body", "height", "--model /nonexistent.npz --out /nonexistent/m.npz"},
    {"body/e3g-body", "--preview-size", "body", "preview_size", "--model /nonexistent.npz --out /nonexistent/m.npz"},
    {"subdiv/e3g-subdiv", "--level", "subdiv", "level", "--model /nonexistent.npz --out /nonexistent/d.npz"},
    {"subdiv/e3g-subdiv", "--num-betas", "subdiv", "num_betas", "--model /nonexistent.npz --out /nonexistent/d.npz"},
    {"subdiv/e3g-subdiv", "--num-expression", "subdiv", "num_expression", "--model /nonexistent.npz --out /nonexistent/d.npz"},
    {"bake/e3g-bake", "--uv-size", "bake", "uv_size", "--dense /nonexistent.npz --out-dir /nonexistent/b"},
    {"bake/e3g-bake", "--knn", "bake", "knn", "--dense /nonexistent.npz --out-dir /nonexistent/b"},
    {"dataset/e3g-scans", "--subjects", "scans", "subjects", "--model /nonexistent.npz --out-dir /nonexistent/s"},
    {"dataset/e3g-scans", "--texture-size", "scans", "texture_size", "--model /nonexistent.npz --out-dir /nonexistent/s"},
    {"dataset/e3g-scans", "--seed", "pipeline", "seed", "--model /nonexistent.npz --out-dir /nonexistent/s"},
    {"dataset/e3g-views", "--azimuths", "views", "azimuths", "--scans /nonexistent --out /nonexistent/v --ids a"},
    {"dataset/e3g-views", "--elevations", "views", "elevations", "--scans /nonexistent --out /nonexistent/v --ids a"},
    {"dataset/e3g-views", "--resolution", "views", "resolution", "--scans /nonexistent --out /nonexistent/v --ids a"},
    {"train/e3g-train", "--iterations", "train", "iterations", "--model /nonexistent.npz --dense /nonexistent.npz --volume /nonexistent.npz --anchors /nonexistent.npz --views /nonexistent --out /nonexistent/t"},
    {"train/e3g-sample", "--seed", "sample", "seed", "--model /nonexistent.npz --dense /nonexistent.npz --volume /nonexistent.npz --anchors /nonexistent.npz --train /nonexistent --views /nonexistent --out /nonexistent/s"},
    {"train/e3g-sample", "--count", "sample", "count", "--model /nonexistent.npz --dense /nonexistent.npz --volume /nonexistent.npz --anchors /nonexistent.npz --train /nonexistent --views /nonexistent --out /nonexistent/s"},
};

/* Runs PROG ARGS OPTS (option-value pairs, quoted); the exit status, and stderr into err. */
static int run_opts(const char *prog, const char *args, const char *opts, char *err, size_t cap)
{
    const char *root = getenv("E3G_BUILD_ROOT");
    assert_non_null(root);
    char cmd[4096];
    snprintf(cmd, sizeof cmd, "E3G_THREADS=1 '%s/%s' %s %s 2>&1 >/dev/null", root, prog, args,
             opts);
    FILE *p = popen(cmd, "r");
    assert_non_null(p);
    size_t n = fread(err, 1, cap - 1, p);
    err[n] = '\0';
    int st = pclose(p);
    return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

/* Runs PROG ARGS OPT VALUE. */
static int run(const mirror *m, const char *value, char *err, size_t cap)
{
    char opt[512];
    snprintf(opt, sizeof opt, "%s '%s'", m->opt, value);
    return run_opts(m->prog, m->args, opt, err, cap);
}

static void fmt(const e3g_cfg_key *k, double x, char *buf, size_t cap)
{
    if (k->type == E3G_CFG_INT)
        snprintf(buf, cap, "%ld", (long)x);
    else
        snprintf(buf, cap, "%.15g", x);
}

/* Values just outside the schema's range are refused, one run each (a program stops at the first
 * bad value); the bounds themselves are accepted, all options of one program in one run (one run
 * at the lower bounds, one at the upper: a refused value names its option). */
static void test_programs_use_schema_ranges(void **state)
{
    (void)state;
    char err[8192], lo[64], hi[64], below[64], above[64], want[256];
    char ok[2][2048];
    size_t nmirrors = sizeof mirrors / sizeof *mirrors;
    for (size_t i = 0; i < nmirrors; i++) {
        const mirror *m = &mirrors[i];
        const e3g_cfg_key *k = e3g_schema_key(m->section, m->key);
        int is_int = k->type == E3G_CFG_INT;
        double step = is_int ? 1.0 : 1e-3;
        fmt(k, k->min - step, below, sizeof below);
        fmt(k, k->max + step, above, sizeof above);
        fmt(k, k->min, lo, sizeof lo);
        fmt(k, k->max, hi, sizeof hi);
        const char *vals[2] = {below, above};
        for (int j = 0; j < 2; j++) {
            int rc = run(m, vals[j], err, sizeof err);
            snprintf(want, sizeof want, "%s '%s': expected %s %s..%s", m->opt, vals[j],
                     is_int ? "an integer" : "a number", lo, hi);
            if (rc != 2 || !strstr(err, want))
                fail_msg("%s %s %s: exit %d, expected 2 with \"%s\"; stderr:\n%s", m->prog,
                         m->opt, vals[j], rc, want, err);
        }
    }
    for (size_t i = 0; i < nmirrors; i++) {
        const mirror *m = &mirrors[i];
        int first = 1;
        for (size_t j = 0; j < i; j++)
            first = first && strcmp(mirrors[j].prog, m->prog) != 0;
        if (!first)
            continue;
        size_t len[2] = {0, 0};
        ok[0][0] = ok[1][0] = '\0';
        for (size_t j = i; j < nmirrors; j++) {
            const mirror *o = &mirrors[j];
            if (strcmp(o->prog, m->prog) != 0)
                continue;
            assert_string_equal(o->args, m->args);
            const e3g_cfg_key *k = e3g_schema_key(o->section, o->key);
            fmt(k, k->min, lo, sizeof lo);
            fmt(k, k->max, hi, sizeof hi);
            const char *bound[2] = {lo, hi};
            for (int b = 0; b < 2; b++)
                len[b] += (size_t)snprintf(ok[b] + len[b], sizeof ok[b] - len[b], " %s '%s'",
                                           o->opt, bound[b]);
        }
        for (int b = 0; b < 2; b++) {
            int rc = run_opts(m->prog, m->args, ok[b], err, sizeof err);
            if (rc == 2 || strstr(err, "expected an integer") || strstr(err, "expected a number"))
                fail_msg("%s%s (in the schema's range) was refused: exit %d; stderr:\n%s",
                         m->prog, ok[b], rc, err);
        }
    }
}

static void test_bake_volume_ranges(void **state)
{
    (void)state;
    const mirror m = {"bake/e3g-bake", "--volume", "bake", "volume_d",
                      "--dense /nonexistent.npz --out-dir /nonexistent/b"};
    const char *names[3] = {"volume_d", "volume_h", "volume_w"};
    char want[256], err[8192], bad[64];
    for (int a = 0; a < 3; a++) {
        const e3g_cfg_key *k = e3g_schema_key("bake", names[a]);
        long v[3] = {e3g_config_int(NULL, "bake", "volume_d"),
                     e3g_config_int(NULL, "bake", "volume_h"),
                     e3g_config_int(NULL, "bake", "volume_w")};
        v[a] = (long)k->max + 1;
        snprintf(bad, sizeof bad, "%ld,%ld,%ld", v[0], v[1], v[2]);
        assert_int_equal(run(&m, bad, err, sizeof err), 2);
        snprintf(want, sizeof want, "%c %ld..%ld", "DHW"[a], (long)k->min, (long)k->max);
        if (!strstr(err, want))
            fail_msg("--volume %s: expected \"%s\" in:\n%s", bad, want, err);
        v[a] = (long)k->min;
        snprintf(bad, sizeof bad, "%ld,%ld,%ld", v[0], v[1], v[2]);
        assert_int_not_equal(run(&m, bad, err, sizeof err), 2);
    }
}

/* The README's config table cell for a range: "a..b" (%g, whole numbers past 1e6 in full), the
 * choices of an enum as "`a`, `b`", else an em dash. */
static void range_cell(const e3g_cfg_key *k, char *buf, size_t cap)
{
    if (k->type == E3G_CFG_INT || k->type == E3G_CFG_FLOAT) {
        char lo[64], hi[64];
        snprintf(lo, sizeof lo, fabs(k->min) < 1e6 ? "%g" : "%.0f", k->min);
        snprintf(hi, sizeof hi, fabs(k->max) < 1e6 ? "%g" : "%.0f", k->max);
        snprintf(buf, cap, "%s..%s", lo, hi);
    } else if (k->type == E3G_CFG_ENUM) {
        size_t n = 0;
        buf[0] = '\0';
        for (const char *c = k->choices; *c;) {
            size_t len = strcspn(c, "|");
            n += (size_t)snprintf(buf + n, cap - n, "%s`%.*s`", n ? ", " : "", (int)len, c);
            c += len + (c[len] == '|');
        }
    } else {
        snprintf(buf, cap, "\u2014");
    }
}

static void test_readme_table(void **state)
{
    (void)state;
    char path[4096];
    snprintf(path, sizeof path, "%s/README.md", getenv("E3G_SOURCE_ROOT"));
    char *text;
    size_t len;
    e3g_err err = {{0}};
    assert_int_equal(e3g_read_file(path, &text, &len, &err), 0);
    int keys = 0;
    for (const e3g_cfg_key *k = e3g_config_schema; k->section; k++, keys++) {
        char def[128], range[256], row[512];
        if (k->def[0])
            snprintf(def, sizeof def, "`%s`", k->def);
        else
            snprintf(def, sizeof def, "empty");
        range_cell(k, range, sizeof range);
        snprintf(row, sizeof row, "\n| `[%s] %s` | %s | %s | ", k->section, k->key, def, range);
        if (!strstr(text, row))
            fail_msg("README.md: no config table row starting '%s' (the schema's default and "
                     "range)", row + 1);
    }
    /* No row for a key the schema lacks: the table has exactly one row per key. */
    int rows = 0;
    for (const char *p = strstr(text, "\n| `["); p; p = strstr(p + 1, "\n| `["))
        rows++;
    assert_int_equal(rows, keys);
    free(text);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_schema_api),
        cmocka_unit_test(test_cli_key),
        cmocka_unit_test(test_programs_use_schema_ranges),
        cmocka_unit_test(test_bake_volume_ranges),
        cmocka_unit_test(test_readme_table),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}

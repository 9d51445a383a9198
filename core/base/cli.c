/* cli.c — the shared command-line parser (cli.h): matches `--name`, `--name value` and
 * `--name=value` against a program's option table, answers --help and --version, and reports
 * usage errors as "PROG: message" with a near-miss suggestion; checks the values of options that
 * mirror config keys against the schema's ranges. It never exits and keeps no state: what the
 * values mean, and which options are required, is left to each program. */
#include "cli.h"

#include "config.h"
#include "suggest.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>

static void usage_tail(const e3g_cli_info *info)
{
    if (info->short_errors)
        fprintf(stderr, "(%s --help for usage)\n", info->prog);
    else if (info->usage)
        info->usage(stderr);
}

int e3g_cli_usage_error(const e3g_cli_info *info, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "%s: ", info->prog);
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
    usage_tail(info);
    return E3G_CLI_EXIT_USAGE;
}

/* The option whose name is exactly the first n characters of arg, or NULL. */
static const e3g_cli_opt *find_opt(const e3g_cli_opt *opts, const char *arg, size_t n)
{
    for (const e3g_cli_opt *o = opts; o->name; o++)
        if (strlen(o->name) == n && strncmp(o->name, arg, n) == 0)
            return o;
    return NULL;
}

/* Nearest option name to `typed` (suggest.h's rule), or NULL. */
static const char *suggest(const e3g_cli_opt *opts, const char *typed)
{
    size_t n = 0;
    while (opts[n].name)
        n++;
    const char **names = e3g_malloc((n ? n : 1) * sizeof *names);
    for (size_t i = 0; i < n; i++)
        names[i] = opts[i].name;
    const char *best = e3g_suggest(typed, names, n);
    free(names);
    return best;
}

static int unknown(const e3g_cli_opt *opts, const e3g_cli_info *info, const char *arg, size_t n)
{
    char typed[128];
    snprintf(typed, sizeof typed, "%.*s", (int)(n < sizeof typed ? n : sizeof typed - 1), arg);
    const char *near = arg[0] == '-' ? suggest(opts, typed) : NULL;
    if (near)
        return e3g_cli_usage_error(info, "unknown argument '%s'; did you mean '%s'?", arg, near);
    return e3g_cli_usage_error(info, "unknown argument '%s'", arg);
}

int e3g_cli_parse(int argc, char **argv, const e3g_cli_opt *opts, const e3g_cli_info *info)
{
    for (const e3g_cli_opt *o = opts; o->name; o++)
        if (o->kind == E3G_CLI_FLAG && o->set == 0 && strncmp(o->name, "--no-", 5) != 0) {
            fprintf(stderr, "%s: internal error: the option table's flag '%s' sets 0 (only a "
                    "--no-... flag may; give it .set = 1)\n", info->prog, o->name);
            return E3G_CLI_EXIT_INTERNAL;
        }
    for (int i = 1; i < argc; i++) {
        const char *arg = argv[i];
        if (strcmp(arg, "--help") == 0 || strcmp(arg, "-h") == 0) {
            if (info->usage)
                info->usage(stdout);
            return 0;
        }
        if (strcmp(arg, "--version") == 0) {
            puts(info->version);
            return 0;
        }
        const char *eq = strchr(arg, '=');
        size_t n = eq ? (size_t)(eq - arg) : strlen(arg);
        const e3g_cli_opt *o = find_opt(opts, arg, n);
        if (!o)
            return unknown(opts, info, arg, n);
        if (o->kind == E3G_CLI_FLAG) {
            if (eq)
                return e3g_cli_usage_error(info, "option '%s' takes no value", o->name);
            *o->flag = o->set;
        } else if (eq) {
            *o->value = eq + 1;
        } else if (i + 1 < argc) {
            *o->value = argv[++i];
        } else {
            return e3g_cli_usage_error(info, "option '%s' needs a value", arg);
        }
    }
    return -1;
}

int e3g_cli_int(const char *s, long lo, long hi, int *out)
{
    char *end = NULL;
    errno = 0;
    long v = strtol(s, &end, 10);
    if (errno || end == s || *end || v < lo || v > hi)
        return -1;
    *out = (int)v;
    return 0;
}

int e3g_cli_float(const char *s, double lo, double hi, double *out)
{
    char *end = NULL;
    double v = strtod(s, &end);
    if (end == s || *end || !isfinite(v) || v < lo || v > hi)
        return -1;
    *out = v;
    return 0;
}

/* The schema entry of [section] key, which must be of type t (else a programming error). */
static const e3g_cfg_key *key_of_type(const char *section, const char *key, e3g_cfg_type t,
                                      const char *fn)
{
    const e3g_cfg_key *k = e3g_schema_key(section, key);
    if (k->type != t) {
        fprintf(stderr, "%s: [%s] %s has another type in the config schema (programming "
                "error)\n", fn, section, key);
        abort();
    }
    return k;
}

int e3g_cli_key_int(const e3g_cli_info *info, const char *opt, const char *text,
                    const char *section, const char *key, int *out)
{
    const e3g_cfg_key *k = key_of_type(section, key, E3G_CFG_INT, "e3g_cli_key_int");
    if (e3g_cli_int(text, (long)k->min, (long)k->max, out) == 0)
        return 0;
    return e3g_cli_usage_error(info, "%s '%s': expected an integer %ld..%ld", opt, text,
                               (long)k->min, (long)k->max);
}

int e3g_cli_key_float(const e3g_cli_info *info, const char *opt, const char *text,
                      const char *section, const char *key, double *out)
{
    const e3g_cfg_key *k = key_of_type(section, key, E3G_CFG_FLOAT, "e3g_cli_key_float");
    if (e3g_cli_float(text, k->min, k->max, out) == 0)
        return 0;
    return e3g_cli_usage_error(info, "%s '%s': expected a number %.15g..%.15g", opt, text, k->min,
                               k->max);
}

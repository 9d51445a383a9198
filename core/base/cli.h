/* cli.h — the one command-line parser of the stage and viewer programs: a table of long options
 * (`--name value`, `--name=value`, or a flag), --help / -h and --version, and usage errors that
 * name the program and exit 2. Values are kept as text (pointers into argv) and checked later by
 * the program: an option that mirrors a config key with e3g_cli_key_int / e3g_cli_key_float,
 * which take the range from the config schema (config_schema.c) and word the message alike in
 * every program; any other with e3g_cli_int / e3g_cli_float and the program's own range. */
#ifndef E3G_CLI_H
#define E3G_CLI_H

#include <stdio.h>

#define E3G_CLI_EXIT_USAGE 2
#define E3G_CLI_EXIT_INTERNAL 70 /* a bad option table: a programming error */

typedef enum e3g_cli_kind {
    E3G_CLI_VALUE, /* takes a value: *value = the text (into argv, not copied) */
    E3G_CLI_FLAG,  /* takes none: *flag = set (0 only for a "--no-..." flag: the parser refuses
                      any other flag that sets 0, the default a forgotten .set = 1 gives) */
} e3g_cli_kind;

typedef struct e3g_cli_opt {
    const char *name; /* with its dashes, "--level"; a zeroed entry ({0}) ends the table */
    e3g_cli_kind kind;
    const char **value;
    int *flag;
    int set;
} e3g_cli_opt;

typedef struct e3g_cli_info {
    const char *prog;         /* "e3g-subdiv": prefixes every message */
    const char *version;      /* the line --version prints */
    void (*usage)(FILE *fp);  /* the --help text */
    int short_errors;         /* 1: a usage error ends with "(PROG --help for usage)";
                                 0: with the whole usage text on stderr */
} e3g_cli_info;

/* Parses argv[1..argc-1] against opts (a later repeat of an option wins). Returns -1 to go on,
 * or the exit code: E3G_CLI_EXIT_INTERNAL (message on stderr, whatever argv holds) when a flag
 * that is not "--no-..." sets 0, 0 after --help (usage on stdout) or --version,
 * E3G_CLI_EXIT_USAGE after a
 * usage error (unknown argument, with the nearest known option suggested; a missing value; a
 * value given to a flag), which it has printed to stderr. For a subcommand, pass argc - 1 and
 * argv + 1. */
int e3g_cli_parse(int argc, char **argv, const e3g_cli_opt *opts, const e3g_cli_info *info);

/* Prints "PROG: <message>" and the usage (or the hint) to stderr; returns E3G_CLI_EXIT_USAGE. */
int e3g_cli_usage_error(const e3g_cli_info *info, const char *fmt, ...)
    __attribute__((format(printf, 2, 3)));

/* A whole decimal integer in [lo, hi] (no sign-only, no trailing text, no overflow) into *out;
 * 0, or -1 leaving *out as it was. */
int e3g_cli_int(const char *s, long lo, long hi, int *out);

/* A finite decimal number in [lo, hi] into *out; 0, or -1 leaving *out as it was. */
int e3g_cli_float(const char *s, double lo, double hi, double *out);

/* The value of option opt ("--uv-size"), given as text, of a command-line option that mirrors the
 * INT key [section] key: a whole number in the schema's range into *out. 0, or
 * E3G_CLI_EXIT_USAGE after "PROG: OPT 'TEXT': expected an integer MIN..MAX" (as
 * e3g_cli_usage_error), leaving *out as it was. */
int e3g_cli_key_int(const e3g_cli_info *info, const char *opt, const char *text,
                    const char *section, const char *key, int *out);

/* The same for a FLOAT key: "PROG: OPT 'TEXT': expected a number MIN..MAX". */
int e3g_cli_key_float(const e3g_cli_info *info, const char *opt, const char *text,
                      const char *section, const char *key, double *out);

#endif

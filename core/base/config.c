/* config.c — loads the INI config with libinih and checks it against e3g_config_schema[].
 * inih splits "key = value" lines; a line reader in front of it counts lines (this inih build
 * does not pass line numbers to the handler), strips comments and leading blanks, and tracks the
 * current section, so every message carries "file:line". Errors: unknown sections or keys (with
 * the nearest known name), wrong types, out-of-range values, repeated keys. Getters cannot fail. */
#include "config.h"
#include "fsutil.h"
#include "suggest.h"

#include <ini.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

/* Longest line accepted, so long model paths fit. Debian's libinih sizes its (stack) line buffer
 * from the runtime variable ini_max_line, which we raise once. */
#define CFG_MAX_LINE 4096

typedef struct {
    char *raw;   /* value as written (trimmed), or the schema default */
    int line;    /* 0: default */
    int64_t i;
    double f;
    int b;
} cfg_val;

struct e3g_config {
    char *path;
    size_t nkeys;
    cfg_val *v; /* indexed like e3g_config_schema */
};

/* ---- schema lookups ---- */

static size_t schema_len(void)
{
    size_t n = 0;
    while (e3g_config_schema[n].section)
        n++;
    return n;
}

static long find_key(const char *section, const char *key)
{
    for (size_t i = 0; e3g_config_schema[i].section; i++)
        if (!strcmp(e3g_config_schema[i].section, section) && !strcmp(e3g_config_schema[i].key, key))
            return (long)i;
    return -1;
}

/* The schema's spelling of a section name (a stable pointer), or NULL. */
static const char *find_section(const char *name)
{
    for (size_t i = 0; e3g_config_schema[i].section; i++)
        if (!strcmp(e3g_config_schema[i].section, name))
            return e3g_config_schema[i].section;
    return NULL;
}

/* True when schema entry i is the first one of its section (to list each section once). */
static int first_of_section(size_t i)
{
    for (size_t j = 0; j < i; j++)
        if (!strcmp(e3g_config_schema[j].section, e3g_config_schema[i].section))
            return 0;
    return 1;
}

/* ---- suggestions ---- */

/* Nearest section name (section == NULL) or key of `section` to `typed` (suggest.h's rule). */
static const char *suggest(const char *section, const char *typed)
{
    size_t n = schema_len(), m = 0;
    const char **cand = e3g_malloc(n * sizeof *cand);
    for (size_t i = 0; i < n; i++) {
        const e3g_cfg_key *k = &e3g_config_schema[i];
        if (section ? !strcmp(k->section, section) : first_of_section(i))
            cand[m++] = section ? k->key : k->section;
    }
    const char *best = e3g_suggest(typed, cand, m);
    free(cand);
    return best;
}

/* Appends the known names ("[a], [b]" or "k1, k2") to buf for messages without a near miss. */
static void list_known(const char *section, char *buf, size_t cap)
{
    size_t used = 0;
    buf[0] = '\0';
    for (size_t i = 0; e3g_config_schema[i].section; i++) {
        const e3g_cfg_key *k = &e3g_config_schema[i];
        int n;
        if (section && strcmp(k->section, section))
            continue;
        if (!section && !first_of_section(i))
            continue;
        n = snprintf(buf + used, cap - used, section ? "%s%s" : "%s[%s]", used ? ", " : "",
                     section ? k->key : k->section);
        if (n < 0 || (size_t)n >= cap - used)
            return;
        used += (size_t)n;
    }
}

/* ---- values ---- */

static void expectation(const e3g_cfg_key *k, int with_range, char *buf, size_t cap)
{
    switch (k->type) {
    case E3G_CFG_INT:
        if (with_range)
            snprintf(buf, cap, "expected an integer in [%.15g, %.15g]", k->min, k->max);
        else
            snprintf(buf, cap, "expected an integer");
        break;
    case E3G_CFG_FLOAT:
        if (with_range)
            snprintf(buf, cap, "expected a number in [%.15g, %.15g]", k->min, k->max);
        else
            snprintf(buf, cap, "expected a number");
        break;
    case E3G_CFG_BOOL:
        snprintf(buf, cap, "expected a boolean (true/false, yes/no, on/off, 1/0)");
        break;
    case E3G_CFG_ENUM:
        snprintf(buf, cap, "expected one of %s", k->choices);
        break;
    case E3G_CFG_STRING:
        snprintf(buf, cap, "expected a string");
        break;
    }
}

static int parse_bool(const char *s, int *out)
{
    static const char *yes[] = {"true", "yes", "on", "1"}, *no[] = {"false", "no", "off", "0"};
    for (size_t i = 0; i < E3G_ARRAY_LEN(yes); i++) {
        if (!strcasecmp(s, yes[i]) || !strcasecmp(s, no[i])) {
            *out = !strcasecmp(s, yes[i]);
            return 0;
        }
    }
    return -1;
}

/* Exact match of s against one of the '|'-separated choices. */
static int enum_has(const char *choices, const char *s)
{
    size_t n = strlen(s);
    for (const char *p = choices; *p;) {
        const char *bar = strchr(p, '|');
        size_t len = bar ? (size_t)(bar - p) : strlen(p);
        if (len == n && n && !strncmp(p, s, n))
            return 1;
        p += len + (bar != NULL);
    }
    return 0;
}

enum { VAL_OK = 0, VAL_TYPE = 1, VAL_RANGE = 2 };

/* Parses s as key k into v (raw is not touched). */
static int parse_value(const e3g_cfg_key *k, const char *s, cfg_val *v)
{
    char *end;
    switch (k->type) {
    case E3G_CFG_INT: {
        long long x;
        if (!*s)
            return VAL_TYPE;
        x = strtoll(s, &end, 10);
        if (*end)
            return VAL_TYPE;
        if ((double)x < k->min || (double)x > k->max) /* also catches strtoll's ERANGE clamp */
            return VAL_RANGE;
        v->i = x;
        return VAL_OK;
    }
    case E3G_CFG_FLOAT: {
        double x;
        if (!*s)
            return VAL_TYPE;
        x = strtod(s, &end);
        if (*end || !isfinite(x))
            return VAL_TYPE;
        if (x < k->min || x > k->max)
            return VAL_RANGE;
        v->f = x;
        return VAL_OK;
    }
    case E3G_CFG_BOOL:
        return parse_bool(s, &v->b) ? VAL_TYPE : VAL_OK;
    case E3G_CFG_ENUM:
        return enum_has(k->choices, s) ? VAL_OK : VAL_TYPE;
    case E3G_CFG_STRING:
        return VAL_OK;
    }
    return VAL_TYPE;
}

/* Shortest "%.Ng" that reads back as the same double, so 1.70 and 1.7 print alike. */
static void print_double(double x, char *buf, size_t cap)
{
    for (int prec = 15; prec <= 17; prec++) {
        snprintf(buf, cap, "%.*g", prec, x);
        if (strtod(buf, NULL) == x)
            return;
    }
}

/* ---- the line reader in front of inih ---- */

typedef struct {
    const char *name;
    const char *text;
    const char *p;       /* next unread character */
    int lineno;          /* lines handed to inih so far */
    const char *section; /* schema spelling; NULL before any [section] */
    int section_unknown; /* current [section] is not in the schema (already reported) */
    e3g_config *cfg;
    int err_line;        /* line of the first error we found, 0 if none */
    e3g_err err;
} parse_state;

static int record(parse_state *st, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

static int record(parse_state *st, const char *fmt, ...)
{
    if (st->err_line)
        return 0; /* keep the first error */
    st->err_line = st->lineno;
    int n = snprintf(st->err.msg, sizeof st->err.msg, "%s:%d: ", st->name, st->lineno);
    if (n < 0 || (size_t)n >= sizeof st->err.msg)
        return 0;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(st->err.msg + n, sizeof st->err.msg - (size_t)n, fmt, ap);
    va_end(ap);
    return 0;
}

static int is_blank(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\f' || c == '\v'; }

/* Cuts a ';' comment that starts the line or follows a blank, then trailing blanks. */
static size_t strip_comment(const char *s, size_t n)
{
    if (n && (s[0] == ';' || s[0] == '#'))
        return 0;
    for (size_t i = 1; i < n; i++)
        if (s[i] == ';' && is_blank(s[i - 1])) {
            n = i;
            break;
        }
    while (n && is_blank(s[n - 1]))
        n--;
    return n;
}

/* "[name]" line: makes name the current section, or reports it. Leaves the syntax error of a
 * missing ']' to inih. */
static void enter_section(parse_state *st, const char *s, size_t n)
{
    const char *close = memchr(s, ']', n);
    if (!close)
        return;
    const char *b = s + 1, *e = close;
    while (b < e && is_blank(*b))
        b++;
    while (e > b && is_blank(e[-1]))
        e--;
    char name[256];
    snprintf(name, sizeof name, "%.*s", (int)(e - b), b);
    st->section = find_section(name);
    st->section_unknown = st->section == NULL;
    if (close + 1 != s + n) {
        record(st, "unexpected text after [%s]: '%.*s'", name, (int)(s + n - close - 1), close + 1);
        return;
    }
    if (st->section)
        return;
    const char *near = suggest(NULL, name);
    char known[512];
    list_known(NULL, known, sizeof known);
    if (near)
        record(st, "unknown section [%s]; did you mean [%s]?", name, near);
    else
        record(st, "unknown section [%s]; known sections: %s", name, known);
}

/* fgets-style reader handed to ini_parse_stream: one source line per call. */
static char *read_line(char *buf, int cap, void *stream)
{
    parse_state *st = stream;
    if (!*st->p)
        return NULL;
    const char *nl = strchr(st->p, '\n');
    size_t n = nl ? (size_t)(nl - st->p) : strlen(st->p);
    const char *s = st->p;
    st->p += n + (nl != NULL);
    st->lineno++;
    if (st->lineno == 1 && n >= 3 && !memcmp(s, "\xEF\xBB\xBF", 3)) /* UTF-8 BOM */
        s += 3, n -= 3;
    while (n && is_blank(*s)) /* no leading blanks: inih would take them as a continuation */
        s++, n--;
    n = strip_comment(s, n);
    if (n + 2 > (size_t)cap) {
        record(st, "line longer than %d characters", cap - 2);
        n = 0;
    }
    if (n && s[0] == '[')
        enter_section(st, s, n);
    memcpy(buf, s, n);
    buf[n] = '\n';
    buf[n + 1] = '\0';
    return buf;
}

/* inih handler: one "key = value" of the current section. */
static int on_key(void *user, const char *inih_section, const char *key, const char *value)
{
    parse_state *st = user;
    (void)inih_section; /* we track sections ourselves, trimmed and validated */
    if (st->section_unknown)
        return 1; /* its header was reported */
    if (!st->section)
        return record(st, "key '%s' is outside any [section]", key);
    long i = find_key(st->section, key);
    if (i < 0) {
        const char *near = suggest(st->section, key);
        char known[512];
        list_known(st->section, known, sizeof known);
        if (near)
            return record(st, "[%s] unknown key '%s'; did you mean '%s'?", st->section, key, near);
        return record(st, "[%s] unknown key '%s'; known keys: %s", st->section, key, known);
    }
    const e3g_cfg_key *k = &e3g_config_schema[i];
    cfg_val *v = &st->cfg->v[i];
    if (v->line)
        return record(st, "[%s] duplicate key '%s' (first set on line %d)", k->section, key, v->line);
    int r = parse_value(k, value, v);
    if (r != VAL_OK) {
        char want[256];
        expectation(k, r == VAL_RANGE, want, sizeof want);
        if (r == VAL_RANGE)
            return record(st, "[%s] %s = %s: %s", k->section, key, value, want);
        return record(st, "[%s] %s = '%s': %s", k->section, key, value, want);
    }
    free(v->raw);
    v->raw = e3g_strdup(value);
    v->line = st->lineno;
    return 1;
}

/* The text of line `lineno` (1-based) of text, for syntax messages. */
static void line_text(const char *text, int lineno, char *buf, size_t cap)
{
    const char *s = text;
    for (int i = 1; i < lineno && s; i++) {
        s = strchr(s, '\n');
        if (s)
            s++;
    }
    if (!s) {
        buf[0] = '\0';
        return;
    }
    size_t n = strcspn(s, "\r\n");
    while (n && is_blank(*s))
        s++, n--;
    snprintf(buf, cap, "%.*s", (int)(n > 200 ? 200 : n), s);
}

static int syntax_error(const char *name, const char *text, int lineno, e3g_err *err)
{
    char line[256];
    line_text(text, lineno, line, sizeof line);
    if (line[0] == '[')
        return e3g_fail(err, "%s:%d: section header '%s' has no closing ']'", name, lineno, line);
    return e3g_fail(err, "%s:%d: expected '[section]' or 'key = value', got '%s'", name, lineno,
                    line);
}

/* ---- public ---- */

static int set_defaults(e3g_config *c, e3g_err *err)
{
    for (size_t i = 0; i < c->nkeys; i++) {
        const e3g_cfg_key *k = &e3g_config_schema[i];
        if (parse_value(k, k->def, &c->v[i]) != VAL_OK)
            return e3g_fail(err, "config schema: [%s] %s: default '%s' is not a valid value",
                            k->section, k->key, k->def);
        c->v[i].raw = e3g_strdup(k->def);
    }
    return 0;
}

int e3g_config_parse(const char *text, const char *name, e3g_config **out, e3g_err *err)
{
    *out = NULL;
    e3g_config *c = e3g_calloc(1, sizeof *c);
    c->path = e3g_strdup(name);
    c->nkeys = schema_len();
    c->v = e3g_calloc(c->nkeys, sizeof *c->v);
    if (set_defaults(c, err) != 0) {
        e3g_config_free(c);
        return -1;
    }
    parse_state st = {.name = name, .text = text, .p = text, .cfg = c};
    if (ini_max_line < CFG_MAX_LINE)
        ini_max_line = CFG_MAX_LINE;
    int r = ini_parse_stream(read_line, &st, on_key, &st);
    if (r == -2 || r == -1) {
        e3g_config_free(c);
        return e3g_fail(err, "%s: the INI parser failed (code %d)", name, r);
    }
    if (r > 0 && (!st.err_line || r < st.err_line)) {
        e3g_config_free(c);
        return syntax_error(name, text, r, err);
    }
    if (st.err_line) {
        e3g_config_free(c);
        return e3g_fail(err, "%s", st.err.msg);
    }
    *out = c;
    return 0;
}

int e3g_config_load(const char *path, e3g_config **out, e3g_err *err)
{
    char *text;
    size_t n;
    *out = NULL;
    if (e3g_read_file(path, &text, &n, err) != 0)
        return -1;
    if (strlen(text) != n) {
        free(text);
        return e3g_fail(err, "%s: contains a NUL byte; expected an INI text file", path);
    }
    int r = e3g_config_parse(text, path, out, err);
    free(text);
    return r;
}

void e3g_config_free(e3g_config *c)
{
    if (!c)
        return;
    for (size_t i = 0; i < c->nkeys; i++)
        free(c->v[i].raw);
    free(c->v);
    free(c->path);
    free(c);
}

const char *e3g_config_path(const e3g_config *c)
{
    return c->path;
}

static const char *type_name(e3g_cfg_type t)
{
    static const char *names[] = {"INT", "FLOAT", "BOOL", "STRING", "ENUM"};
    return (unsigned)t < E3G_ARRAY_LEN(names) ? names[t] : "?";
}

/* Index of [section] key; the one abort allowed here: a key the schema does not declare. */
static long must_find_key(const char *section, const char *key, const char *getter)
{
    long i = find_key(section, key);
    if (i < 0) {
        fprintf(stderr, "%s: [%s] %s is not in the config schema (programming error)\n", getter,
                section, key);
        abort();
    }
    return i;
}

const e3g_cfg_key *e3g_schema_key(const char *section, const char *key)
{
    return &e3g_config_schema[must_find_key(section, key, "e3g_schema_key")];
}

/* The defaults, parsed once (the empty file) for getters given c == NULL. */
static e3g_config *g_defaults;
static pthread_once_t g_defaults_once = PTHREAD_ONCE_INIT;

static void parse_defaults(void)
{
    e3g_err err;
    if (e3g_config_parse("", "(defaults)", &g_defaults, &err) != 0) {
        fprintf(stderr, "%s (programming error)\n", err.msg);
        abort();
    }
}

static const e3g_config *or_defaults(const e3g_config *c)
{
    if (c)
        return c;
    pthread_once(&g_defaults_once, parse_defaults);
    return g_defaults;
}

/* A getter asked for a key or type the schema does not declare aborts. */
static const cfg_val *lookup(const e3g_config *c, const char *section, const char *key,
                             const char *getter, int t1, int t2)
{
    long i = must_find_key(section, key, getter);
    c = or_defaults(c);
    e3g_cfg_type t = e3g_config_schema[i].type;
    if ((int)t != t1 && (int)t != t2) {
        fprintf(stderr, "%s: [%s] %s is of type %s (programming error)\n", getter, section, key,
                type_name(t));
        abort();
    }
    return &c->v[i];
}

int64_t e3g_config_int(const e3g_config *c, const char *section, const char *key)
{
    return lookup(c, section, key, "e3g_config_int", E3G_CFG_INT, -1)->i;
}

double e3g_config_float(const e3g_config *c, const char *section, const char *key)
{
    return lookup(c, section, key, "e3g_config_float", E3G_CFG_FLOAT, -1)->f;
}

int e3g_config_bool(const e3g_config *c, const char *section, const char *key)
{
    return lookup(c, section, key, "e3g_config_bool", E3G_CFG_BOOL, -1)->b;
}

const char *e3g_config_str(const e3g_config *c, const char *section, const char *key)
{
    return lookup(c, section, key, "e3g_config_str", E3G_CFG_STRING, E3G_CFG_ENUM)->raw;
}

int e3g_config_line(const e3g_config *c, const char *section, const char *key)
{
    long i = must_find_key(section, key, "e3g_config_line");
    return or_defaults(c)->v[i].line;
}

static void format_value(const e3g_cfg_key *k, const cfg_val *v, char *buf, size_t cap)
{
    switch (k->type) {
    case E3G_CFG_INT:
        snprintf(buf, cap, "%lld", (long long)v->i);
        break;
    case E3G_CFG_FLOAT:
        print_double(v->f, buf, cap);
        break;
    case E3G_CFG_BOOL:
        snprintf(buf, cap, "%s", v->b ? "true" : "false");
        break;
    case E3G_CFG_STRING:
    case E3G_CFG_ENUM:
        buf[0] = '\0'; /* written by the caller: strings can be as long as a line */
        break;
    }
}

char *e3g_config_section_canonical(const e3g_config *c, const char *section)
{
    if (!find_section(section)) {
        fprintf(stderr, "e3g_config_section_canonical: no section [%s] in the config schema "
                        "(programming error)\n", section);
        abort();
    }
    size_t cap = 256, len = 0;
    char *out = e3g_malloc(cap);
    out[0] = '\0';
    for (size_t i = 0; i < c->nkeys; i++) {
        const e3g_cfg_key *k = &e3g_config_schema[i];
        if (strcmp(k->section, section))
            continue;
        char num[64];
        format_value(k, &c->v[i], num, sizeof num);
        const char *val = (k->type == E3G_CFG_STRING || k->type == E3G_CFG_ENUM) ? c->v[i].raw : num;
        size_t need = strlen(k->key) + strlen(val) + 3;
        if (len + need > cap) {
            cap = 2 * (len + need);
            out = e3g_realloc(out, cap);
        }
        len += (size_t)snprintf(out + len, cap - len, "%s=%s\n", k->key, val);
    }
    return out;
}

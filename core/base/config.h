/* config.h — the one INI config file (libinih) checked against one schema.
 * Every section and key the project knows is declared in config_schema.c with its type, default,
 * range and help; loading a file rejects unknown sections or keys (suggesting the nearest known
 * name), wrong types and out-of-range values, each with "file:line", the key and what was
 * expected. Getters then cannot fail: asking for a key the schema lacks is a programming error
 * and aborts. Relative paths in values are relative to the current directory. */
#ifndef E3G_CONFIG_H
#define E3G_CONFIG_H

#include "e3g.h"

typedef enum {
    E3G_CFG_INT, E3G_CFG_FLOAT, E3G_CFG_BOOL, E3G_CFG_STRING, E3G_CFG_ENUM
} e3g_cfg_type;

typedef struct e3g_cfg_key {
    const char *section;
    const char *key;
    e3g_cfg_type type;
    const char *def;       /* default, as it would be written in the file */
    double min, max;       /* inclusive range for INT and FLOAT */
    const char *choices;   /* ENUM: "linear|loop" */
    const char *help;      /* one line, shown by README generation and errors */
} e3g_cfg_key;

/* The schema, terminated by an entry with section == NULL. */
extern const e3g_cfg_key e3g_config_schema[];

/* The schema's entry for [section] key: type, default (as text), range, choices, help. The one
 * source of every default and range: programs and libraries read theirs from here (or from the
 * getters below with c == NULL). A key the schema lacks is a programming error and aborts. */
const e3g_cfg_key *e3g_schema_key(const char *section, const char *key);

typedef struct e3g_config e3g_config;

/* Parses and validates. `name` is the file name used in messages. */
int e3g_config_parse(const char *text, const char *name, e3g_config **out, e3g_err *err);
int e3g_config_load(const char *path, e3g_config **out, e3g_err *err);
void e3g_config_free(e3g_config *c);
const char *e3g_config_path(const e3g_config *c);

/* Values of a loaded config; c == NULL gives the schema's default (parsed as a file would be). */
int64_t e3g_config_int(const e3g_config *c, const char *section, const char *key);
double e3g_config_float(const e3g_config *c, const char *section, const char *key);
int e3g_config_bool(const e3g_config *c, const char *section, const char *key);
const char *e3g_config_str(const e3g_config *c, const char *section, const char *key);
/* Line of the key in the file, or 0 when the default is in force (always 0 for c == NULL). */
int e3g_config_line(const e3g_config *c, const char *section, const char *key);

/* Canonical text of one section for stamps: every schema key of the section, in schema order,
 * "key=value\n" with values normalised (ints and floats re-printed, bools as true/false), so
 * reordering keys, comments or whitespace do not change it, but any value change does. Defaults
 * included, so writing a default explicitly changes nothing. malloc'd. */
char *e3g_config_section_canonical(const e3g_config *c, const char *section);

#endif

/* stamp.c — computing, storing and comparing stage stamps (see stamp.h): the key hashes the
 * stage's canonical config text, its inputs' content hashes and its program's `--version`
 * output; the file also keeps the texts themselves so `e3gen status` can say which key changed.
 * Stamp files are small JSON documents (jansson), written atomically. */
#include "stamp.h"

#include "fsutil.h"
#include "json_util.h"

#include <dirent.h>
#include <errno.h>
#include <jansson.h>
#include <spawn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

extern char **environ;

#define STAMP_FORMAT 1

typedef struct stamp_item {
    char *name;   /* section name; input/output path; external "[sec] key" */
    char *text;   /* section canonical text; external: the file path; inputs: producing stage */
    char hash[33];
} stamp_item;

typedef struct item_list {
    stamp_item *v;
    int n, cap;
} item_list;

struct e3g_stamp {
    char *stage;
    char *program;
    char *version;      /* the program's --version output, trimmed */
    item_list config;   /* name = section, text = canonical "key=value\n" lines */
    item_list external; /* name = "[sec] key", text = path, hash = content */
    item_list inputs;   /* name = path, text = producing stage, hash = content */
    item_list outputs;  /* name = path, hash = content */
};

void e3g_why_add(e3g_why *w, const char *fmt, ...)
{
    size_t len = strlen(w->text);
    if (w->n > 0 && len + 2 < sizeof w->text) {
        memcpy(w->text + len, "; ", 3);
        len += 2;
    }
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(w->text + len, sizeof w->text - len, fmt, ap);
    va_end(ap);
    w->n++;
}

static stamp_item *items_add(item_list *l, const char *name, const char *text, const char *hash)
{
    if (l->n == l->cap) {
        l->cap = l->cap ? 2 * l->cap : 4;
        l->v = e3g_realloc(l->v, (size_t)l->cap * sizeof *l->v);
    }
    stamp_item *it = &l->v[l->n++];
    it->name = e3g_strdup(name);
    it->text = e3g_strdup(text ? text : "");
    snprintf(it->hash, sizeof it->hash, "%s", hash ? hash : "");
    return it;
}

static const stamp_item *items_find(const item_list *l, const char *name)
{
    for (int i = 0; i < l->n; i++)
        if (strcmp(l->v[i].name, name) == 0)
            return &l->v[i];
    return NULL;
}

static void items_free(item_list *l)
{
    for (int i = 0; i < l->n; i++) {
        free(l->v[i].name);
        free(l->v[i].text);
    }
    free(l->v);
}

void e3g_stamp_free(e3g_stamp *st)
{
    if (!st)
        return;
    free(st->stage);
    free(st->program);
    free(st->version);
    items_free(&st->config);
    items_free(&st->external);
    items_free(&st->inputs);
    items_free(&st->outputs);
    free(st);
}

static e3g_stamp *stamp_new(const char *stage, const char *program, const char *version)
{
    e3g_stamp *st = e3g_calloc(1, sizeof *st);
    st->stage = e3g_strdup(stage);
    st->program = e3g_strdup(program);
    st->version = e3g_strdup(version);
    return st;
}

/* ---- hashing artifacts ---- */

typedef struct path_list {
    char **v;
    int n, cap;
} path_list;

static void paths_add(path_list *l, const char *s)
{
    if (l->n == l->cap) {
        l->cap = l->cap ? 2 * l->cap : 16;
        l->v = e3g_realloc(l->v, (size_t)l->cap * sizeof *l->v);
    }
    l->v[l->n++] = e3g_strdup(s);
}

static void paths_free(path_list *l)
{
    for (int i = 0; i < l->n; i++)
        free(l->v[i]);
    free(l->v);
}

static int cmp_str(const void *a, const void *b)
{
    return strcmp(*(char *const *)a, *(char *const *)b);
}

/* Files below root/rel (relative paths), skipping "*.tmp.*" leftovers of killed writers. */
static int list_files(const char *root, const char *rel, path_list *out, e3g_err *err)
{
    char dir[8192];
    snprintf(dir, sizeof dir, "%s%s%s", root, *rel ? "/" : "", rel);
    DIR *d = opendir(dir);
    if (!d)
        return e3g_fail(err, "%s: cannot list directory: %s", dir, strerror(errno));
    int rc = 0;
    struct dirent *e;
    while (rc == 0 && (e = readdir(d)) != NULL) {
        if (strcmp(e->d_name, ".") == 0 || strcmp(e->d_name, "..") == 0 ||
            strstr(e->d_name, ".tmp.") != NULL)
            continue;
        char sub[8192], full[16384];
        snprintf(sub, sizeof sub, "%s%s%s", rel, *rel ? "/" : "", e->d_name);
        snprintf(full, sizeof full, "%s/%s", root, sub);
        struct stat st;
        if (stat(full, &st) != 0)
            continue; /* vanished or a dangling link: not part of the artifact */
        if (S_ISDIR(st.st_mode))
            rc = list_files(root, sub, out, err);
        else if (S_ISREG(st.st_mode))
            paths_add(out, sub);
    }
    closedir(d);
    return rc;
}

static int hash_dir(const char *path, e3g_hash128 *out, e3g_err *err)
{
    path_list files = {0};
    if (list_files(path, "", &files, err) != 0) {
        paths_free(&files);
        return -1;
    }
    qsort(files.v, (size_t)files.n, sizeof *files.v, cmp_str);
    e3g_hasher *h = e3g_hasher_new();
    e3g_hasher_update_str(h, "e3gen-dir-1");
    int rc = 0;
    for (int i = 0; i < files.n && rc == 0; i++) {
        char full[16384], hex[33];
        e3g_hash128 fh;
        snprintf(full, sizeof full, "%s/%s", path, files.v[i]);
        rc = e3g_hash_file(full, &fh, err);
        e3g_hash_hex(fh, hex);
        e3g_hasher_update_str(h, files.v[i]);
        e3g_hasher_update_str(h, hex);
    }
    *out = e3g_hasher_final(h);
    paths_free(&files);
    return rc;
}

int e3g_artifact_hash(const char *path, int is_dir, e3g_hash128 *out, e3g_err *err)
{
    struct stat st;
    if (stat(path, &st) != 0)
        return 1;
    if (is_dir)
        return S_ISDIR(st.st_mode) ? hash_dir(path, out, err) : 1;
    if (!S_ISREG(st.st_mode))
        return 1;
    return e3g_hash_file(path, out, err);
}

/* ---- the program's version ---- */

static void trim_right(char *s)
{
    size_t n = strlen(s);
    while (n > 0 && (s[n - 1] == '\n' || s[n - 1] == '\r' || s[n - 1] == ' '))
        s[--n] = '\0';
}

/* Runs `prog --version` and returns its standard output, trimmed (malloc'd). */
static int program_version(const char *prog, char **out, e3g_err *err)
{
    int fd[2];
    if (pipe(fd) != 0)
        return e3g_fail(err, "%s --version: pipe: %s", prog, strerror(errno));
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_adddup2(&fa, fd[1], STDOUT_FILENO);
    posix_spawn_file_actions_addclose(&fa, fd[0]);
    posix_spawn_file_actions_addclose(&fa, fd[1]);
    char *argv[] = {(char *)prog, "--version", NULL};
    pid_t pid;
    int rc = posix_spawn(&pid, prog, &fa, NULL, argv, environ);
    posix_spawn_file_actions_destroy(&fa);
    close(fd[1]);
    if (rc != 0) {
        close(fd[0]);
        return e3g_fail(err, "%s --version: cannot start: %s", prog, strerror(rc));
    }
    size_t n = 0, cap = 256;
    char *buf = e3g_malloc(cap);
    ssize_t got;
    while ((got = read(fd[0], buf + n, cap - n - 1)) > 0 || (got < 0 && errno == EINTR)) {
        if (got < 0)
            continue;
        n += (size_t)got;
        if (cap - n < 2)
            buf = e3g_realloc(buf, cap *= 2);
    }
    buf[n] = '\0';
    close(fd[0]);
    int status;
    while (waitpid(pid, &status, 0) < 0 && errno == EINTR)
        ;
    if (!WIFEXITED(status) || WEXITSTATUS(status) != 0 || n == 0) {
        free(buf);
        return e3g_fail(err, "%s --version: expected a version line and exit status 0, got %s "
                        "%d", prog, WIFEXITED(status) ? "exit" : "signal",
                        WIFEXITED(status) ? WEXITSTATUS(status) : WTERMSIG(status));
    }
    trim_right(buf);
    *out = buf;
    return 0;
}

/* ---- computing a stamp ---- */

/* The "key=value\n" line of key in a canonical section text, appended to *acc. */
static void append_key_line(char **acc, const char *canon, const char *key)
{
    size_t klen = strlen(key);
    for (const char *line = canon; *line;) {
        const char *end = strchr(line, '\n');
        size_t len = end ? (size_t)(end - line + 1) : strlen(line);
        if (strncmp(line, key, klen) == 0 && line[klen] == '=') {
            size_t old = *acc ? strlen(*acc) : 0;
            *acc = e3g_realloc(*acc, old + len + 1);
            memcpy(*acc + old, line, len);
            (*acc)[old + len] = '\0';
        }
        line += len;
    }
}

static void add_config(e3g_stamp *st, const e3g_stage *s, const e3g_config *cfg)
{
    char *own = e3g_config_section_canonical(cfg, s->section);
    items_add(&st->config, s->section, own, NULL);
    free(own);
    /* Keys of other sections, grouped per section in the order first named. */
    for (int i = 0; i < (int)E3G_ARRAY_LEN(s->shared_keys) && s->shared_keys[i]; i++) {
        char sec[128];
        const char *dot = strchr(s->shared_keys[i], '.');
        snprintf(sec, sizeof sec, "%.*s", (int)(dot - s->shared_keys[i]), s->shared_keys[i]);
        if (items_find(&st->config, sec))
            continue;
        char *canon = e3g_config_section_canonical(cfg, sec), *acc = NULL;
        for (int j = i; j < (int)E3G_ARRAY_LEN(s->shared_keys) && s->shared_keys[j]; j++) {
            const char *d = strchr(s->shared_keys[j], '.');
            if ((size_t)(d - s->shared_keys[j]) == strlen(sec) &&
                strncmp(s->shared_keys[j], sec, strlen(sec)) == 0)
                append_key_line(&acc, canon, d + 1);
        }
        items_add(&st->config, sec, acc ? acc : "", NULL);
        free(acc);
        free(canon);
    }
}

/* Adds the content hash of one input; returns 1 (with a reason) when it is missing. */
static int add_input(item_list *l, const char *name, const char *text, const char *path,
                     int is_dir, const char *what, e3g_why *why, e3g_err *err)
{
    e3g_hash128 h;
    int rc = e3g_artifact_hash(path, is_dir, &h, err);
    if (rc < 0)
        return -1;
    if (rc == 1) {
        e3g_why_add(why, "%s missing", what);
        return 1;
    }
    char hex[33];
    e3g_hash_hex(h, hex);
    items_add(l, name, text, hex);
    return 0;
}

static int add_inputs(e3g_stamp *st, const e3g_stage *s, const e3g_pipeline *p, e3g_why *why,
                      e3g_err *err)
{
    int missing = 0;
    for (int i = 0; i < E3G_STAGE_MAX_IO && s->external[i]; i++) {
        char sec[128];
        const char *key;
        e3g_split_key(s->external[i], s->section, sec, sizeof sec, &key);
        const char *file = e3g_config_str(p->cfg, sec, key);
        if (!*file)
            continue;
        char label[256], what[4400];
        snprintf(label, sizeof label, "[%s] %s", sec, key);
        snprintf(what, sizeof what, "input %s (%s)", file, label);
        struct stat sb;
        int is_dir = stat(file, &sb) == 0 && S_ISDIR(sb.st_mode);
        int rc = add_input(&st->external, label, file, file, is_dir, what, why, err);
        if (rc < 0)
            return -1;
        missing |= rc;
    }
    for (const e3g_artifact *a = s->inputs; a->path; a++) {
        if (!e3g_input_enabled(a, p->cfg))
            continue; /* its stage is off: not an input of this run */
        char *path = e3g_work_path(p, a->path), what[4200];
        snprintf(what, sizeof what, "input %s", a->path);
        int rc = add_input(&st->inputs, a->path, a->from, path, a->is_dir, what, why, err);
        free(path);
        if (rc < 0)
            return -1;
        missing |= rc;
    }
    return missing;
}

int e3g_stamp_compute(const e3g_stage *s, const e3g_pipeline *p, e3g_stamp **out, e3g_why *why,
                      e3g_err *err)
{
    *out = NULL;
    char prog[4096], *version = NULL;
    if (e3g_stage_program(s, p, prog, sizeof prog, err) != 0 ||
        program_version(prog, &version, err) != 0)
        return -1;
    e3g_stamp *st = stamp_new(s->name, s->program, version);
    free(version);
    add_config(st, s, p->cfg);
    int rc = add_inputs(st, s, p, why, err);
    if (rc != 0) {
        e3g_stamp_free(st);
        return rc;
    }
    *out = st;
    return 0;
}

e3g_hash128 e3g_stamp_key(const e3g_stamp *st)
{
    e3g_hasher *h = e3g_hasher_new();
    e3g_hasher_update_str(h, "e3gen-stamp-1");
    e3g_hasher_update_str(h, st->stage);
    e3g_hasher_update_str(h, st->version);
    const item_list *lists[] = {&st->config, &st->external, &st->inputs};
    for (int k = 0; k < 3; k++) {
        e3g_hasher_update_str(h, k == 0 ? "config" : k == 1 ? "external" : "inputs");
        for (int i = 0; i < lists[k]->n; i++) {
            const stamp_item *it = &lists[k]->v[i];
            /* An external file's path is already in the config text; only its content counts. */
            e3g_hasher_update_str(h, it->name);
            e3g_hasher_update_str(h, k == 0 ? it->text : it->hash);
        }
    }
    return e3g_hasher_final(h);
}

int e3g_stamp_add_outputs(e3g_stamp *st, const e3g_stage *s, const e3g_pipeline *p,
                          e3g_err *err)
{
    for (const e3g_artifact *o = s->outputs; o->path; o++) {
        if (!e3g_output_enabled(s, o, p->cfg))
            continue;
        char *path = e3g_work_path(p, o->path);
        e3g_hash128 h;
        int rc = e3g_artifact_hash(path, o->is_dir, &h, err);
        if (rc == 1)
            e3g_fail(err, "stage %s: %s exited 0 but did not write its output %s%s", s->name,
                     s->program, path, o->is_dir ? "/ (a directory)" : "");
        free(path);
        if (rc != 0)
            return -1;
        char hex[33];
        e3g_hash_hex(h, hex);
        items_add(&st->outputs, o->path, NULL, hex);
    }
    return 0;
}

int e3g_stamp_outputs_equal(const e3g_stamp *a, const e3g_stamp *b)
{
    if (a->outputs.n != b->outputs.n)
        return 0;
    for (int i = 0; i < a->outputs.n; i++) {
        const stamp_item *o = items_find(&b->outputs, a->outputs.v[i].name);
        if (!o || strcmp(o->hash, a->outputs.v[i].hash) != 0)
            return 0;
    }
    return 1;
}

/* ---- the stamp file ---- */

/* <work_dir>/.e3gen/<stage><ext>, malloc'd. */
static char *stage_file(const e3g_pipeline *p, const char *stage, const char *ext)
{
    char rel[256];
    snprintf(rel, sizeof rel, ".e3gen/%s%s", stage, ext);
    return e3g_work_path(p, rel);
}

char *e3g_stamp_path(const e3g_pipeline *p, const char *stage)
{
    return stage_file(p, stage, ".stamp");
}

char *e3g_started_path(const e3g_pipeline *p, const char *stage)
{
    return stage_file(p, stage, ".started");
}

static json_t *items_to_json(const item_list *l, const char *name_key, const char *text_key,
                             int with_hash)
{
    json_t *arr = json_array();
    for (int i = 0; i < l->n; i++) {
        json_t *o = json_object();
        json_object_set_new(o, name_key, json_string(l->v[i].name));
        if (text_key)
            json_object_set_new(o, text_key, json_string(l->v[i].text));
        if (with_hash)
            json_object_set_new(o, "hash", json_string(l->v[i].hash));
        json_array_append_new(arr, o);
    }
    return arr;
}

int e3g_stamp_write(const e3g_stamp *st, const char *path, e3g_err *err)
{
    char key[33];
    e3g_hash_hex(e3g_stamp_key(st), key);
    json_t *root = json_object();
    json_object_set_new(root, "format", json_integer(STAMP_FORMAT));
    json_object_set_new(root, "stage", json_string(st->stage));
    json_object_set_new(root, "key", json_string(key));
    json_object_set_new(root, "program", json_string(st->program));
    json_object_set_new(root, "version", json_string(st->version));
    json_object_set_new(root, "config", items_to_json(&st->config, "section", "text", 0));
    json_object_set_new(root, "external", items_to_json(&st->external, "key", "path", 1));
    json_object_set_new(root, "inputs", items_to_json(&st->inputs, "path", "from", 1));
    json_object_set_new(root, "outputs", items_to_json(&st->outputs, "path", NULL, 1));
    int rc = e3g_json_write_atomic(path, root, JSON_INDENT(2) | JSON_PRESERVE_ORDER, err);
    json_decref(root);
    return rc;
}

static const char *json_str_field(json_t *o, const char *key)
{
    json_t *v = json_object_get(o, key);
    return json_is_string(v) ? json_string_value(v) : NULL;
}

static int items_from_json(json_t *arr, item_list *l, const char *name_key,
                           const char *text_key, int with_hash)
{
    if (!json_is_array(arr))
        return -1;
    size_t i;
    json_t *o;
    json_array_foreach(arr, i, o) {
        const char *name = json_str_field(o, name_key);
        const char *text = text_key ? json_str_field(o, text_key) : "";
        const char *hash = with_hash ? json_str_field(o, "hash") : "";
        if (!name || !text || !hash || strlen(hash) > 32)
            return -1;
        items_add(l, name, text, hash);
    }
    return 0;
}

int e3g_stamp_read(const char *path, e3g_stamp **out, e3g_err *err)
{
    *out = NULL;
    if (!e3g_file_exists(path))
        return 1;
    char *text;
    size_t n;
    if (e3g_read_file(path, &text, &n, err) != 0)
        return -1;
    json_error_t jerr;
    json_t *root = json_loadb(text, n, 0, &jerr);
    free(text);
    if (!root)
        return e3g_fail(err, "%s:%d: stamp is not valid JSON: %s", path, jerr.line, jerr.text);
    const char *stage = json_str_field(root, "stage"), *prog = json_str_field(root, "program");
    const char *version = json_str_field(root, "version");
    json_t *fmt = json_object_get(root, "format");
    int rc = -1;
    e3g_stamp *st = NULL;
    if (stage && prog && version && json_is_integer(fmt) &&
        json_integer_value(fmt) == STAMP_FORMAT) {
        st = stamp_new(stage, prog, version);
        rc = items_from_json(json_object_get(root, "config"), &st->config, "section", "text", 0);
        if (rc == 0)
            rc = items_from_json(json_object_get(root, "external"), &st->external, "key",
                                 "path", 1);
        if (rc == 0)
            rc = items_from_json(json_object_get(root, "inputs"), &st->inputs, "path", "from",
                                 1);
        if (rc == 0)
            rc = items_from_json(json_object_get(root, "outputs"), &st->outputs, "path", NULL,
                                 1);
    }
    json_decref(root);
    if (rc != 0) {
        e3g_stamp_free(st);
        return e3g_fail(err, "%s: expected a stamp of format %d with stage, program, version, "
                        "config, external, inputs and outputs", path, STAMP_FORMAT);
    }
    *out = st;
    return 0;
}

/* ---- why a stage is stale ---- */

/* Value of key in canonical text, or NULL; *len gets its length. */
static const char *canon_value(const char *canon, const char *key, size_t klen, size_t *len)
{
    for (const char *line = canon; *line;) {
        const char *end = strchr(line, '\n');
        size_t n = end ? (size_t)(end - line) : strlen(line);
        if (n > klen && strncmp(line, key, klen) == 0 && line[klen] == '=') {
            *len = n - klen - 1;
            return line + klen + 1;
        }
        line += n + (end ? 1 : 0);
    }
    return NULL;
}

/* Key by key: "[subdiv] level changed (1 -> 2)". */
static void diff_section(const char *sec, const char *old, const char *now, e3g_why *why)
{
    for (int pass = 0; pass < 2; pass++) {
        const char *a = pass == 0 ? now : old, *b = pass == 0 ? old : now;
        for (const char *line = a; *line;) {
            const char *end = strchr(line, '\n');
            size_t n = end ? (size_t)(end - line) : strlen(line);
            const char *eq = memchr(line, '=', n);
            if (eq) {
                size_t klen = (size_t)(eq - line), vlen = n - klen - 1, olen;
                const char *ov = canon_value(b, line, klen, &olen);
                if (!ov && pass == 0)
                    e3g_why_add(why, "[%s] %.*s added (= %.*s)", sec, (int)klen, line,
                                (int)vlen, eq + 1);
                else if (!ov)
                    e3g_why_add(why, "[%s] %.*s removed", sec, (int)klen, line);
                else if (pass == 0 && (olen != vlen || memcmp(ov, eq + 1, vlen) != 0))
                    e3g_why_add(why, "[%s] %.*s changed (%.*s -> %.*s)", sec, (int)klen, line,
                                olen ? (int)olen : 2, olen ? ov : "\"\"",
                                vlen ? (int)vlen : 2, vlen ? eq + 1 : "\"\"");
            }
            line += n + (end ? 1 : 0);
        }
    }
}

static void diff_hashed(const item_list *old, const item_list *now, int external, e3g_why *why)
{
    for (int i = 0; i < now->n; i++) {
        const stamp_item *it = &now->v[i], *o = items_find(old, it->name);
        const char *what = external ? it->text : it->name;
        /* A newly named or another external file: the config diff says so. */
        if (external && (!o || strcmp(o->text, it->text) != 0))
            continue;
        if (!o)
            e3g_why_add(why, "input %s is new", what);
        else if (strcmp(o->hash, it->hash) != 0)
            e3g_why_add(why, "input %s changed", what);
    }
}

/* What changed from `old` to `now`, into why: the program version, the config sections (when
 * with_config), the external files and the input artifacts. */
static void diff_sources(const e3g_stamp *old, const e3g_stamp *now, int with_config,
                         e3g_why *why)
{
    if (strcmp(old->version, now->version) != 0)
        e3g_why_add(why, "program %s version changed (%s -> %s)", now->program, old->version,
                    now->version);
    for (int i = 0; with_config && i < now->config.n; i++) {
        const stamp_item *o = items_find(&old->config, now->config.v[i].name);
        diff_section(now->config.v[i].name, o ? o->text : "", now->config.v[i].text, why);
    }
    diff_hashed(&old->external, &now->external, 1, why);
    diff_hashed(&old->inputs, &now->inputs, 0, why);
}

/* Why the stamp `now` differs from the stored `old`. */
static void stamp_diff(const e3g_stamp *old, const e3g_stamp *now, e3g_why *why)
{
    int before = why->n;
    diff_sources(old, now, 1, why);
    if (why->n == before)
        e3g_why_add(why, "stamp differs (inputs or settings no longer match)");
}

int e3g_stamp_same_inputs(const e3g_stamp *old, const e3g_stamp *now, e3g_why *why)
{
    int before = why->n;
    diff_sources(old, now, 0, why);
    for (int i = 0; i < old->inputs.n; i++)
        if (!items_find(&now->inputs, old->inputs.v[i].name))
            e3g_why_add(why, "input %s is no longer read", old->inputs.v[i].name);
    return why->n == before;
}

/* Whether every recorded output still has its recorded content. */
static int check_outputs(const e3g_stamp *old, const e3g_stage *s, const e3g_pipeline *p,
                         e3g_why *why, e3g_err *err)
{
    int ok = 1;
    for (const e3g_artifact *o = s->outputs; o->path; o++) {
        if (!e3g_output_enabled(s, o, p->cfg))
            continue;
        const stamp_item *rec = items_find(&old->outputs, o->path);
        char *path = e3g_work_path(p, o->path);
        e3g_hash128 h;
        int rc = e3g_artifact_hash(path, o->is_dir, &h, err);
        free(path);
        if (rc < 0)
            return -1;
        char hex[33] = "";
        if (rc == 0)
            e3g_hash_hex(h, hex);
        if (rc == 1)
            e3g_why_add(why, "output %s missing", o->path);
        else if (!rec)
            e3g_why_add(why, "output %s not recorded in the stamp", o->path);
        else if (strcmp(rec->hash, hex) != 0)
            e3g_why_add(why, "output %s changed since it was written", o->path);
        ok &= rc == 0 && rec && strcmp(rec->hash, hex) == 0;
    }
    return ok;
}

/* No stamp: never run, or a run that did not finish (outputs or leftovers exist). */
static void explain_no_stamp(const e3g_stage *s, const e3g_pipeline *p, e3g_why *why)
{
    int any = 0;
    for (const e3g_artifact *o = s->outputs; o->path && !any; o++) {
        char *path = e3g_work_path(p, o->path);
        any = e3g_file_exists(path);
        free(path);
    }
    e3g_why_add(why, any ? "no stamp: the last run did not finish" : "never run");
}

int e3g_stage_check(const e3g_stage *s, const e3g_pipeline *p, e3g_stamp **now_out,
                    e3g_stamp **old_out, e3g_why *why, e3g_err *err)
{
    e3g_stamp *old = NULL, *now = NULL;
    char *spath = e3g_stamp_path(p, s->name);
    e3g_err rerr;
    int rrc = e3g_stamp_read(spath, &old, &rerr);
    free(spath);
    e3g_why missing = {0};
    if (e3g_stamp_compute(s, p, &now, &missing, err) < 0) {
        e3g_stamp_free(old);
        return -1;
    }
    int fresh = 0;
    if (rrc == 1) {
        explain_no_stamp(s, p, why);
    } else if (rrc < 0) {
        e3g_why_add(why, "stamp unreadable (%s)", rerr.msg);
    } else {
        int same = now && e3g_hash_eq(e3g_stamp_key(old), e3g_stamp_key(now));
        if (!now)
            e3g_why_add(why, "%s", missing.text);
        else if (!same)
            stamp_diff(old, now, why);
        int outs = check_outputs(old, s, p, why, err);
        if (outs < 0) {
            e3g_stamp_free(old);
            e3g_stamp_free(now);
            return -1;
        }
        fresh = same && outs;
    }
    if (now_out)
        *now_out = now;
    else
        e3g_stamp_free(now);
    if (old_out)
        *old_out = old;
    else
        e3g_stamp_free(old);
    return fresh;
}

/* graph.c — the stage graph: ONE table of stages (program, config section, inputs, outputs,
 * argument builder) that the driver schedules, stamps and cleans. A new stage adds itself to
 * e3g_stages[] below and nowhere else. Also: finding a stage by name and its program on disk. */
#include "graph.h"

#include "suggest.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

/* THE STAGE GRAPH. Later stages (bake, scans, views, train, sample, edit, export) add themselves
 * here, after the stages they read from. Paths are relative to [pipeline] work_dir. Every stage
 * also depends on [pipeline] seed: seeds decide artifacts. */
const e3g_stage e3g_stages[] = {
    {
        .name = "body", .program = "e3g-body", .section = "body",
        .shared_keys = {"pipeline.seed"},
        .external = {"model"},
        .outputs = {
            {.path = "body/model.npz", .flag = "--out"},
            {.path = "body/preview", .is_dir = 1, .flag = "--preview", .enabled_by = "preview"},
        },
        .build_argv = e3g_argv_standard,
    },
    {
        .name = "subdiv", .program = "e3g-subdiv", .section = "subdiv",
        .shared_keys = {"pipeline.seed"},
        .inputs = {
            {.path = "body/model.npz", .flag = "--model", .from = "body"},
        },
        .outputs = {
            {.path = "subdiv/dense.npz", .flag = "--out"},
        },
        .build_argv = e3g_argv_standard,
    },
    {
        .name = "bake", .program = "e3g-bake", .section = "bake",
        .shared_keys = {"pipeline.seed"},
        .inputs = {
            {.path = "subdiv/dense.npz", .flag = "--dense", .from = "subdiv"},
        },
        .outputs = {
            {.path = "bake/anchors.npz", .flag = "--anchors"},
            {.path = "bake/skin_volume.npz", .flag = "--volume-out"},
            {.path = "bake/uvmap.npz", .flag = "--uvmap"},
        },
        .build_argv = e3g_argv_standard,
    },
    {
        .name = "scans", .program = "e3g-scans", .section = "scans",
        .shared_keys = {"pipeline.seed"},
        .inputs = {
            {.path = "body/model.npz", .flag = "--model", .from = "body"},
        },
        .external = {"thuman_dir", "smplx_dir"},
        .outputs = {
            {.path = "scans", .is_dir = 1, .flag = "--out-dir"},
        },
        .build_argv = e3g_argv_standard,
    },
    {
        /* No seed: the renders are a pure function of the scans and [views]. One job per
         * identity: with -j N the driver runs N shards (--shard K/N), then the contact sheet. */
        .name = "views", .program = "e3g-views", .section = "views",
        .inputs = {
            {.path = "scans", .is_dir = 1, .flag = "--scans", .from = "scans"},
        },
        .outputs = {
            {.path = "views", .is_dir = 1, .flag = "--out"},
        },
        .build_argv = e3g_argv_standard,
        .shard_flag = "--shard", .final_flag = "--contact-sheet-only",
    },
};
const int e3g_num_stages = (int)E3G_ARRAY_LEN(e3g_stages);

void e3g_argv_add(e3g_argv *a, const char *s)
{
    if (a->n + 2 > a->cap) {
        a->cap = a->cap ? 2 * a->cap : 16;
        a->v = e3g_realloc(a->v, (size_t)a->cap * sizeof *a->v);
    }
    a->v[a->n++] = e3g_strdup(s);
    a->v[a->n] = NULL;
}

void e3g_argv_free(e3g_argv *a)
{
    for (int i = 0; i < a->n; i++)
        free(a->v[i]);
    free(a->v);
    a->v = NULL;
    a->n = a->cap = 0;
}

char *e3g_argv_join(const e3g_argv *a)
{
    size_t len = 1;
    for (int i = 0; i < a->n; i++)
        len += strlen(a->v[i]) + 3;
    char *s = e3g_malloc(len), *q = s;
    for (int i = 0; i < a->n; i++) {
        int quote = a->v[i][0] == '\0' || strpbrk(a->v[i], " \t'\"") != NULL;
        q += sprintf(q, "%s%s%s%s", i ? " " : "", quote ? "'" : "", a->v[i], quote ? "'" : "");
    }
    *q = '\0';
    return s;
}

char *e3g_work_path(const e3g_pipeline *p, const char *rel)
{
    size_t n = strlen(p->work_dir) + strlen(rel) + 2;
    char *s = e3g_malloc(n);
    snprintf(s, n, "%s/%s", p->work_dir, rel);
    return s;
}

static int add_path_arg(e3g_argv *av, const e3g_pipeline *p, const e3g_artifact *a)
{
    if (!a->flag)
        return 0;
    char *path = e3g_work_path(p, a->path);
    e3g_argv_add(av, a->flag);
    e3g_argv_add(av, path);
    free(path);
    return 0;
}

int e3g_argv_standard(const e3g_stage *s, const e3g_pipeline *p, e3g_argv *av, e3g_err *err)
{
    if (!p->config_path)
        return e3g_fail(err, "stage %s: no config file to hand to %s", s->name, s->program);
    e3g_argv_add(av, "--config");
    e3g_argv_add(av, p->config_path);
    for (const e3g_artifact *a = s->inputs; a->path; a++)
        add_path_arg(av, p, a);
    for (const e3g_artifact *o = s->outputs; o->path; o++)
        if (e3g_output_enabled(s, o, p->cfg))
            add_path_arg(av, p, o);
    return 0;
}

int e3g_output_enabled(const e3g_stage *s, const e3g_artifact *o, const e3g_config *cfg)
{
    return !o->enabled_by || e3g_config_bool(cfg, s->section, o->enabled_by);
}

static int stage_index(const char *name)
{
    for (int i = 0; i < e3g_num_stages; i++)
        if (strcmp(e3g_stages[i].name, name) == 0)
            return i;
    return -1;
}

int e3g_stage_find(const char *name, e3g_err *err)
{
    int i = stage_index(name);
    if (i >= 0)
        return i;
    const char **names = e3g_malloc((size_t)e3g_num_stages * sizeof *names + 1);
    char list[1024] = "";
    for (int k = 0; k < e3g_num_stages; k++) {
        names[k] = e3g_stages[k].name;
        size_t len = strlen(list);
        snprintf(list + len, sizeof list - len, "%s%s", k ? ", " : "", e3g_stages[k].name);
    }
    /* Suggest only what is plausibly a typo, not any name at all. */
    const char *best = e3g_suggest(name, names, (size_t)e3g_num_stages);
    if (best)
        e3g_fail(err, "unknown stage '%s' (did you mean '%s'?); stages are: %s", name, best, list);
    else
        e3g_fail(err, "unknown stage '%s'; stages are: %s", name, list);
    free(names);
    return -1;
}

int e3g_stage_depends_on(int i, int j)
{
    for (const e3g_artifact *a = e3g_stages[i].inputs; a->path; a++)
        if (strcmp(a->from, e3g_stages[j].name) == 0)
            return 1;
    return 0;
}

int e3g_graph_check(e3g_err *err)
{
    for (int i = 0; i < e3g_num_stages; i++) {
        const e3g_stage *s = &e3g_stages[i];
        if (stage_index(s->name) != i)
            return e3g_fail(err, "stage graph: stage '%s' listed twice", s->name);
        for (const e3g_artifact *a = s->inputs; a->path; a++) {
            int j = a->from ? stage_index(a->from) : -1;
            if (j < 0 || j >= i)
                return e3g_fail(err, "stage graph: stage '%s' input '%s': expected an upstream "
                                "stage listed before it, got '%s'", s->name, a->path,
                                a->from ? a->from : "(none)");
        }
    }
    return 0;
}

static int is_executable(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0 && S_ISREG(st.st_mode) && access(path, X_OK) == 0;
}

int e3g_stage_program(const e3g_stage *s, const e3g_pipeline *p, char *out, size_t cap,
                      e3g_err *err)
{
    const char *bin = getenv("E3G_BIN_DIR");
    if (bin && *bin) {
        snprintf(out, cap, "%s/%s", bin, s->program);
        if (is_executable(out))
            return 0;
        return e3g_fail(err, "stage %s: program %s not found (E3G_BIN_DIR=%s)", s->name,
                        out, bin);
    }
    char side[4400], tree[4400];
    snprintf(side, sizeof side, "%s/%s", p->exe_dir, s->program);
    const char *rel = NULL;
    for (const e3g_program_path *pp = e3g_program_paths; pp->program; pp++)
        if (strcmp(pp->program, s->program) == 0)
            rel = pp->path;
    if (rel)
        snprintf(tree, sizeof tree, "%s/../%s", p->exe_dir, rel);
    else
        snprintf(tree, sizeof tree, "(no build of %s registered in meson's stage_programs)",
                 s->program);
    const char *found = is_executable(side) ? side : is_executable(tree) ? tree : NULL;
    if (!found)
        return e3g_fail(err, "stage %s: program %s not found: looked for %s and %s (build it, "
                        "or set E3G_BIN_DIR to the folder holding it)", s->name, s->program,
                        side, tree);
    if (strlen(found) >= cap)
        return e3g_fail(err, "stage %s: program path too long: %s", s->name, found);
    memcpy(out, found, strlen(found) + 1);
    return 0;
}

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
    {
        /* The same synthetic subjects in the pose of [train] novel_pose, to check the fitted
         * avatars in a pose never trained on; only when that key names a pose file. */
        .name = "novel_scans", .program = "e3g-scans", .section = "scans",
        .shared_keys = {"pipeline.seed", "train.novel_pose"},
        .enabled_if = "train.novel_pose",
        .inputs = {
            {.path = "body/model.npz", .flag = "--model", .from = "body"},
        },
        .external = {"thuman_dir", "smplx_dir", "train.novel_pose"},
        .outputs = {
            {.path = "scans_novel", .is_dir = 1, .flag = "--out-dir"},
        },
        .build_argv = e3g_argv_novel_scans,
    },
    {
        .name = "novel_views", .program = "e3g-views", .section = "views",
        .enabled_if = "train.novel_pose",
        .inputs = {
            {.path = "scans_novel", .is_dir = 1, .flag = "--scans", .from = "novel_scans"},
        },
        .outputs = {
            {.path = "views_novel", .is_dir = 1, .flag = "--out"},
        },
        .build_argv = e3g_argv_standard,
        .shard_flag = "--shard", .final_flag = "--contact-sheet-only",
    },
    {
        /* Synthetic subjects never trained on, for the memorisation measure of the sample
         * stage: [sample] heldout_subjects of them from the generator of scans with the seed
         * [pipeline] seed + [sample] heldout_seed. Always synthetic: with [scans] source =
         * thuman2 the same scans would come back. */
        .name = "heldout_scans", .program = "e3g-scans", .section = "scans",
        .shared_keys = {"pipeline.seed", "sample.heldout_subjects", "sample.heldout_seed"},
        .inputs = {
            {.path = "body/model.npz", .flag = "--model", .from = "body"},
        },
        .outputs = {
            {.path = "scans_heldout", .is_dir = 1, .flag = "--out-dir"},
        },
        .build_argv = e3g_argv_heldout_scans,
    },
    {
        .name = "heldout_views", .program = "e3g-views", .section = "views",
        .inputs = {
            {.path = "scans_heldout", .is_dir = 1, .flag = "--scans", .from = "heldout_scans"},
        },
        .outputs = {
            {.path = "views_heldout", .is_dir = 1, .flag = "--out"},
        },
        .build_argv = e3g_argv_standard,
        .shard_flag = "--shard", .final_flag = "--contact-sheet-only",
    },
    {
        /* Resumable: a killed run goes on from train/'s checkpoint unless an input changed
         * since it started (then train/ is emptied); a completed one whose inputs or [train]
         * changed starts over in an emptied train/. [train] of a killed run is the program's
         * to judge: --restart-stale starts over when the checkpoint's fingerprint differs, and
         * goes on when only the run's length (iterations, prior_iterations) changed. */
        .name = "train", .program = "e3g-train", .section = "train",
        .shared_keys = {"pipeline.seed"},
        .inputs = {
            {.path = "body/model.npz", .flag = "--model", .from = "body"},
            {.path = "subdiv/dense.npz", .flag = "--dense", .from = "subdiv"},
            {.path = "bake/skin_volume.npz", .flag = "--volume", .from = "bake"},
            {.path = "bake/anchors.npz", .flag = "--anchors", .from = "bake"},
            {.path = "views", .is_dir = 1, .flag = "--views", .from = "views"},
            {.path = "views_novel", .is_dir = 1, .flag = "--novel-views", .from = "novel_views",
             .optional = 1},
        },
        .external = {"vgg"},
        .outputs = {
            {.path = "train", .is_dir = 1, .flag = "--out", .resume = 1},
        },
        .build_argv = e3g_argv_train,
        .launcher = e3g_launcher_mpi,
    },
    {
        /* New avatars from the prior of train/model.npz and the memorisation measures against
         * the training subjects (views/) and the held-out ones (views_heldout/). It reads the
         * [train] section too (the model's shapes), whose changes reach it through train/. */
        .name = "sample", .program = "e3g-sample", .section = "sample",
        .shared_keys = {"pipeline.seed"},
        .inputs = {
            {.path = "body/model.npz", .flag = "--model", .from = "body"},
            {.path = "subdiv/dense.npz", .flag = "--dense", .from = "subdiv"},
            {.path = "bake/skin_volume.npz", .flag = "--volume", .from = "bake"},
            {.path = "bake/anchors.npz", .flag = "--anchors", .from = "bake"},
            {.path = "train", .is_dir = 1, .flag = "--train", .from = "train"},
            {.path = "views", .is_dir = 1, .flag = "--views", .from = "views"},
            {.path = "views_heldout", .is_dir = 1, .flag = "--heldout-views",
             .from = "heldout_views"},
        },
        .external = {"pose", "inception"},
        .outputs = {
            {.path = "sample", .is_dir = 1, .flag = "--out"},
        },
        .build_argv = e3g_argv_standard,
    },
    {
        /* The edits [edit] edits lists (transfers and direct local edits of sampled and fitted
         * avatars), each into edit/<name>.npz, with the part masks in edit/masks/. Exists only
         * when the list is non-empty. */
        .name = "edit", .program = "e3g-edit", .section = "edit",
        .shared_keys = {"pipeline.seed"},
        .enabled_if = "edit.edits",
        .inputs = {
            {.path = "body/model.npz", .flag = "--model", .from = "body"},
            {.path = "subdiv/dense.npz", .flag = "--dense", .from = "subdiv"},
            {.path = "bake/skin_volume.npz", .flag = "--volume", .from = "bake"},
            {.path = "bake/anchors.npz", .flag = "--anchors", .from = "bake"},
            {.path = "bake/uvmap.npz", .flag = "--uvmap", .from = "bake"},
            {.path = "train", .is_dir = 1, .flag = "--train", .from = "train"},
            {.path = "sample", .is_dir = 1, .flag = "--samples", .from = "sample"},
        },
        .outputs = {
            {.path = "edit", .is_dir = 1, .flag = "--out"},
        },
        .build_argv = e3g_argv_standard,
    },
    {
        /* The fitted avatars (train/fit/), the samples (sample/) and the edited avatars (edit/,
         * when [edit] lists edits) posed in [export] poses and motions, written per format as
         * out/<avatar>_<pose>.<ext> with previews; only when [export] avatars picks some. The
         * pose folder's contents are stamped. */
        .name = "export", .program = "e3g-export", .section = "export",
        .enabled_if = "export.avatars",
        .inputs = {
            {.path = "body/model.npz", .flag = "--model", .from = "body"},
            {.path = "subdiv/dense.npz", .flag = "--dense", .from = "subdiv"},
            {.path = "bake/skin_volume.npz", .flag = "--volume", .from = "bake"},
            {.path = "bake/anchors.npz", .flag = "--anchors", .from = "bake"},
            {.path = "train", .is_dir = 1, .flag = "--train", .from = "train"},
            {.path = "sample", .is_dir = 1, .flag = "--sample", .from = "sample"},
            {.path = "edit", .is_dir = 1, .flag = "--edit", .from = "edit", .optional = 1},
        },
        .external = {"pose_dir"},
        .outputs = {
            {.path = "out", .is_dir = 1, .flag = "--out"},
        },
        .build_argv = e3g_argv_standard,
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
        if (e3g_input_enabled(a, p->cfg))
            add_path_arg(av, p, a);
    for (const e3g_artifact *o = s->outputs; o->path; o++)
        if (e3g_output_enabled(s, o, p->cfg))
            add_path_arg(av, p, o);
    return 0;
}

int e3g_argv_novel_scans(const e3g_stage *s, const e3g_pipeline *p, e3g_argv *av, e3g_err *err)
{
    if (e3g_argv_standard(s, p, av, err) != 0)
        return -1;
    e3g_argv_add(av, "--pose");
    e3g_argv_add(av, e3g_config_str(p->cfg, "train", "novel_pose"));
    return 0;
}

int e3g_argv_heldout_scans(const e3g_stage *s, const e3g_pipeline *p, e3g_argv *av,
                           e3g_err *err)
{
    if (e3g_argv_standard(s, p, av, err) != 0)
        return -1;
    /* seeds stay within [0, 2^31 - 1) ([pipeline] seed's range) */
    int64_t seed = (e3g_config_int(p->cfg, "pipeline", "seed") +
                    e3g_config_int(p->cfg, "sample", "heldout_seed")) % 2147483647;
    char num[32];
    e3g_argv_add(av, "--source");
    e3g_argv_add(av, "synthetic");
    snprintf(num, sizeof num, "%lld", (long long)seed);
    e3g_argv_add(av, "--seed");
    e3g_argv_add(av, num);
    snprintf(num, sizeof num, "%lld", (long long)e3g_config_int(p->cfg, "sample",
                                                                "heldout_subjects"));
    e3g_argv_add(av, "--subjects");
    e3g_argv_add(av, num);
    return 0;
}

int e3g_argv_train(const e3g_stage *s, const e3g_pipeline *p, e3g_argv *av, e3g_err *err)
{
    if (e3g_argv_standard(s, p, av, err) != 0)
        return -1;
    e3g_argv_add(av, "--restart-stale");
    return 0;
}

/* dir/name of the first PATH entry holding an executable name, into out. */
static int find_on_path(const char *name, char *out, size_t cap)
{
    const char *path = getenv("PATH");
    for (const char *d = path ? path : ""; *d;) {
        size_t n = strcspn(d, ":");
        snprintf(out, cap, "%.*s/%s", n ? (int)n : 1, n ? d : ".", name);
        if (access(out, X_OK) == 0)
            return 0;
        d += n + (d[n] == ':');
    }
    return -1;
}

int e3g_launcher_mpi(const e3g_stage *s, const e3g_pipeline *p, e3g_argv *av, e3g_err *err)
{
    int64_t ranks = e3g_config_int(p->cfg, s->section, "ranks");
    if (ranks <= 1)
        return 0;
    char mpirun[4096], n[32];
    if (find_on_path("mpirun", mpirun, sizeof mpirun) != 0)
        return e3g_fail(err, "stage %s: %s: [%s] ranks = %lld needs mpirun, which is not on "
                        "PATH (install an MPI such as openmpi-bin, or set ranks = 1)", s->name,
                        e3g_config_path(p->cfg), s->section, (long long)ranks);
    snprintf(n, sizeof n, "%lld", (long long)ranks);
    /* Open MPI refuses to start as root (containers) and to start more ranks than cores unless
     * told; the variables mean nothing to other MPIs, and a value the user set is kept. */
    if (geteuid() == 0) {
        setenv("OMPI_ALLOW_RUN_AS_ROOT", "1", 0);
        setenv("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1", 0);
    }
    setenv("OMPI_MCA_rmaps_base_oversubscribe", "1", 0);
    e3g_argv_add(av, mpirun);
    e3g_argv_add(av, "-n");
    e3g_argv_add(av, n);
    return 0;
}

void e3g_split_key(const char *name, const char *section, char *sec, size_t cap,
                   const char **key)
{
    const char *dot = strchr(name, '.');
    if (!dot) {
        snprintf(sec, cap, "%s", section);
        *key = name;
        return;
    }
    snprintf(sec, cap, "%.*s", (int)(dot - name), name);
    *key = dot + 1;
}

int e3g_stage_enabled(const e3g_stage *s, const e3g_config *cfg)
{
    if (!s->enabled_if)
        return 1;
    char sec[128];
    const char *key;
    e3g_split_key(s->enabled_if, s->section, sec, sizeof sec, &key);
    return *e3g_config_str(cfg, sec, key) != '\0';
}
int e3g_output_enabled(const e3g_stage *s, const e3g_artifact *o, const e3g_config *cfg)
{
    return !o->enabled_by || e3g_config_bool(cfg, s->section, o->enabled_by);
}

static int stage_index(const char *name);

int e3g_input_enabled(const e3g_artifact *a, const e3g_config *cfg)
{
    int j = a->from ? stage_index(a->from) : -1;
    return j < 0 || e3g_stage_enabled(&e3g_stages[j], cfg);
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
            const char *off = e3g_stages[j].enabled_if;
            if (off && !a->optional && !(s->enabled_if && strcmp(s->enabled_if, off) == 0))
                return e3g_fail(err, "stage graph: stage '%s' input '%s': stage '%s' is off "
                                "when %s is empty, so the input must be optional", s->name,
                                a->path, a->from, off);
        }
        if (s->enabled_if) {
            char sec[128];
            const char *key;
            e3g_split_key(s->enabled_if, s->section, sec, sizeof sec, &key);
            const e3g_cfg_key *k = strchr(s->enabled_if, '.') ? e3g_schema_key(sec, key) : NULL;
            if (!k || k->type != E3G_CFG_STRING)
                return e3g_fail(err, "stage graph: stage '%s' enabled_if '%s': expected "
                                "\"section.key\" of a string key of the config schema",
                                s->name, s->enabled_if);
        }
        for (int e = 0; e < E3G_STAGE_MAX_IO && s->external[e]; e++) {
            if (!strchr(s->external[e], '.'))
                continue;
            int shared = 0;
            for (int k = 0; k < (int)E3G_ARRAY_LEN(s->shared_keys) && s->shared_keys[k]; k++)
                shared |= strcmp(s->shared_keys[k], s->external[e]) == 0;
            if (!shared)
                return e3g_fail(err, "stage graph: stage '%s' external '%s': a key of another "
                                "section must also be in shared_keys (its path is stamped "
                                "there)", s->name, s->external[e]);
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

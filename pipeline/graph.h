/* graph.h — the stage graph the driver knows: for every stage its program, config section,
 * input artifacts (made by upstream stages or named by config keys), output artifacts, and how
 * its command line is built. The table itself lives in graph.c; stages are listed in an order
 * where every stage comes after the stages it reads from. */
#ifndef E3G_PIPELINE_GRAPH_H
#define E3G_PIPELINE_GRAPH_H

#include "e3g.h"
#include "config.h"

#define E3G_STAGE_MAX_IO 8

/* One artifact: a path relative to the work dir, a file or a directory of files. */
typedef struct e3g_artifact {
    const char *path;
    int is_dir;
    const char *flag;       /* command-line flag that hands the path to the program ("--out") */
    const char *from;       /* inputs: the upstream stage that writes it */
    const char *enabled_by; /* outputs: bool key of the stage's section switching it on, or NULL */
    int optional;           /* inputs: `from` may be switched off (its enabled_if key is empty);
                               the input is then dropped from the argv and the stamp */
    int resume;             /* directory outputs: the program resumes from what it finds there.
                               Before the stage runs, the directory is removed when the stage
                               had a stamp (the last run completed and its inputs, config or
                               --force now ask for a new one); without a stamp (a run killed,
                               failed or interrupted) it is kept for the program to resume,
                               unless that run was started from another program version,
                               external files or inputs (<stage>.started, stamp.h). */
} e3g_artifact;

/* Everything a stage needs to know about this run. */
typedef struct e3g_pipeline {
    const e3g_config *cfg;
    const char *config_path; /* handed to stage programs; NULL for status and clean */
    const char *work_dir;
    char exe_dir[4096];      /* directory of the e3gen executable */
} e3g_pipeline;

/* A growing NULL-terminated argument vector; strings owned by it. */
typedef struct e3g_argv {
    char **v;
    int n, cap;
} e3g_argv;

void e3g_argv_add(e3g_argv *a, const char *s);
void e3g_argv_free(e3g_argv *a);
/* "a b 'c d'": for log lines. malloc'd. */
char *e3g_argv_join(const e3g_argv *a);

typedef struct e3g_stage e3g_stage;
struct e3g_stage {
    const char *name;
    const char *program;    /* "e3g-body" */
    const char *section;    /* its config section */
    const char *shared_keys[4];                 /* "section.key" of other sections it reads */
    e3g_artifact inputs[E3G_STAGE_MAX_IO];      /* from upstream stages; path NULL ends */
    const char *external[E3G_STAGE_MAX_IO];     /* string keys naming input files, used when
                                                   non-empty: "key" of `section`, or
                                                   "section.key" of another section (which must
                                                   also be in shared_keys); NULL ends */
    /* "section.key" of a STRING key, or NULL: the stage exists only when that key is non-empty.
     * A switched-off stage never runs, `status` shows it as off, and its outputs are inputs of
     * no one: consumers must mark those inputs optional (or be switched by the same key). */
    const char *enabled_if;
    e3g_artifact outputs[E3G_STAGE_MAX_IO];     /* path NULL ends */
    /* Appends the program's arguments (after the program path) to av. */
    int (*build_argv)(const e3g_stage *s, const e3g_pipeline *p, e3g_argv *av, e3g_err *err);
    /* Optional: fills av with a launcher the program runs under ("/usr/bin/mpirun", "-n", "4"),
     * or leaves it empty to run the program directly. NULL: always direct. */
    int (*launcher)(const e3g_stage *s, const e3g_pipeline *p, e3g_argv *av, e3g_err *err);
    /* Per-item stages (views: one job per identity), or NULL. With free job slots the driver
     * starts K copies of the program at once (K = the free slots of -j, at most
     * E3G_STAGE_MAX_SHARDS), the k-th with `shard_flag k/K` appended; K = 1 runs it plainly.
     * When all copies succeeded and K > 1, it runs the program once more with final_flag
     * appended (when non-NULL), to combine the shards' outputs. The program's outputs must not
     * depend on K; one stamp covers the whole stage. */
    const char *shard_flag;
    const char *final_flag;
};

#define E3G_STAGE_MAX_SHARDS 64

extern const e3g_stage e3g_stages[];
extern const int e3g_num_stages;

/* The argument builder most stages use: --config CFG, then `flag path` for every input and
 * enabled output that has a flag, in table order. */
int e3g_argv_standard(const e3g_stage *s, const e3g_pipeline *p, e3g_argv *av, e3g_err *err);

/* The argument builders of the stages that add to the standard ones. */
int e3g_argv_novel_scans(const e3g_stage *s, const e3g_pipeline *p, e3g_argv *av, e3g_err *err);
int e3g_argv_train(const e3g_stage *s, const e3g_pipeline *p, e3g_argv *av, e3g_err *err);
/* The standard arguments, then --source synthetic --seed ([pipeline] seed + [sample]
 * heldout_seed, mod 2^31 - 1) --subjects [sample] heldout_subjects. */
int e3g_argv_heldout_scans(const e3g_stage *s, const e3g_pipeline *p, e3g_argv *av,
                           e3g_err *err);
/* Launcher: `mpirun -n RANKS` when [section] ranks > 1 (mpirun looked up on PATH; fails when
 * it is not there), else none. */
int e3g_launcher_mpi(const e3g_stage *s, const e3g_pipeline *p, e3g_argv *av, e3g_err *err);

/* Index of a stage by name, or -1 with a message suggesting the nearest name. */
int e3g_stage_find(const char *name, e3g_err *err);
/* Whether stage j is a direct upstream of stage i. */
int e3g_stage_depends_on(int i, int j);
/* Checks the table: unique names, upstreams known and listed earlier, enabled_if naming a
 * STRING key, inputs from a stage that can be switched off optional (or switched by the same
 * key), "section.key" externals also in shared_keys. */
int e3g_graph_check(e3g_err *err);

/* Whether a stage exists under this config (its enabled_if key, if any, is non-empty). */
int e3g_stage_enabled(const e3g_stage *s, const e3g_config *cfg);
/* Whether an input is read under this config: its producing stage is enabled. */
int e3g_input_enabled(const e3g_artifact *a, const e3g_config *cfg);
/* The section and key of "section.key" (or of a plain key of `section`). */
void e3g_split_key(const char *name, const char *section, char *sec, size_t cap,
                   const char **key);

/* Whether an output is written under this config. */
int e3g_output_enabled(const e3g_stage *s, const e3g_artifact *o, const e3g_config *cfg);

/* "<work_dir>/<rel>", malloc'd. */
char *e3g_work_path(const e3g_pipeline *p, const char *rel);

/* Where the build put each stage program, relative to the build root (generated from
 * pipeline/meson.build into stage_programs.c; ends with a NULL name). */
typedef struct e3g_program_path {
    const char *program; /* "e3g-body" */
    const char *path;    /* "body/e3g-body" */
} e3g_program_path;
extern const e3g_program_path e3g_program_paths[];

/* Path of the stage's program: $E3G_BIN_DIR/prog, else <exe_dir>/prog, else the build tree's
 * <exe_dir>/../<path of e3g_program_paths>. Fails naming the places looked at. */
int e3g_stage_program(const e3g_stage *s, const e3g_pipeline *p, char *out, size_t cap,
                      e3g_err *err);

#endif

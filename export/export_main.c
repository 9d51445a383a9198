/* export_main.c — the `e3g-export` program (stage "export"): avatar files (train/fit/<id>.npz,
 * sample/<k>.npz, or one named file) posed in SMPL-X poses and in the frames of motions, written
 * as out/<avatar>_<pose>.<ext> in each requested format, with previews and out/export.json (what
 * was written). Thin: options over the [export] section, every input loaded and checked before
 * anything is written, then posing (pose.h), the writers of the format table and the previews
 * (preview.h). No neural network. Usage errors exit 2, runtime errors 1 with
 * "e3g-export: <message>". */
#include "avatar.h"
#include "body.h"
#include "cli.h"
#include "config.h"
#include "deform.h"
#include "dense.h"
#include "fsutil.h"
#include "gaussians_ply.h"
#include "hash.h"
#include "json_util.h"
#include "log.h"
#include "motion.h"
#include "pose.h"
#include "preview.h"
#include "skin_volume.h"
#include "suggest.h"
#include "threads.h"
#ifdef E3G_HAVE_GLB
#include "glb.h"
#endif
#ifdef E3G_HAVE_SPZ
#include "spz.h"
#endif

#include <ctype.h>
#include <dirent.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Bump the suffix whenever the output for the same inputs changes: the driver hashes this
 * string into the stage stamp. */
#define EXPORT_VERSION "e3g-export " E3G_VERSION " (export-1)"

#define NAME_CAP 256
#define PATH_CAP 4400
#define SHEET_MAX_PIXELS (1LL << 24) /* the contact sheet's tiles shrink to stay below this */

typedef struct export_args {
    const char *config, *model, *dense, *volume, *anchors, *train, *sample, *edit, *avatar, *out;
    const char *avatars, *pose_dir, *poses, *motions, *frames, *formats, *compression;
    const char *previews, *preview_size;
} export_args;

static void formats_built(char *buf, size_t cap);

static void usage(FILE *fp)
{
    fputs("usage: e3g-export [--config CFG] --model BODY.npz --dense DENSE.npz --volume SKIN.npz\n"
          "                  --anchors ANCHORS.npz (--train DIR | --sample DIR | --edit DIR |\n"
          "                  --avatar A.npz)...\n"
          "                  --out DIR [--avatars SEL] [--pose-dir DIR] [--poses LIST]\n"
          "                  [--motions LIST] [--frames START:END:STEP] [--formats LIST]\n"
          "                  [--compression NAME] [--previews LIST] [--preview-size N]\n"
          "       e3g-export --version | --help\n"
          "\n"
          "Poses avatar files as training poses them (the body library's deformation, base\n"
          "scales of the posed centres; no neural network) and writes, into --out:\n"
          "  <avatar>_<pose>.<ext>   every avatar in every pose and motion frame, per format\n"
          "                          (ply: Inria 3DGS PLY; glb: glTF KHR_gaussian_splatting;\n"
          "                          spz); a motion frame's pose is <motion>_<frame>\n"
          "  contact_sheet.png       previews: avatars (rows) x poses (columns), front views\n"
          "  <avatar>_<pose>_turntable.png   previews: views around the avatar\n"
          "  <avatar>_<motion>_<frame>.png   previews: every exported motion frame\n"
          "  <avatar>_skinned.glb    [export] skinned: the canonical pose with a skin\n"
          "  export.json             the avatars, poses, formats and files written\n"
          "Avatars: --train DIR (DIR/fit/<id>.npz, named <id>), --sample DIR (DIR/<k>.npz,\n"
          "named sample<k>), --edit DIR (DIR/<name>.npz, the edit stage's), or --avatar A.npz\n"
          "alone (named by its file); --avatars picks from the folders: all, fit, sample, edit\n"
          "or names (\"s0000 sample0001\"). Poses: --poses names\n"
          "pose_dir/<name>.json files (SMPL-X parameters as `e3g-body pose` reads them) or\n"
          "paths; --motions names pose_dir/<name>.npz AMASS-style SMPL-X motions (poses (N,165),\n"
          "trans (N,3), betas, mocap_frame_rate) or paths, whose frames --frames picks (END\n"
          "empty or -1: to the last). --previews: sheet, turntable, frames (or \"none\").\n"
          "Every option overrides its key of the [export] section of --config. Lists are\n"
          "space- or comma-separated. Prints the time taken and the previews' measured\n"
          "render frames/s. E3G_THREADS sets the thread count (results do not depend on it).\n",
          fp);
    char built[64];
    formats_built(built, sizeof built);
    fprintf(fp, "Formats of this build: %s.\n", built);
}

static const e3g_cli_info cli = {"e3g-export", EXPORT_VERSION, usage, 1};

static int parse_args(int argc, char **argv, export_args *a)
{
    memset(a, 0, sizeof *a);
    e3g_cli_opt opts[] = {
        {"--config", E3G_CLI_VALUE, .value = &a->config},
        {"--model", E3G_CLI_VALUE, .value = &a->model},
        {"--dense", E3G_CLI_VALUE, .value = &a->dense},
        {"--volume", E3G_CLI_VALUE, .value = &a->volume},
        {"--anchors", E3G_CLI_VALUE, .value = &a->anchors},
        {"--train", E3G_CLI_VALUE, .value = &a->train},
        {"--sample", E3G_CLI_VALUE, .value = &a->sample},
        {"--edit", E3G_CLI_VALUE, .value = &a->edit},
        {"--avatar", E3G_CLI_VALUE, .value = &a->avatar},
        {"--out", E3G_CLI_VALUE, .value = &a->out},
        {"--avatars", E3G_CLI_VALUE, .value = &a->avatars},
        {"--pose-dir", E3G_CLI_VALUE, .value = &a->pose_dir},
        {"--poses", E3G_CLI_VALUE, .value = &a->poses},
        {"--motions", E3G_CLI_VALUE, .value = &a->motions},
        {"--frames", E3G_CLI_VALUE, .value = &a->frames},
        {"--formats", E3G_CLI_VALUE, .value = &a->formats},
        {"--compression", E3G_CLI_VALUE, .value = &a->compression},
        {"--previews", E3G_CLI_VALUE, .value = &a->previews},
        {"--preview-size", E3G_CLI_VALUE, .value = &a->preview_size},
        {0},
    };
    int rc = e3g_cli_parse(argc, argv, opts, &cli);
    if (rc >= 0)
        return rc;
    const char *need[][2] = {{"--model", a->model},     {"--dense", a->dense},
                             {"--volume", a->volume},   {"--anchors", a->anchors},
                             {"--out", a->out}};
    for (size_t i = 0; i < E3G_ARRAY_LEN(need); i++)
        if (!need[i][1])
            return e3g_cli_usage_error(&cli, "%s is required", need[i][0]);
    if (!a->train && !a->sample && !a->edit && !a->avatar)
        return e3g_cli_usage_error(&cli, "no avatars: give --train DIR, --sample DIR, --edit DIR "
                                   "or --avatar A.npz");
    return -1;
}

static int runtime_error(const e3g_err *err)
{
    fprintf(stderr, "e3g-export: %s\n", err->msg);
    return 1;
}

/* ---- lists of words ----------------------------------------------------------------------- */

typedef struct words {
    char **w;
    int n;
} words;

/* Splits at spaces, tabs and commas. */
static void words_split(const char *s, words *out)
{
    out->w = NULL, out->n = 0;
    for (const char *p = s; *p;) {
        p += strspn(p, " \t,");
        size_t len = strcspn(p, " \t,");
        if (!len)
            break;
        out->w = e3g_realloc(out->w, (size_t)(out->n + 1) * sizeof *out->w);
        char *w = e3g_malloc(len + 1);
        memcpy(w, p, len), w[len] = '\0';
        out->w[out->n++] = w;
        p += len;
    }
}

static void words_free(words *w)
{
    for (int i = 0; i < w->n; i++)
        free(w->w[i]);
    free(w->w);
    w->w = NULL, w->n = 0;
}

/* ---- formats: one row per writer ---------------------------------------------------------- */

typedef struct export_settings export_settings;
typedef int (*export_write_fn)(const char *path, const e3g_gaussians *g,
                               const export_settings *s, e3g_err *err);

typedef struct export_format {
    const char *name;      /* as [export] formats names it; also the file extension */
    export_write_fn write; /* NULL: not in this build, for the reason below */
    const char *missing;
} export_format;

static int write_ply(const char *path, const e3g_gaussians *g, const export_settings *s,
                     e3g_err *err)
{
    (void)s;
    return e3g_gaussians_save_ply(path, g, err);
}

enum { PREVIEW_SHEET = 1, PREVIEW_TURNTABLE = 2, PREVIEW_FRAMES = 4 };

/* The .glb settings of [export], as the writer's options take them. */
typedef struct glb_settings {
    int position_bits, rotation_bits, scale_bits, sh_bits;  /* meshopt */
    int draco_position_bits, draco_generic_bits;
    int color_fallback;
    int spz_fractional_bits;   /* [export] spz_fractional_bits (the .spz writer's) */
} glb_settings;

struct export_settings {
    const char *avatars, *pose_dir, *poses, *motions, *compression;
    e3g_frame_range frames;
    unsigned formats;   /* bit f: export_formats[f] */
    unsigned previews;  /* PREVIEW_* */
    int preview_size, turntable_views;
    glb_settings glb;
    int skinned, skinned_body; /* out/<avatar>_skinned.glb, with the body mesh */
};

#ifdef E3G_HAVE_GLB
static int glb_options(const export_settings *s, e3g_glb_options *o, e3g_err *err)
{
    e3g_glb_options_default(o);
    if (e3g_glb_compression_from_name(s->compression, &o->compression) != 0)
        return e3g_fail(err, "compression '%s': unknown to the glTF writer", s->compression);
    o->position_bits = s->glb.position_bits, o->rotation_bits = s->glb.rotation_bits;
    o->scale_bits = s->glb.scale_bits, o->sh_bits = s->glb.sh_bits;
    o->draco_position_bits = s->glb.draco_position_bits;
    o->draco_generic_bits = s->glb.draco_generic_bits;
    o->color_fallback = s->glb.color_fallback;
    o->generator = EXPORT_VERSION;
    return 0;
}

static int write_glb(const char *path, const e3g_gaussians *g, const export_settings *s,
                     e3g_err *err)
{
    e3g_glb_options o;
    if (glb_options(s, &o, err) != 0)
        return -1;
    return e3g_glb_save(path, g, &o, err);
}
#endif

#ifdef E3G_HAVE_SPZ
/* SPZ version 2 (the one every reader the project checks loads), our world axes as SPZ's RUB,
 * positions with [export] spz_fractional_bits. */
static int write_spz(const char *path, const e3g_gaussians *g, const export_settings *s,
                     e3g_err *err)
{
    /* The writer takes scale and rotation (train's cov3 beside them is their product) */
    e3g_spz_opts o = {.version = 2, .fractional_bits = s->glb.spz_fractional_bits};
    return e3g_spz_save_opts(path, g, &o, err);
}
#endif

enum { FORMAT_PLY, FORMAT_GLB, FORMAT_SPZ }; /* rows of the table below */

static const export_format export_formats[] = {
    {"ply", write_ply, NULL},
#ifdef E3G_HAVE_GLB
    {"glb", write_glb, NULL},
#else
    {"glb", NULL, "the glTF writer is not in this build (meson found no tinygltf, Draco or "
                  "meshoptimizer)"},
#endif
#ifdef E3G_HAVE_SPZ
    {"spz", write_spz, NULL},
#else
    {"spz", NULL, "the SPZ writer (export/spz.h) is not in this build"},
#endif
};
#define NFORMATS ((int)E3G_ARRAY_LEN(export_formats))

/* "ply glb": the formats this build writes. */
static void formats_built(char *buf, size_t cap)
{
    size_t n = 0;
    buf[0] = '\0';
    for (int f = 0; f < NFORMATS; f++)
        if (export_formats[f].write)
            n += (size_t)snprintf(buf + n, n < cap ? cap - n : 0, "%s%s", n ? " " : "",
                                  export_formats[f].name);
}

/* Each requested writer on one Gaussian, before any file is written: options it refuses
 * (a compression it does not implement, bits out of its range) are reported up front. */
static int probe_writers(const export_settings *s, e3g_err *err)
{
    (void)s;
#ifdef E3G_HAVE_GLB
    if ((s->formats & (1u << FORMAT_GLB)) || s->skinned) {
        e3g_gaussians *g = e3g_gaussians_alloc(1);
        g->scale[0] = g->scale[1] = g->scale[2] = 0.01f;
        g->opacity[0] = 0.5f;
        e3g_glb_options o;
        void *buf = NULL;
        size_t n;
        int rc = glb_options(s, &o, err);
        if (rc == 0)
            rc = e3g_glb_serialize(g, &o, &buf, &n, err);
        free(buf);
        e3g_gaussians_free(g);
        if (rc != 0)
            return e3g_failwrap(err, "format glb, compression %s", s->compression);
    }
#endif
    return 0;
}

/* Where a setting came from, for messages: "--formats" or "CFG: [export] formats". */
static void origin(const export_args *a, const char *opt, const char *given, const char *key,
                   char *buf, size_t cap)
{
    if (given)
        snprintf(buf, cap, "%s", opt);
    else
        snprintf(buf, cap, "%s: [export] %s", a->config ? a->config : "(defaults)", key);
}

static int parse_formats(const char *text, const char *what, unsigned *mask, e3g_err *err)
{
    words w;
    words_split(text, &w);
    *mask = 0;
    int rc = 0;
    for (int i = 0; i < w.n && rc == 0; i++) {
        int f = 0;
        while (f < NFORMATS && strcmp(export_formats[f].name, w.w[i]) != 0)
            f++;
        if (f == NFORMATS)
            rc = e3g_fail(err, "%s: unknown format '%s' (expected ply, glb or spz)", what,
                          w.w[i]);
        else if (!export_formats[f].write) {
            char built[64];
            formats_built(built, sizeof built);
            rc = e3g_fail(err, "%s: format '%s': %s; formats of this build: %s", what, w.w[i],
                          export_formats[f].missing, built);
        }
        else
            *mask |= 1u << f;
    }
    if (rc == 0 && !*mask && w.n == 0)
        rc = e3g_fail(err, "%s: no format (expected one or more of ply, glb, spz)", what);
    words_free(&w);
    return rc;
}

static int parse_previews(const char *text, const char *what, unsigned *mask, e3g_err *err)
{
    static const char *const names[] = {"sheet", "turntable", "frames"};
    words w;
    words_split(text, &w);
    *mask = 0;
    int rc = 0;
    for (int i = 0; i < w.n && rc == 0; i++) {
        int k = 0;
        while (k < 3 && strcmp(names[k], w.w[i]) != 0)
            k++;
        if (k < 3)
            *mask |= 1u << k;
        else if (strcmp(w.w[i], "none") != 0)
            rc = e3g_fail(err, "%s: unknown preview '%s' (expected sheet, turntable, frames or "
                          "none)", what, w.w[i]);
    }
    words_free(&w);
    return rc;
}

static int check_compression(const char *name, const char *what, e3g_err *err)
{
    const char *choices = e3g_schema_key("export", "compression")->choices;
    for (const char *c = choices; *c;) {
        size_t len = strcspn(c, "|");
        if (strlen(name) == len && strncmp(c, name, len) == 0)
            return 0;
        c += len + (c[len] == '|');
    }
    return e3g_fail(err, "%s: unknown compression '%s' (expected one of %s)", what, name,
                    choices);
}

/* The settings: [export] of cfg, then the options. Returns -1 to go on, else an exit code. */
static int settings_from(const e3g_config *cfg, const export_args *a, export_settings *s,
                         e3g_err *err)
{
    s->avatars = a->avatars ? a->avatars : e3g_config_str(cfg, "export", "avatars");
    if (!a->avatars && !a->avatar && !*s->avatars)
        s->avatars = "all"; /* the key is empty when the stage is off; run by hand: all */
    s->pose_dir = a->pose_dir ? a->pose_dir : e3g_config_str(cfg, "export", "pose_dir");
    s->poses = a->poses ? a->poses : e3g_config_str(cfg, "export", "poses");
    s->motions = a->motions ? a->motions : e3g_config_str(cfg, "export", "motions");
    s->compression = a->compression ? a->compression
                                    : e3g_config_str(cfg, "export", "compression");
    s->frames.start = e3g_config_int(cfg, "export", "motion_start");
    s->frames.end = e3g_config_int(cfg, "export", "motion_end");
    s->frames.step = e3g_config_int(cfg, "export", "motion_step");
    s->glb = (glb_settings){
        .position_bits = (int)e3g_config_int(cfg, "export", "meshopt_position_bits"),
        .rotation_bits = (int)e3g_config_int(cfg, "export", "meshopt_rotation_bits"),
        .scale_bits = (int)e3g_config_int(cfg, "export", "meshopt_scale_bits"),
        .sh_bits = (int)e3g_config_int(cfg, "export", "meshopt_sh_bits"),
        .draco_position_bits = (int)e3g_config_int(cfg, "export", "draco_position_bits"),
        .draco_generic_bits = (int)e3g_config_int(cfg, "export", "draco_generic_bits"),
        .color_fallback = e3g_config_bool(cfg, "export", "color_fallback"),
        .spz_fractional_bits = (int)e3g_config_int(cfg, "export", "spz_fractional_bits"),
    };
    s->skinned = e3g_config_bool(cfg, "export", "skinned");
    s->skinned_body = e3g_config_bool(cfg, "export", "skinned_body");
    s->preview_size = (int)e3g_config_int(cfg, "export", "preview_size");
    s->turntable_views = (int)e3g_config_int(cfg, "export", "turntable_views");
    int rc;
    if (a->preview_size && (rc = e3g_cli_key_int(&cli, "--preview-size", a->preview_size,
                                                 "export", "preview_size", &s->preview_size)))
        return rc;
    char what[PATH_CAP];
    if (a->frames && e3g_frame_range_parse(a->frames, &s->frames, err) != 0)
        return e3g_cli_usage_error(&cli, "--%s", err->msg);
    origin(a, "--formats", a->formats, "formats", what, sizeof what);
    if (parse_formats(a->formats ? a->formats : e3g_config_str(cfg, "export", "formats"), what,
                      &s->formats, err) != 0)
        return a->formats ? e3g_cli_usage_error(&cli, "%s", err->msg) : runtime_error(err);
    origin(a, "--previews", a->previews, "previews", what, sizeof what);
    if (parse_previews(a->previews ? a->previews : e3g_config_str(cfg, "export", "previews"),
                       what, &s->previews, err) != 0)
        return a->previews ? e3g_cli_usage_error(&cli, "%s", err->msg) : runtime_error(err);
    if (a->compression && check_compression(a->compression, "--compression", err) != 0)
        return e3g_cli_usage_error(&cli, "%s", err->msg);
    if (s->skinned && !export_formats[FORMAT_GLB].write) {
        e3g_fail(err, "%s: [export] skinned: %s", a->config ? a->config : "(defaults)",
                 export_formats[FORMAT_GLB].missing);
        return runtime_error(err);
    }
    if (probe_writers(s, err) != 0)
        return runtime_error(err);
    return -1;
}

/* ---- avatars ------------------------------------------------------------------------------ */

typedef struct export_avatar {
    char name[NAME_CAP];
    char path[PATH_CAP + NAME_CAP + 8];
    int source;            /* SRC_* */
    e3g_avatar *a;
} export_avatar;

typedef struct avatar_list {
    export_avatar *v;
    int n;
} avatar_list;

static void avatars_free(avatar_list *l)
{
    for (int i = 0; i < l->n; i++)
        e3g_avatar_free(l->v[i].a);
    free(l->v);
    l->v = NULL, l->n = 0;
}

static int cmp_str(const void *a, const void *b)
{
    return strcmp(*(char *const *)a, *(char *const *)b);
}

/* The <base>.npz files of dir, sorted (temporary leftovers "*.tmp.*" skipped). A missing folder
 * holds none. */
static int list_npz(const char *dir, words *out, e3g_err *err)
{
    out->w = NULL, out->n = 0;
    DIR *d = opendir(dir);
    if (!d)
        return e3g_file_exists(dir) ? e3g_fail(err, "%s: cannot list the folder", dir) : 0;
    for (struct dirent *e; (e = readdir(d));) {
        size_t len = strlen(e->d_name);
        if (e->d_name[0] == '.' || len <= 4 || strcmp(e->d_name + len - 4, ".npz") != 0 ||
            strstr(e->d_name, ".tmp."))
            continue;
        out->w = e3g_realloc(out->w, (size_t)(out->n + 1) * sizeof *out->w);
        out->w[out->n] = e3g_strdup(e->d_name);
        out->w[out->n++][len - 4] = '\0';
    }
    closedir(d);
    if (out->n > 1)
        qsort(out->w, (size_t)out->n, sizeof *out->w, cmp_str);
    return 0;
}

static void avatar_add(avatar_list *l, const char *name, const char *path, int source)
{
    l->v = e3g_realloc(l->v, (size_t)(l->n + 1) * sizeof *l->v);
    export_avatar *e = &l->v[l->n++];
    memset(e, 0, sizeof *e);
    snprintf(e->name, sizeof e->name, "%s", name);
    snprintf(e->path, sizeof e->path, "%s", path);
    e->source = source;
}

/* Where avatar files come from: the folders (train/fit/<id>.npz as <id>, sample/<k>.npz as
 * sample<k>, edit/<name>.npz as <name>) and --avatar. */
enum { SRC_FIT, SRC_SAMPLE, SRC_EDIT, SRC_FILE };
static const char *const source_word[] = {"fit", "sample", "edit"};

/* The folder of a source ("" when not given), into dir. */
static void source_dir(const export_args *a, int src, char *dir, size_t cap)
{
    const char *root = src == SRC_FIT ? a->train : src == SRC_SAMPLE ? a->sample : a->edit;
    if (!root)
        dir[0] = '\0';
    else
        snprintf(dir, cap, src == SRC_FIT ? "%s/fit" : "%s", root);
}

static int avatars_found(const export_args *a, avatar_list *l, e3g_err *err)
{
    char dir[PATH_CAP], path[PATH_CAP + NAME_CAP], name[NAME_CAP];
    for (int src = SRC_FIT; src <= SRC_EDIT; src++) {
        source_dir(a, src, dir, sizeof dir);
        words f;
        if (!*dir || list_npz(dir, &f, err) != 0) {
            if (*dir)
                return -1;
            continue;
        }
        for (int i = 0; i < f.n; i++) {
            snprintf(path, sizeof path, "%s/%s.npz", dir, f.w[i]);
            snprintf(name, sizeof name, "%s%s", src == SRC_SAMPLE ? "sample" : "", f.w[i]);
            for (int k = 0; k < l->n; k++)
                if (strcmp(l->v[k].name, name) == 0) {
                    words_free(&f);
                    return e3g_fail(err, "%s and %s both name avatar '%s' (output names must be "
                                    "unique: rename the edit)", l->v[k].path, path, name);
                }
            avatar_add(l, name, path, src);
        }
        words_free(&f);
    }
    return 0;
}

/* The avatars to export: --avatar alone, or those of the folders that sel picks. */
static int avatars_select(const export_args *a, const char *sel, avatar_list *out, e3g_err *err)
{
    out->v = NULL, out->n = 0;
    if (a->avatar) {
        const char *slash = strrchr(a->avatar, '/'), *base = slash ? slash + 1 : a->avatar;
        char name[NAME_CAP];
        snprintf(name, sizeof name, "%.*s", (int)strcspn(base, "."), base);
        avatar_add(out, name, a->avatar, SRC_FILE);
        return 0;
    }
    avatar_list all = {0};
    if (avatars_found(a, &all, err) != 0)
        return -1;
    words w;
    words_split(sel, &w);
    int rc = 0;
    char *pick = e3g_calloc((size_t)all.n + 1, 1);
    for (int i = 0; i < w.n && rc == 0; i++) {
        int any = 0, src = -1;
        for (int k = 0; k < 3; k++)
            if (strcmp(w.w[i], source_word[k]) == 0)
                src = k;
        for (int k = 0; k < all.n; k++) {
            int m = strcmp(w.w[i], "all") == 0 || src == all.v[k].source ||
                    strcmp(w.w[i], all.v[k].name) == 0;
            pick[k] |= (char)m, any |= m;
        }
        if (any)
            continue;
        const char **names = e3g_malloc(((size_t)all.n + 1) * sizeof *names);
        for (int k = 0; k < all.n; k++)
            names[k] = all.v[k].name;
        const char *near = e3g_suggest(w.w[i], names, (size_t)all.n);
        char dir[PATH_CAP];
        if (src >= 0) {
            source_dir(a, src, dir, sizeof dir);
            rc = e3g_fail(err, "avatars '%s': no avatar files in %s", w.w[i],
                          *dir ? dir : src == SRC_FIT ? "(no --train folder)"
                                 : src == SRC_SAMPLE ? "(no --sample folder)"
                                                     : "(no --edit folder)");
        } else if (strcmp(w.w[i], "all") == 0) {
            rc = e3g_fail(err, "avatars 'all': no avatar files in the folders given (train/fit, "
                          "sample, edit)");
        } else if (near) {
            rc = e3g_fail(err, "avatars: no avatar '%s' (did you mean '%s'?)", w.w[i], near);
        } else {
            rc = e3g_fail(err, "avatars: no avatar '%s' (%d avatar files found%s%s)", w.w[i],
                          all.n, all.n ? ", the first " : "", all.n ? all.v[0].name : "");
        }
        free(names);
    }
    if (rc == 0 && w.n == 0)
        rc = e3g_fail(err, "avatars: empty selection (expected all, fit, sample, edit or "
                      "names)");
    for (int k = 0; rc == 0 && k < all.n; k++)
        if (pick[k])
            avatar_add(out, all.v[k].name, all.v[k].path, all.v[k].source);
    free(pick);
    words_free(&w);
    avatars_free(&all);
    if (rc != 0)
        avatars_free(out);
    return rc;
}

/* ---- poses and motion frames -------------------------------------------------------------- */

typedef struct export_pose {
    char name[NAME_CAP];   /* file stem: <pose>, or <motion>_<frame> */
    char file[PATH_CAP];
    int64_t frame;         /* the motion frame, or -1 for a pose file */
    int motion;            /* index of its motion (box shared by its frames), or -1 */
    e3g_pose_params p;
} export_pose;

typedef struct pose_list {
    export_pose *v;
    int n, nstatic;        /* the pose files come first */
    double *fps;           /* per motion */
    int nmotions;
} pose_list;

static void poses_free(pose_list *l)
{
    free(l->v), free(l->fps);
    memset(l, 0, sizeof *l);
}

/* A list entry: a name in dir (dir/<name><ext>) or a path (holds '/' or ends with ext). */
static void resolve(const char *dir, const char *word, const char *ext, char *path, size_t cap,
                    char *name, size_t ncap)
{
    size_t len = strlen(word), el = strlen(ext);
    int is_path = strchr(word, '/') || (len > el && strcmp(word + len - el, ext) == 0);
    if (is_path)
        snprintf(path, cap, "%s", word);
    else
        snprintf(path, cap, "%s/%s%s", dir, word, ext);
    const char *slash = strrchr(word, '/'), *base = slash ? slash + 1 : word;
    size_t bl = strlen(base);
    if (bl > el && strcmp(base + bl - el, ext) == 0)
        bl -= el;
    snprintf(name, ncap, "%.*s", (int)bl, base);
}

static export_pose *pose_add(pose_list *l)
{
    l->v = e3g_realloc(l->v, (size_t)(l->n + 1) * sizeof *l->v);
    export_pose *e = &l->v[l->n++];
    memset(e, 0, sizeof *e);
    e->frame = -1, e->motion = -1;
    return e;
}

/* A name that is safe in file names and unique among the poses so far. */
static int check_pose_name(const pose_list *l, const char *name, const char *file, e3g_err *err)
{
    if (!*name)
        return e3g_fail(err, "%s: an empty pose name", file);
    for (const char *c = name; *c; c++)
        if (!isalnum((unsigned char)*c) && *c != '_' && *c != '-' && *c != '.')
            return e3g_fail(err, "%s: pose name '%s': expected letters, digits, '_', '-' or "
                            "'.' (it names the output files)", file, name);
    for (int i = 0; i < l->n; i++)
        if (strcmp(l->v[i].name, name) == 0)
            return e3g_fail(err, "%s: pose name '%s' is also the name of %s (output names must "
                            "be unique)", file, name, l->v[i].file);
    return 0;
}

/* The pose files and the picked motion frames, read and checked (no body needed yet). */
static int load_poses(const export_settings *s, pose_list *l, e3g_err *err)
{
    memset(l, 0, sizeof *l);
    words w;
    words_split(s->poses, &w);
    char path[PATH_CAP], name[NAME_CAP];
    int rc = 0;
    for (int i = 0; i < w.n && rc == 0; i++) {
        resolve(s->pose_dir, w.w[i], ".json", path, sizeof path, name, sizeof name);
        if ((rc = check_pose_name(l, name, path, err)) != 0)
            break;
        export_pose *e = pose_add(l);
        snprintf(e->name, sizeof e->name, "%s", name);
        snprintf(e->file, sizeof e->file, "%s", path);
        if (!e3g_file_exists(path))
            rc = e3g_fail(err, "pose '%s': %s: not found (poses name pose_dir/<name>.json files "
                          "or paths)", w.w[i], path);
        else
            rc = e3g_pose_params_load_json(path, &e->p, err);
    }
    l->nstatic = l->n;
    words_free(&w);
    words_split(s->motions, &w);
    for (int i = 0; i < w.n && rc == 0; i++) {
        resolve(s->pose_dir, w.w[i], ".npz", path, sizeof path, name, sizeof name);
        e3g_motion *m = NULL;
        int64_t *idx = NULL, nf = 0;
        if (!e3g_file_exists(path))
            rc = e3g_fail(err, "motion '%s': %s: not found (motions name pose_dir/<name>.npz "
                          "files or paths)", w.w[i], path);
        else if ((rc = e3g_motion_load(path, &m, err)) == 0)
            rc = e3g_frame_range_select(&s->frames, m->frames, path, &idx, &nf, err);
        if (rc == 0) {
            l->fps = e3g_realloc(l->fps, (size_t)(l->nmotions + 1) * sizeof *l->fps);
            l->fps[l->nmotions] = m->fps;
        }
        for (int64_t k = 0; k < nf && rc == 0; k++) {
            char fname[NAME_CAP];
            snprintf(fname, sizeof fname, "%.200s_%04lld", name, (long long)idx[k]);
            if ((rc = check_pose_name(l, fname, path, err)) != 0)
                break;
            export_pose *e = pose_add(l);
            snprintf(e->name, sizeof e->name, "%s", fname);
            snprintf(e->file, sizeof e->file, "%s", path);
            e->frame = idx[k];
            e->motion = l->nmotions;
            e3g_motion_frame(m, idx[k], 300, 100, &e->p);
        }
        if (rc == 0)
            l->nmotions++;
        free(idx);
        e3g_motion_free(m);
    }
    words_free(&w);
    for (int i = 0; rc == 0 && s->skinned && i < l->n; i++)
        if (strcmp(l->v[i].name, "skinned") == 0)
            rc = e3g_fail(err, "%s: pose name 'skinned' is also the name of the skinned export "
                          "([export] skinned = true); rename the pose", l->v[i].file);
    if (rc == 0 && l->n == 0)
        rc = e3g_fail(err, "nothing to export: no poses and no motions");
    if (rc != 0)
        poses_free(l);
    return rc;
}

/* A motion's betas and expression beyond the body model's components are dropped (AMASS fits
 * 16 betas); a pose file asking for more is an error of the body model's. */
static void fit_motions_to_body(pose_list *l, const e3g_body *body)
{
    int nb = body->shape_space, ne = body->n_shapedirs - body->shape_space;
    for (int i = 0; i < l->n; i++) {
        e3g_pose_params *p = &l->v[i].p;
        if (l->v[i].motion < 0)
            continue;
        p->n_betas = p->n_betas < nb ? p->n_betas : nb;
        p->n_expression = p->n_expression < ne ? p->n_expression : ne;
    }
}

/* ---- the run ------------------------------------------------------------------------------ */

typedef struct export_run {
    const export_settings *s;
    const char *out;
    const e3g_body *body;
    const e3g_dense *dense;
    const e3g_skin_volume *vol;
    const e3g_deformer *def;
    avatar_list avatars;
    pose_list poses;
    e3g_preview_box *boxes;   /* per pose */
    e3g_previewer *pv;
    e3g_preview_grid sheet;
    int sheet_tile;
    json_t *files;            /* names written, in order */
    double t_load, t_pose, t_write;
    int64_t posed;
} export_run;

/* The framing box of every pose: its posed body; a motion's frames share the union of theirs. */
static int frame_boxes(export_run *r, e3g_err *err)
{
    const pose_list *l = &r->poses;
    r->boxes = e3g_malloc((size_t)l->n * sizeof *r->boxes);
    e3g_preview_box *mb = e3g_malloc(((size_t)l->nmotions + 1) * sizeof *mb);
    for (int m = 0; m < l->nmotions; m++)
        e3g_preview_box_empty(&mb[m]);
    int rc = 0;
    for (int i = 0; i < l->n && rc == 0; i++) {
        e3g_preview_box_empty(&r->boxes[i]);
        e3g_preview_box *b = l->v[i].motion >= 0 ? &mb[l->v[i].motion] : &r->boxes[i];
        if (e3g_preview_box_add_pose(b, r->body, &l->v[i].p, err) != 0)
            rc = e3g_failwrap(err, "%s", l->v[i].file);
    }
    for (int i = 0; i < l->n && rc == 0; i++)
        if (l->v[i].motion >= 0)
            r->boxes[i] = mb[l->v[i].motion];
    free(mb);
    return rc;
}

static int write_preview(export_run *r, const e3g_gaussians *g, int ai, int pi, e3g_err *err)
{
    const export_settings *s = r->s;
    const export_pose *p = &r->poses.v[pi];
    const e3g_preview_box *box = &r->boxes[pi];
    int size = s->preview_size, rc = 0;
    char path[PATH_CAP + 2 * NAME_CAP];
    e3g_camera cam;
    float *rgb = e3g_malloc((size_t)size * size * 3 * sizeof *rgb);
    if (p->motion < 0 && (s->previews & PREVIEW_SHEET)) {
        rc = e3g_preview_camera(box, r->sheet_tile, 0.0, &cam, err);
        if (rc == 0)
            rc = e3g_preview_render(r->pv, &cam, g, rgb, err);
        if (rc == 0)
            e3g_preview_grid_put(&r->sheet, ai, pi, rgb);
    }
    if (rc == 0 && p->motion < 0 && (s->previews & PREVIEW_TURNTABLE)) {
        e3g_preview_grid strip;
        rc = e3g_preview_grid_init(&strip, 1, s->turntable_views, size, err);
        for (int v = 0; rc == 0 && v < s->turntable_views; v++) {
            double az = 2.0 * M_PI * v / s->turntable_views;
            rc = e3g_preview_camera(box, size, az, &cam, err);
            if (rc == 0)
                rc = e3g_preview_render(r->pv, &cam, g, rgb, err);
            if (rc == 0)
                e3g_preview_grid_put(&strip, 0, v, rgb);
        }
        snprintf(path, sizeof path, "%s/%s_%s_turntable.png", r->out, r->avatars.v[ai].name,
                 p->name);
        if (rc == 0 && (rc = e3g_preview_grid_save(&strip, path, err)) == 0)
            json_array_append_new(r->files, json_string(strrchr(path, '/') + 1));
        e3g_preview_grid_release(&strip);
    }
    if (rc == 0 && p->motion >= 0 && (s->previews & PREVIEW_FRAMES)) {
        e3g_preview_grid one;
        rc = e3g_preview_grid_init(&one, 1, 1, size, err);
        if (rc == 0)
            rc = e3g_preview_camera(box, size, 0.0, &cam, err);
        if (rc == 0)
            rc = e3g_preview_render(r->pv, &cam, g, one.px, err);
        snprintf(path, sizeof path, "%s/%s_%s.png", r->out, r->avatars.v[ai].name, p->name);
        if (rc == 0 && (rc = e3g_preview_grid_save(&one, path, err)) == 0)
            json_array_append_new(r->files, json_string(strrchr(path, '/') + 1));
        e3g_preview_grid_release(&one);
    }
    free(rgb);
    return rc;
}

/* Avatar ai in pose pi (prepared as dp): every format, then its previews. */
static int export_one(export_run *r, const e3g_deform_pose *dp, int ai, int pi, e3g_err *err)
{
    const export_avatar *av = &r->avatars.v[ai];
    const export_pose *p = &r->poses.v[pi];
    e3g_gaussians *g = NULL;
    double t0 = e3g_now();
    if (e3g_pose_avatar_prepared(r->def, av->a, dp, &g, err) != 0)
        return e3g_failwrap(err, "%s in %s", av->path, p->name);
    r->t_pose += e3g_now() - t0;
    r->posed++;
    int rc = 0;
    char path[PATH_CAP + 2 * NAME_CAP + 8];
    for (int f = 0; f < NFORMATS && rc == 0; f++) {
        if (!(r->s->formats & (1u << f)))
            continue;
        snprintf(path, sizeof path, "%s/%s_%s.%s", r->out, av->name, p->name,
                 export_formats[f].name);
        t0 = e3g_now();
        rc = export_formats[f].write(path, g, r->s, err);
        r->t_write += e3g_now() - t0;
        if (rc == 0)
            json_array_append_new(r->files, json_string(strrchr(path, '/') + 1));
    }
    if (rc == 0 && r->s->previews)
        rc = write_preview(r, g, ai, pi, err);
    e3g_gaussians_free(g);
    return rc;
}

#ifdef E3G_HAVE_GLB
/* Top-4 joints and weights of n rows of 55 dense weights (doubles or floats, one is NULL). */
static int top4(const double *wd, const float *wf, int64_t n, uint16_t **joints, float **weights,
                e3g_err *err)
{
    float *w = (float *)wf;
    if (wd) {
        w = e3g_malloc((size_t)n * E3G_NJOINTS * sizeof *w);
        for (int64_t i = 0; i < n * E3G_NJOINTS; i++)
            w[i] = (float)wd[i];
    }
    *joints = e3g_malloc((size_t)n * 4 * sizeof **joints);
    *weights = e3g_malloc((size_t)n * 4 * sizeof **weights);
    int rc = e3g_glb_top4(w, n, E3G_NJOINTS, *joints, *weights, err);
    if (wd)
        free(w);
    return rc;
}

/* out/<avatar>_skinned.glb: the avatar in the deformer's canonical pose (zero pose, flat hands,
 * no shape: the bind pose, joints at the template's rest joints) with a skin of the 55 joints
 * and, per Gaussian, the top 4 of the weights the deformation blends; with skinned_body the
 * dense body too. A runtime that skins these Gaussians (linear blend of the joints) does not
 * reproduce the shape and pose correctives, nor the covariance's blend M: the posed exports do. */
static int export_skinned(export_run *r, int ai, e3g_err *err)
{
    const export_avatar *av = &r->avatars.v[ai];
    const e3g_dense *dn = r->dense;
    int64_t n = av->a->n;
    e3g_pose_params p;
    e3g_pose_params_zero(&p);
    p.flat_hand_mean = 1;
    e3g_gaussians *g = NULL;
    if (e3g_pose_avatar(r->def, av->a, &p, &g, err) != 0)
        return e3g_failwrap(err, "%s: skinned export", av->path);
    float *w = e3g_malloc((size_t)n * E3G_NJOINTS * sizeof *w);
    e3g_pose_skin_weights(dn, r->vol, av->a, w);
    uint16_t *jo = NULL, *bj = NULL;
    float *wt = NULL, *bw = NULL, *bpos = NULL;
    uint32_t *bf = NULL;
    int parents[E3G_NJOINTS];
    float bind[E3G_NJOINTS * 16];
    for (int j = 0; j < E3G_NJOINTS; j++) {
        parents[j] = dn->parents[j];
        float *m = bind + 16 * j;
        memset(m, 0, 16 * sizeof *m);
        m[0] = m[5] = m[10] = m[15] = 1;
        for (int k = 0; k < 3; k++)
            m[4 * k + 3] = (float)dn->joints_template[3 * j + k];
    }
    e3g_glb_skin sk = {.n_joints = E3G_NJOINTS, .parents = parents, .bind_world = bind,
                       .joint_names = e3g_joint_names};
    int rc = top4(NULL, w, n, &jo, &wt, err);
    sk.joints = jo, sk.weights = wt;
    if (rc == 0 && r->s->skinned_body) {
        bpos = e3g_malloc((size_t)dn->nv * 3 * sizeof *bpos);
        bf = e3g_malloc((size_t)dn->nf * 3 * sizeof *bf);
        for (int64_t i = 0; i < (int64_t)dn->nv * 3; i++)
            bpos[i] = (float)dn->vertices[i];
        for (int64_t i = 0; i < (int64_t)dn->nf * 3; i++)
            bf[i] = (uint32_t)dn->faces[i];
        rc = top4(dn->weights, NULL, dn->nv, &bj, &bw, err);
        sk.body_nv = dn->nv, sk.body_nf = dn->nf, sk.body_pos = bpos, sk.body_faces = bf;
        sk.body_joints = bj, sk.body_weights = bw;
    }
    e3g_glb_options o;
    if (rc == 0)
        rc = glb_options(r->s, &o, err);
    char path[PATH_CAP + NAME_CAP + 16];
    snprintf(path, sizeof path, "%s/%s_skinned.glb", r->out, av->name);
    if (rc == 0) {
        o.skin = &sk;
        double t0 = e3g_now();
        rc = e3g_glb_save(path, g, &o, err);
        r->t_write += e3g_now() - t0;
    }
    if (rc == 0)
        json_array_append_new(r->files, json_string(strrchr(path, '/') + 1));
    free(w), free(jo), free(wt), free(bj), free(bw), free(bpos), free(bf);
    e3g_gaussians_free(g);
    return rc;
}
#endif

static json_t *manifest(const export_run *r)
{
    const export_settings *s = r->s;
    json_t *root = json_object(), *av = json_array(), *po = json_array(), *fm = json_array();
    json_object_set_new(root, "version", json_string(EXPORT_VERSION));
    json_object_set_new(root, "gaussians", json_integer(e3g_deformer_count(r->def)));
    for (int i = 0; i < r->avatars.n; i++) {
        json_t *o = json_object();
        json_object_set_new(o, "name", json_string(r->avatars.v[i].name));
        json_object_set_new(o, "file", json_string(r->avatars.v[i].path));
        json_array_append_new(av, o);
    }
    for (int i = 0; i < r->poses.n; i++) {
        const export_pose *p = &r->poses.v[i];
        json_t *o = json_object();
        json_object_set_new(o, "name", json_string(p->name));
        json_object_set_new(o, "file", json_string(p->file));
        if (p->frame >= 0) {
            json_object_set_new(o, "frame", json_integer(p->frame));
            double fps = r->poses.fps[p->motion];
            json_object_set_new(o, "fps", fps > 0 ? json_real(fps / (double)s->frames.step)
                                                  : json_null());
        }
        json_array_append_new(po, o);
    }
    for (int f = 0; f < NFORMATS; f++)
        if (s->formats & (1u << f))
            json_array_append_new(fm, json_string(export_formats[f].name));
    json_object_set_new(root, "avatars", av);
    json_object_set_new(root, "poses", po);
    json_object_set_new(root, "formats", fm);
    json_object_set_new(root, "compression", json_string(s->compression));
    json_object_set_new(root, "preview_size", json_integer(s->preview_size));
    json_object_set_new(root, "skinned", json_boolean(s->skinned));
    json_object_set_new(root, "files", json_incref(r->files));
    return root;
}

static int run_export(export_run *r, e3g_err *err)
{
    const export_settings *s = r->s;
    if (e3g_mkdirs(r->out, err) != 0)
        return -1;
    int nstatic = r->poses.nstatic, rc = 0;
    if ((s->previews & PREVIEW_SHEET) && nstatic > 0) {
        int64_t cells = (int64_t)r->avatars.n * nstatic;
        int tile = s->preview_size;
        while (tile > 64 && cells * tile * tile > SHEET_MAX_PIXELS)
            tile /= 2;
        r->sheet_tile = tile;
        if (e3g_preview_grid_init(&r->sheet, r->avatars.n, nstatic, tile, err) != 0)
            return -1;
    }
    for (int pi = 0; pi < r->poses.n && rc == 0; pi++) {
        e3g_deform_pose dp;
        if (e3g_deform_pose_prepare(r->def, &r->poses.v[pi].p, &dp, err) != 0)
            return e3g_failwrap(err, "%s", r->poses.v[pi].file);
        for (int ai = 0; ai < r->avatars.n && rc == 0; ai++)
            rc = export_one(r, &dp, ai, pi, err);
        e3g_deform_pose_release(&dp);
    }
#ifdef E3G_HAVE_GLB
    for (int ai = 0; s->skinned && ai < r->avatars.n && rc == 0; ai++)
        rc = export_skinned(r, ai, err);
#endif
    char path[PATH_CAP + 32];
    if (rc == 0 && r->sheet.px) {
        snprintf(path, sizeof path, "%s/contact_sheet.png", r->out);
        if ((rc = e3g_preview_grid_save(&r->sheet, path, err)) == 0)
            json_array_append_new(r->files, json_string("contact_sheet.png"));
    }
    if (rc == 0) {
        snprintf(path, sizeof path, "%s/export.json", r->out);
        json_t *m = manifest(r);
        rc = e3g_json_write_atomic(path, m, JSON_INDENT(1) | JSON_PRESERVE_ORDER, err);
        json_decref(m);
    }
    return rc;
}

static void report(const export_run *r, double total)
{
    printf("export: %lld posed avatars (%d avatars x %d poses), %zu files in %.2f s: loading "
           "%.2f s, posing %.2f s (%.1f ms each, %lld Gaussians), writing %.2f s\n",
           (long long)r->posed, r->avatars.n, r->poses.n, json_array_size(r->files), total,
           r->t_load, r->t_pose,
           r->posed ? 1e3 * r->t_pose / (double)r->posed : 0.0,
           (long long)e3g_deformer_count(r->def), r->t_write);
    int64_t renders;
    double sec;
    e3g_preview_stats(r->pv, &renders, &sec);
    if (renders > 0)
        printf("preview: %lld renders in %.2f s: %.1f frames/s (rasterizer only, up to %dx%d, "
               "%d threads)\n", (long long)renders, sec, sec > 0 ? (double)renders / sec : 0.0,
               r->s->preview_size, r->s->preview_size, e3g_threads_get());
    fflush(stdout);
}

int main(int argc, char **argv)
{
    e3g_log_set_program("e3g-export");
    export_args a;
    int rc = parse_args(argc, argv, &a);
    if (rc >= 0)
        return rc;
    e3g_err err = {{0}};
    e3g_config *cfg = NULL;
    if (a.config && e3g_config_load(a.config, &cfg, &err))
        return runtime_error(&err);
    export_settings s;
    if ((rc = settings_from(cfg, &a, &s, &err)) >= 0) {
        e3g_config_free(cfg);
        return rc;
    }
    e3g_body *body = NULL;
    e3g_dense *dense = NULL;
    e3g_skin_volume *vol = NULL;
    e3g_deformer *def = NULL;
    e3g_hash128 hash;
    export_run r = {.s = &s, .out = a.out};
    double t0 = e3g_now();
    rc = -1;
    /* Everything is loaded and checked before the first file is written; the small inputs
     * first, so that their errors come before the body model's seconds of loading. */
    if (load_poses(&s, &r.poses, &err) != 0 || e3g_hash_file(a.anchors, &hash, &err) != 0 ||
        avatars_select(&a, s.avatars, &r.avatars, &err) != 0)
        goto done;
    for (int i = 0; i < r.avatars.n; i++)
        if (e3g_avatar_load(r.avatars.v[i].path, &hash, 0, &r.avatars.v[i].a, &err) != 0)
            goto done;
    if (e3g_body_load(a.model, &body, &err) || e3g_dense_load(a.dense, &dense, &err) ||
        e3g_skin_volume_load(a.volume, &vol, &err))
        goto done;
    if (!(def = e3g_deformer_new(body, dense, vol, NULL, &err)))
        goto done;
    for (int i = 0; i < r.avatars.n; i++)
        if (r.avatars.v[i].a->n != e3g_deformer_count(def)) {
            e3g_fail(&err, "%s: %lld Gaussians, expected %lld (one per triangle of %s)",
                     r.avatars.v[i].path, (long long)r.avatars.v[i].a->n,
                     (long long)e3g_deformer_count(def), a.dense);
            goto done;
        }
    fit_motions_to_body(&r.poses, body);
    r.body = body, r.dense = dense, r.vol = vol, r.def = def;
    if (frame_boxes(&r, &err) != 0)
        goto done;
    r.t_load = e3g_now() - t0;
    r.pv = e3g_previewer_new();
    r.files = json_array();
    e3g_info("%d avatars x %d poses (%d pose files, %d motion frames), %lld Gaussians each -> "
             "%s", r.avatars.n, r.poses.n, r.poses.nstatic, r.poses.n - r.poses.nstatic,
             (long long)e3g_deformer_count(def), a.out);
    rc = run_export(&r, &err);
    if (rc == 0)
        report(&r, e3g_now() - t0);
done:
    json_decref(r.files);
    e3g_previewer_free(r.pv);
    e3g_preview_grid_release(&r.sheet);
    free(r.boxes);
    poses_free(&r.poses);
    avatars_free(&r.avatars);
    e3g_deformer_free(def);
    e3g_skin_volume_free(vol);
    e3g_dense_free(dense);
    e3g_body_free(body);
    e3g_config_free(cfg);
    return rc ? runtime_error(&err) : 0;
}

/* views_main.c — the `e3g-views` program (stage "views"): renders every identity of a scans
 * folder (or this process's shard of them) from the fixed camera rig into views/<id>/, then the
 * contact sheet when it handled the whole batch. A bad scan is reported by name and skipped; the
 * run then exits 1 listing the failures. Thin: arguments over the [views] config section in,
 * library calls (views.h, contact_sheet.h), artifacts out. Usage errors exit 2. */
#include "cli.h"
#include "config.h"
#include "contact_sheet.h"
#include "fsutil.h"
#include "log.h"
#include "threads.h"
#include "views.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

/* Bump the suffix whenever the output for the same inputs changes: the driver hashes this
 * string into the stage stamp. */
#define VIEWS_VERSION "e3g-views " E3G_VERSION " (views-1)"

typedef struct views_args {
    const char *config, *scans, *out, *ids, *shard;
    const char *azimuths, *elevations, *resolution, *shading; /* as given; parsed later */
    int antialias;   /* -1: not given */
    int sheet_only;
} views_args;

static void usage(FILE *fp)
{
    fputs("usage: e3g-views [--config CFG] --scans DIR --out DIR [--ids A,B,...] [--shard K/N]\n"
          "                 [--azimuths N] [--elevations N] [--resolution N]\n"
          "                 [--shading unlit|lambert] [--antialias | --no-antialias]\n"
          "       e3g-views [--config CFG] --out DIR --contact-sheet-only\n"
          "       e3g-views --version | --help\n"
          "\n"
          "Stage 'views': renders each identity DIR/<id>/{mesh.obj, its texture, smplx.json} by\n"
          "Embree ray casting from azimuths x elevations cameras (distance 10, looking at the\n"
          "origin, focal 5000 px at 1024^2 scaled with the resolution) into\n"
          "OUT/<id>/<aa>_<e>.png (RGBA over white) and OUT/<id>/cameras.json, and\n"
          "OUT/contact_sheet.png when it rendered the whole batch. Command-line values override\n"
          "the [views] keys of CFG.\n"
          "Shards: --shard K/N renders the identities i (sorted by name) with i mod N = K; without\n"
          "it the shard comes from OMPI_COMM_WORLD_RANK/SIZE, PMI_RANK/SIZE or\n"
          "SLURM_ARRAY_TASK_ID/COUNT, so `mpirun -n 8 e3g-views ...` splits the batch. A sharded\n"
          "run makes no contact sheet: run --contact-sheet-only once all shards are done.\n"
          "A scan that fails is reported by name and skipped; the exit status is then 1.\n"
          "Threads: E3G_THREADS (default: all CPUs, divided among the shards of --shard K/N);\n"
          "output is the same for any count.\n",
          fp);
}

static const e3g_cli_info cli = {"e3g-views", VIEWS_VERSION, usage, 0};

/* Returns -1 to continue, else an exit code (0 for --help / --version). */
static int parse_args(int argc, char **argv, views_args *a)
{
    memset(a, 0, sizeof *a);
    a->antialias = -1;
    const e3g_cli_opt opts[] = {
        {"--config", E3G_CLI_VALUE, .value = &a->config},
        {"--scans", E3G_CLI_VALUE, .value = &a->scans},
        {"--out", E3G_CLI_VALUE, .value = &a->out},
        {"--ids", E3G_CLI_VALUE, .value = &a->ids},
        {"--shard", E3G_CLI_VALUE, .value = &a->shard},
        {"--azimuths", E3G_CLI_VALUE, .value = &a->azimuths},
        {"--elevations", E3G_CLI_VALUE, .value = &a->elevations},
        {"--resolution", E3G_CLI_VALUE, .value = &a->resolution},
        {"--shading", E3G_CLI_VALUE, .value = &a->shading},
        {"--antialias", E3G_CLI_FLAG, .flag = &a->antialias, .set = 1},
        {"--no-antialias", E3G_CLI_FLAG, .flag = &a->antialias, .set = 0},
        {"--contact-sheet-only", E3G_CLI_FLAG, .flag = &a->sheet_only, .set = 1},
        {0},
    };
    int rc = e3g_cli_parse(argc, argv, opts, &cli);
    if (rc >= 0)
        return rc;
    if (!a->out)
        return e3g_cli_usage_error(&cli, "--out DIR is required");
    if (!a->scans && !a->sheet_only)
        return e3g_cli_usage_error(&cli, "--scans DIR is required");
    return -1;
}

/* Options from the config (or the schema defaults), then the command line over them, plus the
 * contact sheet's. Returns -1 to go on, else an exit code. */
static int resolve_opts(const views_args *a, e3g_views_opts *o, e3g_sheet_opts *so)
{
    e3g_config *cfg = NULL;
    e3g_err err;
    int rc = a->config ? e3g_config_load(a->config, &cfg, &err)
                       : e3g_config_parse("", "(defaults)", &cfg, &err);
    if (rc != 0) {
        fprintf(stderr, "e3g-views: %s\n", err.msg);
        return 1;
    }
    e3g_views_opts_from_config(cfg, o);
    e3g_sheet_opts_default(so);
    so->max_identities = (int)e3g_config_int(cfg, "views", "sheet_identities");
    so->columns = (int)e3g_config_int(cfg, "views", "sheet_views");
    e3g_config_free(cfg);
    if (a->azimuths && (rc = e3g_cli_key_int(&cli, "--azimuths", a->azimuths, "views",
                                             "azimuths", &o->azimuths)))
        return rc;
    if (a->elevations && (rc = e3g_cli_key_int(&cli, "--elevations", a->elevations, "views",
                                               "elevations", &o->elevations)))
        return rc;
    if (a->resolution && (rc = e3g_cli_key_int(&cli, "--resolution", a->resolution, "views",
                                               "resolution", &o->resolution)))
        return rc;
    if (a->shading) {
        if (strcmp(a->shading, "unlit") && strcmp(a->shading, "lambert"))
            return e3g_cli_usage_error(&cli, "--shading: expected unlit or lambert, got '%s'",
                                       a->shading);
        o->shading = a->shading[0] == 'l' ? E3G_VIEWS_LAMBERT : E3G_VIEWS_UNLIT;
    }
    if (a->antialias >= 0)
        o->antialias = a->antialias;
    return -1;
}

/* --ids "a,b,c" into a list (empty names rejected). */
static int split_ids(const char *s, char ***ids, int *n)
{
    int cnt = 1;
    for (const char *p = s; *p; p++)
        cnt += *p == ',';
    char **v = e3g_calloc((size_t)cnt, sizeof *v);
    const char *p = s;
    for (int i = 0; i < cnt; i++) {
        size_t len = strcspn(p, ",");
        if (len == 0 || memchr(p, '/', len)) {
            e3g_free_names(v, i);
            return -1;
        }
        v[i] = e3g_malloc(len + 1);
        memcpy(v[i], p, len);
        v[i][len] = '\0';
        p += len + 1;
    }
    *ids = v;
    *n = cnt;
    return 0;
}

/* This process's shard: --shard, else the launcher's environment, else 0/1. */
static int pick_shard(const views_args *a, int *k, int *n)
{
    e3g_err err;
    *k = 0;
    *n = 1;
    if (a->shard) {
        if (e3g_views_shard_parse(a->shard, k, n, &err) != 0)
            return e3g_cli_usage_error(&cli, "%s", err.msg);
        /* --shard comes from the driver's -j N: N shards share this machine, so unless the user
         * chose E3G_THREADS each takes its share of the CPUs (results do not depend on it). */
        const char *env = getenv("E3G_THREADS");
        long cpus = sysconf(_SC_NPROCESSORS_ONLN);
        if ((!env || !*env) && *n > 1 && cpus > 0)
            e3g_threads_set(cpus / *n > 1 ? (int)(cpus / *n) : 1);
        return -1;
    }
    const char *src = NULL;
    int rc = e3g_views_shard_from_env(k, n, &src, &err);
    if (rc < 0) {
        fprintf(stderr, "e3g-views: %s\n", err.msg);
        return 1;
    }
    if (rc > 0)
        e3g_info("shard %d/%d from %s", *k, *n, src);
    return -1;
}

static int make_sheet(const char *out, const e3g_views_opts *o, const e3g_sheet_opts *so)
{
    if (so->max_identities == 0)
        return 0;
    char **ids = NULL;
    int n = 0;
    e3g_err err;
    char path[4200];
    snprintf(path, sizeof path, "%s/contact_sheet.png", out);
    int rc = e3g_views_list_ids(out, &ids, &n, &err);
    if (rc == 0 && n == 0) {
        e3g_info("no rendered identities in %s: no contact sheet", out);
    } else if (rc == 0) {
        rc = e3g_contact_sheet(out, ids, n, o, so, path, &err);
        if (rc == 0)
            e3g_info("wrote %s", path);
    }
    if (rc != 0)
        fprintf(stderr, "e3g-views: %s\n", err.msg);
    e3g_free_names(ids, n);
    return rc == 0 ? 0 : 1;
}

/* Renders this shard's identities; failures are collected, not fatal. Returns the exit code. */
static int render_batch(const views_args *a, const e3g_views_opts *o, char **ids, int n, int k,
                        int nshards)
{
    e3g_err err;
    if (e3g_mkdirs(a->out, &err) != 0) {
        fprintf(stderr, "e3g-views: %s\n", err.msg);
        return 1;
    }
    e3g_views_renderer *r = e3g_views_renderer_new(&err);
    if (!r) {
        fprintf(stderr, "e3g-views: %s\n", err.msg);
        return 1;
    }
    int mine = 0, failed = 0;
    for (int i = 0; i < n; i++)
        mine += e3g_views_shard_owns(i, k, nshards);
    e3g_info("%d identities of %d (shard %d/%d), %d views each at %d px", mine, n, k, nshards,
             o->azimuths * o->elevations, o->resolution);
    char failures[1024] = "";
    e3g_progress *pg = e3g_progress_begin("identities", mine);
    for (int i = 0; i < n; i++) {
        if (!e3g_views_shard_owns(i, k, nshards))
            continue;
        char dir[4200];
        snprintf(dir, sizeof dir, "%s/%s", a->scans, ids[i]);
        if (e3g_views_identity(r, dir, ids[i], a->out, o, NULL, &err) != 0) {
            e3g_error("%s (skipped)", err.msg);
            size_t len = strlen(failures);
            snprintf(failures + len, sizeof failures - len, "%s%s", failed ? ", " : "", ids[i]);
            failed++;
        }
        e3g_progress_add(pg, 1);
    }
    e3g_progress_end(pg);
    e3g_views_renderer_free(r);
    if (failed) {
        fprintf(stderr, "e3g-views: %d of %d identities failed: %s\n", failed, mine, failures);
        return 1;
    }
    return 0;
}

int main(int argc, char **argv)
{
    e3g_log_set_program("e3g-views");
    views_args a;
    int rc = parse_args(argc, argv, &a);
    if (rc >= 0)
        return rc;
    e3g_views_opts o;
    e3g_sheet_opts so;
    if ((rc = resolve_opts(&a, &o, &so)) >= 0)
        return rc;
    if (a.sheet_only)
        return make_sheet(a.out, &o, &so);
    int k, nshards;
    if ((rc = pick_shard(&a, &k, &nshards)) >= 0)
        return rc;
    char **ids = NULL;
    int n = 0;
    e3g_err err;
    if (a.ids) {
        if (split_ids(a.ids, &ids, &n) != 0)
            return e3g_cli_usage_error(&cli,
                                       "--ids: expected comma-separated folder names, got '%s'",
                                       a.ids);
    } else if (e3g_views_list_ids(a.scans, &ids, &n, &err) != 0) {
        fprintf(stderr, "e3g-views: %s\n", err.msg);
        return 1;
    }
    rc = render_batch(&a, &o, ids, n, k, nshards);
    e3g_free_names(ids, n);
    /* The sheet needs every identity: only a run that had them all makes it. */
    if (rc == 0 && nshards == 1 && !a.ids)
        rc = make_sheet(a.out, &o, &so);
    return rc;
}

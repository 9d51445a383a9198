/* bake_main.c — the `e3g-bake` program (stage "bake"): reads subdiv/dense.npz and writes
 * bake/anchors.npz (core/body/anchors.h), bake/skin_volume.npz (core/body/skin_volume.h) and
 * bake/uvmap.npz (core/body/uvmap.h); the layouts live in those headers. Thin: options
 * (command line over the [bake] section of --config), library calls, artifacts out. The three
 * files are all written under temporary names first and renamed into place only when all
 * succeeded. Usage errors exit 2, runtime errors exit 1 with "e3g-bake: <message>". */
#include "cli.h"
#include "config.h"
#include "embree_device.h"
#include "fsutil.h"
#include "log.h"
#include "scales.h"
#include "anchors.h"
#include "dense.h"
#include "skinning.h"
#include "uvmap_bake.h"
#include "volume_bake.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

/* Bump the suffix whenever the output for the same inputs changes: the driver hashes this
 * string into the stage stamp. */
#define BAKE_VERSION "e3g-bake " E3G_VERSION " (bake-1)"

#define NOUT 3

typedef struct bake_args {
    const char *config, *dense, *out_dir;
    const char *out[NOUT];                   /* anchors, volume, uvmap: explicit paths */
    const char *uv_size, *volume, *knn;      /* as given; parsed later */
} bake_args;

static const char *const out_names[NOUT] = {"anchors.npz", "skin_volume.npz", "uvmap.npz"};

typedef struct bake_opts {
    int uv_size;
    e3g_volume_opts vol;
} bake_opts;

static void usage(FILE *fp)
{
    fputs("usage: e3g-bake [--config CFG] --dense DENSE.npz (--out-dir DIR | --anchors A.npz\n"
          "                --volume-out V.npz --uvmap U.npz) [--uv-size N] [--volume D,H,W]\n"
          "                [--knn K]\n"
          "       e3g-bake --version | --help\n"
          "\n"
          "Stage 'bake': from the dense template writes\n"
          "  anchors.npz      per Gaussian (= dense triangle): position, uv, frame, part, face,\n"
          "                   weights (skinning: volume for body, triangle for face/hands), scale\n"
          "                   (RMS distance to the 3 nearest other anchors)\n"
          "  skin_volume.npz  weights (D,H,W,55) over the canonical box, bbox_min, bbox_max\n"
          "  uvmap.npz        face, bary, position, covered for each texel of an N x N UV map\n"
          "--out-dir DIR names all three inside DIR; per-file options override it. Command-line\n"
          "values override the [bake] keys of CFG (uv_size, volume_d/h/w, knn, dist_min,\n"
          "dist_max, bbox_scale). Threads: E3G_THREADS; output is the same for any count.\n",
          fp);
}

static const e3g_cli_info cli = {"e3g-bake", BAKE_VERSION, usage, 0};

static int runtime_error(const e3g_err *err)
{
    fprintf(stderr, "e3g-bake: %s\n", err->msg);
    return 1;
}

/* Returns -1 to continue, else an exit code (0 for --help / --version). */
static int parse_args(int argc, char **argv, bake_args *a)
{
    memset(a, 0, sizeof *a);
    const e3g_cli_opt opts[] = {
        {"--config", E3G_CLI_VALUE, .value = &a->config},
        {"--dense", E3G_CLI_VALUE, .value = &a->dense},
        {"--out-dir", E3G_CLI_VALUE, .value = &a->out_dir},
        {"--anchors", E3G_CLI_VALUE, .value = &a->out[0]},
        {"--volume-out", E3G_CLI_VALUE, .value = &a->out[1]},
        {"--uvmap", E3G_CLI_VALUE, .value = &a->out[2]},
        {"--uv-size", E3G_CLI_VALUE, .value = &a->uv_size},
        {"--volume", E3G_CLI_VALUE, .value = &a->volume},
        {"--knn", E3G_CLI_VALUE, .value = &a->knn},
        {0},
    };
    return e3g_cli_parse(argc, argv, opts, &cli);
}

/* "D,H,W", each in its schema range (volume_d, volume_h, volume_w). */
static int parse_grid(const char *s, e3g_volume_opts *o)
{
    static const char *const keys[3] = {"volume_d", "volume_h", "volume_w"};
    int v[3];
    char buf[64];
    snprintf(buf, sizeof buf, "%s", s);
    char *save = NULL, *tok = strtok_r(buf, ",", &save);
    for (int i = 0; i < 3; i++, tok = strtok_r(NULL, ",", &save)) {
        const e3g_cfg_key *k = e3g_schema_key("bake", keys[i]);
        if (!tok || e3g_cli_int(tok, (long)k->min, (long)k->max, &v[i])) return -1;
    }
    if (tok) return -1;
    o->d = v[0];
    o->h = v[1];
    o->w = v[2];
    return 0;
}

/* The usage error of a bad --volume, with the schema's ranges. */
static int grid_error(const char *s)
{
    const e3g_cfg_key *d = e3g_schema_key("bake", "volume_d"), *h = e3g_schema_key("bake", "volume_h"),
                      *w = e3g_schema_key("bake", "volume_w");
    return e3g_cli_usage_error(&cli, "--volume '%s': expected D,H,W with D %ld..%ld, H %ld..%ld, "
                               "W %ld..%ld", s, (long)d->min, (long)d->max, (long)h->min,
                               (long)h->max, (long)w->min, (long)w->max);
}

static void opts_from_config(const e3g_config *c, bake_opts *o)
{
    o->uv_size = (int)e3g_config_int(c, "bake", "uv_size");
    o->vol.d = (int)e3g_config_int(c, "bake", "volume_d");
    o->vol.h = (int)e3g_config_int(c, "bake", "volume_h");
    o->vol.w = (int)e3g_config_int(c, "bake", "volume_w");
    o->vol.k = (int)e3g_config_int(c, "bake", "knn");
    o->vol.dist_min = e3g_config_float(c, "bake", "dist_min");
    o->vol.dist_max = e3g_config_float(c, "bake", "dist_max");
    o->vol.bbox_scale = e3g_config_float(c, "bake", "bbox_scale");
}

/* Options from the config (or, without one, the schema's defaults), then the command line over
 * them, in the schema's ranges. Returns -1 to go on, else an exit code. */
static int resolve_options(const bake_args *a, bake_opts *o)
{
    e3g_config *c = NULL;
    if (a->config) {
        e3g_err err = {{0}};
        if (e3g_config_load(a->config, &c, &err)) return runtime_error(&err);
    }
    e3g_volume_opts_default(&o->vol);
    o->vol.progress = 1;
    opts_from_config(c, o); /* c == NULL: the defaults */
    e3g_config_free(c);
    int rc;
    if (a->uv_size &&
        (rc = e3g_cli_key_int(&cli, "--uv-size", a->uv_size, "bake", "uv_size", &o->uv_size)))
        return rc;
    if (a->volume && parse_grid(a->volume, &o->vol))
        return grid_error(a->volume);
    if (a->knn && (rc = e3g_cli_key_int(&cli, "--knn", a->knn, "bake", "knn", &o->vol.k)))
        return rc;
    return -1;
}

/* The anchors of d with their skinning weights and initial scales. */
static int bake_anchors(const e3g_dense *d, const e3g_skin_volume *vol, e3g_embree *dev,
                        e3g_anchors **out, e3g_err *err)
{
    int64_t m = d->nf;
    e3g_anchors *a = e3g_anchors_alloc(d->nf);
    memcpy(a->position, d->anchor_position, (size_t)m * 3 * sizeof *a->position);
    memcpy(a->uv, d->anchor_uv, (size_t)m * 2 * sizeof *a->uv);
    memcpy(a->frame, d->anchor_frame, (size_t)m * 9 * sizeof *a->frame);
    memcpy(a->part, d->anchor_part, (size_t)m * sizeof *a->part);
    memcpy(a->face, d->anchor_face, (size_t)m * sizeof *a->face);
    if (e3g_skin_weights(vol, d->anchor_position, d->anchor_part, d->anchor_weights, m,
                         a->weights, err) ||
        e3g_initial_scales(dev, d->anchor_position, m, a->scale, err)) {
        e3g_anchors_free(a);
        return -1;
    }
    *out = a;
    return 0;
}

/* The three artifacts, in memory. */
typedef struct bake_out {
    e3g_anchors *anchors;
    e3g_skin_volume *volume;
    e3g_uvmap *uvmap;
} bake_out;

static void bake_out_free(bake_out *b)
{
    e3g_anchors_free(b->anchors);
    e3g_skin_volume_free(b->volume);
    e3g_uvmap_free(b->uvmap);
}

static int bake_all(const e3g_dense *d, const bake_opts *o, bake_out *b, e3g_err *err)
{
    e3g_embree *dev = e3g_embree_new(err);
    if (!dev) return -1;
    double t = e3g_now();
    int rc = e3g_volume_bake(dev, d->vertices, d->weights, d->nv, &o->vol, &b->volume, err);
    if (rc == 0) {
        e3g_info("skinning volume %dx%dx%d, K = %d: %.2f s", o->vol.d, o->vol.h, o->vol.w,
                 o->vol.k, e3g_now() - t);
        t = e3g_now();
        rc = bake_anchors(d, b->volume, dev, &b->anchors, err);
    }
    if (rc == 0) {
        e3g_info("anchors: %d skinning weights and initial scales: %.2f s", d->nf,
                 e3g_now() - t);
        t = e3g_now();
        rc = e3g_uvmap_bake(dev, d, o->uv_size, o->uv_size, 1, &b->uvmap, err);
    }
    if (rc == 0)
        e3g_info("uv map %dx%d: %.2f s", o->uv_size, o->uv_size, e3g_now() - t);
    e3g_embree_free(dev);
    return rc;
}

/* Output i of b saved (atomically) at path. */
static int save_one(const bake_out *b, int i, const char *path, e3g_err *err)
{
    if (i == 0) return e3g_anchors_save(b->anchors, path, err);
    if (i == 1) return e3g_skin_volume_save(b->volume, path, err);
    return e3g_uvmap_save(b->uvmap, path, err);
}

/* Saves every file under "<path>.new.<pid>" (each atomically), then renames all into place; on
 * any failure removes what it wrote, so no partial set is left. */
static int save_all(const bake_out *b, char path[NOUT][4096], e3g_err *err)
{
    char tmp[NOUT][4200];
    int done = 0, rc = 0;
    for (; done < NOUT; done++) {
        snprintf(tmp[done], sizeof tmp[done], "%s.new.%ld", path[done], (long)getpid());
        if (save_one(b, done, tmp[done], err)) {
            rc = -1;
            break;
        }
    }
    for (int i = 0; rc == 0 && i < NOUT; i++)
        if (rename(tmp[i], path[i]) != 0)
            rc = e3g_fail(err, "%s: cannot rename into place: %s", path[i], strerror(errno));
    if (rc)
        for (int i = 0; i < done; i++)
            unlink(tmp[i]);
    return rc;
}

static int output_paths(const bake_args *a, char path[NOUT][4096])
{
    for (int i = 0; i < NOUT; i++) {
        if (a->out[i])
            snprintf(path[i], 4096, "%s", a->out[i]);
        else if (a->out_dir)
            snprintf(path[i], 4096, "%s/%s", a->out_dir, out_names[i]);
        else
            return -1;
    }
    return 0;
}

int main(int argc, char **argv)
{
    e3g_log_set_program("e3g-bake");
    bake_args a;
    int rc = parse_args(argc, argv, &a);
    if (rc >= 0) return rc;
    char path[NOUT][4096];
    if (!a.dense) return e3g_cli_usage_error(&cli, "--dense is required");
    if (output_paths(&a, path))
        return e3g_cli_usage_error(&cli,
                                   "--out-dir, or all of --anchors, --volume-out and --uvmap, "
                                   "are required");
    bake_opts o;
    rc = resolve_options(&a, &o);
    if (rc >= 0) return rc;

    e3g_err err = {{0}};
    e3g_dense *d = NULL;
    double t0 = e3g_now();
    if (e3g_dense_load(a.dense, &d, &err)) return runtime_error(&err);
    e3g_info("%s: %d vertices, %d anchors", a.dense, d->nv, d->nf);
    bake_out b = {NULL, NULL, NULL};
    rc = bake_all(d, &o, &b, &err);
    for (int i = 0; rc == 0 && i < NOUT; i++)
        rc = e3g_mkdirs_for(path[i], &err);
    if (rc == 0)
        rc = save_all(&b, path, &err);
    if (rc == 0)
        e3g_info("wrote %s, %s, %s (%.2f s)", path[0], path[1], path[2], e3g_now() - t0);
    bake_out_free(&b);
    e3g_dense_free(d);
    return rc ? runtime_error(&err) : 0;
}

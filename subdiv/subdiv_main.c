/* subdiv_main.c — the `e3g-subdiv` program (stage "subdiv"): reads body/model.npz, subdivides it
 * with OpenSubdiv (linear midpoint split or Loop), refines every per-vertex quantity, computes one
 * anchor per dense triangle, and writes subdiv/dense.npz atomically (layout in dense.h).
 * Thin: arguments (command line over the [subdiv] section of --config) in, library calls, artifact
 * out. Usage errors exit 2, runtime errors exit 1 with "e3g-subdiv: <message>". */
#include "body.h"
#include "cli.h"
#include "config.h"
#include "dense_build.h"
#include "log.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Bump the suffix whenever the output for the same inputs changes: the driver hashes this
 * string into the stage stamp. */
#define SUBDIV_VERSION "e3g-subdiv " E3G_VERSION " (subdiv-1)"


typedef struct subdiv_args {
    const char *config, *model, *out;
    const char *level, *scheme, *num_betas, *num_expression; /* as given; parsed later */
    int posedirs;                                              /* -1: not given */
} subdiv_args;

static void usage(FILE *fp)
{
    fputs("usage: e3g-subdiv [--config CFG] --model MODEL.npz --out DENSE.npz [--level N]\n"
          "                  [--scheme linear|loop] [--num-betas N] [--num-expression N]\n"
          "                  [--posedirs | --no-posedirs]\n"
          "       e3g-subdiv --version | --help\n"
          "\n"
          "Stage 'subdiv': subdivides the body model N times (0..4; each level splits every\n"
          "triangle into 4) with OpenSubdiv, 'linear' (exact midpoints, the default) or 'loop'\n"
          "(smooth); refines the template, the first num_betas shape and num_expression\n"
          "expression blendshapes, posedirs, skinning weights, part labels and face-varying UVs\n"
          "with the same stencils; and adds one anchor per dense triangle (centroid, UV centroid,\n"
          "tangent frame, part, averaged weights and blendshapes). Command-line values override\n"
          "the [subdiv] keys of CFG (level, scheme, num_betas, num_expression, posedirs).\n"
          "Threads: E3G_THREADS (default: all CPUs); output is the same for any count.\n",
          fp);
}

static const e3g_cli_info cli = {"e3g-subdiv", SUBDIV_VERSION, usage, 0};

static int runtime_error(const e3g_err *err)
{
    fprintf(stderr, "e3g-subdiv: %s\n", err->msg);
    return 1;
}

/* Returns -1 to continue, else an exit code (0 for --help / --version). */
static int parse_args(int argc, char **argv, subdiv_args *a)
{
    memset(a, 0, sizeof *a);
    a->posedirs = -1;
    const e3g_cli_opt opts[] = {
        {"--config", E3G_CLI_VALUE, .value = &a->config},
        {"--model", E3G_CLI_VALUE, .value = &a->model},
        {"--out", E3G_CLI_VALUE, .value = &a->out},
        {"--level", E3G_CLI_VALUE, .value = &a->level},
        {"--scheme", E3G_CLI_VALUE, .value = &a->scheme},
        {"--num-betas", E3G_CLI_VALUE, .value = &a->num_betas},
        {"--num-expression", E3G_CLI_VALUE, .value = &a->num_expression},
        {"--posedirs", E3G_CLI_FLAG, .flag = &a->posedirs, .set = 1},
        {"--no-posedirs", E3G_CLI_FLAG, .flag = &a->posedirs, .set = 0},
        {0},
    };
    return e3g_cli_parse(argc, argv, opts, &cli);
}

/* Options from the config (or the defaults), then the command line over them. Returns -1 to go
 * on, else an exit code. */
static int resolve_options(const subdiv_args *a, e3g_dense_opts *o)
{
    e3g_dense_opts_default(o);
    o->progress = 1;
    if (a->config) {
        e3g_err err = {{0}};
        e3g_config *c = NULL;
        if (e3g_config_load(a->config, &c, &err)) return runtime_error(&err);
        o->level = (int)e3g_config_int(c, "subdiv", "level");
        int bad = e3g_osd_scheme_parse(e3g_config_str(c, "subdiv", "scheme"), &o->scheme);
        o->num_betas = (int)e3g_config_int(c, "subdiv", "num_betas");
        o->num_expression = (int)e3g_config_int(c, "subdiv", "num_expression");
        o->posedirs = e3g_config_bool(c, "subdiv", "posedirs");
        e3g_config_free(c);
        if (bad) {
            e3g_fail(&err, "%s: [subdiv] scheme: expected linear or loop", a->config);
            return runtime_error(&err);
        }
    }
    int rc;
    if (a->level && (rc = e3g_cli_key_int(&cli, "--level", a->level, "subdiv", "level", &o->level)))
        return rc;
    if (a->scheme && e3g_osd_scheme_parse(a->scheme, &o->scheme))
        return e3g_cli_usage_error(&cli, "--scheme '%s': expected linear or loop", a->scheme);
    if (a->num_betas && (rc = e3g_cli_key_int(&cli, "--num-betas", a->num_betas, "subdiv",
                                              "num_betas", &o->num_betas)))
        return rc;
    if (a->num_expression && (rc = e3g_cli_key_int(&cli, "--num-expression", a->num_expression,
                                                   "subdiv", "num_expression",
                                                   &o->num_expression)))
        return rc;
    if (a->posedirs >= 0) o->posedirs = a->posedirs;
    return -1;
}

int main(int argc, char **argv)
{
    e3g_log_set_program("e3g-subdiv");
    subdiv_args a;
    int rc = parse_args(argc, argv, &a);
    if (rc >= 0) return rc;
    if (!a.model || !a.out)
        return e3g_cli_usage_error(&cli, "--model and --out are required");
    e3g_dense_opts o;
    rc = resolve_options(&a, &o);
    if (rc >= 0) return rc;

    e3g_err err = {{0}};
    e3g_body *b = NULL;
    e3g_dense *d = NULL;
    double t0 = e3g_now();
    if (e3g_body_load(a.model, &b, &err)) return runtime_error(&err);
    e3g_info("%s: %d vertices, %d triangles; %s level %d, %d shape + %d expression components%s",
             a.model, b->nv, b->nf, e3g_osd_scheme_name(o.scheme), o.level, o.num_betas,
             o.num_expression, o.posedirs ? ", posedirs" : "");
    if (e3g_dense_build(b, &o, &d, &err)) {
        e3g_failwrap(&err, "%s", a.model);
        e3g_body_free(b);
        return runtime_error(&err);
    }
    e3g_body_free(b);
    rc = e3g_dense_save(d, a.out, &err);
    if (rc == 0)
        e3g_info("wrote %s: %d vertices, %d anchors (%.2f s)", a.out, d->nv, d->nf,
                 e3g_now() - t0);
    e3g_dense_free(d);
    return rc ? runtime_error(&err) : 0;
}

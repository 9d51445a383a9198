/* testsynth.c — the synthetic body and its level-0 dense template, built once per test program
 * for the tests that need a real body surface, with a cmocka group setup around it. Test code
 * only. */
#include "testsynth.h"

#include "dense_build.h"
#include "log.h"
#include "synth_body.h"

#include <stdio.h>

int t_synth_dense(e3g_body **body, e3g_dense **dense)
{
    e3g_log_set_level(E3G_LOG_WARN);
    e3g_err err = {{0}};
    e3g_synth_opts so;
    e3g_synth_opts_default(&so);
    if (e3g_synth_body_build(&so, body, &err)) {
        fprintf(stderr, "synth: %s\n", err.msg);
        return -1;
    }
    e3g_dense_opts o;
    e3g_dense_opts_default(&o);
    o.level = 0;
    o.posedirs = 0;
    if (e3g_dense_build(*body, &o, dense, &err)) {
        fprintf(stderr, "dense: %s\n", err.msg);
        return -1;
    }
    return 0;
}

static e3g_body *g_body;
static e3g_dense *g_dense;

int t_synth_group_setup(void **state)
{
    (void)state;
    return t_synth_dense(&g_body, &g_dense);
}

int t_synth_group_teardown(void **state)
{
    (void)state;
    e3g_dense_free(g_dense);
    e3g_body_free(g_body);
    g_dense = NULL;
    g_body = NULL;
    return 0;
}

const e3g_body *t_synth_body(void) { return g_body; }

const e3g_dense *t_synth_template(void) { return g_dense; }

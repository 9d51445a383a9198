/* dense_build.c — builds the dense template (core/body/dense.h) from a body model: one Far
 * refiner (osd_bridge.h), whose base-to-last-level stencils refine every per-vertex array row by
 * row in parallel straight into its output type (f8 geometry and weights, f4 blendshapes),
 * face-varying UVs, part labels via refined one-hot channels, then the anchors (dense.c).
 * Deterministic: each output row is written by one task. Reading and writing dense.npz is not
 * here (core/body/dense.c needs no OpenSubdiv). */
#include "dense_build.h"

#include "config.h"
#include "log.h"
#include "threads.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The dense template's scheme numbers and level bound are the bridge's. */
_Static_assert(E3G_DENSE_LINEAR == (int)E3G_OSD_LINEAR && E3G_DENSE_LOOP == (int)E3G_OSD_LOOP,
               "dense.h scheme values differ from osd_bridge.h");
_Static_assert(E3G_DENSE_MAX_LEVEL == E3G_OSD_MAX_LEVEL,
               "dense.h level bound differs from osd_bridge.h");

#define ROW_CHUNK 256 /* rows per parallel task: a fixed size, so results ignore thread count */

void e3g_dense_opts_default(e3g_dense_opts *o)
{
    /* The [subdiv] section's schema defaults (config_schema.c). */
    o->level = (int)e3g_config_int(NULL, "subdiv", "level");
    if (e3g_osd_scheme_parse(e3g_config_str(NULL, "subdiv", "scheme"), &o->scheme) != 0)
        o->scheme = E3G_OSD_LINEAR; /* unreachable: the schema's choices are the parser's */
    o->num_betas = (int)e3g_config_int(NULL, "subdiv", "num_betas");
    o->num_expression = (int)e3g_config_int(NULL, "subdiv", "num_expression");
    o->posedirs = e3g_config_bool(NULL, "subdiv", "posedirs");
    o->progress = 0;
}

static int dense_k(const e3g_dense *d) { return d->num_betas + d->num_expression; }

/* ---- stencil application ------------------------------------------------------------------ */

/* One task's rows of e3g_dense_apply_stencils; one accumulator row per task. */
typedef struct apply_ctx {
    const e3g_osd_stencils *st;
    const double *src;
    int64_t stride;
    const int32_t *cols;
    int k;
    double *dst_d;
    float *dst_f;
    e3g_progress *prog;
} apply_ctx;

static void apply_range(void *vctx, int64_t begin, int64_t end, int64_t chunk_index)
{
    const apply_ctx *c = vctx;
    (void)chunk_index;
    double *acc = e3g_malloc(sizeof(double) * (size_t)c->k);
    for (int64_t i = begin; i < end; i++) {
        memset(acc, 0, sizeof(double) * (size_t)c->k);
        int32_t off = c->st->offset[i];
        for (int32_t j = 0; j < c->st->size[i]; j++) {
            double w = c->st->weight[off + j];
            const double *row = c->src + (int64_t)c->st->index[off + j] * c->stride;
            if (c->cols)
                for (int q = 0; q < c->k; q++) acc[q] += w * row[c->cols[q]];
            else
                for (int q = 0; q < c->k; q++) acc[q] += w * row[q];
        }
        if (c->dst_d)
            memcpy(c->dst_d + i * c->k, acc, sizeof(double) * (size_t)c->k);
        else
            for (int q = 0; q < c->k; q++) c->dst_f[i * c->k + q] = (float)acc[q];
    }
    free(acc);
    if (c->prog) e3g_progress_add(c->prog, end - begin);
}

void e3g_dense_apply_stencils(const e3g_osd_stencils *st, const double *src, int64_t stride,
                              const int32_t *cols, int k, double *dst_d, float *dst_f,
                              const char *what, int progress)
{
    apply_ctx c = {st, src, stride, cols, k, dst_d, dst_f, NULL};
    if (progress) c.prog = e3g_progress_begin(what, st->count);
    e3g_parallel_for(st->count, ROW_CHUNK, apply_range, &c);
    if (c.prog) e3g_progress_end(c.prog);
}

/* ---- building ----------------------------------------------------------------------------- */

static int check_inputs(const e3g_body *b, const e3g_dense_opts *o, e3g_err *err)
{
    if (!b || !b->v_template || !b->faces || !b->vt || !b->ft || !b->weights || !b->shapedirs ||
        !b->J_regressor)
        return e3g_fail(err, "dense: body model: missing template, faces, UVs, weights, "
                             "shapedirs or joint regressor");
    if (o->level < 0 || o->level > E3G_OSD_MAX_LEVEL)
        return e3g_fail(err, "dense: level %d: expected 0..%d", o->level, E3G_OSD_MAX_LEVEL);
    if (o->scheme != E3G_OSD_LINEAR && o->scheme != E3G_OSD_LOOP)
        return e3g_fail(err, "dense: scheme %d: expected linear or loop", (int)o->scheme);
    if (o->num_betas < 0 || o->num_expression < 0)
        return e3g_fail(err, "dense: num_betas %d, num_expression %d: expected >= 0",
                        o->num_betas, o->num_expression);
    if (b->shape_space < 0 || b->shape_space > b->n_shapedirs)
        return e3g_fail(err, "dense: body model: shape_space %d: expected 0..%d", b->shape_space,
                        b->n_shapedirs);
    if (b->parts)
        for (int v = 0; v < b->nv; v++)
            if (b->parts[v] < 0 || b->parts[v] >= E3G_NPARTS)
                return e3g_fail(err, "dense: body model: part_labels[%d] = %d: expected 0..%d", v,
                                b->parts[v], E3G_NPARTS - 1);
    return 0;
}

/* Clamps the kept component counts to what the model has, saying so. */
static void kept_counts(const e3g_body *b, const e3g_dense_opts *o, int *nb, int *ne)
{
    int have_b = b->shape_space, have_e = b->n_shapedirs - b->shape_space;
    *nb = o->num_betas < have_b ? o->num_betas : have_b;
    *ne = o->num_expression < have_e ? o->num_expression : have_e;
    if (*nb != o->num_betas)
        e3g_warn("num_betas %d clamped to %d: the model has %d shape components", o->num_betas,
                 *nb, have_b);
    if (*ne != o->num_expression)
        e3g_warn("num_expression %d clamped to %d: the model has %d expression components",
                 o->num_expression, *ne, have_e);
}

/* Columns of a base shapedirs row (3 x n_shapedirs) that make the kept (3 x K) row. */
static int32_t *shapedir_columns(const e3g_body *b, int nb, int ne)
{
    int K = nb + ne;
    int32_t *cols = e3g_malloc(sizeof(int32_t) * (size_t)(3 * K > 0 ? 3 * K : 1));
    for (int d = 0; d < 3; d++)
        for (int j = 0; j < K; j++)
            cols[d * K + j] = d * b->n_shapedirs + (j < nb ? j : b->shape_space + (j - nb));
    return cols;
}

/* Parts: one-hot channels refined like any other quantity, then argmax (ties: lower label). */
static void refine_parts(const e3g_body *b, const e3g_osd_stencils *st, int32_t *parts)
{
    double *onehot = e3g_calloc((size_t)b->nv * E3G_NPARTS, sizeof(double));
    for (int v = 0; v < b->nv; v++) onehot[v * E3G_NPARTS + (b->parts ? b->parts[v] : 0)] = 1.0;
    double *ref = e3g_malloc(sizeof(double) * (size_t)st->count * E3G_NPARTS);
    e3g_dense_apply_stencils(st, onehot, E3G_NPARTS, NULL, E3G_NPARTS, ref, NULL, "parts", 0);
    for (int i = 0; i < st->count; i++) {
        int best = 0;
        for (int p = 1; p < E3G_NPARTS; p++)
            if (ref[i * E3G_NPARTS + p] > ref[i * E3G_NPARTS + best]) best = p;
        parts[i] = best;
    }
    free(ref);
    free(onehot);
}

/* Topology and UVs of the last level. */
static int refine_topology(const e3g_body *b, e3g_osd *h, e3g_dense *d, e3g_err *err)
{
    d->nv = e3g_osd_num_vertices(h);
    d->nf = e3g_osd_num_faces(h);
    d->nuv = e3g_osd_num_fvar_values(h);
    d->faces = e3g_malloc(sizeof(int32_t) * 3 * (size_t)d->nf);
    d->uv_faces = e3g_malloc(sizeof(int32_t) * 3 * (size_t)d->nf);
    d->uv = e3g_malloc(sizeof(double) * 2 * (size_t)d->nuv);
    if (e3g_osd_faces(h, d->faces, err) || e3g_osd_fvar_faces(h, d->uv_faces, err) ||
        e3g_osd_refine_fvar(h, b->vt, 2, d->uv, err))
        return -1;
    return 0;
}

/* Template, weights, parts, kept shapedirs and optionally posedirs, with the same stencils. */
static void refine_vertex_data(const e3g_body *b, const e3g_osd_stencils *st, int with_posedirs,
                               int progress, e3g_dense *d)
{
    size_t N = (size_t)d->nv;
    int K = dense_k(d), P = 3 * E3G_NPOSE_FEAT;
    d->vertices = e3g_malloc(sizeof(double) * 3 * N);
    e3g_dense_apply_stencils(st, b->v_template, 3, NULL, 3, d->vertices, NULL, "vertices", 0);
    d->weights = e3g_malloc(sizeof(double) * E3G_NJOINTS * N);
    e3g_dense_apply_stencils(st, b->weights, E3G_NJOINTS, NULL, E3G_NJOINTS, d->weights, NULL,
                             "weights", 0);
    d->parts = e3g_malloc(sizeof(int32_t) * N);
    refine_parts(b, st, d->parts);
    d->shapedirs = e3g_malloc(sizeof(float) * 3 * (size_t)(K > 0 ? K : 1) * N);
    if (K > 0) {
        int32_t *cols = shapedir_columns(b, d->num_betas, d->num_expression);
        e3g_dense_apply_stencils(st, b->shapedirs, 3 * (int64_t)b->n_shapedirs, cols, 3 * K,
                                 NULL, d->shapedirs, "shapedirs", 0);
        free(cols);
    }
    if (with_posedirs) {
        d->posedirs = e3g_malloc(sizeof(float) * (size_t)P * N);
        e3g_dense_apply_stencils(st, b->posedirs, P, NULL, P, NULL, d->posedirs, "posedirs",
                                 progress);
    }
}

int e3g_dense_build(const e3g_body *b, const e3g_dense_opts *o, e3g_dense **out, e3g_err *err)
{
    *out = NULL;
    if (check_inputs(b, o, err)) return -1;
    e3g_dense *d = e3g_calloc(1, sizeof *d);
    d->level = o->level;
    d->scheme = o->scheme;
    d->has_posedirs = o->posedirs && b->posedirs;
    if (o->posedirs && !b->posedirs) e3g_warn("the model has no posedirs: none kept");
    kept_counts(b, o, &d->num_betas, &d->num_expression);
    memcpy(d->parents, b->parents, sizeof d->parents);
    e3g_body_regress_joints(b, b->v_template, d->joints_template);

    e3g_osd *h = NULL;
    e3g_osd_stencils st;
    double t0 = e3g_now();
    if (e3g_osd_create(b->nv, b->nf, b->faces, b->nvt, b->ft, o->scheme, o->level, &h, err) ||
        e3g_osd_get_stencils(h, &st, err) || refine_topology(b, h, d, err)) {
        e3g_failwrap(err, "dense: %s level %d", e3g_osd_scheme_name(o->scheme), o->level);
        e3g_osd_free(h);
        e3g_dense_free(d);
        return -1;
    }
    e3g_info("%s level %d: %d vertices, %d triangles, %d UVs (%.2f s)",
             e3g_osd_scheme_name(o->scheme), o->level, d->nv, d->nf, d->nuv, e3g_now() - t0);
    refine_vertex_data(b, &st, d->has_posedirs, o->progress, d);
    e3g_osd_free(h);
    if (e3g_dense_compute_anchors(d, o->progress, err)) {
        e3g_dense_free(d);
        return -1;
    }
    *out = d;
    return 0;
}

/* scans_synth.c — one synthetic clothed subject: random parameters and look from the subject's
 * own random stream, the body posed by e3g_body_lbs, clothing layers over it (scans_layers.c),
 * the atlas painted (scans_paint.c), and the layers joined into one textured mesh (separate
 * shells in one OBJ); with a novel pose, the painted layers moved onto the body in that pose.
 * Also writing a subject's folder, shared with the THuman2.0 reader. */
#include "scans_internal.h"

#include "fsutil.h"
#include "image.h"
#include "normals.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

void e3g_scan_clear(e3g_scan *s)
{
    e3g_mesh_free(s->mesh);
    free(s->rgb);
    memset(s, 0, sizeof *s);
}

static void dominant_joints(const e3g_body *b, int32_t *dom)
{
    for (int v = 0; v < b->nv; v++) {
        const double *w = b->weights + (size_t)v * E3G_NJOINTS;
        int best = 0;
        for (int j = 1; j < E3G_NJOINTS; j++)
            if (w[j] > w[best])
                best = j;
        dom[v] = best;
    }
}

static int geom_build(const e3g_body *b, const e3g_scan_params *params, e3g_subject_geom *g,
                      e3g_err *err)
{
    memset(g, 0, sizeof *g);
    g->body = b;
    size_t n3 = (size_t)b->nv * 3;
    g->rest = e3g_malloc(n3 * sizeof(double));
    g->posed = e3g_malloc(n3 * sizeof(double));
    g->normals = e3g_malloc(n3 * sizeof(double));
    g->dominant = e3g_malloc((size_t)b->nv * sizeof(int32_t));
    e3g_pose_params pose;
    e3g_scan_params_to_pose(params, &pose);
    e3g_body_shape(b, &pose, g->rest);
    e3g_body_regress_joints(b, g->rest, g->rest_joints);
    if (e3g_body_lbs(b, &pose, g->posed, g->posed_joints, g->A, err) != 0)
        return -1;
    e3g_vertex_normals(g->posed, b->nv, b->faces, b->nf, g->normals);
    dominant_joints(b, g->dominant);
    return 0;
}

static void geom_free(e3g_subject_geom *g)
{
    free(g->rest);
    free(g->posed);
    free(g->normals);
    free(g->dominant);
}

/* Layers, skin first, as one mesh: vertex and UV indices offset per layer. */
static e3g_mesh *join_layers(const e3g_layer layers[LAYER_COUNT])
{
    int nv = 0, nf = 0, nuv = 0;
    for (int k = 0; k < LAYER_COUNT; k++)
        nv += layers[k].nv, nf += layers[k].nf, nuv += layers[k].nuv;
    e3g_mesh *m = e3g_mesh_alloc(nv, nf, nuv);
    int ov = 0, of = 0, ouv = 0;
    for (int k = 0; k < LAYER_COUNT; k++) {
        const e3g_layer *l = &layers[k];
        memcpy(m->verts + 3 * (size_t)ov, l->verts, (size_t)l->nv * 3 * sizeof(double));
        memcpy(m->uv + 2 * (size_t)ouv, l->uv, (size_t)l->nuv * 2 * sizeof(double));
        for (int i = 0; i < 3 * l->nf; i++) {
            m->faces[3 * (size_t)of + i] = l->faces[i] + ov;
            m->uv_faces[3 * (size_t)of + i] = l->uv_faces[i] + ouv;
        }
        ov += l->nv, of += l->nf, ouv += l->nuv;
    }
    return m;
}

int e3g_synth_subject(const e3g_body *body, const e3g_synth_subject_opts *o, int index,
                      e3g_scan *out, e3g_err *err)
{
    memset(out, 0, sizeof *out);
    e3g_rng rng;
    e3g_rng_seed(&rng, o->seed, (uint64_t)index);
    e3g_look look;
    e3g_scan_params_sample(&rng, &out->params);
    e3g_look_sample(&rng, &look);
    e3g_subject_geom g;
    e3g_layer layers[LAYER_COUNT];
    if (geom_build(body, &out->params, &g, err) != 0) {
        geom_free(&g);
        return e3g_failwrap(err, "synthetic subject %d", index);
    }
    if (e3g_layers_build(&g, &look, layers, err) != 0) {
        geom_free(&g);
        return -1;
    }
    out->tex_w = out->tex_h = o->texture_size;
    out->rgb = e3g_malloc((size_t)o->texture_size * o->texture_size * 3 * sizeof(float));
    e3g_paint_atlas(&g, &look, layers, o->texture_size, out->rgb);
    int rc = 0;
    if (o->pose) { /* the same subject, painted above in its own pose, moved into the novel one */
        e3g_scan_pose_apply(o->pose, &out->params);
        e3g_subject_geom gp;
        rc = geom_build(body, &out->params, &gp, err);
        if (rc == 0)
            e3g_layers_repose(&gp, &look, layers);
        geom_free(&gp);
    }
    if (rc == 0)
        out->mesh = join_layers(layers);
    for (int k = 0; k < LAYER_COUNT; k++)
        e3g_layer_free(&layers[k]);
    geom_free(&g);
    if (rc != 0) {
        e3g_scan_clear(out);
        return e3g_failwrap(err, "synthetic subject %d", index);
    }
    return 0;
}

/* ---- writing a subject ---- */

static void remove_subject_files(const char *dir)
{
    static const char *const names[] = {"texture.png", "mesh.obj", "mesh.mtl", "smplx.json"};
    char path[4200];
    for (size_t i = 0; i < E3G_ARRAY_LEN(names); i++) {
        snprintf(path, sizeof path, "%s/%s", dir, names[i]);
        remove(path);
    }
    remove(dir);
}

int e3g_scan_write(const char *out_dir, const char *id, const char *source, const e3g_scan *s,
                   e3g_err *err)
{
    char dir[4096], path[4200];
    if (snprintf(dir, sizeof dir, "%s/%s", out_dir, id) >= (int)sizeof dir)
        return e3g_fail(err, "%s/%s: path too long", out_dir, id);
    if (e3g_mkdirs(dir, err) != 0)
        return -1;
    snprintf(path, sizeof path, "%s/texture.png", dir);
    int rc = e3g_image_write(path, s->rgb, s->tex_w, s->tex_h, 3, err);
    if (rc == 0) {
        snprintf(path, sizeof path, "%s/mesh.obj", dir);
        rc = e3g_mesh_save(path, s->mesh, "texture.png", err);
    }
    if (rc == 0) {
        snprintf(path, sizeof path, "%s/smplx.json", dir);
        rc = e3g_scan_params_write_json(path, id, source, &s->params, err);
    }
    if (rc != 0)
        remove_subject_files(dir);
    return rc;
}

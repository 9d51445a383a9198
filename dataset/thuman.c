/* thuman.c — THuman2.0-layout scans: DIR/<id>/<id>.obj with its texture (the .mtl's map_Kd, else
 * material0.jpeg / .jpg / .png beside the OBJ) and the SMPL-X fit pickle (read by the restricted
 * unpickler, core/io/unpickle.h), normalised as the paper's code: v' = (v - transl) / scale +
 * (0, 0.35, 0). Errors name the scan's file; the batch driver (scans_main.c) decides what a
 * failure means. Does not repair meshes or resample textures. */
#include "scans.h"

#include "fsutil.h"
#include "image.h"
#include "unpickle.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

int e3g_thuman_list(const char *dir, char ***ids, int *n, e3g_err *err)
{
    return e3g_list_dirs(dir, 0, "open the THuman2.0 folder", ids, n, err);
}

/* ---- the fit ---- */

/* Copies `want` numbers of key into dst; a missing optional key leaves dst as it is. */
static int fit_numbers(const char *path, const e3g_pyval *root, const char *key, double *dst,
                       int want, int required, e3g_err *err)
{
    const e3g_pyval *v = e3g_py_dict_get(root, key);
    if (!v) {
        if (required)
            return e3g_fail(err, "%s: key '%s' missing: expected %d numbers", path, key, want);
        return 0;
    }
    double buf[400];
    int64_t n = e3g_py_numbers(v, buf, 400);
    if (n < 0)
        return e3g_fail(err, "%s: key '%s': expected a numpy array or numbers", path, key);
    /* betas / expression may carry more components than the 10 the layout keeps */
    int extra_ok = strcmp(key, "betas") == 0 || strcmp(key, "expression") == 0;
    if (n != want && !(extra_ok && n > want && n <= 400))
        return e3g_fail(err, "%s: key '%s': expected %d numbers, got %lld", path, key, want,
                        (long long)n);
    for (int i = 0; i < want; i++) {
        if (!isfinite(buf[i]))
            return e3g_fail(err, "%s: key '%s': value %d is not finite", path, key, i);
        dst[i] = buf[i];
    }
    return 0;
}

int e3g_thuman_read_fit(const char *pkl_path, e3g_scan_params *p, e3g_err *err)
{
    e3g_pickle *pk = NULL;
    memset(p, 0, sizeof *p);
    p->source_scale = 1.0;
    if (e3g_unpickle_file(pkl_path, &pk, err) != 0)
        return -1;
    const e3g_pyval *root = e3g_pickle_root(pk);
    int rc = 0;
    if (root->type != E3G_PY_DICT)
        rc = e3g_fail(err, "%s: expected a dict of SMPL-X parameters at the top", pkl_path);
    struct { const char *key; double *dst; int n, required; } keys[] = {
        {"betas", p->betas, 10, 1}, {"global_orient", p->global_orient, 3, 1},
        {"body_pose", p->body_pose, 63, 1}, {"transl", p->source_transl, 3, 0},
        {"left_hand_pose", p->left_hand_pose, 12, 0}, {"right_hand_pose", p->right_hand_pose, 12, 0},
        {"jaw_pose", p->jaw_pose, 3, 0}, {"leye_pose", p->leye_pose, 3, 0},
        {"reye_pose", p->reye_pose, 3, 0}, {"expression", p->expression, 10, 0},
        {"scale", &p->source_scale, 1, 0},
    };
    for (size_t i = 0; rc == 0 && i < E3G_ARRAY_LEN(keys); i++)
        rc = fit_numbers(pkl_path, root, keys[i].key, keys[i].dst, keys[i].n, keys[i].required,
                         err);
    if (rc == 0 && !(p->source_scale > 0))
        rc = e3g_fail(err, "%s: key 'scale': expected a positive number, got %g", pkl_path,
                      p->source_scale);
    e3g_pickle_free(pk);
    /* The normalised scan: scale 1, and the normalisation's offset as the translation. */
    p->scale = 1.0;
    p->transl[0] = 0, p->transl[1] = E3G_SCANS_Y_OFFSET, p->transl[2] = 0;
    return rc;
}

/* ---- one scan ---- */

static int find_texture(const char *scan_dir, const e3g_mesh *m, const char *obj, char *out,
                        size_t cap, e3g_err *err)
{
    if (m->texture[0]) {
        snprintf(out, cap, "%s", m->texture);
        return 0;
    }
    static const char *const names[] = {"material0.jpeg", "material0.jpg", "material0.png"};
    for (size_t i = 0; i < E3G_ARRAY_LEN(names); i++) {
        snprintf(out, cap, "%s/%s", scan_dir, names[i]);
        if (e3g_file_exists(out))
            return 0;
    }
    return e3g_fail(err, "%s: no texture: its .mtl names no map_Kd and %s/material0.{jpeg,jpg,png} "
                    "does not exist", obj, scan_dir);
}

/* RGB from an image of 1 to 4 channels (alpha dropped). */
static float *to_rgb(const float *px, int w, int h, int ch)
{
    float *rgb = e3g_malloc((size_t)w * h * 3 * sizeof(float));
    for (size_t i = 0; i < (size_t)w * h; i++)
        for (int k = 0; k < 3; k++)
            rgb[3 * i + k] = px[(size_t)ch * i + (ch >= 3 ? k : 0)];
    return rgb;
}

static void normalise(e3g_mesh *m, const e3g_scan_params *p)
{
    for (int i = 0; i < m->nv; i++)
        for (int k = 0; k < 3; k++) {
            double *x = m->verts + 3 * i + k;
            *x = (*x - p->source_transl[k]) / p->source_scale + (k == 1 ? E3G_SCANS_Y_OFFSET : 0);
        }
}

int e3g_thuman_load(const char *dir, const char *smplx_dir, const char *id, e3g_scan *out,
                    e3g_err *err)
{
    memset(out, 0, sizeof *out);
    char scan_dir[4200], obj[4600], pkl[4600], tex[4600];
    snprintf(scan_dir, sizeof scan_dir, "%s/%s", dir, id);
    snprintf(obj, sizeof obj, "%s/%s.obj", scan_dir, id);
    if (smplx_dir && smplx_dir[0])
        snprintf(pkl, sizeof pkl, "%s/%s/smplx_param.pkl", smplx_dir, id);
    else
        snprintf(pkl, sizeof pkl, "%s/smplx_param.pkl", scan_dir);
    if (e3g_mesh_load(obj, &out->mesh, err) != 0)
        return -1;
    int rc = 0;
    if (!out->mesh->uv_faces)
        rc = e3g_fail(err, "%s: no texture coordinates (vt): expected a textured scan", obj);
    if (rc == 0)
        rc = find_texture(scan_dir, out->mesh, obj, tex, sizeof tex, err);
    float *px = NULL;
    int ch = 0;
    if (rc == 0)
        rc = e3g_image_read(tex, &px, &out->tex_w, &out->tex_h, &ch, err);
    if (rc == 0) {
        out->rgb = to_rgb(px, out->tex_w, out->tex_h, ch);
        rc = e3g_thuman_read_fit(pkl, &out->params, err);
    }
    free(px);
    if (rc != 0) {
        e3g_scan_clear(out);
        return -1;
    }
    normalise(out->mesh, &out->params);
    return 0;
}

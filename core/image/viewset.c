/* viewset.c — the view set of one identity (viewset.h): building it, checking it, writing
 * cameras.json byte-for-byte as the layout says, and the validating loader (which reads the
 * cameras through core/camera/camera_json.h and, when asked, the images through image.h). Does
 * not render: dataset/views.c does, and writes its set through e3g_viewset_save. */
#include "viewset.h"

#include "camera_json.h"
#include "fsutil.h"
#include "image.h"
#include "json_util.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

e3g_viewset *e3g_viewset_new(const char *identity, json_t *smplx)
{
    e3g_viewset *vs = e3g_calloc(1, sizeof *vs);
    snprintf(vs->identity, sizeof vs->identity, "%s", identity);
    vs->smplx = smplx ? json_incref(smplx) : NULL;
    return vs;
}

void e3g_viewset_add(e3g_viewset *vs, const e3g_view *v)
{
    e3g_view *grown = realloc(vs->views, (size_t)(vs->count + 1) * sizeof *grown);
    if (!grown) {
        fputs("e3g: out of memory\n", stderr);
        abort();
    }
    vs->views = grown;
    vs->views[vs->count++] = *v;
}

void e3g_viewset_free(e3g_viewset *vs)
{
    if (!vs) return;
    if (vs->images)
        for (int i = 0; i < vs->count; i++) free(vs->images[i]);
    free(vs->images);
    free(vs->channels);
    free(vs->views);
    json_decref(vs->smplx);
    free(vs);
}

/* ---- checks ------------------------------------------------------------------------------- */

static int check_file_name(const char *name, const char *what, int i, e3g_err *err)
{
    if (!name[0] || strchr(name, '/') || strcmp(name, ".") == 0 || strcmp(name, "..") == 0)
        return e3g_fail(err, "%s: view %d: key 'file': '%s': expected a plain file name inside "
                             "the folder", what, i, name);
    return 0;
}

static int check_smplx(const json_t *smplx, const char *what, e3g_err *err)
{
    const json_t *p = json_is_object(smplx) ? json_object_get(smplx, "params_123") : NULL;
    int ok = json_is_array(p) && json_array_size(p) == 123;
    for (size_t i = 0; ok && i < 123; i++) {
        const json_t *x = json_array_get(p, i);
        ok = json_is_number(x) && isfinite(json_number_value(x));
    }
    if (!json_is_object(smplx))
        return e3g_fail(err, "%s: key 'smplx': expected an object (the scan's smplx.json)", what);
    if (!ok)
        return e3g_fail(err, "%s: key 'smplx': field 'params_123': expected an array of 123 "
                             "finite numbers", what);
    return 0;
}

static int check_view(const e3g_viewset *vs, int i, const char *what, e3g_err *err)
{
    const e3g_view *v = &vs->views[i];
    if (check_file_name(v->file, what, i, err)) return -1;
    if (v->azimuth_index < 0 || v->elevation_index < 0)
        return e3g_fail(err, "%s: view %d: key '%s': %d: expected a whole number >= 0", what, i,
                        v->azimuth_index < 0 ? "azimuth_index" : "elevation_index",
                        v->azimuth_index < 0 ? v->azimuth_index : v->elevation_index);
    if (!isfinite(v->azimuth))
        return e3g_fail(err, "%s: view %d: key 'azimuth': expected a finite number", what, i);
    if (!(v->polar >= 0 && v->polar <= M_PI))
        return e3g_fail(err, "%s: view %d: key 'polar': %g: expected a finite number in [0, pi]",
                        what, i, v->polar);
    for (int k = 0; k < i; k++) {
        const e3g_view *u = &vs->views[k];
        if (strcmp(u->file, v->file) == 0)
            return e3g_fail(err, "%s: view %d: key 'file': '%s' is also view %d's (expected "
                                 "unique files)", what, i, v->file, k);
        if (u->azimuth_index == v->azimuth_index && u->elevation_index == v->elevation_index)
            return e3g_fail(err, "%s: view %d: keys 'azimuth_index', 'elevation_index': (%d, %d) "
                                 "is also view %d's (expected unique pairs)", what, i,
                            v->azimuth_index, v->elevation_index, k);
    }
    char cw[4400];
    snprintf(cw, sizeof cw, "%s: view %d", what, i);
    return e3g_camera_validate(&v->camera, cw, err);
}

int e3g_viewset_check(const e3g_viewset *vs, const char *what, e3g_err *err)
{
    if (!vs->identity[0] || strchr(vs->identity, '/'))
        return e3g_fail(err, "%s: key 'identity': '%s': expected a non-empty name without '/'",
                        what, vs->identity);
    if (vs->count < 1)
        return e3g_fail(err, "%s: key 'views': expected at least one view", what);
    for (int i = 0; i < vs->count; i++)
        if (check_view(vs, i, what, err)) return -1;
    return check_smplx(vs->smplx, what, err);
}

/* ---- writing ------------------------------------------------------------------------------ */

/* The view's rig fields, then its camera as e3g_camera_to_json writes it (intrinsics and
 * camera_to_world, in that order). */
static json_t *view_json(const e3g_view *v)
{
    json_t *o = json_object();
    json_object_set_new(o, "file", json_string(v->file));
    json_object_set_new(o, "azimuth_index", json_integer(v->azimuth_index));
    json_object_set_new(o, "elevation_index", json_integer(v->elevation_index));
    json_object_set_new(o, "azimuth", json_real(v->azimuth));
    json_object_set_new(o, "polar", json_real(v->polar));
    json_t *cam = e3g_camera_to_json(&v->camera, E3G_CAMERA_C2W);
    json_object_update(o, cam); /* iterates cam in insertion order: key order is kept */
    json_decref(cam);
    return o;
}

int e3g_viewset_save(const e3g_viewset *vs, const char *dir, e3g_err *err)
{
    char path[4200];
    snprintf(path, sizeof path, "%s/cameras.json", dir);
    if (e3g_viewset_check(vs, path, err)) return -1;
    json_t *root = json_object(), *list = json_array();
    json_object_set_new(root, "identity", json_string(vs->identity));
    json_object_set_new(root, "views", list);
    json_object_set(root, "smplx", vs->smplx);
    for (int i = 0; i < vs->count; i++) json_array_append_new(list, view_json(&vs->views[i]));
    int rc = e3g_json_write_atomic(path, root, JSON_INDENT(1) | JSON_PRESERVE_ORDER |
                                   JSON_REAL_PRECISION(17), err);
    json_decref(root);
    return rc;
}

/* ---- reading ------------------------------------------------------------------------------ */

static const char *const view_keys[] = {
    "file", "azimuth_index", "elevation_index", "azimuth", "polar", "width", "height",
    "fx", "fy", "cx", "cy", "camera_to_world", "world_to_camera",
};
static const char *const root_keys[] = {"identity", "views", "smplx"};

static int get_index(const json_t *o, const char *what, const char *key, int *out, e3g_err *err)
{
    const json_t *x = json_object_get(o, key);
    if (!x) return e3g_fail(err, "%s: missing key '%s'", what, key);
    double d = json_is_number(x) ? json_number_value(x) : -1;
    if (!json_is_number(x) || !(d >= 0 && d <= 1e6 && d == floor(d)))
        return e3g_fail(err, "%s: key '%s': expected a whole number >= 0, got %s", what, key,
                        json_is_number(x) ? "another number" : e3g_json_kind(x));
    *out = (int)d;
    return 0;
}

static int get_real(const json_t *o, const char *what, const char *key, double *out, e3g_err *err)
{
    const json_t *x = json_object_get(o, key);
    if (!x) return e3g_fail(err, "%s: missing key '%s'", what, key);
    if (!json_is_number(x) || !isfinite(json_number_value(x)))
        return e3g_fail(err, "%s: key '%s': expected a finite number, got %s", what, key,
                        e3g_json_kind(x));
    *out = json_number_value(x);
    return 0;
}

static int view_from_json(const json_t *o, const char *what, e3g_view *v, e3g_err *err)
{
    memset(v, 0, sizeof *v);
    if (!json_is_object(o))
        return e3g_fail(err, "%s: expected an object, got %s", what, e3g_json_kind(o));
    if (e3g_json_check_keys(o, view_keys, E3G_ARRAY_LEN(view_keys), what,
                            "file, azimuth_index, elevation_index, azimuth, polar and a camera",
                            err))
        return -1;
    const json_t *f = json_object_get(o, "file");
    if (!f) return e3g_fail(err, "%s: missing key 'file'", what);
    if (!json_is_string(f) || json_string_length(f) >= E3G_VIEWSET_FILE_MAX)
        return e3g_fail(err, "%s: key 'file': expected a file name of under %d bytes, got %s",
                        what, E3G_VIEWSET_FILE_MAX, e3g_json_kind(f));
    snprintf(v->file, sizeof v->file, "%s", json_string_value(f));
    if (get_index(o, what, "azimuth_index", &v->azimuth_index, err) ||
        get_index(o, what, "elevation_index", &v->elevation_index, err) ||
        get_real(o, what, "azimuth", &v->azimuth, err) ||
        get_real(o, what, "polar", &v->polar, err))
        return -1;
    return e3g_camera_from_json(o, what, 1, &v->camera, err);
}

int e3g_viewset_from_json(const json_t *root, const char *path, e3g_viewset **out,
                          e3g_err *err)
{
    *out = NULL;
    if (!json_is_object(root))
        return e3g_fail(err, "%s: expected an object with keys identity, views and smplx, got %s",
                        path, e3g_json_kind(root));
    if (e3g_json_check_keys(root, root_keys, E3G_ARRAY_LEN(root_keys), path,
                            "identity, views and smplx", err))
        return -1;
    const json_t *id = json_object_get(root, "identity");
    if (!id) return e3g_fail(err, "%s: missing key 'identity'", path);
    if (!json_is_string(id) || json_string_length(id) >= 256)
        return e3g_fail(err, "%s: key 'identity': expected a name (a string of under 256 bytes), "
                             "got %s", path, e3g_json_kind(id));
    if (!json_object_get(root, "views")) return e3g_fail(err, "%s: missing key 'views'", path);
    if (!json_object_get(root, "smplx")) return e3g_fail(err, "%s: missing key 'smplx'", path);
    const json_t *list = e3g_camera_json_list(root, path, err);
    if (!list) return -1;
    e3g_viewset *vs = e3g_viewset_new(json_string_value(id), json_object_get(root, "smplx"));
    for (size_t i = 0; i < json_array_size(list); i++) {
        char what[4400];
        e3g_view v;
        snprintf(what, sizeof what, "%s: view %zu", path, i);
        if (view_from_json(json_array_get(list, i), what, &v, err)) {
            e3g_viewset_free(vs);
            return -1;
        }
        e3g_viewset_add(vs, &v);
    }
    if (e3g_viewset_check(vs, path, err)) {
        e3g_viewset_free(vs);
        return -1;
    }
    *out = vs;
    return 0;
}

/* The image files of vs in dir: present, and with read, of the views' sizes. */
static int load_images(e3g_viewset *vs, const char *dir, const char *path, int read,
                       e3g_err *err)
{
    if (read) {
        vs->images = e3g_calloc((size_t)vs->count, sizeof *vs->images);
        vs->channels = e3g_calloc((size_t)vs->count, sizeof *vs->channels);
    }
    for (int i = 0; i < vs->count; i++) {
        const e3g_view *v = &vs->views[i];
        char img[4400];
        snprintf(img, sizeof img, "%s/%s", dir, v->file);
        if (access(img, R_OK) != 0)
            return e3g_fail(err, "%s: view %d: key 'file': %s: no such readable file", path, i,
                            img);
        if (!read) continue;
        int w = 0, h = 0;
        if (e3g_image_read(img, &vs->images[i], &w, &h, &vs->channels[i], err))
            return e3g_failwrap(err, "%s: view %d", path, i);
        if (w != v->camera.width || h != v->camera.height)
            return e3g_fail(err, "%s: view %d: %s is %dx%d, expected the camera's %dx%d (keys "
                                 "'width', 'height')", path, i, img, w, h, v->camera.width,
                            v->camera.height);
    }
    return 0;
}

int e3g_viewset_load(const char *dir, int flags, e3g_viewset **out, e3g_err *err)
{
    char path[4200];
    *out = NULL;
    snprintf(path, sizeof path, "%s/cameras.json", dir);
    json_error_t je;
    json_t *root = json_load_file(path, JSON_REJECT_DUPLICATES, &je);
    if (!root)
        return e3g_fail(err, "%s:%d: invalid JSON: %s", path, je.line, je.text);
    e3g_viewset *vs = NULL;
    int rc = e3g_viewset_from_json(root, path, &vs, err);
    json_decref(root);
    if (rc == 0 && (flags & (E3G_VIEWSET_CHECK_FILES | E3G_VIEWSET_READ_IMAGES)))
        rc = load_images(vs, dir, path, (flags & E3G_VIEWSET_READ_IMAGES) != 0, err);
    if (rc) {
        e3g_viewset_free(vs);
        return -1;
    }
    *out = vs;
    return 0;
}

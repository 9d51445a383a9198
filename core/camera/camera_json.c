/* camera_json.c — reads and writes one pinhole camera as JSON (see camera_json.h) with jansson:
 * intrinsics, and the extrinsics as a world-to-camera or camera-to-world 4x4 matrix checked for
 * rigidity and re-orthonormalised; and the list of cameras of a file of several views, with one
 * picked by index or file name. The rest of a views file (identity, per-view metadata, images) is
 * core/image/viewset.c's. */
#include "camera_json.h"

#include "config.h"
#include "json_util.h"
#include "fsutil.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

static const char *const known_keys[] = {"width", "height", "fx", "fy", "cx", "cy",
                                         "world_to_camera", "camera_to_world"};

static int check_known_keys(const json_t *obj, const char *what, e3g_err *err)
{
    return e3g_json_check_keys(obj, known_keys, E3G_ARRAY_LEN(known_keys), what,
                               "width, height, fx, fy, cx, cy and world_to_camera or "
                               "camera_to_world", err);
}

static int get_number(const json_t *obj, const char *what, const char *key, double *v,
                      e3g_err *err)
{
    const json_t *x = json_object_get(obj, key);
    if (!x)
        return e3g_fail(err, "%s: missing key '%s'", what, key);
    if (!json_is_number(x))
        return e3g_fail(err, "%s: key '%s': expected a number, got %s", what, key, e3g_json_kind(x));
    *v = json_number_value(x);
    if (!isfinite(*v))
        return e3g_fail(err, "%s: key '%s': expected a finite number", what, key);
    return 0;
}

/* width / height: a positive whole number (12 or 12.0). */
static int get_size(const json_t *obj, const char *what, const char *key, int *v, e3g_err *err)
{
    double d = 0.0;
    if (get_number(obj, what, key, &d, err) != 0)
        return -1;
    if (!(d >= 1 && d <= 65536 && d == floor(d)))
        return e3g_fail(err, "%s: key '%s': expected a whole number of pixels in 1..65536, got %g",
                        what, key, d);
    *v = (int)d;
    return 0;
}

static int get_matrix_entry(const json_t *x, const char *what, const char *key, int i, double *v,
                            e3g_err *err)
{
    if (!json_is_number(x))
        return e3g_fail(err, "%s: key '%s': entry %d: expected a number, got %s", what, key, i,
                        e3g_json_kind(x));
    *v = json_number_value(x);
    if (!isfinite(*v))
        return e3g_fail(err, "%s: key '%s': entry %d is not finite", what, key, i);
    return 0;
}

/* 16 numbers row-major, or 4 rows of 4. */
static int get_matrix(const json_t *a, const char *what, const char *key, double m[16],
                      e3g_err *err)
{
    const char *want = "expected 16 numbers (row-major 4x4) or 4 rows of 4";
    if (!json_is_array(a))
        return e3g_fail(err, "%s: key '%s': %s, got %s", what, key, want, e3g_json_kind(a));
    size_t n = json_array_size(a);
    if (n == 4 && json_is_array(json_array_get(a, 0))) {
        for (size_t r = 0; r < 4; r++) {
            const json_t *row = json_array_get(a, r);
            if (!json_is_array(row) || json_array_size(row) != 4)
                return e3g_fail(err, "%s: key '%s': row %zu: expected an array of 4 numbers",
                                what, key, r);
            for (size_t c = 0; c < 4; c++)
                if (get_matrix_entry(json_array_get(row, c), what, key, (int)(4 * r + c),
                                     &m[4 * r + c], err) != 0)
                    return -1;
        }
        return 0;
    }
    if (n != 16)
        return e3g_fail(err, "%s: key '%s': %s, got %zu entries", what, key, want, n);
    for (size_t i = 0; i < 16; i++)
        if (get_matrix_entry(json_array_get(a, i), what, key, (int)i, &m[i], err) != 0)
            return -1;
    return 0;
}

static double det3(const double A[9])
{
    return A[0] * (A[4] * A[8] - A[5] * A[7]) - A[1] * (A[3] * A[8] - A[5] * A[6]) +
           A[2] * (A[3] * A[7] - A[4] * A[6]);
}

/* The nearest rotation to A (polar factor) by Newton's iteration X <- (X + X^-T) / 2, which
 * converges quadratically from a near-rotation: A within 1e-4 reaches double precision in a
 * few steps. */
static void orthonormalize(double A[9])
{
    for (int it = 0; it < 6; it++) {
        double d = det3(A), C[9]; /* C = cofactor(A) = det(A) A^-T */
        C[0] = A[4] * A[8] - A[5] * A[7];
        C[1] = A[5] * A[6] - A[3] * A[8];
        C[2] = A[3] * A[7] - A[4] * A[6];
        C[3] = A[2] * A[7] - A[1] * A[8];
        C[4] = A[0] * A[8] - A[2] * A[6];
        C[5] = A[1] * A[6] - A[0] * A[7];
        C[6] = A[1] * A[5] - A[2] * A[4];
        C[7] = A[2] * A[3] - A[0] * A[5];
        C[8] = A[0] * A[4] - A[1] * A[3];
        for (int i = 0; i < 9; i++)
            A[i] = 0.5 * (A[i] + C[i] / d);
    }
}

/* Checks the matrix is rigid (rotation within 1e-4, bottom row 0 0 0 1) and cleans the
 * rotation. */
static int check_rigid(double m[16], const char *what, const char *key, e3g_err *err)
{
    if (m[12] != 0 || m[13] != 0 || m[14] != 0 || m[15] != 1)
        return e3g_fail(err, "%s: key '%s': bottom row is (%g %g %g %g), expected (0 0 0 1)",
                        what, key, m[12], m[13], m[14], m[15]);
    double R[9] = {m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]};
    double orth = 0;
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            double d = R[3 * i] * R[3 * j] + R[3 * i + 1] * R[3 * j + 1] +
                       R[3 * i + 2] * R[3 * j + 2];
            orth = fmax(orth, fabs(d - (i == j)));
        }
    double det = det3(R);
    if (!(orth <= 1e-4) || !(fabs(det - 1) <= 1e-4))
        return e3g_fail(err, "%s: key '%s': the upper 3x3 is not a rotation (|R R^T - I| = %.3g, "
                             "det = %.6g; expected orthonormal within 1e-4 and det +1)", what, key,
                        orth, det);
    orthonormalize(R);
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            m[4 * i + j] = R[3 * i + j];
    return 0;
}

static int read_extrinsics(const json_t *obj, const char *what, e3g_camera *cam, e3g_err *err)
{
    const json_t *w2c = json_object_get(obj, "world_to_camera");
    const json_t *c2w = json_object_get(obj, "camera_to_world");
    if (w2c && c2w)
        return e3g_fail(err, "%s: both 'world_to_camera' and 'camera_to_world' given (expected "
                             "one)", what);
    if (!w2c && !c2w)
        return e3g_fail(err, "%s: missing key 'world_to_camera' (or 'camera_to_world')", what);
    const char *key = w2c ? "world_to_camera" : "camera_to_world";
    double m[16];
    if (get_matrix(w2c ? w2c : c2w, what, key, m, err) != 0 || check_rigid(m, what, key, err) != 0)
        return -1;
    if (c2w)
        return e3g_camera_from_c2w(cam, m, err) == 0 ? 0 : e3g_failwrap(err, "%s", what);
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++)
            cam->R[3 * i + j] = m[4 * i + j];
        cam->t[i] = m[4 * i + 3];
    }
    return 0;
}

int e3g_camera_from_json(const json_t *obj, const char *what, int allow_extra, e3g_camera *cam,
                         e3g_err *err)
{
    if (!json_is_object(obj))
        return e3g_fail(err, "%s: expected a JSON object (a camera), got %s", what,
                        e3g_json_kind(obj));
    if (!allow_extra && check_known_keys(obj, what, err) != 0)
        return -1;
    e3g_camera c;
    memset(&c, 0, sizeof c);
    const char *names[] = {"fx", "fy", "cx", "cy"};
    double *dst[] = {&c.fx, &c.fy, &c.cx, &c.cy};
    if (get_size(obj, what, "width", &c.width, err) != 0 ||
        get_size(obj, what, "height", &c.height, err) != 0)
        return -1;
    for (int i = 0; i < 4; i++)
        if (get_number(obj, what, names[i], dst[i], err) != 0)
            return -1;
    if (!(c.fx > 0))
        return e3g_fail(err, "%s: key 'fx': expected a positive focal length, got %g", what, c.fx);
    if (!(c.fy > 0))
        return e3g_fail(err, "%s: key 'fy': expected a positive focal length, got %g", what, c.fy);
    if (read_extrinsics(obj, what, &c, err) != 0 || e3g_camera_validate(&c, what, err) != 0)
        return -1;
    *cam = c;
    return 0;
}

json_t *e3g_camera_to_json(const e3g_camera *cam, e3g_camera_form form)
{
    json_t *o = json_object();
    json_object_set_new(o, "width", json_integer(cam->width));
    json_object_set_new(o, "height", json_integer(cam->height));
    json_object_set_new(o, "fx", json_real(cam->fx));
    json_object_set_new(o, "fy", json_real(cam->fy));
    json_object_set_new(o, "cx", json_real(cam->cx));
    json_object_set_new(o, "cy", json_real(cam->cy));
    double m[16];
    if (form == E3G_CAMERA_C2W)
        e3g_camera_c2w(cam, m);
    else
        e3g_camera_w2c(cam, m);
    json_t *a = json_array();
    for (int i = 0; i < 16; i++)
        json_array_append_new(a, json_real(m[i] == 0 ? 0.0 : m[i])); /* no "-0.0" */
    json_object_set_new(o, form == E3G_CAMERA_C2W ? "camera_to_world" : "world_to_camera", a);
    return o;
}

int e3g_camera_load_json(const char *path, e3g_camera *cam, e3g_err *err)
{
    json_error_t je;
    json_t *root = json_load_file(path, JSON_REJECT_DUPLICATES, &je);
    if (!root)
        return e3g_fail(err, "%s:%d: invalid JSON: %s", path, je.line, je.text);
    int rc = e3g_camera_from_json(root, path, 0, cam, err);
    json_decref(root);
    return rc;
}

/* The entry of `list` named by index or "file" name; NULL if none. */
static const json_t *find_view(const json_t *list, const char *view)
{
    char *end;
    long k = strtol(view, &end, 10);
    if (end != view && !*end)
        return k >= 0 && (size_t)k < json_array_size(list) ? json_array_get(list, (size_t)k)
                                                           : NULL;
    for (size_t i = 0; i < json_array_size(list); i++) {
        const json_t *f = json_object_get(json_array_get(list, i), "file");
        if (json_is_string(f) && strcmp(json_string_value(f), view) == 0)
            return json_array_get(list, i);
    }
    return NULL;
}

const json_t *e3g_camera_json_list(const json_t *root, const char *path, e3g_err *err)
{
    const json_t *list = json_is_array(root) ? root : json_object_get(root, "views");
    if (!json_is_array(list)) {
        e3g_fail(err, "%s: expected a JSON array of cameras or an object with a 'views' array",
                 path);
        return NULL;
    }
    return list;
}

int e3g_camera_load_json_view(const char *path, const char *view, e3g_camera *cam, e3g_err *err)
{
    json_error_t je;
    json_t *root = json_load_file(path, JSON_REJECT_DUPLICATES, &je);
    if (!root)
        return e3g_fail(err, "%s:%d: invalid JSON: %s", path, je.line, je.text);
    const json_t *list = e3g_camera_json_list(root, path, err);
    int rc;
    if (!list) {
        rc = -1;
    } else {
        const json_t *v = find_view(list, view);
        char what[4200];
        snprintf(what, sizeof what, "%s: view '%s'", path, view);
        rc = v ? e3g_camera_from_json(v, what, 1, cam, err)
               : e3g_fail(err, "%s: no view '%s' (expected an index 0..%zu or a 'file' name)",
                          path, view, json_array_size(list) ? json_array_size(list) - 1 : 0);
    }
    json_decref(root);
    return rc;
}

int e3g_camera_save_json(const char *path, const e3g_camera *cam, e3g_camera_form form,
                         e3g_err *err)
{
    json_t *o = e3g_camera_to_json(cam, form);
    /* Indented, but each matrix on one line. */
    int rc = e3g_json_write_atomic(path, o, JSON_INDENT(2) | JSON_PRESERVE_ORDER |
                                   JSON_REAL_PRECISION(17) | E3G_JSON_FLAT_ARRAYS, err);
    json_decref(o);
    return rc;
}

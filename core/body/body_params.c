/* body_params.c — SMPL-X pose and shape parameters: zeroing and reading the JSON layout
 * ({"betas": [...], "body_pose": [63 numbers], "hand_pca": 6, ...}, see the README). Missing keys
 * mean zeros; wrong lengths, non-numbers, non-finite values and unknown keys are errors that name
 * the file and the key (unknown keys with the nearest known one). */
#include "body.h"
#include "config.h"
#include "json_util.h"

#include <jansson.h>
#include <math.h>
#include <string.h>

void e3g_pose_params_zero(e3g_pose_params *p)
{
    memset(p, 0, sizeof *p);
}

void e3g_pose_params_from_123(const double v[E3G_POSE_NPARAMS], e3g_pose_params *p)
{
    e3g_pose_params_zero(p);
    const double *x = v + 1;   /* v[0] is the scale, which the reference ignores */
    memcpy(p->transl, x, 3 * sizeof *x), x += 3;
    memcpy(p->global_orient, x, 3 * sizeof *x), x += 3;
    memcpy(p->body_pose, x, 63 * sizeof *x), x += 63;
    memcpy(p->betas, x, 10 * sizeof *x), x += 10, p->n_betas = 10;
    memcpy(p->left_hand_pose, x, 12 * sizeof *x), x += 12;
    memcpy(p->right_hand_pose, x, 12 * sizeof *x), x += 12, p->hand_pca = 12;
    memcpy(p->jaw_pose, x, 3 * sizeof *x), x += 3;
    memcpy(p->leye_pose, x, 3 * sizeof *x), x += 3;
    memcpy(p->reye_pose, x, 3 * sizeof *x), x += 3;
    memcpy(p->expression, x, 10 * sizeof *x), p->n_expression = 10;
}

static const char *const known_keys[] = {
    "betas", "expression", "global_orient", "body_pose", "jaw_pose", "leye_pose", "reye_pose",
    "left_hand_pose", "right_hand_pose", "hand_pca", "flat_hand_mean", "transl",
};

/* Reads the numeric array `key` into dst. Exactly `want` numbers when exact, else 0..want
 * numbers; the count read goes to *n (may be NULL). Absent keys leave dst untouched (zeros). */
static int read_numbers(const char *path, const json_t *root, const char *key, double *dst,
                        int want, int exact, int *n, e3g_err *err)
{
    const json_t *a = json_object_get(root, key);
    if (!a)
        return 0;
    const char *how = exact ? "" : "at most ";
    if (!json_is_array(a))
        return e3g_fail(err, "%s: key '%s': expected an array of %s%d numbers, got %s", path, key,
                        how, want, e3g_json_kind(a));
    int got = (int)json_array_size(a);
    if (exact ? got != want : got > want)
        return e3g_fail(err, "%s: key '%s': expected %s%d numbers, got %d", path, key, how, want,
                        got);
    for (int i = 0; i < got; i++) {
        const json_t *x = json_array_get(a, (size_t)i);
        if (!json_is_number(x))
            return e3g_fail(err, "%s: key '%s': element %d: expected a number, got %s", path,
                            key, i, e3g_json_kind(x));
        double v = json_number_value(x);
        if (!isfinite(v))
            return e3g_fail(err, "%s: key '%s': element %d: expected a finite number", path, key,
                            i);
        dst[i] = v;
    }
    if (n)
        *n = got;
    return 0;
}

static int check_known_keys(const char *path, json_t *root, e3g_err *err)
{
    return e3g_json_check_keys(root, known_keys, E3G_ARRAY_LEN(known_keys), path,
                               "one of betas, expression, global_orient, body_pose, jaw_pose, "
                               "leye_pose, reye_pose, left_hand_pose, right_hand_pose, hand_pca, "
                               "flat_hand_mean, transl", err);
}

static int read_flags(const char *path, const json_t *root, e3g_pose_params *p, e3g_err *err)
{
    const json_t *v = json_object_get(root, "hand_pca");
    if (v) {
        if (!json_is_integer(v) || json_integer_value(v) < 1 || json_integer_value(v) > 45)
            return e3g_fail(err, "%s: key 'hand_pca': expected an integer 1..45 (the number of "
                            "PCA coefficients per hand; omit it for 45-d axis-angle)", path);
        p->hand_pca = (int)json_integer_value(v);
    }
    v = json_object_get(root, "flat_hand_mean");
    if (v) {
        if (!json_is_boolean(v))
            return e3g_fail(err, "%s: key 'flat_hand_mean': expected true or false, got %s", path,
                            e3g_json_kind(v));
        p->flat_hand_mean = json_is_true(v);
    }
    return 0;
}

static int read_params(const char *path, json_t *root, e3g_pose_params *p, e3g_err *err)
{
    if (!json_is_object(root))
        return e3g_fail(err, "%s: expected a JSON object of SMPL-X parameters, got %s", path,
                        e3g_json_kind(root));
    if (check_known_keys(path, root, err) != 0 || read_flags(path, root, p, err) != 0)
        return -1;
    int nh = p->hand_pca > 0 ? p->hand_pca : 45;
    if (read_numbers(path, root, "betas", p->betas, 300, 0, &p->n_betas, err) != 0 ||
        read_numbers(path, root, "expression", p->expression, 100, 0, &p->n_expression, err) != 0 ||
        read_numbers(path, root, "global_orient", p->global_orient, 3, 1, NULL, err) != 0 ||
        read_numbers(path, root, "body_pose", p->body_pose, 63, 1, NULL, err) != 0 ||
        read_numbers(path, root, "jaw_pose", p->jaw_pose, 3, 1, NULL, err) != 0 ||
        read_numbers(path, root, "leye_pose", p->leye_pose, 3, 1, NULL, err) != 0 ||
        read_numbers(path, root, "reye_pose", p->reye_pose, 3, 1, NULL, err) != 0 ||
        read_numbers(path, root, "left_hand_pose", p->left_hand_pose, nh, 1, NULL, err) != 0 ||
        read_numbers(path, root, "right_hand_pose", p->right_hand_pose, nh, 1, NULL, err) != 0 ||
        read_numbers(path, root, "transl", p->transl, 3, 1, NULL, err) != 0)
        return -1;
    return 0;
}

int e3g_pose_params_load_json(const char *path, e3g_pose_params *p, e3g_err *err)
{
    e3g_pose_params_zero(p);
    json_error_t je;
    json_t *root = json_load_file(path, JSON_REJECT_DUPLICATES, &je);
    if (!root)
        return e3g_fail(err, "%s:%d: invalid JSON: %s", path, je.line, je.text);
    int rc = read_params(path, root, p, err);
    json_decref(root);
    if (rc != 0)
        e3g_pose_params_zero(p);
    return rc;
}

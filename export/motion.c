/* motion.c — AMASS-style SMPL-X motions (motion.h): the checked reading of poses, trans, betas,
 * expression and mocap_frame_rate from an .npz, one frame as SMPL-X parameters, and frame
 * ranges ("START:END:STEP") and the frames they pick. Not here: posing (pose.h), output names. */
#include "motion.h"

#include "npy.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

void e3g_motion_free(e3g_motion *m)
{
    if (!m)
        return;
    free(m->poses), free(m->trans), free(m->expression), free(m->betas);
    free(m);
}

/* Key `key` of z, when present, must hold floats. */
static int check_float(const e3g_npz *z, const char *path, const char *key, int required,
                       e3g_err *err)
{
    const e3g_array *a = e3g_npz_get(z, key);
    if (!a)
        return required ? e3g_fail(err, "%s: missing array '%s' (an AMASS-style SMPL-X motion "
                                   "holds poses (N,165) and trans (N,3))", path, key)
                        : 0;
    if (a->dtype != E3G_F4 && a->dtype != E3G_F8)
        return e3g_fail(err, "%s: array '%s': dtype %s, expected <f4 or <f8", path, key,
                        e3g_dtype_name(a->dtype));
    return 0;
}

/* Every entry of a rows x cols array finite; the message names the frame (row). */
static int check_finite(const char *path, const char *key, const double *v, int64_t rows,
                        int64_t cols, e3g_err *err)
{
    for (int64_t i = 0; i < rows * cols; i++)
        if (!isfinite(v[i]))
            return e3g_fail(err, "%s: array '%s': frame %lld, column %lld is %g: expected a "
                            "finite number", path, key, (long long)(i / cols),
                            (long long)(i % cols), v[i]);
    return 0;
}

static int read_fps(const e3g_npz *z, const char *path, double *fps, e3g_err *err)
{
    const e3g_array *a = e3g_npz_get(z, "mocap_frame_rate");
    *fps = 0;
    if (!a)
        return 0;
    if (a->count != 1 || a->ndim > 1 || a->dtype == E3G_B1)
        return e3g_fail(err, "%s: array 'mocap_frame_rate': expected one number (shape ()), "
                        "got %lld values of %s", path, (long long)a->count,
                        e3g_dtype_name(a->dtype));
    double *v;
    int64_t shape[1] = {1};
    int rc = a->ndim == 0 ? e3g_npz_get_f64(z, "mocap_frame_rate", 0, shape, &v, err)
                          : e3g_npz_get_f64(z, "mocap_frame_rate", 1, shape, &v, err);
    if (rc != 0)
        return -1;
    *fps = v[0];
    free(v);
    if (!isfinite(*fps) || !(*fps > 0))
        return e3g_fail(err, "%s: array 'mocap_frame_rate': %g, expected a finite number > 0",
                        path, *fps);
    return 0;
}

static int read_motion(const e3g_npz *z, const char *path, e3g_motion *m, e3g_err *err)
{
    if (check_float(z, path, "poses", 1, err) || check_float(z, path, "trans", 1, err) ||
        check_float(z, path, "betas", 0, err) || check_float(z, path, "expression", 0, err))
        return -1;
    int64_t ps[2] = {-1, E3G_MOTION_POSE_DIM};
    if (e3g_npz_get_f64(z, "poses", 2, ps, &m->poses, err) != 0)
        return -1;
    m->frames = ps[0];
    if (m->frames < 1)
        return e3g_fail(err, "%s: array 'poses': no frames (shape (0,165))", path);
    int64_t ts[2] = {m->frames, 3};
    if (e3g_npz_get_f64(z, "trans", 2, ts, &m->trans, err) != 0)
        return -1;
    if (check_finite(path, "poses", m->poses, m->frames, E3G_MOTION_POSE_DIM, err) ||
        check_finite(path, "trans", m->trans, m->frames, 3, err))
        return -1;
    if (e3g_npz_has(z, "betas")) {
        int64_t bs[1] = {-1};
        if (e3g_npz_get_f64(z, "betas", 1, bs, &m->betas, err) != 0)
            return -1;
        m->n_betas = (int)(bs[0] < 300 ? bs[0] : 300);
        for (int k = 0; k < m->n_betas; k++)
            if (!isfinite(m->betas[k]))
                return e3g_fail(err, "%s: array 'betas': entry %d is %g: expected a finite "
                                "number", path, k, m->betas[k]);
    }
    if (e3g_npz_has(z, "expression")) {
        int64_t es[2] = {m->frames, -1};
        if (e3g_npz_get_f64(z, "expression", 2, es, &m->expression, err) != 0)
            return -1;
        if (es[1] > 100)
            return e3g_fail(err, "%s: array 'expression': %lld coefficients per frame, expected "
                            "at most 100", path, (long long)es[1]);
        m->n_expression = (int)es[1];
        if (check_finite(path, "expression", m->expression, m->frames, es[1], err))
            return -1;
    }
    return read_fps(z, path, &m->fps, err);
}

int e3g_motion_load(const char *path, e3g_motion **out, e3g_err *err)
{
    *out = NULL;
    e3g_npz *z = NULL;
    if (e3g_npz_load(path, &z, err) != 0)
        return -1;
    e3g_motion *m = e3g_calloc(1, sizeof *m);
    int rc = read_motion(z, path, m, err);
    e3g_npz_free(z);
    if (rc != 0) {
        e3g_motion_free(m);
        return -1;
    }
    *out = m;
    return 0;
}

void e3g_motion_frame(const e3g_motion *m, int64_t i, int max_betas, int max_expression,
                      e3g_pose_params *p)
{
    e3g_pose_params_zero(p);
    const double *v = m->poses + i * E3G_MOTION_POSE_DIM;
    memcpy(p->global_orient, v, 3 * sizeof *v);
    memcpy(p->body_pose, v + 3, 63 * sizeof *v);
    memcpy(p->jaw_pose, v + 66, 3 * sizeof *v);
    memcpy(p->leye_pose, v + 69, 3 * sizeof *v);
    memcpy(p->reye_pose, v + 72, 3 * sizeof *v);
    memcpy(p->left_hand_pose, v + 75, 45 * sizeof *v);
    memcpy(p->right_hand_pose, v + 120, 45 * sizeof *v);
    p->hand_pca = 0;
    p->flat_hand_mean = 1;
    memcpy(p->transl, m->trans + i * 3, 3 * sizeof *v);
    p->n_betas = m->n_betas < max_betas ? m->n_betas : max_betas;
    if (p->n_betas > 0)
        memcpy(p->betas, m->betas, (size_t)p->n_betas * sizeof *v);
    p->n_expression = m->n_expression < max_expression ? m->n_expression : max_expression;
    if (p->n_expression > 0)
        memcpy(p->expression, m->expression + i * m->n_expression,
               (size_t)p->n_expression * sizeof *v);
}

/* A whole decimal number >= lo at s[0..len): 0, or -1. Empty text gives `empty`. */
static int parse_field(const char *s, size_t len, int64_t lo, int64_t empty, int64_t *out)
{
    if (len == 0) {
        *out = empty;
        return 0;
    }
    char buf[32];
    if (len >= sizeof buf)
        return -1;
    memcpy(buf, s, len);
    buf[len] = '\0';
    char *end;
    errno = 0;
    long long v = strtoll(buf, &end, 10);
    if (errno || *end || end == buf || v < lo)
        return -1;
    *out = v;
    return 0;
}

int e3g_frame_range_parse(const char *text, e3g_frame_range *r, e3g_err *err)
{
    const char *c1 = strchr(text, ':');
    const char *c2 = c1 ? strchr(c1 + 1, ':') : NULL;
    size_t l0 = c1 ? (size_t)(c1 - text) : strlen(text);
    size_t l1 = c1 ? (c2 ? (size_t)(c2 - c1 - 1) : strlen(c1 + 1)) : 0;
    size_t l2 = c2 ? strlen(c2 + 1) : 0;
    e3g_frame_range f;
    int bad = (c2 && strchr(c2 + 1, ':')) || l0 == 0 ||
              parse_field(text, l0, 0, 0, &f.start) != 0 ||
              parse_field(c1 ? c1 + 1 : "", l1, -1, -1, &f.end) != 0 ||
              parse_field(c2 ? c2 + 1 : "", l2, 1, 1, &f.step) != 0 || (c2 && l2 == 0);
    if (bad)
        return e3g_fail(err, "frames '%s': expected START[:END[:STEP]] (whole numbers: START "
                        ">= 0, END > START or empty / -1 for the last frame, STEP >= 1), e.g. "
                        "0::4", text);
    *r = f;
    return 0;
}

int e3g_frame_range_select(const e3g_frame_range *r, int64_t frames, const char *what,
                           int64_t **idx, int64_t *n, e3g_err *err)
{
    *idx = NULL;
    *n = 0;
    int64_t end = r->end < 0 ? frames : r->end;
    if (r->step < 1 || r->start < 0)
        return e3g_fail(err, "%s: frames %lld:%lld:%lld: expected START >= 0 and STEP >= 1",
                        what, (long long)r->start, (long long)r->end, (long long)r->step);
    if (end > frames || r->start >= frames)
        return e3g_fail(err, "%s: frames %lld:%lld: the motion has %lld frames (0..%lld)", what,
                        (long long)r->start, (long long)(r->end < 0 ? -1 : end),
                        (long long)frames, (long long)frames - 1);
    if (r->start >= end)
        return e3g_fail(err, "%s: frames %lld:%lld pick no frame of the %lld", what,
                        (long long)r->start, (long long)end, (long long)frames);
    *n = (end - r->start + r->step - 1) / r->step;
    *idx = e3g_malloc((size_t)*n * sizeof **idx);
    for (int64_t k = 0; k < *n; k++)
        (*idx)[k] = r->start + k * r->step;
    return 0;
}

/* subjects.c — loading the view sets of all identities for training (subjects.h): cameras,
 * parameters, 8-bit images and the held-out split. Not here: rendering or losses. */
#include "subjects.h"

#include "fsutil.h"
#include "viewset.h"

#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The subject's parameters: e3g_viewset_load has checked that smplx.params_123 holds 123 finite
 * numbers. */
static void read_params(const e3g_viewset *vs, e3g_pose_params *p)
{
    const json_t *a = json_object_get(vs->smplx, "params_123");
    double v[E3G_POSE_NPARAMS];
    for (int i = 0; i < E3G_POSE_NPARAMS; i++)
        v[i] = json_number_value(json_array_get(a, (size_t)i));
    e3g_pose_params_from_123(v, p);
}

static void mark_heldout(const e3g_viewset *vs, int holdout, int *held)
{
    int A = 0, E = 0;
    for (int v = 0; v < vs->count; v++) {
        if (vs->views[v].azimuth_index + 1 > A)
            A = vs->views[v].azimuth_index + 1;
        if (vs->views[v].elevation_index + 1 > E)
            E = vs->views[v].elevation_index + 1;
    }
    for (int k = 0; k < holdout; k++) {
        int az = (int)floor((k + 0.5) * A / holdout), el = k % E, found = -1;
        for (int v = 0; v < vs->count && found < 0; v++)
            if (vs->views[v].azimuth_index == az && vs->views[v].elevation_index == el)
                found = v;
        /* A set that is not a full grid: the k-th of holdout evenly spaced views in file order. */
        if (found < 0 || held[found])
            found = (int)((k + 0.5) * vs->count / holdout);
        while (held[found])
            found = (found + 1) % vs->count;
        held[found] = 1;
    }
}

static int load_one(const char *views_dir, const char *name, int holdout, e3g_subjects *all,
                    e3g_subject *s, e3g_err *err)
{
    char dir[4096];
    snprintf(dir, sizeof dir, "%s/%s", views_dir, name);
    e3g_viewset *vs = NULL;
    if (e3g_viewset_load(dir, E3G_VIEWSET_READ_IMAGES, &vs, err) != 0)
        return -1;
    int rc = -1;
    if (strlen(name) >= E3G_SUBJECT_ID_MAX) {
        e3g_fail(err, "%s: identity name longer than %d characters", dir, E3G_SUBJECT_ID_MAX - 1);
        goto done;
    }
    if (holdout >= vs->count) {
        e3g_fail(err, "%s: %d views, but [train] holdout_views = %d leaves none to train on", dir,
                 vs->count, holdout);
        goto done;
    }
    read_params(vs, &s->pose);
    snprintf(s->id, sizeof s->id, "%s", name);
    s->nviews = vs->count;
    s->cams = e3g_calloc((size_t)vs->count, sizeof *s->cams);
    s->rgb = e3g_calloc((size_t)vs->count, sizeof *s->rgb);
    s->heldout = e3g_calloc((size_t)vs->count, sizeof *s->heldout);
    for (int v = 0; v < vs->count; v++) {
        const e3g_camera *c = &vs->views[v].camera;
        if (all->width == 0)
            all->width = c->width, all->height = c->height;
        if (c->width != all->width || c->height != all->height) {
            e3g_fail(err, "%s/%s: %dx%d, but the first view of the first subject is %dx%d: "
                     "every view must have one size", dir, vs->views[v].file, c->width,
                     c->height, all->width, all->height);
            goto done;
        }
        s->cams[v] = *c;
        int ch = vs->channels[v];
        int64_t np = (int64_t)c->width * c->height;
        uint8_t *dst = s->rgb[v] = e3g_malloc((size_t)np * 3);
        const float *src = vs->images[v];
        for (int64_t i = 0; i < np; i++)
            for (int k = 0; k < 3; k++) {
                float x = src[i * ch + (ch >= 3 ? k : 0)];
                x = x < 0 ? 0 : x > 1 ? 1 : x;
                dst[i * 3 + k] = (uint8_t)lrintf(x * 255.0f);
            }
    }
    mark_heldout(vs, holdout, s->heldout);
    s->train_idx = e3g_malloc((size_t)vs->count * sizeof *s->train_idx);
    for (int v = 0; v < vs->count; v++)
        if (!s->heldout[v])
            s->train_idx[s->ntrain++] = v;
    rc = 0;
done:
    e3g_viewset_free(vs);
    return rc;
}

static void subject_free(e3g_subject *s)
{
    for (int v = 0; s->rgb && v < s->nviews; v++)
        free(s->rgb[v]);
    free(s->rgb);
    free(s->cams);
    free(s->heldout);
    free(s->train_idx);
}

int e3g_subjects_load(const char *views_dir, int holdout, int max_subjects,
                      e3g_subjects **out, e3g_err *err)
{
    char **names = NULL;
    int n = 0;
    if (e3g_list_dirs(views_dir, 1, "identity", &names, &n, err) != 0)
        return -1;
    if (n == 0) {
        e3g_free_names(names, n);
        return e3g_fail(err, "%s: no identity folders (run the views stage first)", views_dir);
    }
    int total = n;
    if (max_subjects > 0 && n > max_subjects)
        n = max_subjects;
    e3g_subjects *all = e3g_calloc(1, sizeof *all);
    all->s = e3g_calloc((size_t)n, sizeof *all->s);
    int rc = 0;
    for (int i = 0; i < n && rc == 0; i++, all->count++)
        rc = load_one(views_dir, names[i], holdout, all, &all->s[i], err);
    e3g_free_names(names, total);
    if (rc != 0) {
        e3g_subjects_free(all);
        return -1;
    }
    *out = all;
    return 0;
}

void e3g_subjects_free(e3g_subjects *all)
{
    if (!all)
        return;
    for (int i = 0; i < all->count; i++)
        subject_free(&all->s[i]);
    free(all->s);
    free(all);
}

void e3g_subject_image(const e3g_subjects *all, const e3g_subject *s, int v, float *rgb)
{
    int64_t n = (int64_t)all->width * all->height * 3;
    for (int64_t i = 0; i < n; i++)
        rgb[i] = s->rgb[v][i] * (1.0f / 255.0f);
}

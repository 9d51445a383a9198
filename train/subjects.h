/* subjects.h — the training data of e3g-train: every identity under views/ (core/image/viewset.h)
 * with its cameras, its SMPL-X parameters (smplx "params_123") and its images as 8-bit RGB over
 * white, and the fixed split of each subject's views into training and held-out views.
 * Everything is loaded into memory (8-bit: 24 subjects x 54 views at 256^2 take 255 MB; the
 * paper's 500 x 54 at 1024^2 would not fit, and needs per-batch loading — not built). */
#ifndef E3G_TRAIN_SUBJECTS_H
#define E3G_TRAIN_SUBJECTS_H

#include "body.h"
#include "camera.h"
#include "e3g.h"

#include <stdint.h>

#define E3G_SUBJECT_ID_MAX 32

typedef struct e3g_subject {
    char id[E3G_SUBJECT_ID_MAX];
    e3g_pose_params pose;
    int nviews;
    e3g_camera *cams;        /* nviews */
    uint8_t **rgb;           /* nviews images, width x height x 3 */
    int *heldout;            /* nviews flags: 1 = never trained on */
    int ntrain;              /* views with heldout 0 */
    int *train_idx;          /* ntrain view indices */
} e3g_subject;

typedef struct e3g_subjects {
    int count;
    e3g_subject *s;
    int width, height;       /* one size for every view of every subject */
} e3g_subjects;

/* The held-out views of a view grid: for k = 0..holdout-1 the view with azimuth index
 * floor((k + 0.5) * A / holdout) and elevation index k mod E (A azimuths, E elevations found in
 * the set), i.e. spread over azimuth and elevation. */

/* Loads views_dir/<id>/ for every identity folder (sorted by name). holdout: views per subject
 * kept out of training (0..nviews-1). max_subjects > 0 keeps the first N. Errors name the
 * folder, file and key: different image sizes, a view without an image, a bad params_123. */
int e3g_subjects_load(const char *views_dir, int holdout, int max_subjects,
                      e3g_subjects **out, e3g_err *err);
void e3g_subjects_free(e3g_subjects *s);

/* View v of subject s as float RGB in [0, 1] (width x height x 3). */
void e3g_subject_image(const e3g_subjects *all, const e3g_subject *s, int v, float *rgb);

#endif

/* sample.h — e3g-sample's library: new avatars drawn from the trained prior (DDIM on the
 * activated codes with the EMA UNet of train/model.npz, decoded by the EMA decoders in eval
 * mode), the contact sheet of them, and the memorisation measures of issue 12:
 *   - nearest training / held-out subject: each sample rendered in subject j's pose and body
 *     shape from measure_views of j's cameras and compared with j's images (mean PSNR, SSIM over
 *     those views); the nearest subject of a set is the one of highest mean PSNR. A model that
 *     copies its training subjects is much closer to them than to held-out subjects of the same
 *     generator;
 *   - spread: the mean PSNR over all pairs of samples of their contact-sheet renders (one pose,
 *     the same cameras): high means the samples look alike;
 *   - person-likeness: the IoU of each sample's silhouette (alpha > 0.5) with the silhouette of
 *     the bare body model posed as the sheet (SMPL-X mesh, ray cast), averaged over the sheet
 *     views; the fraction of samples at IoU >= 0.8.
 * Sample k's noise comes from a seed of ([pipeline] seed, [sample] seed, k) alone, so it is the
 * same whatever the count; everything is bit-identical for any thread count.
 * FID / KID (with [sample] inception): the contact-sheet renders of the samples against the
 * training subjects' images from the same camera indices, through train/inception.h, fid.h.
 * Not here:
 * option parsing (sample_main.c). */
#ifndef E3G_TRAIN_SAMPLE_H
#define E3G_TRAIN_SAMPLE_H

#include "config.h"
#include "e3g.h"
#include "model.h"
#include "render_eval.h"
#include "subjects.h"

#include <stdint.h>

#define E3G_SAMPLE_IOU_PERSON 0.8   /* a silhouette at least this close to the body's: a person */

typedef struct e3g_sample_config {
    int count;              /* samples */
    int steps;              /* DDIM steps (reference 50) */
    uint64_t pipeline_seed, seed;
    int measure_views;      /* views per reference subject in the nearest-subject measure */
    int sheet_views;        /* contact-sheet columns (also the spread and silhouette views) */
    char pose[4096];        /* pose JSON of the sheet; empty: the first training subject's */
    double betas[10];       /* the sheet body's shape, when nbetas > 0 */
    int nbetas;
    int max_subjects;       /* [train] max_subjects: the training subjects the model saw */
    char inception[4096];   /* FID Inception-v3 weights .npz (train/inception.h); empty: no FID */
} e3g_sample_config;

/* The [sample] section (and [pipeline] seed, [train] max_subjects) of a validated config. */
int e3g_sample_config_from(const e3g_config *cfg, e3g_sample_config *c, e3g_err *err);

/* The noise seed of sample k. */
uint64_t e3g_sample_seed(const e3g_sample_config *c, int k);

/* One activated code (c x h x w of the model) by DDIM from seed. Fails when the model has no
 * UNet ([train] prior off). */
int e3g_sample_code(const e3g_model *m, int steps, uint64_t seed, float *code, e3g_err *err);

/* n distinct views of a camera rig spread in azimuth: for k < n the camera whose azimuth about
 * the rig's centre (mean camera centre; azimuth atan2(x, z), 0 = front +z) is nearest 2 pi k / n,
 * ties (a ring above another) to the one nearest the rig's mean height. n <= ncams. */
void e3g_sample_pick_views(const e3g_camera *cams, int ncams, int n, int *out);

/* Silhouettes (1 = covered) of the body model in pose p, one per camera (width x height each),
 * by ray casting its mesh. masks: n caller arrays. */
int e3g_sample_body_masks(const e3g_body *b, const e3g_pose_params *p, const e3g_camera *cams,
                          int n, uint8_t **masks, e3g_err *err);
/* IoU of {alpha > 0.5} and {mask != 0} over npix pixels; 1 when both are empty. */
double e3g_silhouette_iou(const float *alpha, const uint8_t *mask, int64_t npix);

/* The avatar in r (decoded) against every subject of set: in subject j's pose (dps[j]) from
 * nviews of its cameras (e3g_sample_pick_views), mean PSNR and SSIM over them into psnr[j],
 * ssim[j]. */
int e3g_sample_compare(e3g_render_eval *r, const e3g_subjects *set, const e3g_deform_pose *dps,
                       int nviews, double *psnr, double *ssim, e3g_err *err);
/* Index of the highest of psnr[0..n) (the first of equals); -1 when n == 0. */
int e3g_sample_nearest(const double *psnr, int n);
/* Mean over pairs k < l of samples and over views v of the PSNR of imgs[k][v] and imgs[l][v]
 * (imgs[k * nviews + v], n floats each); NaN with fewer than 2 samples. */
double e3g_sample_pairwise_psnr(const float *const *imgs, int count, int nviews, int64_t n);

typedef struct e3g_sample_inputs {
    const e3g_model *model;
    const e3g_body *body;
    const e3g_subjects *train;     /* the training subjects (views/) */
    const e3g_subjects *heldout;   /* held-out subjects (views_heldout/), or NULL */
    e3g_hash128 template_hash;
    const char *version;           /* the program's version line, into metrics.json */
} e3g_sample_inputs;

/* Draws c->count samples and writes into out_dir: <k>.npz (k = 0000, ...; the avatar file of
 * core/body/avatar.h), contact_sheet.png (a row per sample, sheet_views columns) and
 * metrics.json (keys: README), each atomically, metrics.json last. Everything is computed
 * before the first file is written: a failure to load, sample or measure writes nothing. */
int e3g_sample_run(const e3g_sample_config *c, const e3g_sample_inputs *in, const char *out_dir,
                   e3g_err *err);

#endif

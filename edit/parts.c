/* parts.c — the editable regions on the dense template and the UV layout, and mask PNGs
 * (parts.h). The rules are plain geometry in the canonical pose; nothing here knows an avatar. */
#include "parts.h"

#include "fsutil.h"
#include "image.h"
#include "suggest.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Joint indices (SMPL-X order, which the synthetic body shares). */
enum {
    J_PELVIS = 0, J_LHIP = 1, J_RHIP = 2, J_SPINE1 = 3, J_LANKLE = 7, J_RANKLE = 8, J_NECK = 12,
    J_HEAD = 15, J_LSHOULDER = 16, J_RSHOULDER = 17, J_LWRIST = 20, J_RWRIST = 21, J_JAW = 22,
    J_LEYE = 23, J_REYE = 24, J_FINGERS = 25
};

static const char *const NAMES[E3G_EDIT_NPARTS] = {
    "face", "hair", "upper_clothes", "lower_clothes", "shoes", "hands",
};

const char *e3g_edit_part_name(int part)
{
    return part >= 0 && part < E3G_EDIT_NPARTS ? NAMES[part] : "none";
}

int e3g_edit_part_find(const char *name, const char *what, e3g_err *err)
{
    for (int p = 0; p < E3G_EDIT_NPARTS; p++)
        if (strcmp(name, NAMES[p]) == 0)
            return p;
    const char *near = e3g_suggest(name, NAMES, E3G_EDIT_NPARTS);
    char hint[96] = "";
    if (near)
        snprintf(hint, sizeof hint, " (did you mean '%s'?)", near);
    e3g_fail(err, "%s: unknown part '%s'%s; expected one of face, hair, upper_clothes, "
             "lower_clothes, shoes, hands", what, name, hint);
    return -1;
}

/* The template's landmarks the rules are written in (canonical pose). */
typedef struct landmarks {
    double waist, hem, neck, ankle, eye, eye_z, head, mid_x;
    double shoulder_x, wrist_x;   /* |x| of the shoulder and wrist joints, both sides' mean */
} landmarks;

static void get_landmarks(const e3g_dense *d, landmarks *L)
{
    const double *J = d->joints_template;
#define JY(j) J[3 * (j) + 1]
    L->waist = JY(J_PELVIS) + 0.25 * (JY(J_SPINE1) - JY(J_PELVIS)) + 0.03;
    L->hem = L->waist - 0.07;
    L->neck = JY(J_NECK);
    L->ankle = 0.5 * (JY(J_LANKLE) + JY(J_RANKLE));
    L->eye = 0.5 * (JY(J_LEYE) + JY(J_REYE));
    L->eye_z = 0.5 * (J[3 * J_LEYE + 2] + J[3 * J_REYE + 2]);
    L->head = JY(J_HEAD);
#undef JY
    L->mid_x = J[3 * J_HEAD];
    L->shoulder_x = 0.5 * (fabs(J[3 * J_LSHOULDER] - L->mid_x) + fabs(J[3 * J_RSHOULDER] - L->mid_x));
    L->wrist_x = 0.5 * (fabs(J[3 * J_LWRIST] - L->mid_x) + fabs(J[3 * J_RWRIST] - L->mid_x));
}

static int dominant_joint(const double *w)
{
    int best = 0;
    for (int j = 1; j < E3G_NJOINTS; j++)
        if (w[j] > w[best])
            best = j;
    return best;
}

static double smoothstep(double a, double b, double x)
{
    double t = (x - a) / (b - a);
    t = t < 0 ? 0 : t > 1 ? 1 : t;
    return t * t * (3 - 2 * t);
}

/* The long hairstyle's hairline at angle theta around the head (0 front, pi back). */
static double hairline(const landmarks *L, double theta)
{
    double front = L->eye + 0.028, side = L->eye - 0.035, back = L->head - 0.08;
    double t = fabs(theta) / M_PI;
    return t < 0.5 ? front + (side - front) * smoothstep(0.2, 0.5, t)
                   : side + (back - side) * smoothstep(0.5, 0.85, t);
}

static int label_of(const landmarks *L, int part, int j, const double *p)
{
    if (part == E3G_PART_LHAND || part == E3G_PART_RHAND)
        return E3G_EDIT_HANDS;
    int headj = j == J_HEAD || j == J_JAW || j == J_LEYE || j == J_REYE;
    if (part == E3G_PART_FACE || headj) {
        double x = p[0] - L->mid_x;
        double theta = atan2(x, p[2] - (L->eye_z - 0.09));
        int hair = (j == J_HEAD || j == J_JAW) && p[1] >= L->neck - 0.02 && fabs(x) <= 0.16 &&
                   p[1] >= hairline(L, theta) &&
                   !(p[1] < L->eye - 0.01 && fabs(theta) < 0.45 * M_PI);
        if (hair)
            return E3G_EDIT_HAIR;
        return fabs(theta) < 0.5 * M_PI ? E3G_EDIT_FACE : -1;
    }
    if (j >= J_FINGERS || j == J_LWRIST || j == J_RWRIST || (j == J_NECK && p[1] > L->neck - 0.015))
        return -1;
    if (p[1] < L->ankle + 0.03)
        return E3G_EDIT_SHOES;
    double ax = fabs(p[0] - L->mid_x);
    if (ax > L->shoulder_x + 0.02) /* on an arm (T-pose: all above the waist) */
        return ax < L->wrist_x - 0.03 ? E3G_EDIT_UPPER : -1;
    if (p[1] > L->hem && j != J_LHIP && j != J_RHIP)
        return E3G_EDIT_UPPER;
    return p[1] < L->waist ? E3G_EDIT_LOWER : -1;
}

void e3g_edit_part_labels(const e3g_dense *d, int8_t *label)
{
    landmarks L;
    get_landmarks(d, &L);
    for (int t = 0; t < d->nf; t++)
        label[t] = (int8_t)label_of(&L, d->anchor_part[t],
                                    dominant_joint(d->anchor_weights + (int64_t)t * E3G_NJOINTS),
                                    d->anchor_position + 3 * (int64_t)t);
}

static int texel_of(double u, int n)
{
    int i = (int)floor(u * n);
    return i < 0 ? 0 : i >= n ? n - 1 : i;
}

void e3g_edit_texel_mask(const e3g_uvmap *um, const uint8_t *sel, int h, int w, uint8_t *mask)
{
    int sy = (um->h + h - 1) / h, sx = (um->w + w - 1) / w;
    for (int j = 0; j < h; j++)
        for (int i = 0; i < w; i++) {
            int in = 0;
            for (int a = 0; a < sy; a++)
                for (int b = 0; b < sx; b++) {
                    double u = (i + (b + 0.5) / sx) / w, v = (j + (a + 0.5) / sy) / h;
                    int f = um->face[(int64_t)texel_of(v, um->h) * um->w + texel_of(u, um->w)];
                    in += sel[f] != 0;
                }
            mask[(int64_t)j * w + i] = 2 * in >= sx * sy;
        }
}

void e3g_edit_gaussians_in_mask(const e3g_dense *d, const uint8_t *mask, int h, int w,
                                uint8_t *sel)
{
    for (int t = 0; t < d->nf; t++) {
        const double *uv = d->anchor_uv + 2 * (int64_t)t;
        sel[t] = mask[(int64_t)texel_of(uv[1], h) * w + texel_of(uv[0], w)] != 0;
    }
}

void e3g_edit_texel_point(const e3g_uvmap *um, int h, int w, int j, int i, double p[3])
{
    int64_t k = (int64_t)texel_of((j + 0.5) / h, um->h) * um->w + texel_of((i + 0.5) / w, um->w);
    memcpy(p, um->position + 3 * k, 3 * sizeof *p);
}

int e3g_edit_mask_load(const char *path, int h, int w, uint8_t *mask, e3g_err *err)
{
    float *px = NULL;
    int iw, ih, ch;
    if (e3g_image_read(path, &px, &iw, &ih, &ch, err) != 0)
        return e3g_failwrap(err, "mask");
    if (iw != w || ih != h) {
        free(px);
        return e3g_fail(err, "%s: mask of %d x %d pixels, expected %d x %d (the code's size: "
                        "one pixel per texel; `e3g-edit masks` writes masks of that size)", path,
                        iw, ih, w, h);
    }
    int nc = ch >= 3 ? 3 : 1;
    for (int64_t k = 0; k < (int64_t)w * h; k++) {
        double s = 0;
        for (int c = 0; c < nc; c++)
            s += px[k * ch + c];
        mask[k] = s / nc >= 0.5;
    }
    free(px);
    return 0;
}

int e3g_edit_mask_save(const char *path, const uint8_t *mask, int h, int w, e3g_err *err)
{
    float *px = e3g_malloc((size_t)w * h * sizeof *px);
    for (int64_t k = 0; k < (int64_t)w * h; k++)
        px[k] = mask[k] ? 1.0f : 0.0f;
    int rc = e3g_image_write(path, px, w, h, 1, err);
    free(px);
    return rc;
}

int e3g_edit_masks_write(const e3g_dense *d, const e3g_uvmap *um, int h, int w,
                         const char *dir, e3g_err *err)
{
    static const float COLOUR[E3G_EDIT_NPARTS][3] = {
        {1.0f, 0.8f, 0.6f}, {0.5f, 0.3f, 0.1f}, {0.2f, 0.4f, 1.0f},
        {0.1f, 0.7f, 0.3f}, {0.8f, 0.1f, 0.1f}, {1.0f, 1.0f, 0.2f},
    };
    if (e3g_mkdirs(dir, err) != 0)
        return -1;
    int8_t *label = e3g_malloc((size_t)d->nf);
    uint8_t *sel = e3g_malloc((size_t)d->nf), *mask = e3g_malloc((size_t)w * h);
    float *rgb = e3g_calloc((size_t)w * h * 3, sizeof *rgb);
    e3g_edit_part_labels(d, label);
    char path[4200];
    int rc = 0;
    for (int p = 0; p < E3G_EDIT_NPARTS && rc == 0; p++) {
        for (int t = 0; t < d->nf; t++)
            sel[t] = label[t] == p;
        e3g_edit_texel_mask(um, sel, h, w, mask);
        for (int64_t k = 0; k < (int64_t)w * h; k++)
            if (mask[k])
                memcpy(rgb + 3 * k, COLOUR[p], sizeof COLOUR[p]);
        snprintf(path, sizeof path, "%s/%s.png", dir, NAMES[p]);
        rc = e3g_edit_mask_save(path, mask, h, w, err);
    }
    snprintf(path, sizeof path, "%s/parts.png", dir);
    if (rc == 0)
        rc = e3g_image_write(path, rgb, w, h, 3, err);
    free(label), free(sel), free(mask), free(rgb);
    return rc;
}

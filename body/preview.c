/* preview.c — PNG previews of a body model (e3g-body --preview DIR): the T-pose and one posed frame
 * (bent elbows, spread fingers, open jaw), each from the front and from the body's left side,
 * ray cast by core/meshrender with 2x2 supersampling on white, coloured by part label, framed
 * automatically from the posed vertices. Writes DIR/{tpose,posed}_{front,side}.png atomically. */
#include "preview.h"

#include "camera.h"
#include "fsutil.h"
#include "image.h"
#include "meshrender.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

enum { DEFAULT_SIZE = 768, SUPERSAMPLE = 2 };

/* Part colours (display-encoded): warm skin for the body, a lighter peach face, and the two hands
 * in soft blue (left) and green (right) so left and right read at a glance. */
static const float PART_RGB[4][3] = {
    [E3G_PART_BODY] = {0.86f, 0.68f, 0.56f},
    [E3G_PART_FACE] = {0.97f, 0.84f, 0.70f},
    [E3G_PART_LHAND] = {0.52f, 0.68f, 0.90f},
    [E3G_PART_RHAND] = {0.56f, 0.82f, 0.58f},
};
static const float WHITE[3] = {1.0f, 1.0f, 1.0f};
/* Fraction of the image the silhouette's bounding box may fill, and the camera distance in units
 * of the body's bounding-box diagonal (far enough for mild perspective, as a portrait lens). */
static const double FILL = 0.90, DISTANCE = 3.0;

/* Finger abduction about the palm normal (the vertical axis in the T-pose, palms down), radians,
 * for the first joint of index, middle, pinky, ring, thumb (the SMPL-X hand joint order), on the
 * left hand; the right hand mirrors it. Index and thumb fan forward (+z), ring and pinky back. */
static const double LEFT_SPREAD[5] = {-0.22, -0.04, 0.34, 0.16, -0.30};

void e3g_preview_pose(const e3g_body *b, e3g_pose_params *p)
{
    e3g_pose_params_zero(p);
    p->flat_hand_mean = 0;
    /* Elbows (joints 18, 19; body_pose starts at joint 1) flexed 90 degrees about the vertical:
     * the forearms swing forward from the T-pose. */
    p->body_pose[3 * (18 - 1) + 1] = -M_PI / 2;
    p->body_pose[3 * (19 - 1) + 1] = M_PI / 2;
    for (int k = 0; k < 5; k++) {
        p->left_hand_pose[9 * k + 1] = LEFT_SPREAD[k];
        p->right_hand_pose[9 * k + 1] = -LEFT_SPREAD[k];
    }
    p->jaw_pose[0] = 0.35;
    if (b->n_shapedirs > b->shape_space) {
        p->expression[0] = 2.0; /* the first expression component: jaw open on the synthetic body */
        p->n_expression = 1;
    }
}

static void part_colours(const e3g_body *b, float *rgb)
{
    for (int v = 0; v < b->nv; v++) {
        int part = b->parts ? b->parts[v] : E3G_PART_BODY;
        if (part < 0 || part > 3)
            part = E3G_PART_BODY;
        memcpy(rgb + 3 * v, PART_RGB[part], sizeof PART_RGB[part]);
    }
}

/* A camera on the `back` side of the body's bounding-box centre looking at it, world y up, focal
 * length and principal point chosen so the projected vertices fill FILL of the image, centred. */
static int frame_camera(const double *verts, int nv, const double back[3], int w, int h,
                        e3g_camera *cam, e3g_err *err)
{
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (int v = 0; v < nv; v++)
        for (int d = 0; d < 3; d++) {
            lo[d] = fmin(lo[d], verts[3 * v + d]);
            hi[d] = fmax(hi[d], verts[3 * v + d]);
        }
    double c[3], diag2 = 0;
    for (int d = 0; d < 3; d++) {
        c[d] = 0.5 * (lo[d] + hi[d]);
        diag2 += (hi[d] - lo[d]) * (hi[d] - lo[d]);
    }
    double dist = DISTANCE * sqrt(diag2);
    if (!(dist > 0))
        return e3g_fail(err, "preview: the body has no extent (all vertices coincide)");
    double eye[3] = {c[0] + dist * back[0], c[1] + dist * back[1], c[2] + dist * back[2]};
    const double up[3] = {0, 1, 0};
    if (e3g_camera_look_at(cam, eye, c, up, err) != 0)
        return -1;
    double xmin = INFINITY, xmax = -INFINITY, ymin = INFINITY, ymax = -INFINITY;
    for (int v = 0; v < nv; v++) {
        double pc[3];
        e3g_camera_to_cam(cam, verts + 3 * v, pc);
        xmin = fmin(xmin, pc[0] / pc[2]);
        xmax = fmax(xmax, pc[0] / pc[2]);
        ymin = fmin(ymin, pc[1] / pc[2]);
        ymax = fmax(ymax, pc[1] / pc[2]);
    }
    double f = fmin(FILL * w / fmax(xmax - xmin, 1e-9), FILL * h / fmax(ymax - ymin, 1e-9));
    cam->width = w;
    cam->height = h;
    cam->fx = cam->fy = f;
    cam->cx = 0.5 * w - f * 0.5 * (xmin + xmax);
    cam->cy = 0.5 * h - f * 0.5 * (ymin + ymax);
    return 0;
}

/* Renders one view and writes it as an RGB PNG (already composited over white). */
static int render_view(e3g_meshrender *r, const double *verts, int nv, const float *rgb,
                       const double back[3], int w, int h, const char *path, e3g_err *err)
{
    e3g_camera cam;
    if (frame_camera(verts, nv, back, w, h, &cam, err) != 0)
        return e3g_failwrap(err, "%s", path);
    size_t npix = (size_t)w * h;
    float *rgba = e3g_malloc(npix * 4 * sizeof *rgba);
    int rc = e3g_meshrender_render(r, &cam, SUPERSAMPLE, rgb, WHITE, rgba, err);
    if (rc == 0) {
        float *img = e3g_malloc(npix * 3 * sizeof *img);
        for (size_t i = 0; i < npix; i++)
            memcpy(img + 3 * i, rgba + 4 * i, 3 * sizeof *img);
        rc = e3g_image_write(path, img, w, h, 3, err);
        free(img);
    } else {
        e3g_failwrap(err, "%s", path);
    }
    free(rgba);
    return rc;
}

/* Poses the body and renders the front (camera on +z, the way the body faces) and side (camera on
 * +x, seeing the body's left side) views as DIR/<name>_front.png and DIR/<name>_side.png. */
static int render_pose(e3g_meshrender *r, const e3g_body *b, const e3g_pose_params *p,
                       const float *rgb, const char *dir, const char *name, int w, int h,
                       e3g_err *err)
{
    double *verts = e3g_malloc((size_t)b->nv * 3 * sizeof *verts);
    int rc = e3g_body_lbs(b, p, verts, NULL, NULL, err);
    if (rc == 0)
        rc = e3g_meshrender_set_mesh(r, verts, b->nv, b->faces, b->nf, err);
    static const double FRONT[3] = {0, 0, 1}, SIDE[3] = {1, 0, 0};
    const double *backs[2] = {FRONT, SIDE};
    const char *views[2] = {"front", "side"};
    for (int k = 0; k < 2 && rc == 0; k++) {
        char path[4096];
        if (snprintf(path, sizeof path, "%s/%s_%s.png", dir, name, views[k]) >= (int)sizeof path)
            rc = e3g_fail(err, "preview: %s: path too long", dir);
        else
            rc = render_view(r, verts, b->nv, rgb, backs[k], w, h, path, err);
    }
    free(verts);
    return rc;
}

int e3g_body_preview(const e3g_body *b, const char *dir, int size, e3g_err *err)
{
    if (size == 0)
        size = DEFAULT_SIZE;
    if (size < 16 || size > 8192)
        return e3g_fail(err, "preview: size %d, expected 16..8192 pixels (or 0 for %d)", size,
                        DEFAULT_SIZE);
    int h = size, w = 2 * (int)lround(size * 3.0 / 8.0); /* 3/4 of the height, rounded to even */
    if (e3g_mkdirs(dir, err) != 0)
        return -1;
    e3g_meshrender *r = e3g_meshrender_new(err);
    if (!r)
        return -1;
    float *rgb = e3g_malloc((size_t)b->nv * 3 * sizeof *rgb);
    part_colours(b, rgb);
    e3g_pose_params p;
    e3g_pose_params_zero(&p);
    p.flat_hand_mean = 1; /* the T-pose proper: flat hands even where hands_mean is not zero */
    int rc = render_pose(r, b, &p, rgb, dir, "tpose", w, h, err);
    if (rc == 0) {
        e3g_preview_pose(b, &p);
        rc = render_pose(r, b, &p, rgb, dir, "posed", w, h, err);
    }
    free(rgb);
    e3g_meshrender_free(r);
    return rc;
}

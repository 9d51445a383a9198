/* preview.c — previews of posed avatars (preview.h): boxes from the posed body, the framing
 * camera, timed renders over white with the core rasterizer, and grids of tiles written as PNG.
 * Not here: choosing what to render or where it goes. */
#include "preview.h"

#include "fsutil.h"
#include "image.h"
#include "log.h"
#include "splat.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define PREVIEW_MAX_PIXELS (1LL << 28)
#define PREVIEW_MARGIN 1.12 /* the box's cylinder fills 1 / 1.12 of the half view */
#define PREVIEW_PAD 0.08    /* metres around the bare body: clothes and hair reach beyond it */

void e3g_preview_box_empty(e3g_preview_box *b)
{
    for (int k = 0; k < 3; k++)
        b->lo[k] = INFINITY, b->hi[k] = -INFINITY;
}

int e3g_preview_box_add_pose(e3g_preview_box *b, const e3g_body *body, const e3g_pose_params *p,
                             e3g_err *err)
{
    double *v = e3g_malloc((size_t)body->nv * 3 * sizeof *v);
    int rc = e3g_body_lbs(body, p, v, NULL, NULL, err);
    for (int i = 0; rc == 0 && i < body->nv; i++)
        for (int k = 0; k < 3; k++) {
            b->lo[k] = fmin(b->lo[k], v[3 * i + k] - PREVIEW_PAD);
            b->hi[k] = fmax(b->hi[k], v[3 * i + k] + PREVIEW_PAD);
        }
    free(v);
    return rc == 0 ? 0 : e3g_failwrap(err, "preview framing");
}

int e3g_preview_camera(const e3g_preview_box *b, int size, double azimuth, e3g_camera *cam,
                       e3g_err *err)
{
    if (size < 1 || size > E3G_PREVIEW_MAX_SIZE)
        return e3g_fail(err, "preview: size %d, expected 1..%d", size, E3G_PREVIEW_MAX_SIZE);
    if (!(b->lo[0] <= b->hi[0] && b->lo[1] <= b->hi[1] && b->lo[2] <= b->hi[2]))
        return e3g_fail(err, "preview: nothing to frame (an empty box)");
    double c[3], half[3];
    for (int k = 0; k < 3; k++)
        c[k] = 0.5 * (b->lo[k] + b->hi[k]), half[k] = 0.5 * (b->hi[k] - b->lo[k]);
    /* The box's bounding cylinder about the vertical axis through c: radius r, half-height h;
     * seen from any azimuth it spans at most (2r) x (2h) at distance d - r. */
    double r = sqrt(half[0] * half[0] + half[2] * half[2]), h = half[1];
    double t = tan(0.5 * E3G_PREVIEW_FOV);
    double d = r + PREVIEW_MARGIN * fmax(fmax(h, r), 1e-3) / t;
    double eye[3] = {c[0] + d * sin(azimuth), c[1], c[2] + d * cos(azimuth)};
    double up[3] = {0, 1, 0};
    e3g_camera_intrinsics_fov(cam, size, size, E3G_PREVIEW_FOV);
    return e3g_camera_look_at(cam, eye, c, up, err);
}

struct e3g_previewer {
    e3g_splat_ws *ws;
    int64_t renders;
    double seconds;
};

e3g_previewer *e3g_previewer_new(void)
{
    e3g_previewer *p = e3g_calloc(1, sizeof *p);
    p->ws = e3g_splat_ws_new();
    return p;
}

void e3g_previewer_free(e3g_previewer *p)
{
    if (!p)
        return;
    e3g_splat_ws_free(p->ws);
    free(p);
}

int e3g_preview_render(e3g_previewer *p, const e3g_camera *cam, const e3g_gaussians *g,
                       float *rgb, e3g_err *err)
{
    static const float white[3] = {1, 1, 1};
    double t0 = e3g_now();
    if (e3g_splat_forward(p->ws, cam, g, white, rgb, NULL, NULL, err) != 0)
        return e3g_failwrap(err, "preview");
    p->seconds += e3g_now() - t0;
    p->renders++;
    int64_t n = (int64_t)cam->width * cam->height * 3;
    for (int64_t i = 0; i < n; i++)
        rgb[i] = rgb[i] < 0 ? 0.0f : rgb[i] > 1 ? 1.0f : rgb[i];
    return 0;
}

void e3g_preview_stats(const e3g_previewer *p, int64_t *renders, double *seconds)
{
    *renders = p->renders;
    *seconds = p->seconds;
}

int e3g_preview_grid_init(e3g_preview_grid *g, int rows, int cols, int tile, e3g_err *err)
{
    memset(g, 0, sizeof *g);
    if (rows < 1 || cols < 1 || tile < 1 ||
        (int64_t)rows * cols * tile * tile > PREVIEW_MAX_PIXELS)
        return e3g_fail(err, "preview: a grid of %d x %d tiles of %d px: expected at most %lld "
                        "pixels in all (fewer avatars, poses or a smaller preview size)", rows,
                        cols, tile, (long long)PREVIEW_MAX_PIXELS);
    g->rows = rows, g->cols = cols, g->tile = tile;
    size_t n = (size_t)rows * cols * tile * tile * 3;
    g->px = e3g_malloc(n * sizeof *g->px);
    for (size_t i = 0; i < n; i++)
        g->px[i] = 1.0f;
    return 0;
}

void e3g_preview_grid_release(e3g_preview_grid *g)
{
    free(g->px);
    memset(g, 0, sizeof *g);
}

void e3g_preview_grid_put(e3g_preview_grid *g, int r, int c, const float *rgb)
{
    int64_t W = (int64_t)g->cols * g->tile, t = g->tile;
    for (int64_t y = 0; y < t; y++)
        memcpy(g->px + (((int64_t)r * t + y) * W + (int64_t)c * t) * 3, rgb + y * t * 3,
               (size_t)t * 3 * sizeof *rgb);
}

int e3g_preview_grid_save(const e3g_preview_grid *g, const char *path, e3g_err *err)
{
    if (e3g_mkdirs_for(path, err) != 0)
        return -1;
    return e3g_image_write(path, g->px, g->cols * g->tile, g->rows * g->tile, 3, err);
}

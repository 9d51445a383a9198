/* preview.h — pictures of posed avatars for a person to look at, drawn by the core rasterizer
 * (splat.h) over white: square views of at most E3G_PREVIEW_MAX_SIZE pixels, framed on the posed
 * body model (so stray Gaussians do not move the camera and the frames of a motion share one
 * framing), put side by side into grids (a turntable strip, a contact sheet, one frame) and
 * written as PNG. Counts the rasterizer's time and renders, for the frames/s the program prints.
 *
 * Cameras: vertical field of view E3G_PREVIEW_FOV, at the height of the box's centre, looking
 * horizontally at it from azimuth a (0: from +z, the body's front; increasing towards +x), far
 * enough that the box's bounding cylinder around the vertical axis fits with a margin. Not
 * here: what is posed, file names (export_main.c). */
#ifndef E3G_EXPORT_PREVIEW_H
#define E3G_EXPORT_PREVIEW_H

#include "body.h"
#include "camera.h"
#include "e3g.h"
#include "gaussians.h"

#define E3G_PREVIEW_MAX_SIZE 1024
#define E3G_PREVIEW_FOV 0.5235987755982988 /* 30 degrees */

/* An axis-aligned box, empty when lo > hi. */
typedef struct e3g_preview_box {
    double lo[3], hi[3];
} e3g_preview_box;

void e3g_preview_box_empty(e3g_preview_box *b);
/* Grows b by the vertices of body posed with p (e3g_body_lbs). */
int e3g_preview_box_add_pose(e3g_preview_box *b, const e3g_body *body, const e3g_pose_params *p,
                             e3g_err *err);

/* The preview camera of a box (see above): size x size pixels. Fails on an empty box or a size
 * outside 1..E3G_PREVIEW_MAX_SIZE. */
int e3g_preview_camera(const e3g_preview_box *b, int size, double azimuth, e3g_camera *cam,
                       e3g_err *err);

typedef struct e3g_previewer e3g_previewer;

e3g_previewer *e3g_previewer_new(void);
void e3g_previewer_free(e3g_previewer *p);
/* Draws g (its cov3 when set, as train does) seen by cam over white into rgb (cam's H x W x 3,
 * clamped to [0, 1]); the call's rasterizer time is added to the counters. */
int e3g_preview_render(e3g_previewer *p, const e3g_camera *cam, const e3g_gaussians *g,
                       float *rgb, e3g_err *err);
/* Renders so far and their total rasterizer time in seconds. */
void e3g_preview_stats(const e3g_previewer *p, int64_t *renders, double *seconds);

/* A grid of rows x cols square tiles of `tile` pixels, white where nothing is put. */
typedef struct e3g_preview_grid {
    int rows, cols, tile;
    float *px; /* (rows tile) x (cols tile) x 3 */
} e3g_preview_grid;

/* Fails when the grid would pass 2^28 pixels. */
int e3g_preview_grid_init(e3g_preview_grid *g, int rows, int cols, int tile, e3g_err *err);
void e3g_preview_grid_release(e3g_preview_grid *g);
/* Copies a tile x tile x 3 image into cell (r, c). */
void e3g_preview_grid_put(e3g_preview_grid *g, int r, int c, const float *rgb);
/* Writes the grid as an 8-bit RGB PNG, atomically. */
int e3g_preview_grid_save(const e3g_preview_grid *g, const char *path, e3g_err *err);

#endif

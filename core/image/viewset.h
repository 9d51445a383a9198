/* viewset.h — the view set of one identity: views/<id>/cameras.json and the images it lists,
 * written by e3g-views (dataset/views.c) and read by training; e3g-render --view picks one camera
 * of the same file (core/camera/camera_json.h reads the list and the cameras for both). This
 * header is the one place the layout is written.
 *
 * views/<id>/cameras.json: a JSON object, keys in this order,
 *   "identity": "<id>"                  non-empty, no '/'
 *   "views": [ {...}, ... ]             at least one view, in file order, each with keys in order
 *     "file": "00_1.png"                the image, a plain name inside the folder, unique
 *     "azimuth_index", "elevation_index"  whole numbers >= 0; (azimuth, elevation) pairs unique
 *     "azimuth", "polar"                radians: finite, polar in [0, pi]
 *     "width", "height", "fx", "fy", "cx", "cy", "camera_to_world"  the camera, as
 *                                       core/camera/camera_json.h reads it (positive whole
 *                                       sizes, positive focal lengths, a rigid 4x4 matrix of 16
 *                                       numbers; "world_to_camera" is also accepted)
 *   "smplx": {...}                      the scan's smplx.json, carried through unchanged; it must
 *                                       hold "params_123", 123 finite numbers
 * No other keys are allowed (the nearest known key is suggested). Written with one-space
 * indentation, each key on its own line, reals with 17 significant digits (exact round trip),
 * "-0.0" written as 0.0 in the matrix, and a final newline: the same set gives byte-identical
 * files (a loaded set's rotations are re-orthonormalised, so saving it again may change the last
 * digits). The images are RGBA PNGs of width x height (views.h says what they show). */
#ifndef E3G_VIEWSET_H
#define E3G_VIEWSET_H

#include "camera.h"
#include "e3g.h"

#include <jansson.h>

#define E3G_VIEWSET_FILE_MAX 64

typedef struct e3g_view {
    char file[E3G_VIEWSET_FILE_MAX]; /* image name inside the folder, "00_1.png" */
    int azimuth_index, elevation_index;
    double azimuth, polar;           /* radians */
    e3g_camera camera;
} e3g_view;

typedef struct e3g_viewset {
    char identity[256];
    int count;
    e3g_view *views;       /* count views, in file order */
    json_t *smplx;         /* the scan's parameters object; owned (one reference) */
    float **images;        /* after a load with E3G_VIEWSET_READ_IMAGES: count images, each
                            * width x height x channels[i] floats; else NULL */
    int *channels;
} e3g_viewset;

/* Load flags: check that every listed image file exists; also read every image and check its
 * size against the view's width and height. */
enum { E3G_VIEWSET_CHECK_FILES = 1, E3G_VIEWSET_READ_IMAGES = 2 };

/* An empty set; smplx is borrowed (a reference is taken). */
e3g_viewset *e3g_viewset_new(const char *identity, json_t *smplx);
/* Appends a copy of v. */
void e3g_viewset_add(e3g_viewset *vs, const e3g_view *v);
void e3g_viewset_free(e3g_viewset *vs);

/* The checks of the layout above (not the image files); `what` names the set in messages. */
int e3g_viewset_check(const e3g_viewset *vs, const char *what, e3g_err *err);

/* Checks, then writes dir/cameras.json atomically; nothing is written when the check fails. */
int e3g_viewset_save(const e3g_viewset *vs, const char *dir, e3g_err *err);
/* Reads and checks dir/cameras.json (and with flags the images); errors name the file, the view
 * and the key: "views/s0/cameras.json: view 3: key 'polar': ...". */
int e3g_viewset_load(const char *dir, int flags, e3g_viewset **out, e3g_err *err);
/* The same from a parsed document; path names it in messages. */
int e3g_viewset_from_json(const json_t *root, const char *path, e3g_viewset **out,
                          e3g_err *err);

#endif

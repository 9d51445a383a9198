/* camera_json.h — one camera as a JSON object, the form e3g-render reads and the views stage and
 * previews write:
 *   {"width": 512, "height": 512, "fx": 600, "fy": 600, "cx": 256, "cy": 256,
 *    "world_to_camera": [16 numbers, row-major 4x4]}
 * or, instead of "world_to_camera", "camera_to_world" (the dataset's convention; converted).
 * A matrix may also be given as 4 rows of 4 numbers. Conventions are core/camera/camera.h's (OpenCV:
 * x right, y down, z forward; u = fx x / z + cx). The rotation part must be orthonormal within
 * 1e-4 with determinant +1 (it is then re-orthonormalised to double precision, so values printed
 * with 6 digits load), the bottom row (0 0 0 1). Errors name the file and the key. */
#ifndef E3G_CAMERA_JSON_H
#define E3G_CAMERA_JSON_H

#include "camera.h"

#include <jansson.h>

typedef enum { E3G_CAMERA_W2C, E3G_CAMERA_C2W } e3g_camera_form;

/* Reads a camera from a parsed JSON object. `what` names it in messages ("views/cameras.json:
 * camera 3"). With allow_extra, keys other than the camera's are ignored (for callers that keep
 * more per view); otherwise an unknown key is an error naming the nearest known one. */
int e3g_camera_from_json(const json_t *obj, const char *what, int allow_extra, e3g_camera *cam,
                         e3g_err *err);
/* A new JSON object for cam (caller json_decref's it), with the matrix in the given form. */
json_t *e3g_camera_to_json(const e3g_camera *cam, e3g_camera_form form);

/* A file holding one such object; unknown keys are errors. */
int e3g_camera_load_json(const char *path, e3g_camera *cam, e3g_err *err);
/* The camera objects of a file of several views: root itself when it is an array, else root's
 * "views" array (the views stage's cameras.json, core/image/viewset.h); NULL with
 * "PATH: expected a JSON array of cameras or an object with a 'views' array" otherwise. The one
 * reader of that structure, shared by the function below and the view set loader. */
const json_t *e3g_camera_json_list(const json_t *root, const char *path, e3g_err *err);
/* One camera of a file of several views: the views stage's cameras.json ({"views": [{..., "file":
 * "00_1.png", ...}, ...]}) or a bare JSON array of camera objects. `view` picks the entry by its
 * index ("3") or by its "file" name ("00_1.png"); keys other than the camera's are ignored. */
int e3g_camera_load_json_view(const char *path, const char *view, e3g_camera *cam, e3g_err *err);
/* Writes atomically, keys in the order above, numbers with 17 significant digits (exact round
 * trip), two-space indentation with the matrix on one line: the same camera gives
 * byte-identical files. */
int e3g_camera_save_json(const char *path, const e3g_camera *cam, e3g_camera_form form,
                         e3g_err *err);

#endif

/* views.h — the views stage's library: multi-view renders of one textured scan by Embree ray
 * casting (core/geom/meshrender.h traces, this module shades), the fixed camera rig of the
 * paper's renders (azimuth rings at polar angles pi/2 -+ 0.4, distance 10, focal 5000 px at 1024^2), one
 * identity's folder of PNGs + cameras.json, and the identity list split into shards.
 *
 * Conventions, in one place:
 *   camera: core/camera/camera.h (OpenCV: x right, y down, z forward). View (a, e) sits at
 *     10 * (sin(polar) sin(az), cos(polar), sin(polar) cos(az)), looking at the origin with +y up,
 *     az = 2 pi a / azimuths (a = 0 in front of a body facing +z, increasing counter-clockwise
 *     seen from above), polar from +y: pi/2 for one ring, else evenly from pi/2 - 0.4 (e = 0,
 *     above) to pi/2 + 0.4 (below); 3 rings are the paper's.
 *   intrinsics: fx = fy = 5000 * res / 1024, cx = cy = res / 2, square images res x res.
 *   texture: bilinear between texel centres, coordinates clamped at the border (no wrap);
 *     u right, v up as OBJ: texel column = u W - 0.5, row = (1 - v) H - 0.5 (row 0 on top).
 *   pixels: RGB composited over white, A = coverage; with antialias, 2x2 samples at the fixed
 *     offsets (0.25, 0.75) of each pixel, box-averaged.
 *   files: views/<id>/<aa>_<e>.png (aa = azimuth index, 2 digits; e = elevation index, so
 *     "00_1.png" is the front view of the middle ring) and views/<id>/cameras.json (layout in
 *     core/image/viewset.h). */
#ifndef E3G_VIEWS_H
#define E3G_VIEWS_H

#include "camera.h"
#include "config.h"
#include "e3g.h"
#include "fsutil.h"
#include "mesh.h"

#define E3G_VIEWS_DISTANCE 10.0
#define E3G_VIEWS_FOCAL_AT_1024 5000.0
#define E3G_VIEWS_POLAR_SPREAD 0.4
#define E3G_VIEWS_MAX_AZIMUTHS 99
#define E3G_VIEWS_MAX_ELEVATIONS 9

typedef enum { E3G_VIEWS_UNLIT, E3G_VIEWS_LAMBERT } e3g_views_shading;

typedef struct e3g_views_opts {
    int azimuths;   /* 1..99 (default 18) */
    int elevations; /* 1..9 (default 3) */
    int resolution; /* image side in pixels (default 256) */
    e3g_views_shading shading; /* default unlit */
    int antialias;  /* 1: 2x2 samples per pixel (default) */
} e3g_views_opts;

/* The [views] keys' schema defaults (config_schema.c). */
void e3g_views_opts_default(e3g_views_opts *o);
/* From the [views] section (the schema has validated the ranges); cfg == NULL: the defaults. */
void e3g_views_opts_from_config(const e3g_config *cfg, e3g_views_opts *o);
int e3g_views_opts_check(const e3g_views_opts *o, e3g_err *err);

/* Azimuth and polar angle (radians) of view (a, e). */
void e3g_views_angles(const e3g_views_opts *o, int a, int e, double *azimuth, double *polar);
/* The camera of view (a, e) as documented above. */
int e3g_views_camera(const e3g_views_opts *o, int a, int e, e3g_camera *cam, e3g_err *err);
/* "<aa>_<e>.png" into name (at least 16 bytes). */
void e3g_views_file_name(int a, int e, char *name, size_t cap);

/* ---- texture ---- */
typedef struct e3g_views_texture {
    int width, height;
    float *rgb; /* width * height * 3, row 0 at the top (v = 1) */
} e3g_views_texture;

/* Reads an image (1, 3 or 4 channels; alpha ignored); errors name the file. */
int e3g_views_texture_load(const char *path, e3g_views_texture **out, e3g_err *err);
/* A copy of rgb (w * h * 3). */
e3g_views_texture *e3g_views_texture_new(int width, int height, const float *rgb);
void e3g_views_texture_free(e3g_views_texture *t);
/* Bilinear, clamped, at (u, v) in OBJ convention. */
void e3g_views_texture_sample(const e3g_views_texture *t, double u, double v, float rgb[3]);

/* ---- renderer ---- */
typedef struct e3g_views_renderer e3g_views_renderer;

e3g_views_renderer *e3g_views_renderer_new(e3g_err *err);
void e3g_views_renderer_free(e3g_views_renderer *r);
/* Sets the mesh and texture to render; both are borrowed and must outlive the renders. A mesh
 * without UVs or a NULL texture renders light grey. Fails on a mesh meshrender rejects or UV
 * indices out of range. */
int e3g_views_renderer_set(e3g_views_renderer *r, const e3g_mesh *m, const e3g_views_texture *t,
                           e3g_err *err);
/* One view: rgba (cam->width * cam->height * 4) as documented above. Rays traced so far are
 * counted in *rays when rays is non-NULL. */
int e3g_views_render(e3g_views_renderer *r, const e3g_camera *cam, e3g_views_shading shading,
                     int antialias, float *rgba, int64_t *rays, e3g_err *err);

/* ---- one identity ---- */
/* Renders scan_dir/{mesh.obj (+ its texture), smplx.json} into out_dir/<id>/ (all views and
 * cameras.json), built in a temporary folder beside it and renamed into place, so a failure
 * leaves no half-written identity. Errors name the identity and the file. */
int e3g_views_identity(e3g_views_renderer *r, const char *scan_dir, const char *id,
                       const char *out_dir, const e3g_views_opts *o, int64_t *rays,
                       e3g_err *err);

/* ---- identities and shards ---- */
/* Sorted names of the sub-folders of dir, skipping hidden ones and "*.tmp.*" leftovers
 * (e3g_list_dirs; free with e3g_free_names). */
int e3g_views_list_ids(const char *dir, char ***ids, int *n, e3g_err *err);
/* "K/N" with 0 <= K < N. */
int e3g_views_shard_parse(const char *s, int *k, int *n, e3g_err *err);
/* The shard of this process from a launcher's environment: OMPI_COMM_WORLD_RANK/SIZE (Open MPI),
 * PMI_RANK/PMI_SIZE (MPICH, Intel MPI), SLURM_ARRAY_TASK_ID with SLURM_ARRAY_TASK_COUNT (and
 * SLURM_ARRAY_TASK_MIN, subtracted when set). 1 with (k, n) set when one is found, 0 when none,
 * -1 when the variables are malformed. */
int e3g_views_shard_from_env(int *k, int *n, const char **source, e3g_err *err);
/* Identity i (in sorted order) belongs to shard k of n when i mod n == k. */
static inline int e3g_views_shard_owns(int i, int k, int n) { return i % n == k; }

#endif

/* meshrender.h — a small triangle-mesh renderer by Embree 3 ray casting: one primary ray per
 * sample through the pixel centre (i + 0.5, j + 0.5) of an e3g_camera, giving per sample the
 * triangle, barycentrics, camera depth and geometric normal (e3g_meshrender_trace), and clay-like
 * shading from per-vertex normals with an albedo from vertex colours or a caller's lookup
 * (e3g_meshrender_shade*), optionally supersampled s x s and box-filtered (e3g_meshrender_render*).
 * Results are bit-identical for any thread count. Does not do shadows, reflections or textures
 * itself: texture lookup plugs in through e3g_albedo_fn. */
#ifndef E3G_MESHRENDER_H
#define E3G_MESHRENDER_H

#include "camera.h"
#include "e3g.h"

#include <stdint.h>

typedef struct e3g_meshrender e3g_meshrender;

/* Per-sample hits, row-major, top row first. prim[i] < 0 means the ray missed (the hit flag);
 * then bary, depth and normal hold zeros. A hit point is (1-u-v) v0 + u v1 + v v2 for the
 * triangle's corners (v0, v1, v2) in the order of the face array, (u, v) = bary[2i], bary[2i+1].
 * depth is camera z (not ray length). normal is the unit geometric normal in world coordinates,
 * (v1 - v0) x (v2 - v0) normalised, whichever side the ray came from. Zero-initialise the struct;
 * e3g_meshrender_trace (re)allocates the arrays, e3g_hitbuf_free releases them. */
typedef struct e3g_hitbuf {
    int width, height;
    int32_t *prim;  /* w*h */
    float *bary;    /* w*h*2 */
    float *depth;   /* w*h */
    float *normal;  /* w*h*3 */
} e3g_hitbuf;

void e3g_hitbuf_free(e3g_hitbuf *hb);

/* Albedo (display-encoded RGB in [0,1]) at a surface point: triangle prim, barycentrics (u, v).
 * Called concurrently from worker threads, so it must only read shared state. */
typedef void (*e3g_albedo_fn)(void *ctx, int32_t prim, float u, float v, float rgb[3]);

/* Creates the Embree device. NULL with a message on failure. */
e3g_meshrender *e3g_meshrender_new(e3g_err *err);
void e3g_meshrender_free(e3g_meshrender *r);

/* Replaces the mesh: verts (nv x 3) and faces (nf x 3, indices into verts) are copied (the
 * renderer keeps no pointer to them) and the Embree scene is rebuilt; per-vertex normals for
 * smooth shading are area-weighted averages of the face normals. Fails, keeping no mesh, on
 * non-finite vertices, out-of-range indices or empty input. */
int e3g_meshrender_set_mesh(e3g_meshrender *r, const double *verts, int nv, const int32_t *faces,
                            int nf, e3g_err *err);

/* One ray per pixel centre of cam into out (sized cam->width x cam->height). */
int e3g_meshrender_trace(e3g_meshrender *r, const e3g_camera *cam, e3g_hitbuf *out,
                         e3g_err *err);

/* Shades traced samples into rgba (hb->width * hb->height * 4 floats): headlight and a key light
 * from the upper left (both fixed to the camera, Lambert), ambient and a faint highlight, over
 * smooth per-vertex normals, so a body reads like a clay figure. Misses get bg with alpha 0, hits
 * alpha 1. cam must be the camera hb was traced with. vertex_rgb: nv x 3, or NULL for light grey. */
int e3g_meshrender_shade(const e3g_meshrender *r, const e3g_camera *cam, const e3g_hitbuf *hb,
                         const float *vertex_rgb, const float bg[3], float *rgba, e3g_err *err);
int e3g_meshrender_shade_with(const e3g_meshrender *r, const e3g_camera *cam,
                              const e3g_hitbuf *hb, e3g_albedo_fn albedo, void *ctx,
                              const float bg[3], float *rgba, e3g_err *err);

/* Trace + shade with s x s samples per pixel (s = 1..4; sample centres at the pixel centres of
 * the s-times camera), averaged with equal weights: rgba (cam->width * cam->height * 4) is the
 * colour over bg and alpha the coverage. */
int e3g_meshrender_render(e3g_meshrender *r, const e3g_camera *cam, int supersample,
                          const float *vertex_rgb, const float bg[3], float *rgba, e3g_err *err);
int e3g_meshrender_render_with(e3g_meshrender *r, const e3g_camera *cam, int supersample,
                               e3g_albedo_fn albedo, void *ctx, const float bg[3], float *rgba,
                               e3g_err *err);

/* Vertex and face counts of the current mesh (0 when none is set). */
/* Box filter of s x s samples: big is (w s) x (h s) x 4 floats, out w x h x 4; each pixel the
 * mean of its samples summed in a fixed order (deterministic, parallel over rows). */
void e3g_meshrender_downsample(const float *big, int w, int h, int s, float *out);

int e3g_meshrender_nv(const e3g_meshrender *r);
int e3g_meshrender_nf(const e3g_meshrender *r);

#endif

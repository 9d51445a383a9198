/* scans_paint.c — the texture atlas of a synthetic subject: each layer gets a tile of the atlas
 * (its UV bounding box mapped into the tile with a margin), every triangle is rasterised in UV
 * space and each texel gets a procedural colour evaluated at the interpolated rest-pose position:
 * skin with eyes, brows and lips; fabric plain, striped or checked along the body part; hair with
 * strands; shoes with soles. Each tile is first filled with its layer's base colour, so bilinear
 * lookups across chart borders stay in the layer's colour. */
#include "scans_internal.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

enum { J_LHIP = 1, J_LANKLE = 7, J_LSHOULDER = 16, J_LEYE = 23, J_REYE = 24 };

/* Atlas tiles (u0, v0, u1, v1), OBJ convention v up. */
static const double tiles[LAYER_COUNT][4] = {
    [LAYER_SKIN] = {0.0, 0.5, 0.5, 1.0},
    [LAYER_SHIRT] = {0.5, 0.5, 1.0, 1.0},
    [LAYER_LEGS] = {0.0, 0.0, 0.5, 0.5},
    [LAYER_HAIR] = {0.5, 0.25, 1.0, 0.5},
    [LAYER_SHOES] = {0.5, 0.0, 1.0, 0.25},
};

typedef struct paint_ctx {
    const e3g_subject_geom *g;
    const e3g_look *look;
} paint_ctx;

static void mix(float *c, const float *a, const float *b, double t)
{
    for (int k = 0; k < 3; k++)
        c[k] = (float)(a[k] + (b[k] - a[k]) * t);
}

static void scaled(float *c, const float *a, double s)
{
    for (int k = 0; k < 3; k++)
        c[k] = (float)(a[k] * s);
}

/* Cheap deterministic texture noise in [-1, 1] (no tables, no state). */
static double wobble(const double *p, double f)
{
    return sin(p[0] * f * 1.3 + 1.7) * sin(p[1] * f * 1.1 + 0.3) * sin(p[2] * f * 1.7 + 2.1);
}

static const double *rj(const e3g_subject_geom *g, int j)
{
    return g->rest_joints + 3 * j;
}

/* Eyeballs (sclera, iris, pupil), brows and lips on the skin, from the eye joints. */
static int face_feature(const paint_ctx *c, const double *p, float *rgb)
{
    static const float sclera[3] = {0.93f, 0.92f, 0.90f}, pupil[3] = {0.03f, 0.03f, 0.03f};
    for (int e = 0; e < 2; e++) {
        const double *E = rj(c->g, e ? J_REYE : J_LEYE);
        double d[3] = {p[0] - E[0], p[1] - E[1], p[2] - E[2]}, r = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        if (r < 0.0131 && d[2] > 0) {
            double nz = d[2] / r;
            if (nz > 0.955)
                memcpy(rgb, pupil, sizeof pupil);
            else if (nz > 0.82)
                memcpy(rgb, c->look->iris, 3 * sizeof(float));
            else
                memcpy(rgb, sclera, sizeof sclera);
            return 1;
        }
        double bx = fabs(p[0] - E[0] * 1.02), by = p[1] - E[1];
        if (bx < 0.022 && by > 0.015 && by < 0.024 - 0.006 * (bx / 0.022) && p[2] > E[2] - 0.025) {
            mix(rgb, c->look->skin, c->look->hair, 0.8);
            return 1;
        }
    }
    const double *l = rj(c->g, J_LEYE), *r = rj(c->g, J_REYE);
    double my = 0.5 * (l[1] + r[1]) - 0.0705, mz = 0.5 * (l[2] + r[2]);
    double hw = 0.022, x = fabs(p[0]) / hw;
    if (x < 1 && fabs(p[1] - my) < 0.0015 + 0.0045 * (1 - x * x) && p[2] > mz - 0.01) {
        memcpy(rgb, c->look->lips, 3 * sizeof(float));
        return 1;
    }
    return 0;
}

static void paint_skin(const paint_ctx *c, const double *p, float *rgb)
{
    if (face_feature(c, p, rgb))
        return;
    scaled(rgb, c->look->skin, 1.0 + 0.025 * wobble(p, 40));
}

/* Pattern coordinates: along the limb or torso, and around it (arc length). */
static void pattern_coords(const paint_ctx *c, int tube, const double *p, double *along,
                           double *around)
{
    const double *sh = rj(c->g, J_LSHOULDER), *hip = rj(c->g, J_LHIP);
    if (tube) { /* the skirt: one tube around the pelvis axis */
        *along = p[1];
        *around = atan2(p[0], p[2]) * 0.2;
    } else if (fabs(p[0]) > sh[0] + 0.02 && p[1] > hip[1]) { /* arm, along x in the rest pose */
        *along = fabs(p[0]);
        *around = atan2(p[1] - sh[1], p[2] - sh[2]) * 0.045;
    } else if (p[1] < hip[1] - 0.06) { /* leg */
        double cx = p[0] > 0 ? hip[0] : -hip[0];
        *along = p[1];
        *around = atan2(p[0] - cx, p[2] - hip[2]) * 0.075;
    } else {
        *along = p[1];
        *around = atan2(p[0], p[2]) * 0.16;
    }
}

static void paint_fabric(const paint_ctx *c, const e3g_fabric *f, int tube, const double *p,
                         float *rgb)
{
    double along, around;
    pattern_coords(c, tube, p, &along, &around);
    int second = 0;
    if (f->pattern == PAT_STRIPES)
        second = (int)floor(along / f->period) & 1;
    else if (f->pattern == PAT_CHECKS)
        second = ((int)floor(along / f->period) + (int)floor(around / f->period)) & 1;
    const float *base = second ? f->second : f->base;
    scaled(rgb, base, 1.0 + 0.04 * wobble(p, 120));
}

static void paint_hair(const paint_ctx *c, const double *p, float *rgb)
{
    const double *l = rj(c->g, J_LEYE);
    double th = atan2(p[0], p[2] - l[2] + 0.09);
    double strands = 0.5 + 0.5 * sin(th * 70 + 9 * sin(p[1] * 35));
    scaled(rgb, c->look->hair, 0.78 + 0.3 * strands);
}

static void paint_shoe(const paint_ctx *c, const double *p, float *rgb)
{
    static const float sole[3] = {0.85f, 0.84f, 0.80f};
    double floor_y = rj(c->g, J_LANKLE)[1] - 0.075;
    if (p[1] < floor_y + 0.018)
        memcpy(rgb, sole, sizeof sole);
    else
        scaled(rgb, c->look->shoes.base, 1.0 + 0.03 * wobble(p, 90));
}

static void paint_at(const paint_ctx *c, int layer, const double *p, float *rgb)
{
    switch (layer) {
    case LAYER_SKIN: paint_skin(c, p, rgb); break;
    case LAYER_SHIRT: paint_fabric(c, &c->look->shirt, 0, p, rgb); break;
    case LAYER_LEGS:
        paint_fabric(c, &c->look->legs, c->look->legwear == LEGS_SKIRT, p, rgb);
        break;
    case LAYER_HAIR: paint_hair(c, p, rgb); break;
    default: paint_shoe(c, p, rgb); break;
    }
}

static const float *base_colour(const e3g_look *look, int layer)
{
    switch (layer) {
    case LAYER_SKIN: return look->skin;
    case LAYER_SHIRT: return look->shirt.base;
    case LAYER_LEGS: return look->legs.base;
    case LAYER_HAIR: return look->hair;
    default: return look->shoes.base;
    }
}

/* ---- tiles and rasterisation ---- */

/* Maps the layer's UV bounding box into its tile, 2 texels inside the tile's border. */
static void place_in_tile(e3g_layer *l, int layer, int size)
{
    if (l->nuv == 0)
        return;
    double lo[2] = {1e30, 1e30}, hi[2] = {-1e30, -1e30};
    for (int i = 0; i < l->nuv; i++)
        for (int k = 0; k < 2; k++) {
            lo[k] = fmin(lo[k], l->uv[2 * i + k]);
            hi[k] = fmax(hi[k], l->uv[2 * i + k]);
        }
    const double *t = tiles[layer];
    double m = 2.0 / size;
    for (int i = 0; i < l->nuv; i++)
        for (int k = 0; k < 2; k++) {
            double span = hi[k] - lo[k] > 1e-12 ? hi[k] - lo[k] : 1.0;
            double a = t[k] + m, b = t[k + 2] - m;
            l->uv[2 * i + k] = a + (l->uv[2 * i + k] - lo[k]) / span * (b - a);
        }
}

static void fill_tile(float *rgb, int size, int layer, const float *c)
{
    const double *t = tiles[layer];
    int i0 = (int)(t[0] * size), i1 = (int)(t[2] * size);
    int j0 = (int)((1 - t[3]) * size), j1 = (int)((1 - t[1]) * size);
    for (int j = j0; j < j1; j++)
        for (int i = i0; i < i1; i++)
            memcpy(rgb + 3 * ((size_t)j * size + i), c, 3 * sizeof(float));
}

/* Texel centres (i + 0.5, j + 0.5) inside triangle f (pixel space, row 0 at v = 1), with a
 * half-texel allowance so chart borders are covered. */
static void raster_face(const paint_ctx *c, const e3g_layer *l, int layer, int f, int size,
                        float *rgb)
{
    double P[3][2];
    const double *X[3];
    for (int k = 0; k < 3; k++) {
        const double *uv = l->uv + 2 * l->uv_faces[3 * f + k];
        P[k][0] = uv[0] * size;
        P[k][1] = (1.0 - uv[1]) * size;
        X[k] = l->paint + 3 * l->faces[3 * f + k];
    }
    double area = (P[1][0] - P[0][0]) * (P[2][1] - P[0][1]) - (P[2][0] - P[0][0]) * (P[1][1] - P[0][1]);
    if (fabs(area) < 1e-12)
        return;
    double x0 = fmin(P[0][0], fmin(P[1][0], P[2][0])) - 1, x1 = fmax(P[0][0], fmax(P[1][0], P[2][0])) + 1;
    double y0 = fmin(P[0][1], fmin(P[1][1], P[2][1])) - 1, y1 = fmax(P[0][1], fmax(P[1][1], P[2][1])) + 1;
    int i0 = (int)fmax(0, floor(x0)), i1 = (int)fmin(size - 1, ceil(x1));
    int j0 = (int)fmax(0, floor(y0)), j1 = (int)fmin(size - 1, ceil(y1));
    double tol = 0.7 / sqrt(fabs(area)); /* about half a texel in barycentric units */
    for (int j = j0; j <= j1; j++)
        for (int i = i0; i <= i1; i++) {
            double x = i + 0.5, y = j + 0.5, w[3];
            w[1] = ((x - P[0][0]) * (P[2][1] - P[0][1]) - (P[2][0] - P[0][0]) * (y - P[0][1])) / area;
            w[2] = ((P[1][0] - P[0][0]) * (y - P[0][1]) - (x - P[0][0]) * (P[1][1] - P[0][1])) / area;
            w[0] = 1 - w[1] - w[2];
            if (w[0] < -tol || w[1] < -tol || w[2] < -tol)
                continue;
            double p[3];
            for (int k = 0; k < 3; k++)
                p[k] = w[0] * X[0][k] + w[1] * X[1][k] + w[2] * X[2][k];
            paint_at(c, layer, p, rgb + 3 * ((size_t)j * size + i));
        }
}

void e3g_paint_atlas(const e3g_subject_geom *g, const e3g_look *look,
                     e3g_layer layers[LAYER_COUNT], int size, float *rgb)
{
    static const float grey[3] = {0.5f, 0.5f, 0.5f};
    for (size_t i = 0; i < (size_t)size * size; i++)
        memcpy(rgb + 3 * i, grey, sizeof grey);
    paint_ctx c = {g, look};
    for (int k = 0; k < LAYER_COUNT; k++) {
        fill_tile(rgb, size, k, base_colour(look, k));
        place_in_tile(&layers[k], k, size);
        /* Faces are painted in order: where a texel lies in two faces' allowance, the later
         * face wins — deterministic, and both evaluate the same continuous function. */
        for (int f = 0; f < layers[k].nf; f++)
            raster_face(&c, &layers[k], k, f, size, rgb);
    }
}

/* scans_internal.h — what the synthetic-subject files share inside the scans module and nothing
 * else: the per-subject random generator (splitmix64-seeded xoshiro256**), the random "look" of a
 * subject (clothing choices, colours, patterns), clothing layers as submeshes of the posed body,
 * and the texture atlas painter. Not a public API. */
#ifndef E3G_SCANS_INTERNAL_H
#define E3G_SCANS_INTERNAL_H

#include "scans.h"

#include <stdint.h>

/* ---- random numbers: one stream per subject, seeded from (seed, index) ---- */

typedef struct e3g_rng {
    uint64_t s[4];
} e3g_rng;

void e3g_rng_seed(e3g_rng *r, uint64_t seed, uint64_t stream);
uint64_t e3g_rng_next(e3g_rng *r);
double e3g_rng_uniform(e3g_rng *r);                 /* [0, 1) */
double e3g_rng_range(e3g_rng *r, double lo, double hi);
double e3g_rng_normal(e3g_rng *r);                  /* N(0, 1), Box-Muller */
int e3g_rng_int(e3g_rng *r, int n);                 /* 0 .. n-1 */

/* Random shape, mild pose, hands, jaw, eyes and expression (scale 1, transl 0). */
void e3g_scan_params_sample(e3g_rng *r, e3g_scan_params *p);

/* ---- the subject's look ---- */

typedef enum { PAT_PLAIN, PAT_STRIPES, PAT_CHECKS } e3g_pattern;
typedef enum { SLEEVE_SHORT, SLEEVE_LONG } e3g_sleeves;
typedef enum { LEGS_TROUSERS, LEGS_SHORTS, LEGS_SKIRT } e3g_legwear;
typedef enum { HAIR_SHORT, HAIR_BOB, HAIR_LONG } e3g_hairstyle;

typedef struct e3g_fabric {
    float base[3], second[3];
    e3g_pattern pattern;
    double period; /* metres */
} e3g_fabric;

typedef struct e3g_look {
    float skin[3], hair[3], lips[3], iris[3];
    e3g_fabric shirt, legs, shoes;
    e3g_sleeves sleeves;
    e3g_legwear legwear;
    e3g_hairstyle hairstyle;
    double hair_thickness; /* metres above the scalp at the crown */
    double skirt_length;   /* fraction of hip-to-knee below the knee (skirts) */
    double skirt_flare;    /* radius growth per metre of drop */
} e3g_look;

void e3g_look_sample(e3g_rng *r, e3g_look *look);

/* ---- layers ---- */

enum { LAYER_SKIN, LAYER_SHIRT, LAYER_LEGS, LAYER_HAIR, LAYER_SHOES, LAYER_COUNT };

/* A layer's triangles with per-corner UVs in the layer's own [0,1]^2 chart space (mapped into
 * its atlas tile later) and, per vertex, the rest-pose "paint" position the procedural textures
 * are evaluated at (so patterns move with the body). A layer cut from the body also keeps, per
 * vertex, the body vertex under it and its lift along the normal, so it can follow the body into
 * another pose; the skirt (src NULL) is rebuilt around the legs instead. */
typedef struct e3g_layer {
    int nv, nf, nuv;
    double *verts;   /* posed, nv x 3 */
    double *paint;   /* rest-pose coordinates, nv x 3 */
    int32_t *src;    /* body vertex under each vertex, or NULL (the skirt) */
    double *lift;    /* metres along the posed normal, nv (with src) */
    int32_t *faces;  /* nf x 3 */
    double *uv;      /* nuv x 2 */
    int32_t *uv_faces;
} e3g_layer;

void e3g_layer_free(e3g_layer *l);

/* What the layer builders need about the posed subject. */
typedef struct e3g_subject_geom {
    const e3g_body *body;
    double *rest;        /* v_shaped, nv x 3 */
    double *posed;       /* nv x 3 */
    double *normals;     /* posed vertex normals, nv x 3 */
    double rest_joints[55 * 3], posed_joints[55 * 3];
    double A[55 * 12];   /* joint transforms of the pose */
    int32_t *dominant;   /* per vertex: joint of largest skinning weight */
} e3g_subject_geom;

/* Builds every layer of the look (skin always; shirt, legwear, hair, shoes). layers[k] left
 * empty (nf 0) when the look has none. */
int e3g_layers_build(const e3g_subject_geom *g, const e3g_look *look, e3g_layer layers[LAYER_COUNT],
                     e3g_err *err);
/* Moves layers built (and painted) on the subject in its own pose onto g, the same subject in
 * another pose: body-cut layers to g's posed vertices plus their own lifts along g's normals, the
 * skirt rebuilt around g's legs (its own length and flare). Topology, UVs and paint unchanged, so
 * the selections and sizes stay those of the own pose. */
void e3g_layers_repose(const e3g_subject_geom *g, const e3g_look *look,
                       e3g_layer layers[LAYER_COUNT]);

/* ---- painting ---- */

/* Paints every layer into one size x size RGB atlas (row 0 on top) and moves each layer's UVs
 * into its tile. */
void e3g_paint_atlas(const e3g_subject_geom *g, const e3g_look *look,
                     e3g_layer layers[LAYER_COUNT], int size, float *rgb);

#endif

/* parts.h — the editable regions of an avatar: which Gaussians (dense triangles) and which code
 * texels belong to the face, the hair, the upper clothes, the lower clothes, the shoes or the
 * hands, and masks a user paints as PNG.
 *
 * The regions are defined once on the dense template, in its canonical pose (T-pose, arms along
 * x, y up, +z forward), for the synthetic body and for SMPL-X alike, from what every dense
 * template carries: the anchors' part labels (anchor_part: body, face, left and right hand), each
 * anchor's dominant skinning joint (argmax of anchor_weights, the lower joint on ties), its
 * canonical centre and the template's joints. The clothing regions are those of the synthetic
 * subjects' clothing (dataset/scans_layers.c), each at its largest variant so that every
 * generated garment lies inside its region: the long-sleeved shirt, trousers, shoes, the long
 * hairline. The regions are disjoint; the neck, the ears and the back of the head below the
 * hairline belong to none.
 *   hands          anchor_part left or right hand (wrists and fingers)
 *   hair           head or jaw anchors above the hairline (front: eyes + 0.028 m, sides: eyes
 *                  - 0.035, back: head joint - 0.08, blended around the head), the face kept
 *                  clear, within 0.16 m of the midline
 *   face           the other head anchors (face part, or head / jaw / eye joints) facing forward
 *                  (within 90 degrees of +z about the head's axis)
 *   upper_clothes  body anchors (not hand, head, wrist or fingers; the neck only below its base)
 *                  on the arms up to 3 cm before the wrist and on the torso above the shirt hem
 *                  (waist - 0.07 m), hips excluded
 *   lower_clothes  body anchors below the shirt hem and above the shoes
 *   shoes          body anchors below ankle + 0.03 m
 * Texel masks are at the code's resolution: a texel is in a region when most of the points of a
 * sub-texel grid over it (as fine as the UV map, bake/uvmap.npz) lie on triangles of the region
 * (the UV map's triangle under each point; padding texels take the nearest triangle, as baked).
 *
 * Mask PNGs hold the code plane as stored: pixel (row j, column i) is texel (j, i), row 0 at
 * v near 0 (uvmap.h's convention); value >= 0.5 (the mean of the colour channels, alpha ignored)
 * is inside. Not here: what an edit does with a mask (edit.h). */
#ifndef E3G_EDIT_PARTS_H
#define E3G_EDIT_PARTS_H

#include "dense.h"
#include "e3g.h"
#include "uvmap.h"

#include <stdint.h>

enum { E3G_EDIT_FACE, E3G_EDIT_HAIR, E3G_EDIT_UPPER, E3G_EDIT_LOWER, E3G_EDIT_SHOES,
       E3G_EDIT_HANDS, E3G_EDIT_NPARTS };

/* "face", "hair", "upper_clothes", "lower_clothes", "shoes", "hands". */
const char *e3g_edit_part_name(int part);
/* The part of that name, or -1 with "what: unknown part 'X' (did you mean 'Y'?; known: ...)". */
int e3g_edit_part_find(const char *name, const char *what, e3g_err *err);

/* Every anchor's region (0..E3G_EDIT_NPARTS-1, or -1 for none) into label (d->nf). */
void e3g_edit_part_labels(const e3g_dense *d, int8_t *label);

/* The h x w texel mask (1 = in) of the triangles with sel[t] != 0, through the UV map um. */
void e3g_edit_texel_mask(const e3g_uvmap *um, const uint8_t *sel, int h, int w, uint8_t *mask);
/* The Gaussians whose UV (anchor_uv) falls in a texel of the h x w mask, into sel (d->nf). */
void e3g_edit_gaussians_in_mask(const e3g_dense *d, const uint8_t *mask, int h, int w,
                                uint8_t *sel);
/* The canonical surface point under the centre of texel (j, i) of an h x w plane (the UV map's
 * nearest texel), into p. */
void e3g_edit_texel_point(const e3g_uvmap *um, int h, int w, int j, int i, double p[3]);

/* A mask PNG of exactly w x h pixels into mask (h x w); errors name the file and the expected
 * size. */
int e3g_edit_mask_load(const char *path, int h, int w, uint8_t *mask, e3g_err *err);
/* Writes mask (h x w, 0/1) as a grey PNG, atomically. */
int e3g_edit_mask_save(const char *path, const uint8_t *mask, int h, int w, e3g_err *err);

/* Writes dir/<part>.png for every part and dir/parts.png (all regions in colour) at h x w. */
int e3g_edit_masks_write(const e3g_dense *d, const e3g_uvmap *um, int h, int w,
                         const char *dir, e3g_err *err);

#endif

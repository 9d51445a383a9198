/* scans_layers.c — the clothing of a synthetic subject as separate shells over the posed body:
 * shirt, trousers or shorts, shoes and hair are submeshes of the body chosen by region (dominant
 * skinning joint and rest-pose position relative to the joints), pushed out along the posed
 * vertex normals; a skirt is its own flared tube hanging from the waist around the legs; the skin
 * layer is the body minus the faces hidden under offset clothing. Each layer keeps the body's
 * per-corner UVs (chart space) and rest positions for painting, and can be moved onto the same
 * subject in another pose (e3g_layers_repose). No texturing here. */
#include "scans_internal.h"

#include "e3g_math.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* Joint indices (SMPL-X order). */
enum {
    J_PELVIS = 0, J_LHIP = 1, J_SPINE1 = 3, J_LKNEE = 4, J_LANKLE = 7, J_SPINE3 = 9, J_NECK = 12,
    J_LCOLLAR = 13, J_HEAD = 15, J_LSHOULDER = 16, J_LELBOW = 18, J_LWRIST = 20, J_JAW = 22,
    J_LEYE = 23, J_REYE = 24
};

void e3g_layer_free(e3g_layer *l)
{
    free(l->verts);
    free(l->paint);
    free(l->faces);
    free(l->uv);
    free(l->uv_faces);
    free(l->src);
    free(l->lift);
    memset(l, 0, sizeof *l);
}

static const double *rj(const e3g_subject_geom *g, int j)
{
    return g->rest_joints + 3 * j;
}

/* ---- a layer from a face mask of the body ---- */

/* Copies the masked body faces with their vertices (in body order) and UVs; vertex v moves to
 * posed + normal * offset[v] (offset NULL: no move). */
static void layer_from_faces(const e3g_subject_geom *g, const uint8_t *face_mask,
                             const double *offset, e3g_layer *out)
{
    const e3g_body *b = g->body;
    int32_t *vmap = malloc((size_t)b->nv * sizeof *vmap);
    int32_t *tmap = malloc((size_t)b->nvt * sizeof *tmap);
    memset(vmap, 0xff, (size_t)b->nv * sizeof *vmap);
    memset(tmap, 0xff, (size_t)b->nvt * sizeof *tmap);
    int nf = 0;
    for (int f = 0; f < b->nf; f++)
        if (face_mask[f]) {
            nf++;
            for (int c = 0; c < 3; c++) {
                vmap[b->faces[3 * f + c]] = 0;
                tmap[b->ft[3 * f + c]] = 0;
            }
        }
    memset(out, 0, sizeof *out);
    for (int v = 0; v < b->nv; v++)
        if (vmap[v] == 0)
            vmap[v] = out->nv++;
    for (int t = 0; t < b->nvt; t++)
        if (tmap[t] == 0)
            tmap[t] = out->nuv++;
    out->nf = nf;
    out->verts = e3g_malloc((size_t)(out->nv ? out->nv : 1) * 3 * sizeof(double));
    out->paint = e3g_malloc((size_t)(out->nv ? out->nv : 1) * 3 * sizeof(double));
    out->uv = e3g_malloc((size_t)(out->nuv ? out->nuv : 1) * 2 * sizeof(double));
    out->faces = e3g_malloc((size_t)(nf ? nf : 1) * 3 * sizeof(int32_t));
    out->uv_faces = e3g_malloc((size_t)(nf ? nf : 1) * 3 * sizeof(int32_t));
    out->src = e3g_malloc((size_t)(out->nv ? out->nv : 1) * sizeof(int32_t));
    out->lift = e3g_malloc((size_t)(out->nv ? out->nv : 1) * sizeof(double));
    for (int v = 0; v < b->nv; v++) {
        if (vmap[v] < 0)
            continue;
        double d = offset ? offset[v] : 0.0;
        out->src[vmap[v]] = v;
        out->lift[vmap[v]] = d;
        for (int k = 0; k < 3; k++) {
            out->verts[3 * vmap[v] + k] = g->posed[3 * v + k] + d * g->normals[3 * v + k];
            out->paint[3 * vmap[v] + k] = g->rest[3 * v + k];
        }
    }
    for (int t = 0; t < b->nvt; t++)
        if (tmap[t] >= 0) {
            out->uv[2 * tmap[t]] = b->vt[2 * t];
            out->uv[2 * tmap[t] + 1] = b->vt[2 * t + 1];
        }
    int k = 0;
    for (int f = 0; f < b->nf; f++)
        if (face_mask[f]) {
            for (int c = 0; c < 3; c++) {
                out->faces[3 * k + c] = vmap[b->faces[3 * f + c]];
                out->uv_faces[3 * k + c] = tmap[b->ft[3 * f + c]];
            }
            k++;
        }
    free(vmap);
    free(tmap);
}

/* Faces whose three vertices are all selected. */
static void faces_of_selection(const e3g_body *b, const uint8_t *sel, uint8_t *face_mask)
{
    for (int f = 0; f < b->nf; f++) {
        const int32_t *t = b->faces + 3 * f;
        face_mask[f] = sel[t[0]] && sel[t[1]] && sel[t[2]];
    }
}

/* ---- regions, in the rest pose (T-pose: arms along x, legs down) ---- */

static int is_hand_or_head(const e3g_subject_geom *g, int v)
{
    int j = g->dominant[v], part = g->body->parts[v];
    return part != E3G_PART_BODY || j == J_HEAD || j == J_JAW || j == J_LEYE || j == J_REYE ||
           j >= 25 || j == J_LWRIST || j == J_LWRIST + 1;
}

/* y of the trouser waistband: a little above the pelvis joint. */
static double waist_y(const e3g_subject_geom *g)
{
    return rj(g, J_PELVIS)[1] + 0.25 * (rj(g, J_SPINE1)[1] - rj(g, J_PELVIS)[1]) + 0.03;
}

static void select_shirt(const e3g_subject_geom *g, const e3g_look *look, uint8_t *sel)
{
    const double *rest = g->rest;
    double sx = rj(g, J_LSHOULDER)[0], ex = rj(g, J_LELBOW)[0], wx = rj(g, J_LWRIST)[0];
    double sleeve_end = look->sleeves == SLEEVE_LONG ? wx - 0.03 : sx + 0.45 * (ex - sx);
    double hem = waist_y(g) - 0.07, neck = rj(g, J_NECK)[1] - 0.015;
    for (int v = 0; v < g->body->nv; v++) {
        const double *p = rest + 3 * v;
        int j = g->dominant[v];
        sel[v] = 0;
        if (is_hand_or_head(g, v) || (j == J_NECK && p[1] > neck))
            continue;
        double ax = fabs(p[0]);
        if (ax > sx + 0.02) /* on an arm */
            sel[v] = ax < sleeve_end;
        else /* the torso up to the base of the neck, shoulders included */
            sel[v] = p[1] > hem && j != J_LHIP && j != J_LHIP + 1;
    }
}

static void select_legs(const e3g_subject_geom *g, const e3g_look *look, uint8_t *sel)
{
    double top = waist_y(g), bottom;
    if (look->legwear == LEGS_SHORTS)
        bottom = rj(g, J_LKNEE)[1] + 0.35 * (rj(g, J_LHIP)[1] - rj(g, J_LKNEE)[1]);
    else
        bottom = rj(g, J_LANKLE)[1] + 0.05;
    for (int v = 0; v < g->body->nv; v++) { /* the T-pose's arms are all above the waist */
        const double *p = g->rest + 3 * v;
        sel[v] = !is_hand_or_head(g, v) && p[1] < top && p[1] > bottom;
    }
}

static void select_shoes(const e3g_subject_geom *g, uint8_t *sel)
{
    double top = rj(g, J_LANKLE)[1] + 0.03;
    for (int v = 0; v < g->body->nv; v++)
        sel[v] = g->rest[3 * v + 1] < top && g->body->parts[v] == E3G_PART_BODY;
}

/* Height of the hairline at angle theta around the head (0 = front, pi = back), relative to the
 * eyes: above the brows in front, over or below the ears at the sides, at or below the nape. */
static double hairline(const e3g_look *look, double theta, double eye_y, double head_y)
{
    double front = eye_y + (look->hairstyle == HAIR_SHORT ? 0.045 : 0.028);
    double back = look->hairstyle == HAIR_SHORT ? head_y - 0.01
                  : look->hairstyle == HAIR_BOB ? head_y - 0.05 : head_y - 0.08;
    double side = look->hairstyle == HAIR_SHORT ? eye_y + 0.01 : eye_y - 0.035;
    double t = fabs(theta) / M_PI;
    return t < 0.5 ? front + (side - front) * e3g_smoothstep(0.2, 0.5, t)
                   : side + (back - side) * e3g_smoothstep(0.5, 0.85, t);
}

/* Hair: the scalp above the hairline, thicker towards the crown; bobs and long hair hang
 * outwards below the ears, like a volume and not like paint. offset gets each vertex's lift. */
static void select_hair(const e3g_subject_geom *g, const e3g_look *look, uint8_t *sel,
                        double *offset)
{
    const double *el = rj(g, J_LEYE), *er = rj(g, J_REYE);
    double eye_y = 0.5 * (el[1] + er[1]), cz = 0.5 * (el[2] + er[2]) - 0.09;
    double head_y = rj(g, J_HEAD)[1], neck_y = rj(g, J_NECK)[1];
    double crown = eye_y + 0.12;
    for (int v = 0; v < g->body->nv; v++) {
        const double *p = g->rest + 3 * v;
        int j = g->dominant[v];
        sel[v] = 0;
        offset[v] = 0;
        /* head and jaw only: the neck tube runs up inside the head, and a shell over both
         * would show a line where the two cross */
        int on_head = j == J_HEAD || j == J_JAW;
        if (!on_head || p[1] < neck_y - 0.02 || fabs(p[0]) > 0.16)
            continue;
        double theta = atan2(p[0], p[2] - cz);
        double line = hairline(look, theta, eye_y, head_y);
        if (p[1] < line || (p[1] < eye_y - 0.01 && fabs(theta) < 0.45 * M_PI))
            continue; /* the face stays clear */
        sel[v] = 1;
        double up = e3g_smoothstep(line, line + 0.03, p[1]);
        double lift = look->hair_thickness * (0.35 + 0.65 * up);
        lift += 0.012 * e3g_smoothstep(eye_y, crown, p[1]); /* volume on top */
        if (look->hairstyle != HAIR_SHORT) { /* hangs out below the ears, without a kink */
            double below = fmax(0.0, eye_y + 0.01 - p[1]);
            lift += 0.5 * below * below / (below + 0.02);
        }
        offset[v] = lift;
    }
}

/* ---- the skirt: a flared tube from the waist, around whatever the legs do ---- */

#define SKIRT_RINGS 16
#define SKIRT_SEGS 72

/* Largest horizontal distance from the pelvis axis of the leg/hip vertices near height y, per
 * angular bin, in the pelvis frame of the pose. */
static void skirt_extents(const e3g_subject_geom *g, const double *R, const double *o,
                          double y0, double y1, double *ext)
{
    for (int s = 0; s < SKIRT_SEGS; s++)
        ext[s] = 0.0;
    for (int v = 0; v < g->body->nv; v++) {
        int j = g->dominant[v];
        if (is_hand_or_head(g, v) || (j != J_PELVIS && j != J_LHIP && j != J_LHIP + 1 &&
                                      j != J_SPINE1 && j != J_LKNEE && j != J_LKNEE + 1))
            continue;
        double d[3], q[3];
        for (int k = 0; k < 3; k++)
            d[k] = g->posed[3 * v + k] - o[k];
        for (int k = 0; k < 3; k++) /* q = R^T d */
            q[k] = R[k] * d[0] + R[3 + k] * d[1] + R[6 + k] * d[2];
        if (q[1] < y0 || q[1] > y1)
            continue;
        double th = atan2(q[0], q[2]);
        int s = (int)floor((th + M_PI) / (2 * M_PI) * SKIRT_SEGS) % SKIRT_SEGS;
        double r = hypot(q[0], q[2]);
        for (int ds = -2; ds <= 2; ds++) { /* a little angular spread: no spikes between bins */
            int t = (s + ds + SKIRT_SEGS) % SKIRT_SEGS;
            if (r > ext[t])
                ext[t] = r;
        }
    }
}

static void smooth_ring(double *r)
{
    double tmp[SKIRT_SEGS];
    for (int pass = 0; pass < 3; pass++) {
        for (int s = 0; s < SKIRT_SEGS; s++)
            tmp[s] = (r[(s + SKIRT_SEGS - 1) % SKIRT_SEGS] + 2 * r[s] + r[(s + 1) % SKIRT_SEGS]) / 4;
        for (int s = 0; s < SKIRT_SEGS; s++)
            r[s] = fmax(r[s], tmp[s]);
    }
}

static void skirt_faces(e3g_layer *l)
{
    int k = 0, W = SKIRT_SEGS + 1; /* UV columns: the seam column twice */
    for (int i = 0; i + 1 < SKIRT_RINGS; i++)
        for (int s = 0; s < SKIRT_SEGS; s++) {
            int s1 = (s + 1) % SKIRT_SEGS;
            int a = i * SKIRT_SEGS + s, b = (i + 1) * SKIRT_SEGS + s;
            int c = i * SKIRT_SEGS + s1, d = (i + 1) * SKIRT_SEGS + s1;
            int ua = i * W + s, ub = (i + 1) * W + s, uc = i * W + s + 1, ud = (i + 1) * W + s + 1;
            /* (down, around) is outward: theta grows from +z towards +x */
            int32_t tri[2][3] = {{a, b, c}, {c, b, d}}, uvt[2][3] = {{ua, ub, uc}, {uc, ub, ud}};
            for (int t = 0; t < 2; t++, k++)
                for (int m = 0; m < 3; m++) {
                    l->faces[3 * k + m] = tri[t][m];
                    l->uv_faces[3 * k + m] = uvt[t][m];
                }
        }
}

static void build_skirt(const e3g_subject_geom *g, const e3g_look *look, e3g_layer *l)
{
    double R[9], o[3];
    for (int r = 0; r < 3; r++) {
        for (int c = 0; c < 3; c++)
            R[3 * r + c] = g->A[r * 4 + c]; /* A[0]: the pelvis transform */
        o[r] = g->posed_joints[r];
    }
    const double *pj = rj(g, J_PELVIS);
    double top = waist_y(g) - pj[1];
    double knee = rj(g, J_LKNEE)[1] - pj[1], hip = rj(g, J_LHIP)[1] - pj[1];
    double hem = knee - look->skirt_length * (hip - knee);
    memset(l, 0, sizeof *l);
    l->nv = SKIRT_RINGS * SKIRT_SEGS;
    l->nuv = SKIRT_RINGS * (SKIRT_SEGS + 1);
    l->nf = 2 * (SKIRT_RINGS - 1) * SKIRT_SEGS;
    l->verts = e3g_malloc((size_t)l->nv * 3 * sizeof(double));
    l->paint = e3g_malloc((size_t)l->nv * 3 * sizeof(double));
    l->uv = e3g_malloc((size_t)l->nuv * 2 * sizeof(double));
    l->faces = e3g_malloc((size_t)l->nf * 3 * sizeof(int32_t));
    l->uv_faces = e3g_malloc((size_t)l->nf * 3 * sizeof(int32_t));
    double prev[SKIRT_SEGS] = {0}, ext[SKIRT_SEGS];
    for (int i = 0; i < SKIRT_RINGS; i++) {
        double t = (double)i / (SKIRT_RINGS - 1), y = top + t * (hem - top);
        double dy = 0.5 * (top - hem) / (SKIRT_RINGS - 1) + 0.01;
        skirt_extents(g, R, o, y - dy, y + dy, ext);
        for (int s = 0; s < SKIRT_SEGS; s++) {
            double need = ext[s] > 0 ? ext[s] + (i == 0 ? 0.008 : 0.015) : prev[s];
            ext[s] = fmax(need, prev[s] + look->skirt_flare * (top - hem) / (SKIRT_RINGS - 1));
            if (i == 0)
                ext[s] = need;
        }
        smooth_ring(ext);
        for (int s = 0; s < SKIRT_SEGS; s++) {
            double th = -M_PI + 2 * M_PI * (s + 0.5) / SKIRT_SEGS;
            double q[3] = {ext[s] * sin(th), y, ext[s] * cos(th)};
            double *v = l->verts + 3 * (i * SKIRT_SEGS + s), *pp = l->paint + 3 * (i * SKIRT_SEGS + s);
            for (int r = 0; r < 3; r++) {
                v[r] = o[r] + R[3 * r] * q[0] + R[3 * r + 1] * q[1] + R[3 * r + 2] * q[2];
                pp[r] = pj[r] + q[r];
            }
            prev[s] = ext[s];
        }
        for (int s = 0; s <= SKIRT_SEGS; s++) {
            l->uv[2 * (i * (SKIRT_SEGS + 1) + s)] = (double)s / SKIRT_SEGS;
            l->uv[2 * (i * (SKIRT_SEGS + 1) + s) + 1] = 1.0 - t;
        }
    }
    skirt_faces(l);
}

/* ---- all layers ---- */

static void fill(double *x, int n, double value)
{
    for (int i = 0; i < n; i++)
        x[i] = value;
}

/* Shoes are thicker under the sole. */
static void shoe_offsets(const e3g_subject_geom *g, const uint8_t *sel, double *offset)
{
    for (int v = 0; v < g->body->nv; v++)
        offset[v] = sel[v] ? 0.008 + 0.012 * fmax(0.0, -g->normals[3 * v + 1]) : 0.0;
}

int e3g_layers_build(const e3g_subject_geom *g, const e3g_look *look,
                     e3g_layer layers[LAYER_COUNT], e3g_err *err)
{
    const e3g_body *b = g->body;
    uint8_t *sel = e3g_calloc((size_t)b->nv, 1);
    uint8_t *fmask = e3g_calloc((size_t)b->nf, 1), *hidden = e3g_calloc((size_t)b->nf, 1);
    double *offset = e3g_malloc((size_t)b->nv * sizeof(double));
    memset(layers, 0, LAYER_COUNT * sizeof *layers);

    select_shirt(g, look, sel);
    fill(offset, b->nv, 0.009);
    faces_of_selection(b, sel, fmask);
    layer_from_faces(g, fmask, offset, &layers[LAYER_SHIRT]);
    for (int f = 0; f < b->nf; f++)
        hidden[f] |= fmask[f];

    if (look->legwear == LEGS_SKIRT) {
        build_skirt(g, look, &layers[LAYER_LEGS]);
    } else {
        select_legs(g, look, sel);
        fill(offset, b->nv, 0.006);
        faces_of_selection(b, sel, fmask);
        layer_from_faces(g, fmask, offset, &layers[LAYER_LEGS]);
        for (int f = 0; f < b->nf; f++)
            hidden[f] |= fmask[f];
    }

    select_shoes(g, sel);
    shoe_offsets(g, sel, offset);
    faces_of_selection(b, sel, fmask);
    layer_from_faces(g, fmask, offset, &layers[LAYER_SHOES]);
    for (int f = 0; f < b->nf; f++)
        hidden[f] |= fmask[f];

    select_hair(g, look, sel, offset);
    faces_of_selection(b, sel, fmask);
    layer_from_faces(g, fmask, offset, &layers[LAYER_HAIR]);

    for (int f = 0; f < b->nf; f++)
        fmask[f] = !hidden[f];
    layer_from_faces(g, fmask, NULL, &layers[LAYER_SKIN]);
    free(sel);
    free(fmask);
    free(hidden);
    free(offset);
    for (int k = 0; k < LAYER_COUNT; k++)
        if (layers[k].nf == 0 && k != LAYER_LEGS) {
            for (int m = 0; m < LAYER_COUNT; m++)
                e3g_layer_free(&layers[m]);
            return e3g_fail(err, "synthetic subject: clothing layer %d came out empty (the body "
                            "model's regions do not match what the layer builder expects)", k);
        }
    return 0;
}

void e3g_layers_repose(const e3g_subject_geom *g, const e3g_look *look,
                       e3g_layer layers[LAYER_COUNT])
{
    for (int k = 0; k < LAYER_COUNT; k++) {
        e3g_layer *l = &layers[k];
        if (l->nv == 0)
            continue;
        if (!l->src) { /* the skirt: same rings and segments, around the legs of this pose */
            e3g_layer skirt;
            build_skirt(g, look, &skirt);
            memcpy(l->verts, skirt.verts, (size_t)l->nv * 3 * sizeof(double));
            e3g_layer_free(&skirt);
            continue;
        }
        for (int i = 0; i < l->nv; i++) {
            int v = l->src[i];
            for (int c = 0; c < 3; c++)
                l->verts[3 * i + c] = g->posed[3 * v + c] + l->lift[i] * g->normals[3 * v + c];
        }
    }
}

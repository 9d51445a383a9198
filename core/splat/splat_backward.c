/* splat_backward.c — the backward pass of the splat rasterizer, mirroring the reference's
 * backward.cu: each tile replays its pixels back to front from their last contributor and writes
 * the gradient of every (tile, Gaussian) pair into that pair's own slot; then each Gaussian sums
 * its slots in key order (no float atomics: the same bits for any thread count) and chains them
 * through the 2D conic, the EWA projection and the 3D covariance to position, scale, rotation
 * (or, for precomputed covariances, to the stored covariance entries).
 * It needs the workspace of the forward pass just run; it renders nothing. */
#include "splat_common.h"

#include "log.h"
#include "threads.h"

#include <math.h>
#include <stdlib.h>

#define TS E3G_SPLAT_TILE
#define NGRP SPLAT_NGRP

/* ---- per-tile replay (reference renderCUDA backward) ------------------------------------- */

typedef struct bwd_ctx {
    e3g_splat_ws *ws;
    const float *bg, *dL_drgb, *dL_dalpha;
} bwd_ctx;

/* The reference carries, per pixel, the colour accumulated behind the current splat relative to
 * the transmittance after it (accum_rec, with the last colour and alpha); the same quantity in
 * absolute terms, S = sum over the splats behind of c a T, needs no per-splat colour state: with
 * T the transmittance in front of the splat, T (c - accum_rec) = T c - S / (1 - a). Only the
 * dot product Sd = S . dL/d(pixel rgb) is needed. */
#define NLG (NGRP * TS)
typedef struct bwd_px { /* one lane group; flat index 16 q + y, as the forward's tile state */
    vf T, Sd;
    vf dp[3]; /* dL/d(pixel rgb) */
    vf tfx;   /* T_final (dL/dalpha - bg . dL/drgb): the background and alpha terms */
    vi last;
    vf pad;   /* 128 bytes */
} bwd_px;

typedef struct bwd_state {
    bwd_px px[NLG];
} bwd_state;

/* Loads the pixel gradients and forward results of one tile; returns the largest contributor
 * count, where the replay starts, and the smallest in *jmin. */
static int bwd_init(const bwd_ctx *c, bwd_state *s, int x0, int y0, int *jmin)
{
    const e3g_splat_ws *ws = c->ws;
    int W = ws->cam.width, H = ws->cam.height, jmax = 0;
    *jmin = 0; /* a tile at the image edge: its outside pixels replay nothing */
    if (x0 + TS <= W && y0 + TS <= H) { /* a whole tile: four pixels at a time */
        const vf bg0 = vf_set1(c->bg[0]), bg1 = vf_set1(c->bg[1]), bg2 = vf_set1(c->bg[2]);
        vi mx = vi_set1(0), mn = vi_set1(INT32_MAX);
        for (int y = 0; y < TS; y++)
            for (int q = 0; q < NGRP; q++) {
                bwd_px *p = &s->px[TS * q + y];
                int64_t pix = (int64_t)(y0 + y) * W + x0 + SPLAT_VL * q;
                vf tf, da = vf_set1(0.0f);
                memcpy(&tf, ws->t_final + pix, sizeof tf);
                splat_load_rgb4(c->dL_drgb + 3 * pix, &p->dp[0], &p->dp[1], &p->dp[2]);
                if (c->dL_dalpha)
                    memcpy(&da, c->dL_dalpha + pix, sizeof da);
                /* the scalar path's order: ((0 + bg0 d0) + bg1 d1) + bg2 d2 */
                vf bgdot = ((vf_set1(0.0f) + bg0 * p->dp[0]) + bg1 * p->dp[1]) + bg2 * p->dp[2];
                p->T = tf;
                p->Sd = vf_set1(0.0f);
                p->tfx = tf * (da - bgdot);
                memcpy(&p->last, ws->n_contrib + pix, sizeof p->last);
                mx = vi_max(mx, p->last);
                mn = vi_min(mn, p->last);
            }
        *jmin = INT32_MAX;
        for (int l = 0; l < SPLAT_VL; l++) {
            jmax = mx[l] > jmax ? mx[l] : jmax;
            *jmin = mn[l] < *jmin ? mn[l] : *jmin;
        }
        return jmax;
    }
    memset(s, 0, sizeof *s);
    for (int y = 0; y < TS && y0 + y < H; y++)
        for (int x = 0; x < TS && x0 + x < W; x++) {
            int g = TS * (x / SPLAT_VL) + y, l = x % SPLAT_VL;
            int64_t pix = (int64_t)(y0 + y) * W + x0 + x;
            float tf = ws->t_final[pix], bgdot = 0;
            bwd_px *p = &s->px[g];
            p->T[l] = tf;
            for (int ch = 0; ch < 3; ch++) {
                float d = c->dL_drgb[3 * pix + ch];
                p->dp[ch][l] = d;
                bgdot += c->bg[ch] * d;
            }
            float da = c->dL_dalpha ? c->dL_dalpha[pix] : 0.0f;
            p->tfx[l] = tf * (da - bgdot);
            p->last[l] = ws->n_contrib[pix];
            jmax = ws->n_contrib[pix] > jmax ? ws->n_contrib[pix] : jmax;
        }
    return jmax;
}

/* What one splat replays: its colour and opacity, list index, and its gradient sums. */
typedef struct replay_src {
    vf col[3], op, idx;
    vf g[SG_COUNT];
} replay_src;

/* Replays lane group gi of the splat, with oG = o G its opacity times Gaussian values there
 * (where ok), back to front. Lanes it does not touch keep their state (T / 1) and add +0 to the
 * sums. Unchecked: every pixel of the tile considered the whole list. */
SPLAT_INLINE void replay_px(bwd_state *s, int gi, vf oG, vi ok, vf dx, vf dy, replay_src *r,
                           int checked)
{
    const vf one = vf_set1(1.0f);
    bwd_px *p = &s->px[gi];
    vf a = vf_min(vf_set1(E3G_SPLAT_ALPHA_MAX), oG); /* the forward's alpha, bit for bit */
    ok &= a >= vf_set1(E3G_SPLAT_ALPHA_MIN);
    if (checked) /* some pixel of the tile stopped early: only the splats in front of it */
        ok &= (vi)r->idx < p->last;
    vf at = vf_and(ok, a);
    vf inv = one / (one - at); /* exactly 1 where the splat is not replayed */
    vf T = p->T * inv;         /* transmittance in front of this splat */
    vf wgt = at * T;           /* 0 where the splat is not replayed */
    vf d0 = p->dp[0], d1 = p->dp[1], d2 = p->dp[2];
    vf cd = (r->col[0] * d0 + r->col[1] * d1) + r->col[2] * d2, Sd = p->Sd;
    vf dLda = vf_and(ok, T * cd + inv * (p->tfx - Sd));
    p->Sd = Sd + wgt * cd;
    p->T = T;
    r->g[SG_R] += wgt * d0;
    r->g[SG_G] += wgt * d1;
    r->g[SG_B2] += wgt * d2;
    /* with h = dL/dG G = o G dL/dalpha: dL/du = -(A Sx + B Sy), dL/dv = -(C Sy + B Sx),
     * dL/dA = -Sxx / 2, dL/dB = -Sxy, dL/dC = -Syy / 2 for the sums Sx = sum h dx,
     * Sxx = sum h dx dx, ...: the conic terms leave the per-pixel loop; dL/do = sum h / o.
     * (oG is finite: the general exponent is clamped, the fast one bounded, and not-replayed
     * lanes have dLda = 0.) */
    vf h = oG * dLda, hx = h * dx, hy = h * dy;
    r->g[SG_U] += hx;
    r->g[SG_V] += hy;
    r->g[SG_A] += hx * dx;
    r->g[SG_B] += hx * dy;
    r->g[SG_C] += hy * dy;
    r->g[SG_OP] += h;
}

/* Replays Gaussian record rec at tile list index jj over the tile on the pixels splat_key_setup
 * names (the forward blended it nowhere else), with the forward's G; writes its slot. */
SPLAT_INLINE void replay_one(bwd_state *s, const float *rec, int jj, int x0, int y0, float *slot,
                            int checked)
{
    replay_src r = {.col = {vf_set1(rec[SPLAT_R]), vf_set1(rec[SPLAT_G]), vf_set1(rec[SPLAT_B])},
                    .op = vf_set1(rec[SPLAT_OP]), .idx = (vf)vi_set1(jj)};
    for (int k = 0; k < SG_COUNT; k++)
        r.g[k] = vf_set1(0.0f);
    splat_key k;
    if (splat_key_setup(rec, x0, y0, &k)) {
        const vf zero = vf_set1(0.0f);
        const vi all = vi_set1(-1);
        for (int q = 0; q < NGRP; q++) {
            int y = k.j0[q], end = y + k.len[q];
            vf G;
            if (y >= end)
                continue;
            if (splat_group_fast(&k, q, r.op, &G)) {
                for (; y < end; y++) {
                    vf Gy = G;
                    G = splat_step(G, k.ec[q], k.er + y);
                    replay_px(s, TS * q + y, Gy, all, k.dx[q], vf_load1(k.dy + y), &r, checked);
                }
            } else {
                for (; y < end; y++) {
                    vf power = splat_power(&k, q, y); /* > 0 is skipped, as alpha 0 is */
                    replay_px(s, TS * q + y, r.op * splat_exp2(power), power <= zero, k.dx[q],
                              vf_load1(k.dy + y), &r, checked);
                }
            }
        }
    }
    const vf *g = r.g;
    float sx = vf_hsum(g[SG_U]), sy = vf_hsum(g[SG_V]);
    slot[SG_U] = -(rec[SPLAT_CA] * sx + rec[SPLAT_CB] * sy);
    slot[SG_V] = -(rec[SPLAT_CC] * sy + rec[SPLAT_CB] * sx);
    slot[SG_A] = -0.5f * vf_hsum(g[SG_A]);
    slot[SG_B] = -vf_hsum(g[SG_B]);
    slot[SG_C] = -0.5f * vf_hsum(g[SG_C]);
    slot[SG_OP] = vf_hsum(g[SG_OP]) / rec[SPLAT_OP]; /* o > 1/255 for every listed splat */
    for (int e = SG_OP + 1; e < SG_COUNT; e++)
        slot[e] = vf_hsum(g[e]);
}

SPLAT_CLONES static void replay_range(void *vctx, int64_t b, int64_t e, int64_t ci)
{
    (void)ci;
    const bwd_ctx *c = vctx;
    e3g_splat_ws *ws = c->ws;
    bwd_state st, *s = &st; /* 7 KB on the stack: nothing allocated per call */
    for (int64_t t = b; t < e; t++) {
        int x0 = (int)(t % ws->tiles_x) * TS, y0 = (int)(t / ws->tiles_x) * TS;
        uint32_t start = ws->tile_start[t], end = ws->tile_start[t + 1];
        int jmin, jmax = bwd_init(c, s, x0, y0, &jmin);
        const int checked = jmin < (int)(end - start);
        for (uint32_t j = start + (uint32_t)jmax; j < end; j++) /* never reached: zero */
            memset(ws->slots + (size_t)SG_COUNT * ws->list[j].slot, 0, sizeof(float) * SG_COUNT);
        for (int jj = jmax - 1; jj >= 0; jj--) {
            uint32_t j = start + (uint32_t)jj;
            if (jj >= 8) { /* the record read soon, and the slot written soon (scattered) */
                __builtin_prefetch(ws->srec + (size_t)SPLAT_REC * ws->list[j - 8].rank);
                __builtin_prefetch(ws->slots + (size_t)SG_COUNT * ws->list[j - 8].slot, 1);
            }
            const float *rec = ws->srec + (size_t)SPLAT_REC * ws->list[j].rank;
            float *slot = ws->slots + (size_t)SG_COUNT * ws->list[j].slot;
            if (checked) /* two instances: no per-pixel stop test where no pixel stopped */
                replay_one(s, rec, jj, x0, y0, slot, 1);
            else
                replay_one(s, rec, jj, x0, y0, slot, 0);
        }
    }
}

/* ---- per-Gaussian chain rule (reference computeCov2DCUDA, computeCov3D, preprocessCUDA) -- */

typedef struct chain_ctx {
    const e3g_splat_ws *ws;
    const e3g_gaussians *g;
    splat_cam sc;
    e3g_splat_grads *out;
} chain_ctx;

/* dL/d(cov2D a, b, c) from dL/d(conic A, B, C), conic = inverse: A = c/det, B = -b/det, C = a/det. */
static void conic_to_cov2d(const splat_proj *p, const float *s, float d[3])
{
    float a = p->a, b = p->b, c = p->c, det = a * c - b * b;
    float i2 = 1.0f / (det * det);
    d[0] = i2 * (-c * c * s[SG_A] + b * c * s[SG_B] - b * b * s[SG_C]);
    d[1] = i2 * (2.f * b * c * s[SG_A] - (det + 2.f * b * b) * s[SG_B] + 2.f * a * b * s[SG_C]);
    d[2] = i2 * (-b * b * s[SG_A] + a * b * s[SG_B] - a * a * s[SG_C]);
}

/* From dL/d(a, b, c): dL/dSigma3 (symmetric, full 3x3) and dL/dt through the Jacobian (the
 * reference's terms, zeroed in x / y where the 1.3 tan(fov) clamp was active). */
static void cov2d_back(const chain_ctx *c, const splat_proj *p, const float d[3],
                       float dS[9], float dt[3])
{
    const float *M = p->M, *m0 = M, *m1 = M + 3, *W = c->sc.R;
    float G[2][2] = {{d[0], 0.5f * d[1]}, {0.5f * d[1], d[2]}};
    for (int r = 0; r < 3; r++)
        for (int k = 0; k < 3; k++)
            dS[3 * r + k] = M[r] * (G[0][0] * M[k] + G[0][1] * M[3 + k]) +
                            M[3 + r] * (G[1][0] * M[k] + G[1][1] * M[3 + k]);
    const float *cv = p->cov3;
    float S[9] = {cv[0], cv[1], cv[2], cv[1], cv[3], cv[4], cv[2], cv[4], cv[5]};
    float dm0[3], dm1[3];
    for (int r = 0; r < 3; r++) {
        float s0 = S[3 * r] * m0[0] + S[3 * r + 1] * m0[1] + S[3 * r + 2] * m0[2];
        float s1 = S[3 * r] * m1[0] + S[3 * r + 1] * m1[1] + S[3 * r + 2] * m1[2];
        dm0[r] = 2.f * d[0] * s0 + d[1] * s1;
        dm1[r] = 2.f * d[2] * s1 + d[1] * s0;
    }
    float dJ00 = dm0[0] * W[0] + dm0[1] * W[1] + dm0[2] * W[2];
    float dJ02 = dm0[0] * W[6] + dm0[1] * W[7] + dm0[2] * W[8];
    float dJ11 = dm1[0] * W[3] + dm1[1] * W[4] + dm1[2] * W[5];
    float dJ12 = dm1[0] * W[6] + dm1[1] * W[7] + dm1[2] * W[8];
    float fx = c->sc.fx, fy = c->sc.fy, iz = 1.0f / p->t[2], iz2 = iz * iz, iz3 = iz2 * iz;
    dt[0] = p->clamp_x ? 0.0f : -fx * iz2 * dJ02;
    dt[1] = p->clamp_y ? 0.0f : -fy * iz2 * dJ12;
    dt[2] = -fx * iz2 * dJ00 - fy * iz2 * dJ11 + 2.f * fx * p->tc[0] * iz3 * dJ02 +
            2.f * fy * p->tc[1] * iz3 * dJ12;
}

/* From dL/dSigma3: dL/dscale and dL/dq through Sigma = Rq S^2 Rq^T and q -> q/|q|. */
static void cov3d_back(const float dS[9], const splat_proj *p, const float s[3], const float *q,
                       float ds[3], float dq[4])
{
    const float *R = p->Rq;
    float GR[9]; /* dL/dRq = 2 dS Rq S^2 */
    for (int r = 0; r < 3; r++)
        for (int k = 0; k < 3; k++) {
            float dr = dS[3 * r] * R[k] + dS[3 * r + 1] * R[3 + k] + dS[3 * r + 2] * R[6 + k];
            GR[3 * r + k] = 2.f * dr * s[k] * s[k];
        }
    for (int k = 0; k < 3; k++) { /* column k of Rq: r_k; dL/ds_k = 2 s_k r_k^T dS r_k */
        float acc = 0;
        for (int r = 0; r < 3; r++)
            acc += R[3 * r + k] *
                   (dS[3 * r] * R[k] + dS[3 * r + 1] * R[3 + k] + dS[3 * r + 2] * R[6 + k]);
        ds[k] = 2.f * s[k] * acc;
    }
    float w = p->qn[0], x = p->qn[1], y = p->qn[2], z = p->qn[3];
    const float *G = GR;
    float dn[4];
    dn[0] = 2.f * (-z * G[1] + y * G[2] + z * G[3] - x * G[5] - y * G[6] + x * G[7]);
    dn[1] = 2.f * (y * G[1] + z * G[2] + y * G[3] - 2.f * x * G[4] - w * G[5] + z * G[6] +
                   w * G[7] - 2.f * x * G[8]);
    dn[2] = 2.f * (-2.f * y * G[0] + x * G[1] + w * G[2] + x * G[3] + z * G[5] - w * G[6] +
                   z * G[7] - 2.f * y * G[8]);
    dn[3] = 2.f * (-2.f * z * G[0] - w * G[1] + x * G[2] + w * G[3] - 2.f * z * G[4] +
                   y * G[5] + x * G[6] + y * G[7]);
    float norm = sqrtf(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    float dot = dn[0] * p->qn[0] + dn[1] * p->qn[1] + dn[2] * p->qn[2] + dn[3] * p->qn[3];
    for (int k = 0; k < 4; k++)
        dq[k] = (dn[k] - p->qn[k] * dot) / norm;
}

/* From dL/dSigma3 (symmetric): dL/d of the six stored entries xx xy xz yy yz zz of a
 * precomputed covariance, from which Sigma is built symmetric (xy is Sigma01 and Sigma10). */
static void cov3_stored_back(const float dS[9], float dc[6])
{
    dc[0] = dS[0], dc[1] = dS[1] + dS[3], dc[2] = dS[2] + dS[6];
    dc[3] = dS[4], dc[4] = dS[5] + dS[7], dc[5] = dS[8];
}

/* Gaussian i, whose projection p (lane of a 4-wide projection) is valid where valid is set. */
static void chain_one(const chain_ctx *c, int64_t i, const splat_proj4 *p4, int lane, int valid)
{
    const e3g_splat_ws *ws = c->ws;
    e3g_splat_grads *o = c->out;
    float s[SG_COUNT] = {0};
    for (int64_t k = ws->offset[i]; k < ws->offset[i + 1]; k++) /* key order: deterministic */
        for (int e = 0; e < SG_COUNT; e++)
            s[e] += ws->slots[(size_t)SG_COUNT * k + e];
    const int pre = c->g->cov3 != NULL;
    memset(o->pos + 3 * i, 0, 3 * sizeof(float));
    if (o->scale) /* required without precomputed covariances */
        memset(o->scale + 3 * i, 0, 3 * sizeof(float));
    if (o->rot)
        memset(o->rot + 4 * i, 0, 4 * sizeof(float));
    if (pre)
        memset(o->cov3 + 6 * i, 0, 6 * sizeof(float));
    o->opacity[i] = s[SG_OP];
    for (int k = 0; k < 3; k++)
        o->rgb[3 * i + k] = s[SG_R + k];
    if (o->mean2d)
        o->mean2d[2 * i] = s[SG_U], o->mean2d[2 * i + 1] = s[SG_V];
    if (ws->offset[i + 1] == ws->offset[i] || !valid)
        return;
    splat_proj p;
    splat_proj_lane(p4, lane, &p);
    float d2[3], dS[9], dt[3];
    conic_to_cov2d(&p, s, d2);
    cov2d_back(c, &p, d2, dS, dt);
    /* the projected centre u = fx x/z + cx, v = fy y/z + cy */
    float iz = 1.0f / p.t[2], fx = c->sc.fx, fy = c->sc.fy;
    dt[0] += s[SG_U] * fx * iz;
    dt[1] += s[SG_V] * fy * iz;
    dt[2] -= (s[SG_U] * fx * p.t[0] + s[SG_V] * fy * p.t[1]) * iz * iz;
    const float *R = c->sc.R;
    for (int k = 0; k < 3; k++)
        o->pos[3 * i + k] = R[k] * dt[0] + R[3 + k] * dt[1] + R[6 + k] * dt[2];
    if (pre)
        cov3_stored_back(dS, o->cov3 + 6 * i);
    else
        cov3d_back(dS, &p, c->g->scale + 3 * i, c->g->rot + 4 * i, o->scale + 3 * i,
                   o->rot + 4 * i);
}

static void chain_range(void *vctx, int64_t b, int64_t e, int64_t ci)
{
    (void)ci;
    const chain_ctx *c = vctx;
    for (int64_t i = b; i < e; i += SPLAT_VL) { /* projections four at a time */
        int count = e - i < SPLAT_VL ? (int)(e - i) : SPLAT_VL;
        splat_proj4 p4;
        vi valid = splat_project4(&c->sc, c->g, i, count, &p4);
        for (int l = 0; l < count; l++)
            chain_one(c, i + l, &p4, l, valid[l] != 0);
    }
}

/* ---- the pass ---------------------------------------------------------------------------- */

static int same_camera(const e3g_camera *a, const e3g_camera *b)
{
    if (a->width != b->width || a->height != b->height || a->fx != b->fx || a->fy != b->fy ||
        a->cx != b->cx || a->cy != b->cy)
        return 0;
    for (int k = 0; k < 9; k++)
        if (a->R[k] != b->R[k])
            return 0;
    return a->t[0] == b->t[0] && a->t[1] == b->t[1] && a->t[2] == b->t[2];
}

int e3g_splat_backward(e3g_splat_ws *ws, const e3g_camera *cam, const e3g_gaussians *g,
                       const float bg[3], const float *dL_drgb, const float *dL_dalpha,
                       e3g_splat_grads *out, e3g_err *err)
{
    if (!ws || !cam || !g || !bg || !dL_drgb || !out)
        return e3g_fail(err, "splat backward: workspace, camera, Gaussians, background, dL/drgb "
                        "and the gradient record are required");
    if (g->n > 0 && g->cov3 && (!out->pos || !out->cov3 || !out->opacity || !out->rgb))
        return e3g_fail(err, "splat backward: gradient arrays pos, cov3, opacity and rgb are "
                        "required (the Gaussians have precomputed covariances)");
    if (g->n > 0 && !g->cov3 &&
        (!out->pos || !out->scale || !out->rot || !out->opacity || !out->rgb))
        return e3g_fail(err, "splat backward: gradient arrays pos, scale, rot, opacity and rgb "
                        "are required");
    if (!ws->valid || ws->n != g->n || !same_camera(&ws->cam, cam) ||
        memcmp(ws->bg, bg, sizeof ws->bg) != 0)
        return e3g_fail(err, "splat backward: expected the workspace of a forward pass with the "
                        "same camera, Gaussians (%lld) and background", (long long)g->n);
    if (ws->pre_cov != (g->cov3 != NULL))
        return e3g_fail(err, "splat backward: the forward pass was run %s precomputed "
                        "covariances (cov3), this call %s", ws->pre_cov ? "with" : "without",
                        g->cov3 ? "has them" : "has none");
    if (!ws->slots && ws->cap_k > 0)
        ws->slots = e3g_malloc(sizeof(float) * SG_COUNT * (size_t)ws->cap_k);

    double t0 = e3g_now();
    bwd_ctx bc = {.ws = ws, .bg = bg, .dL_drgb = dL_drgb, .dL_dalpha = dL_dalpha};
    e3g_parallel_for((int64_t)ws->tiles_x * ws->tiles_y, 4, replay_range, &bc);
    double t1 = e3g_now();
    chain_ctx cc = {.ws = ws, .g = g, .out = out};
    splat_cam_init(cam, &cc.sc);
    e3g_parallel_for(g->n, 2048, chain_range, &cc);
    double t2 = e3g_now();
    ws->stats.t_bwd_raster = t1 - t0;
    ws->stats.t_bwd_chain = t2 - t1;
    return 0;
}

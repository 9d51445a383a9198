/* splat_common.c — the parts of the splat rasterizer both passes share: the workspace
 * (create, free, grow-on-demand buffers), input validation with messages naming the Gaussian and
 * field, and the projection of one Gaussian (3D covariance from scale and rotation, or the
 * precomputed one, EWA Jacobian with the 1.3 tan(fov) clamp, 2D covariance). It does not
 * rasterise; see splat_forward.c and splat_backward.c. */
#include "splat_common.h"

#include <math.h>
#include <stdlib.h>

e3g_splat_ws *e3g_splat_ws_new(void) { return e3g_calloc(1, sizeof(e3g_splat_ws)); }

void e3g_splat_ws_free(e3g_splat_ws *ws)
{
    if (!ws)
        return;
    free(ws->rec);
    free(ws->srec);
    free(ws->rect);
    free(ws->srect);
    free(ws->soff);
    free(ws->offset);
    free(ws->depth_key);
    free(ws->order);
    free(ws->sort_a);
    free(ws->sort_b);
    free(ws->sort_hist);
    free(ws->list);
    free(ws->slots);
    free(ws->tile_start);
    free(ws->chunk_cnt);
    free(ws->t_final);
    free(ws->n_contrib);
    free(ws);
}

void e3g_splat_get_stats(const e3g_splat_ws *ws, e3g_splat_stats *st) { *st = ws->stats; }

/* Several arrays share one capacity counter, so callers pass a copy of the counter per array
 * and store the new capacity once (see ensure_* in splat_forward.c). */
void e3g_splat_grow(void **p, int64_t *cap, int64_t need, size_t size)
{
    if (need <= *cap && *p)
        return;
    int64_t c = need + need / 4 + 16;
    free(*p);
    /* 64-byte aligned, so a 64-byte Gaussian record is one cache line, not two */
    size_t bytes = ((size_t)c * size + 63) & ~(size_t)63;
    *p = aligned_alloc(64, bytes);
    if (!*p)
        *p = e3g_malloc(bytes); /* e3g_malloc reports and aborts on exhaustion */
    *cap = c;
}

static int check_finite(const float *a, int64_t n, int stride, const char *field,
                        const char *const *comp, e3g_err *err)
{
    for (int64_t i = 0; i < n; i++)
        for (int k = 0; k < stride; k++)
            if (!isfinite(a[i * stride + k]))
                return e3g_fail(err, "gaussians: %s of Gaussian %lld (%s): expected a finite "
                                "number, got %g", field, (long long)i, comp[k],
                                (double)a[i * stride + k]);
    return 0;
}

int e3g_splat_validate_args(const e3g_camera *cam, const e3g_gaussians *g, const float bg[3],
                            e3g_err *err)
{
    static const char *const rgb[] = {"r", "g", "b"};
    if (!cam || !g || !bg)
        return e3g_fail(err, "splat: camera, Gaussians and background are required");
    if (e3g_camera_validate(cam, "splat camera", err))
        return -1;
    if (g->n < 0 || g->n >= (int64_t)UINT32_MAX)
        return e3g_fail(err, "gaussians: count %lld: expected 0 .. 2^32-2", (long long)g->n);
    if (g->n > 0 && g->cov3 && (!g->pos || !g->opacity || !g->rgb))
        return e3g_fail(err, "gaussians: pos, opacity and rgb arrays are required (with cov3)");
    if (g->n > 0 && !g->cov3 && (!g->pos || !g->scale || !g->rot || !g->opacity || !g->rgb))
        return e3g_fail(err, "gaussians: pos, scale, rot, opacity and rgb arrays are required");
    for (int k = 0; k < 3; k++)
        if (!isfinite(bg[k]))
            return e3g_fail(err, "splat: background %s: expected a finite number", rgb[k]);
    return 0;
}

int e3g_splat_validate_gaussians(const e3g_gaussians *g, e3g_err *err)
{
    static const char *const xyz[] = {"x", "y", "z"}, *const wxyz[] = {"w", "x", "y", "z"},
                             *const rgb[] = {"r", "g", "b"}, *const one[] = {"value"},
                             *const sym[] = {"xx", "xy", "xz", "yy", "yz", "zz"};
    const int pre = g->cov3 != NULL; /* precomputed covariances: scale and rot are not read */
    if (check_finite(g->pos, g->n, 3, "position", xyz, err) ||
        (pre && check_finite(g->cov3, g->n, 6, "covariance (cov3)", sym, err)) ||
        (!pre && check_finite(g->scale, g->n, 3, "scale", xyz, err)) ||
        (!pre && check_finite(g->rot, g->n, 4, "rotation", wxyz, err)) ||
        check_finite(g->opacity, g->n, 1, "opacity", one, err) ||
        check_finite(g->rgb, g->n, 3, "colour", rgb, err))
        return -1;
    for (int64_t i = 0; i < g->n; i++) {
        const float *s = pre ? NULL : g->scale + 3 * i, *q = pre ? NULL : g->rot + 4 * i;
        if (s && (s[0] < 0 || s[1] < 0 || s[2] < 0))
            return e3g_fail(err, "gaussians: scale of Gaussian %lld is (%g, %g, %g): expected "
                            "linear standard deviations >= 0", (long long)i, (double)s[0],
                            (double)s[1], (double)s[2]);
        if (q && q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3] < 1e-20f)
            return e3g_fail(err, "gaussians: rotation of Gaussian %lld is a zero quaternion: "
                            "expected a unit quaternion (w, x, y, z)", (long long)i);
        if (!(g->opacity[i] >= 0 && g->opacity[i] <= 1))
            return e3g_fail(err, "gaussians: opacity of Gaussian %lld is %g: expected 0 .. 1 "
                            "(linear, not logit)", (long long)i, (double)g->opacity[i]);
    }
    return 0;
}

void splat_cam_init(const e3g_camera *cam, splat_cam *sc)
{
    for (int k = 0; k < 9; k++)
        sc->R[k] = (float)cam->R[k];
    for (int k = 0; k < 3; k++)
        sc->t[k] = (float)cam->t[k];
    sc->fx = (float)cam->fx, sc->fy = (float)cam->fy;
    sc->cx = (float)cam->cx, sc->cy = (float)cam->cy;
    sc->lim_x = E3G_SPLAT_FOV_CLAMP * ((float)cam->width / (2.0f * sc->fx));
    sc->lim_y = E3G_SPLAT_FOV_CLAMP * ((float)cam->height / (2.0f * sc->fy));
}

/* Rotation matrix (row-major) of the normalised quaternions q (w, x, y, z); qn = q / |q|. */
static void quat_matrix4(const vf q[4], vf qn[4], vf R[9])
{
    const vf one = vf_set1(1.0f), two = vf_set1(2.0f);
    vf inv = one / vf_sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    vf w = q[0] * inv, x = q[1] * inv, y = q[2] * inv, z = q[3] * inv;
    qn[0] = w, qn[1] = x, qn[2] = y, qn[3] = z;
    R[0] = one - two * (y * y + z * z), R[1] = two * (x * y - w * z), R[2] = two * (x * z + w * y);
    R[3] = two * (x * y + w * z), R[4] = one - two * (x * x + z * z), R[5] = two * (y * z - w * x);
    R[6] = two * (x * z - w * y), R[7] = two * (y * z + w * x), R[8] = one - two * (x * x + y * y);
}

/* Sigma = Rq S^2 Rq^T, upper triangle xx xy xz yy yz zz. */
static void cov3d4(const vf Rq[9], const vf s[3], vf c[6])
{
    vf s2[3] = {s[0] * s[0], s[1] * s[1], s[2] * s[2]};
    static const int idx[6][2] = {{0, 0}, {0, 1}, {0, 2}, {1, 1}, {1, 2}, {2, 2}};
    for (int e = 0; e < 6; e++) {
        const vf *ri = Rq + 3 * idx[e][0], *rj = Rq + 3 * idx[e][1];
        c[e] = ri[0] * rj[0] * s2[0] + ri[1] * rj[1] * s2[1] + ri[2] * rj[2] * s2[2];
    }
}

static vf clamp4(vf x, vf lo, vf hi) { return vf_sel(x < lo, lo, vf_sel(x > hi, hi, x)); }

vi splat_project4(const splat_cam *sc, const e3g_gaussians *g, int64_t i, int count,
                  splat_proj4 *p)
{
    vf *m = p->pos, *s = p->scale, *q = p->rot;
    const float *pre = g->cov3; /* precomputed covariances, as the reference's cov3D_precomp */
    for (int l = 0; l < SPLAT_VL; l++) {
        int64_t j = i + (l < count ? l : count - 1);
        for (int k = 0; k < 3; k++)
            m[k][l] = g->pos[3 * j + k];
        if (pre) {
            for (int k = 0; k < 6; k++)
                p->cov3[k][l] = pre[6 * j + k];
            continue;
        }
        for (int k = 0; k < 3; k++)
            s[k][l] = g->scale[3 * j + k];
        for (int k = 0; k < 4; k++)
            q[k][l] = g->rot[4 * j + k];
    }
    for (int r = 0; r < 3; r++)
        p->t[r] = vf_set1(sc->R[3 * r]) * m[0] + vf_set1(sc->R[3 * r + 1]) * m[1] +
                  vf_set1(sc->R[3 * r + 2]) * m[2] + vf_set1(sc->t[r]);
    vf tz = p->t[2], tz2 = tz * tz;
    vi valid = tz > vf_set1(E3G_SPLAT_NEAR);
    const vf lx = vf_set1(sc->lim_x), ly = vf_set1(sc->lim_y);
    const vf fx = vf_set1(sc->fx), fy = vf_set1(sc->fy);
    vf txtz = p->t[0] / tz, tytz = p->t[1] / tz;
    p->clamp_x = (txtz < -lx) | (txtz > lx);
    p->clamp_y = (tytz < -ly) | (tytz > ly);
    p->tc[0] = clamp4(txtz, -lx, lx) * tz;
    p->tc[1] = clamp4(tytz, -ly, ly) * tz;
    p->J[0] = fx / tz;
    p->J[1] = -(fx * p->tc[0]) / tz2;
    p->J[2] = fy / tz;
    p->J[3] = -(fy * p->tc[1]) / tz2;
    for (int k = 0; k < 3; k++) {
        p->M[k] = p->J[0] * vf_set1(sc->R[k]) + p->J[1] * vf_set1(sc->R[6 + k]);
        p->M[3 + k] = p->J[2] * vf_set1(sc->R[3 + k]) + p->J[3] * vf_set1(sc->R[6 + k]);
    }
    if (pre) { /* no scale, rotation or rotation matrix: zeros, so every field is defined */
        memset(p->scale, 0, sizeof p->scale), memset(p->rot, 0, sizeof p->rot);
        memset(p->qn, 0, sizeof p->qn), memset(p->Rq, 0, sizeof p->Rq);
    } else {
        quat_matrix4(q, p->qn, p->Rq);
        cov3d4(p->Rq, s, p->cov3);
    }
    const vf *c = p->cov3, *M = p->M;
    vf S[9] = {c[0], c[1], c[2], c[1], c[3], c[4], c[2], c[4], c[5]};
    vf SM0[3], SM1[3]; /* Sigma m0, Sigma m1 */
    for (int r = 0; r < 3; r++) {
        SM0[r] = S[3 * r] * M[0] + S[3 * r + 1] * M[1] + S[3 * r + 2] * M[2];
        SM1[r] = S[3 * r] * M[3] + S[3 * r + 1] * M[4] + S[3 * r + 2] * M[5];
    }
    const vf lp = vf_set1(E3G_SPLAT_LOWPASS);
    p->a = M[0] * SM0[0] + M[1] * SM0[1] + M[2] * SM0[2] + lp;
    p->b = M[0] * SM1[0] + M[1] * SM1[1] + M[2] * SM1[2];
    p->c = M[3] * SM1[0] + M[4] * SM1[1] + M[5] * SM1[2] + lp;
    return valid;
}

void splat_proj_lane(const splat_proj4 *p4, int l, splat_proj *p)
{
    for (int k = 0; k < 3; k++)
        p->t[k] = p4->t[k][l];
    for (int k = 0; k < 2; k++)
        p->tc[k] = p4->tc[k][l];
    p->clamp_x = p4->clamp_x[l] != 0, p->clamp_y = p4->clamp_y[l] != 0;
    for (int k = 0; k < 4; k++)
        p->J[k] = p4->J[k][l], p->qn[k] = p4->qn[k][l];
    for (int k = 0; k < 6; k++)
        p->M[k] = p4->M[k][l], p->cov3[k] = p4->cov3[k][l];
    for (int k = 0; k < 9; k++)
        p->Rq[k] = p4->Rq[k][l];
    p->a = p4->a[l], p->b = p4->b[l], p->c = p4->c[l];
}

int splat_project(const splat_cam *sc, const e3g_gaussians *g, int64_t i, splat_proj *p)
{
    splat_proj4 p4;
    vi valid = splat_project4(sc, g, i, 1, &p4);
    if (!valid[0])
        return 0;
    splat_proj_lane(&p4, 0, p);
    return 1;
}

/* test_splat.c — unit tests for the splat rasterizer (core/splat.h) against an independent
 * brute-force double-precision renderer written here (per pixel, every Gaussian, the reference's
 * projection, tile rectangles and thresholds): one Gaussian against the closed-form 2D Gaussian,
 * tile-margin cut-off, two-splat compositing, the T early stop and the 1/255 skip, depth, 1 vs 2
 * threads bit-identical, gradients against central finite differences, and input errors; and the
 * same for precomputed covariances (g->cov3), which must also match the scale / rotation path. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "splat.h"
#include "splat_common.h"
#include "testutil.h"
#include "threads.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ---- helpers ------------------------------------------------------------------------------ */

static t_rng g_rng = {0x2545F4914F6CDD1Dull};

/* Camera at the origin looking down +z, 60 degree vertical field of view. */
static void front_camera(e3g_camera *cam, int w, int h)
{
    memset(cam, 0, sizeof *cam);
    e3g_camera_intrinsics_fov(cam, w, h, M_PI / 3);
    cam->R[0] = cam->R[4] = cam->R[8] = 1;
}

/* Parameters in double, 14 per Gaussian: pos 3, scale 3, rot 4 (w x y z), opacity, rgb 3. */
enum { P_POS = 0, P_SCALE = 3, P_ROT = 6, P_OP = 10, P_RGB = 11, P_N = 14 };

typedef struct scene {
    int n;
    double *p;
    e3g_gaussians g; /* float copy, arrays owned here */
} scene;

static void scene_alloc(scene *s, int n)
{
    s->n = n;
    s->p = calloc((size_t)n * P_N, sizeof(double));
    s->g.n = n;
    s->g.pos = calloc((size_t)n * 3, sizeof(float));
    s->g.scale = calloc((size_t)n * 3, sizeof(float));
    s->g.rot = calloc((size_t)n * 4, sizeof(float));
    s->g.opacity = calloc((size_t)n, sizeof(float));
    s->g.rgb = calloc((size_t)n * 3, sizeof(float));
    s->g.sh_rest_count = 0;
    s->g.sh_rest = NULL;
    s->g.cov3 = NULL; /* scale and rot, unless a test sets precomputed covariances */
}

static void scene_free(scene *s)
{
    free(s->p);
    free(s->g.pos), free(s->g.scale), free(s->g.rot), free(s->g.opacity), free(s->g.rgb);
    free(s->g.cov3);
}

/* Rounds the double parameters to float and copies them into g (so both renderers see the same
 * numbers). */
static void scene_sync(scene *s)
{
    for (int i = 0; i < s->n; i++) {
        double *p = s->p + P_N * i;
        for (int k = 0; k < 14; k++)
            p[k] = (double)(float)p[k];
        for (int k = 0; k < 3; k++) {
            s->g.pos[3 * i + k] = (float)p[P_POS + k];
            s->g.scale[3 * i + k] = (float)p[P_SCALE + k];
            s->g.rgb[3 * i + k] = (float)p[P_RGB + k];
        }
        for (int k = 0; k < 4; k++)
            s->g.rot[4 * i + k] = (float)p[P_ROT + k];
        s->g.opacity[i] = (float)p[P_OP];
    }
}

static void set_gaussian(scene *s, int i, double x, double y, double z, double sx, double sy,
                         double sz, const double q[4], double o, double r, double g, double b)
{
    double *p = s->p + P_N * i;
    double v[14] = {x, y, z, sx, sy, sz, q[0], q[1], q[2], q[3], o, r, g, b};
    memcpy(p, v, sizeof v);
}

/* ---- the brute-force reference in double --------------------------------------------------- */

typedef struct rsplat {
    double u, v, A, B, C, o, z, rgb[3];
    int rect[4], idx;
} rsplat;

/* The stored entries xx xy xz yy yz zz of a symmetric 3 x 3 matrix: rows and columns. */
static const int sym_idx[6][2] = {{0, 0}, {0, 1}, {0, 2}, {1, 1}, {1, 2}, {2, 2}};

/* The rotation matrix of the quaternion q (w x y z), normalised here. */
static void ref_quat_matrix(const double *q, double Rq[3][3])
{
    double qn = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    double w = q[0] / qn, x = q[1] / qn, y = q[2] / qn, z = q[3] / qn;
    double R[3][3] = {{1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)},
                      {2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)},
                      {2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)}};
    memcpy(Rq, R, sizeof R);
}

/* The 3D covariance of parameters p from scale and rotation: xx xy xz yy yz zz. */
static void ref_cov3(const double *p, double c[6])
{
    double Rq[3][3];
    ref_quat_matrix(p + P_ROT, Rq);
    for (int e = 0; e < 6; e++) {
        int i = sym_idx[e][0], j = sym_idx[e][1];
        c[e] = 0;
        for (int k = 0; k < 3; k++)
            c[e] += Rq[i][k] * Rq[j][k] * p[P_SCALE + k] * p[P_SCALE + k];
    }
}

/* Projection exactly as the reference: returns 0 if culled. Also gives the 2D covariance. The
 * 3D covariance is pc (xx xy xz yy yz zz, as precomputed ones are stored) or, if NULL, from the
 * scale and rotation of p. */
static int ref_project(const e3g_camera *cam, const double *p, const double *pc, int idx,
                       rsplat *s, double cov[3])
{
    const double *R = cam->R;
    double t[3];
    for (int r = 0; r < 3; r++)
        t[r] = R[3 * r] * p[0] + R[3 * r + 1] * p[1] + R[3 * r + 2] * p[2] + cam->t[r];
    if (t[2] <= 0.2)
        return 0;
    double c6[6];
    if (pc)
        memcpy(c6, pc, sizeof c6);
    else
        ref_cov3(p, c6);
    double S3[3][3] = {{c6[0], c6[1], c6[2]}, {c6[1], c6[3], c6[4]}, {c6[2], c6[4], c6[5]}};
    double limx = 1.3 * cam->width / (2 * cam->fx), limy = 1.3 * cam->height / (2 * cam->fy);
    double tx = fmin(limx, fmax(-limx, t[0] / t[2])) * t[2];
    double ty = fmin(limy, fmax(-limy, t[1] / t[2])) * t[2];
    double J[2][3] = {{cam->fx / t[2], 0, -cam->fx * tx / (t[2] * t[2])},
                      {0, cam->fy / t[2], -cam->fy * ty / (t[2] * t[2])}};
    double M[2][3];
    for (int i = 0; i < 2; i++)
        for (int j = 0; j < 3; j++)
            M[i][j] = J[i][0] * R[j] + J[i][1] * R[3 + j] + J[i][2] * R[6 + j];
    double C2[2][2];
    for (int i = 0; i < 2; i++)
        for (int j = 0; j < 2; j++) {
            C2[i][j] = 0;
            for (int k = 0; k < 3; k++)
                for (int l = 0; l < 3; l++)
                    C2[i][j] += M[i][k] * S3[k][l] * M[j][l];
        }
    double a = C2[0][0] + 0.3, b = C2[0][1], c = C2[1][1] + 0.3, det = a * c - b * b;
    if (det == 0)
        return 0;
    cov[0] = a, cov[1] = b, cov[2] = c;
    double mid = 0.5 * (a + c), l1 = mid + sqrt(fmax(0.1, mid * mid - det));
    int r = (int)ceil(3 * sqrt(l1));
    s->u = cam->fx * t[0] / t[2] + cam->cx;
    s->v = cam->fy * t[1] / t[2] + cam->cy;
    int tx_n = (cam->width + 15) / 16, ty_n = (cam->height + 15) / 16;
    double pu = s->u - 0.5, pv = s->v - 0.5; /* the reference samples pixel i at i */
    int x0 = (int)((pu - r) / 16), y0 = (int)((pv - r) / 16);
    int x1 = (int)((pu + r + 15) / 16), y1 = (int)((pv + r + 15) / 16);
    s->rect[0] = x0 < 0 ? 0 : x0 > tx_n ? tx_n : x0;
    s->rect[1] = y0 < 0 ? 0 : y0 > ty_n ? ty_n : y0;
    s->rect[2] = x1 < 0 ? 0 : x1 > tx_n ? tx_n : x1;
    s->rect[3] = y1 < 0 ? 0 : y1 > ty_n ? ty_n : y1;
    if ((s->rect[2] - s->rect[0]) * (s->rect[3] - s->rect[1]) == 0)
        return 0;
    s->A = c / det, s->B = -b / det, s->C = a / det;
    s->o = p[P_OP], s->z = t[2], s->idx = idx;
    for (int k = 0; k < 3; k++)
        s->rgb[k] = p[P_RGB + k];
    return 1;
}

static int cmp_rsplat(const void *a, const void *b)
{
    const rsplat *x = a, *y = b;
    if (x->z != y->z)
        return x->z < y->z ? -1 : 1;
    return x->idx - y->idx;
}

/* Renders the double parameters (with precomputed covariances pcov, n x 6, unless NULL);
 * returns a hash of every threshold decision, so finite differences can tell when a step crossed
 * one. rgb / alpha / depth may be NULL. */
static uint64_t ref_render(const e3g_camera *cam, int n, const double *params, const double *pcov,
                           const double bg[3], double *rgb, double *alpha, double *depth)
{
    rsplat *sp = malloc(sizeof(rsplat) * (size_t)(n > 0 ? n : 1));
    int m = 0;
    double cov[3];
    uint64_t h = 1469598103934665603ull;
    for (int i = 0; i < n; i++)
        if (ref_project(cam, params + P_N * i, pcov ? pcov + 6 * i : NULL, i, &sp[m], cov))
            m++;
        else
            h = h * 1099511628211ull + 7;
    qsort(sp, (size_t)m, sizeof *sp, cmp_rsplat);
    for (int j = 0; j < cam->height; j++)
        for (int i = 0; i < cam->width; i++) {
            double T = 1, C[3] = {0, 0, 0}, D = 0;
            for (int k = 0; k < m; k++) {
                const rsplat *s = &sp[k];
                int code = 0;
                if (i / 16 >= s->rect[0] && i / 16 < s->rect[2] && j / 16 >= s->rect[1] &&
                    j / 16 < s->rect[3]) {
                    double dx = s->u - (i + 0.5), dy = s->v - (j + 0.5);
                    double power = -0.5 * (s->A * dx * dx + s->C * dy * dy) - s->B * dx * dy;
                    double a = fmin(0.99, s->o * exp(power));
                    code = power > 0 ? 1 : a < 1.0 / 255 ? 2 : 3;
                    if (code == 3) {
                        double tT = T * (1 - a);
                        if (tT < 0.0001) {
                            h = h * 1099511628211ull + 4;
                            break;
                        }
                        for (int ch = 0; ch < 3; ch++)
                            C[ch] += s->rgb[ch] * a * T;
                        D += s->z * a * T;
                        T = tT;
                    }
                }
                h = h * 1099511628211ull + (uint64_t)code;
            }
            size_t pix = (size_t)j * cam->width + i;
            for (int ch = 0; ch < 3 && rgb; ch++)
                rgb[3 * pix + ch] = C[ch] + T * bg[ch];
            if (alpha)
                alpha[pix] = 1 - T;
            if (depth)
                depth[pix] = D;
        }
    free(sp);
    return h;
}

typedef struct render_out {
    float *rgb, *alpha, *depth;
} render_out;

static void render(e3g_splat_ws *ws, const e3g_camera *cam, const scene *s, const float bg[3],
                   render_out *o)
{
    size_t np = (size_t)cam->width * cam->height;
    o->rgb = calloc(np * 3, sizeof(float));
    o->alpha = calloc(np, sizeof(float));
    o->depth = calloc(np, sizeof(float));
    e3g_err err;
    int rc = e3g_splat_forward(ws, cam, &s->g, bg, o->rgb, o->alpha, o->depth, &err);
    if (rc)
        fprintf(stderr, "%s\n", err.msg);
    assert_int_equal(rc, 0);
}

static void render_free(render_out *o) { free(o->rgb), free(o->alpha), free(o->depth); }

static const double q_id[4] = {1, 0, 0, 0};

/* ---- tests -------------------------------------------------------------------------------- */

static void test_exp(void **state)
{
    (void)state;
    double worst = 0;
    for (int k = 0; k <= 200000; k += SPLAT_VL) {
        vf x, got;
        for (int l = 0; l < SPLAT_VL; l++)
            x[l] = (float)(-8.0 * (k + l < 200000 ? k + l : 200000) / 200000.0);
        got = splat_exp(x);
        for (int l = 0; l < SPLAT_VL; l++)
            worst = fmax(worst, fabs(got[l] - exp((double)x[l])) / exp((double)x[l]));
    }
    printf("splat_exp: worst relative error %.3g on [-8, 0]\n", worst);
    assert_true(worst < 1e-6);
    /* below -8 it returns about e^-8: too little for any opacity to reach 1/255 */
    float far = splat_exp(vf_set1(-50.0f))[0];
    assert_true(far > 0 && far < 1.0f / 255);
    assert_true(splat_exp(vf_set1(0.0f))[3] == 1.0f);
}

/* One anisotropic, rotated Gaussian against the closed-form 2D Gaussian on every pixel. */
static void test_single_closed_form(void **state)
{
    (void)state;
    e3g_camera cam;
    front_camera(&cam, 61, 47);
    cam.cx = 29.3, cam.cy = 24.1; /* off-centre principal point */
    scene s;
    scene_alloc(&s, 1);
    double q[4] = {0.9, 0.2, -0.3, 0.25};
    set_gaussian(&s, 0, 0.1, -0.05, 2.5, 0.12, 0.05, 0.08, q, 0.8, 0.9, 0.4, 0.1);
    scene_sync(&s);
    float bg[3] = {0.2f, 0.3f, 0.7f};
    e3g_splat_ws *ws = e3g_splat_ws_new();
    render_out o;
    render(ws, &cam, &s, bg, &o);
    rsplat rs;
    double cov[3];
    assert_true(ref_project(&cam, s.p, NULL, 0, &rs, cov));
    double det = cov[0] * cov[2] - cov[1] * cov[1], worst = 0;
    int covered = 0;
    for (int j = 0; j < cam.height; j++)
        for (int i = 0; i < cam.width; i++) {
            double dx = i + 0.5 - rs.u, dy = j + 0.5 - rs.v;
            double md = (cov[2] * dx * dx - 2 * cov[1] * dx * dy + cov[0] * dy * dy) / det;
            double a = 0.8 * exp(-0.5 * md);
            int in = i / 16 >= rs.rect[0] && i / 16 < rs.rect[2] && j / 16 >= rs.rect[1] &&
                     j / 16 < rs.rect[3];
            if (a < 1.0 / 255 || !in)
                a = 0;
            covered += a > 0;
            size_t pix = (size_t)j * cam.width + i;
            worst = fmax(worst, fabs(o.alpha[pix] - a));
            for (int ch = 0; ch < 3; ch++) {
                double want = s.p[P_RGB + ch] * a + (1 - a) * bg[ch];
                worst = fmax(worst, fabs(o.rgb[3 * pix + ch] - want));
            }
            if (a > 0)
                worst = fmax(worst, fabs(o.depth[pix] - a * 2.5) / 2.5);
        }
    printf("single Gaussian: %d pixels covered, worst error %.3g\n", covered, worst);
    assert_true(covered > 30);
    assert_true(worst < 2e-6);
    render_free(&o);
    scene_free(&s);
    e3g_splat_ws_free(ws);
}

/* A splat whose 3-sigma tile rectangle stops at a tile edge while its tail is still visible:
 * the pixels beyond are exactly background, as in the reference. */
static void test_tile_margin(void **state)
{
    (void)state;
    e3g_camera cam;
    front_camera(&cam, 160, 64);
    scene s;
    scene_alloc(&s, 1);
    /* isotropic sigma_px = 20 (plus low-pass): lambda = 400.3, radius = ceil(3 sqrt(lambda)) = 61;
     * put u - 0.5 - 61 just past 16, so tile 0 is outside the rect while pixel 15 is 62.2 px
     * from the centre, where alpha = 0.9 exp(-62.2^2 / (2 * 400.3)) = 0.007 > 1/255. */
    double z = 3.0, sig = 20.0 * z / cam.fx, u = 16.0 + 61.0 + 0.5 + 0.2;
    double x = (u - cam.cx) * z / cam.fx;
    set_gaussian(&s, 0, x, 0, z, sig, sig, sig, q_id, 0.9, 1, 1, 1);
    scene_sync(&s);
    float bg[3] = {0, 0, 0};
    e3g_splat_ws *ws = e3g_splat_ws_new();
    render_out o;
    render(ws, &cam, &s, bg, &o);
    rsplat rs;
    double cov[3];
    assert_true(ref_project(&cam, s.p, NULL, 0, &rs, cov));
    assert_int_equal(rs.rect[0], 1); /* the rect starts at tile 1 */
    int row = (int)cam.cy;
    double dx = 15.5 - rs.u, dy = row + 0.5 - rs.v;
    double tail = 0.9 * exp(-0.5 * (rs.A * dx * dx + rs.C * dy * dy + 2 * rs.B * dx * dy));
    printf("tile margin: closed-form alpha at pixel 15 = %.4f (> 1/255), rendered %.4f\n", tail,
           (double)o.alpha[row * cam.width + 15]);
    assert_true(tail > 1.0 / 255);
    for (int j = 0; j < cam.height; j++)
        for (int i = 0; i < 16; i++)
            assert_true(o.alpha[j * cam.width + i] == 0.0f &&
                        o.rgb[3 * (j * cam.width + i)] == 0.0f);
    assert_true(o.alpha[row * cam.width + 16] > 1.0f / 255);
    render_free(&o);
    scene_free(&s);
    e3g_splat_ws_free(ws);
}

/* Splats centred on one pixel centre (d = 0 there, so alpha = opacity). */
static void stack_scene(scene *s, int n, const double *op, const double *z, int w, int h,
                        const e3g_camera *cam)
{
    scene_alloc(s, n);
    double pu = w / 2 + 0.5, pv = h / 2 + 0.5;
    for (int i = 0; i < n; i++) {
        double x = (pu - cam->cx) * z[i] / cam->fx, y = (pv - cam->cy) * z[i] / cam->fy;
        double sg = 0.02 * z[i];
        set_gaussian(s, i, x, y, z[i], sg, sg, sg, q_id, op[i], i == 0, i == 1, i >= 2);
    }
    scene_sync(s); /* float rounding leaves d ~ 1e-6 px: alpha = opacity to ~1e-12 */
}

static void test_two_splats(void **state)
{
    (void)state;
    e3g_camera cam;
    front_camera(&cam, 32, 32);
    double op[2] = {0.6, 0.7}, z[2] = {2.0, 3.0}, bgd[3] = {0.1, 0.2, 0.3};
    float bg[3] = {0.1f, 0.2f, 0.3f};
    scene s;
    stack_scene(&s, 2, op, z, 32, 32, &cam);
    e3g_splat_ws *ws = e3g_splat_ws_new();
    render_out o;
    render(ws, &cam, &s, bg, &o);
    size_t pix = 16 * 32 + 16;
    double a1 = s.p[P_OP], a2 = s.p[P_N + P_OP];
    double want[3] = {a1 + (1 - a1) * (1 - a2) * bgd[0], a2 * (1 - a1) + (1 - a1) * (1 - a2) * bgd[1],
                      (1 - a1) * (1 - a2) * bgd[2]};
    for (int ch = 0; ch < 3; ch++)
        assert_true(fabs(o.rgb[3 * pix + ch] - want[ch]) < 2e-6);
    assert_true(fabs(o.alpha[pix] - (1 - (1 - a1) * (1 - a2))) < 2e-6);
    assert_true(fabs(o.depth[pix] - (a1 * 2.0 + (1 - a1) * a2 * 3.0)) < 1e-5);
    /* the order is by depth, not by index: swap them and nothing changes */
    scene t;
    double op2[2] = {0.7, 0.6}, z2[2] = {3.0, 2.0};
    stack_scene(&t, 2, op2, z2, 32, 32, &cam);
    for (int k = 0; k < 3; k++) { /* colours follow the swap */
        t.g.rgb[k] = s.g.rgb[3 + k];
        t.g.rgb[3 + k] = s.g.rgb[k];
    }
    render_out o2;
    render(ws, &cam, &t, bg, &o2);
    assert_memory_equal(o.rgb, o2.rgb, sizeof(float) * 32 * 32 * 3);
    render_free(&o), render_free(&o2);
    scene_free(&s), scene_free(&t);
    e3g_splat_ws_free(ws);
}

/* Transmittance stop: 0.98, 0.98 leave T = 4e-4; a third 0.98 would take it below 1e-4, so it
 * and everything behind are not blended. Opacity below 1/255 is skipped. */
static void test_early_stop_and_skip(void **state)
{
    (void)state;
    e3g_camera cam;
    front_camera(&cam, 32, 32);
    double op[4] = {0.98, 0.98, 0.98, 0.5}, z[4] = {2.0, 2.5, 3.0, 3.5};
    float bg[3] = {0.5f, 0.5f, 0.5f};
    scene s;
    stack_scene(&s, 4, op, z, 32, 32, &cam);
    e3g_splat_ws *ws = e3g_splat_ws_new();
    render_out o;
    render(ws, &cam, &s, bg, &o);
    size_t pix = 16 * 32 + 16;
    double a = s.p[P_OP], T = (1 - a) * (1 - a);
    double want[3] = {a + T * 0.5, a * (1 - a) + T * 0.5, T * 0.5};
    for (int ch = 0; ch < 3; ch++)
        assert_true(fabs(o.rgb[3 * pix + ch] - want[ch]) < 1e-6);
    assert_true(fabs(o.alpha[pix] - (1 - T)) < 1e-6);
    render_free(&o);
    scene_free(&s);

    double op2[2] = {0.0035, 0.0045}, z2[2] = {2.0, 2.0};
    stack_scene(&s, 1, op2, z2, 32, 32, &cam); /* o < 1/255: invisible */
    render(ws, &cam, &s, bg, &o);
    for (int k = 0; k < 32 * 32; k++)
        assert_true(o.alpha[k] == 0.0f && o.rgb[3 * k] == 0.5f);
    render_free(&o);
    scene_free(&s);
    stack_scene(&s, 1, op2 + 1, z2, 32, 32, &cam); /* o > 1/255: visible at the centre */
    render(ws, &cam, &s, bg, &o);
    assert_true(fabs(o.alpha[pix] - s.p[P_OP]) < 1e-7);
    render_free(&o);
    scene_free(&s);
    e3g_splat_ws_free(ws);
}

static void random_scene(scene *s, int n, double xy, double z0, double z1, double s0, double s1,
                         double o0, double o1)
{
    scene_alloc(s, n);
    for (int i = 0; i < n; i++) {
        double q[4] = {t_urange(&g_rng, -1, 1), t_urange(&g_rng, -1, 1), t_urange(&g_rng, -1, 1),
                       t_urange(&g_rng, -1, 1)};
        double z = t_urange(&g_rng, z0, z1);
        set_gaussian(s, i, t_urange(&g_rng, -xy, xy) * z, t_urange(&g_rng, -xy, xy) * z, z,
                     t_urange(&g_rng, s0, s1), t_urange(&g_rng, s0, s1),
                     t_urange(&g_rng, s0, s1), q, t_urange(&g_rng, o0, o1), t_urand(&g_rng),
                     t_urand(&g_rng), t_urand(&g_rng));
    }
    scene_sync(s);
}

/* Renders s with the rasterizer and the brute force; returns the pixels differing by more than
 * 1e-4 (a float/double disagreement at a 1/255 or T threshold) and the worst difference of the
 * others. */
static int compare_to_ref(const e3g_camera *cam, const scene *s, const float bg[3], double *worst)
{
    double bgd[3] = {bg[0], bg[1], bg[2]};
    e3g_splat_ws *ws = e3g_splat_ws_new();
    render_out o;
    render(ws, cam, s, bg, &o);
    size_t np = (size_t)cam->width * cam->height;
    double *rgb = malloc(sizeof(double) * np * 3), *al = malloc(sizeof(double) * np);
    ref_render(cam, s->n, s->p, NULL, bgd, rgb, al, NULL);
    int bad = 0;
    *worst = 0;
    for (size_t k = 0; k < np; k++) {
        double e = fabs(o.alpha[k] - al[k]);
        for (int ch = 0; ch < 3; ch++)
            e = fmax(e, fabs(o.rgb[3 * k + ch] - rgb[3 * k + ch]));
        if (e > 1e-4)
            bad++;
        else
            *worst = fmax(*worst, e);
    }
    free(rgb), free(al);
    render_free(&o);
    e3g_splat_ws_free(ws);
    return bad;
}

/* A random scene against the brute-force double renderer, pixel for pixel. */
static void test_against_bruteforce(void **state)
{
    (void)state;
    e3g_camera cam;
    front_camera(&cam, 83, 70);
    double eye[3] = {0.4, -0.3, -0.5}, target[3] = {0, 0, 2.5}, up[3] = {0.1, -1, 0};
    e3g_err err;
    assert_int_equal(e3g_camera_look_at(&cam, eye, target, up, &err), 0);
    scene s;
    random_scene(&s, 200, 0.6, 2, 4, 0.01, 0.12, 0.05, 0.95);
    float bg[3] = {0.3f, 0.6f, 0.9f};
    double worst;
    int bad = compare_to_ref(&cam, &s, bg, &worst);
    printf("brute force: %d pixels, worst %.3g, %d beyond 1e-4\n", cam.width * cam.height, worst,
           bad);
    assert_true(bad <= 3);
    scene_free(&s);
}

/* Extreme shapes in a random scene against the brute force: needles and pancakes (axis ratios
 * up to 1000), sub-pixel to image-sized splats, opacities from below 1/255 to 1 (the 0.99 cap),
 * splats behind and beside the camera. Exercises the row intervals, the row recurrence and its
 * general-way fallback. */
static void test_extreme_shapes(void **state)
{
    (void)state;
    e3g_camera cam;
    front_camera(&cam, 96, 80);
    scene s;
    int n = 160;
    scene_alloc(&s, n);
    for (int i = 0; i < n; i++) {
        double q[4] = {t_urange(&g_rng, -1, 1), t_urange(&g_rng, -1, 1), t_urange(&g_rng, -1, 1),
                       t_urange(&g_rng, -1, 1)};
        double z = t_urange(&g_rng, 0.3, 6), sc[3];
        for (int k = 0; k < 3; k++)
            sc[k] = exp(t_urange(&g_rng, log(1e-4), log(0.4)));
        double o = i % 9 == 0 ? 1.0 : t_urange(&g_rng, 0.002, 1.0);
        set_gaussian(&s, i, t_urange(&g_rng, -0.8, 0.8) * z, t_urange(&g_rng, -0.7, 0.7) * z, z,
                     sc[0], sc[1], sc[2], q, o, t_urand(&g_rng), t_urand(&g_rng), t_urand(&g_rng));
    }
    scene_sync(&s);
    float bg[3] = {0.2f, 0.1f, 0.4f};
    double worst;
    int bad = compare_to_ref(&cam, &s, bg, &worst);
    printf("extreme shapes: %d pixels, worst %.3g, %d beyond 1e-4\n", cam.width * cam.height,
           worst, bad);
    assert_true(bad <= 8);
    assert_true(worst < 2e-5);
    scene_free(&s);
}

/* The size of the exponent's terms (A dx^2 + C dy^2) / 2 + |B dx dy| of a record at (dx, dy). */
static double term_size(const float *rec, double dx, double dy)
{
    return 0.5 * (fabs(rec[SPLAT_CA]) * dx * dx + fabs(rec[SPLAT_CC]) * dy * dy) +
           fabs(rec[SPLAT_CB] * dx * dy);
}

/* splat_key_setup directly, on the records the forward makes for single extreme splats: every
 * pixel whose alpha (in double, from the record's numbers) reaches 1/255 is among the rows the
 * setup names; where a column group goes the fast way, the recurrence's o G matches the double
 * value wherever alpha >= 1/255 to 2e-6 relative, plus 4 ulp of the exponent's terms (here and
 * on the group's first row: the accuracy a float exponent has at all), plus 6 ulp per step down
 * the column (the factors' rounding, repeated by the recurrence). */
static void test_key_setup(void **state)
{
    (void)state;
    e3g_camera cam;
    front_camera(&cam, 128, 128);
    e3g_splat_ws *ws = e3g_splat_ws_new();
    long checked = 0, fast_px = 0, general_px = 0;
    double worst = 0, worst_abs = 0;
    for (int trial = 0; trial < 300; trial++) {
        scene s;
        scene_alloc(&s, 1);
        double q[4] = {t_urange(&g_rng, -1, 1), t_urange(&g_rng, -1, 1), t_urange(&g_rng, -1, 1),
                       t_urange(&g_rng, -1, 1)};
        double z = t_urange(&g_rng, 0.5, 5), sc[3];
        for (int k = 0; k < 3; k++)
            sc[k] = exp(t_urange(&g_rng, log(3e-4), log(0.3)));
        set_gaussian(&s, 0, t_urange(&g_rng, -0.5, 0.5) * z, t_urange(&g_rng, -0.5, 0.5) * z, z,
                     sc[0], sc[1], sc[2], q, t_urange(&g_rng, 0.01, 1.0), 0.5, 0.5, 0.5);
        scene_sync(&s);
        render_out o;
        float bg[3] = {0, 0, 0};
        render(ws, &cam, &s, bg, &o);
        render_free(&o);
        if (ws->n_visible == 0) {
            scene_free(&s);
            continue;
        }
        const float *rec = ws->srec;
        const int32_t *r = ws->rect;
        for (int ty = r[1]; ty < r[3]; ty++)
            for (int tx = r[0]; tx < r[2]; tx++) {
                int x0 = 16 * tx, y0 = 16 * ty;
                splat_key k;
                int any = splat_key_setup(rec, x0, y0, &k);
                for (int q4 = 0; q4 < SPLAT_NGRP; q4++) {
                    vf G = vf_set1(0.0f);
                    int fast = any && k.len[q4] > 0 &&
                               splat_group_fast(&k, q4, vf_set1(rec[SPLAT_OP]), &G);
                    for (int y = 0; y < 16; y++) {
                        int in = any && y >= k.j0[q4] && y < k.j0[q4] + k.len[q4];
                        for (int l = 0; l < SPLAT_VL; l++) {
                            double dx = (double)rec[SPLAT_U] - (x0 + SPLAT_VL * q4 + l + 0.5);
                            double dy = (double)rec[SPLAT_V] - (y0 + y + 0.5);
                            double pw = -0.5 * (rec[SPLAT_CA] * dx * dx + rec[SPLAT_CC] * dy * dy) -
                                        rec[SPLAT_CB] * dx * dy;
                            double a = rec[SPLAT_OP] * exp(pw);
                            checked++;
                            if (a >= (1.0 / 255) * (1 - 1e-6)) {
                                if (!in)
                                    fprintf(stderr, "trial %d tile %d,%d px %d,%d: alpha %.9g "
                                            "outside rows\n", trial, tx, ty, SPLAT_VL * q4 + l, y,
                                            a);
                                assert_true(in);
                                if (fast) {
                                    /* float exponents are good to a few ulp of their terms'
                                     * size (either way): S, here and on the group's first row */
                                    double dy0 = (double)rec[SPLAT_V] - (y0 + k.j0[q4] + 0.5);
                                    double S = term_size(rec, dx, dy) + term_size(rec, dx, dy0);
                                    double bound = 2e-6 + 0x1p-24 * (4 * S + 6 * (y - k.j0[q4]));
                                    double err = fabs(G[l] - a) / a;
                                    worst = fmax(worst, err / bound);
                                    worst_abs = fmax(worst_abs, err);
                                    fast_px++;
                                } else {
                                    general_px++;
                                }
                            }
                        }
                        if (fast && in)
                            G = splat_step(G, k.ec[q4], k.er + y);
                    }
                }
            }
        scene_free(&s);
    }
    printf("key setup: %ld pixels checked; alpha >= 1/255: %ld fast (worst relative error %.3g, "
           "%.2f of its bound), %ld general\n", checked, fast_px, worst_abs, worst, general_px);
    assert_true(fast_px > 1000 && general_px > 0);
    assert_true(worst <= 1.0);
    e3g_splat_ws_free(ws);
}

typedef struct grads {
    float *pos, *scale, *rot, *op, *rgb, *m2d, *cov3;
} grads;

static void grads_alloc(grads *g, int n)
{
    g->pos = calloc((size_t)n * 3, sizeof(float));
    g->scale = calloc((size_t)n * 3, sizeof(float));
    g->rot = calloc((size_t)n * 4, sizeof(float));
    g->op = calloc((size_t)n, sizeof(float));
    g->rgb = calloc((size_t)n * 3, sizeof(float));
    g->m2d = calloc((size_t)n * 2, sizeof(float));
    g->cov3 = calloc((size_t)n * 6, sizeof(float));
}

static void grads_free(grads *g)
{
    free(g->pos), free(g->scale), free(g->rot), free(g->op), free(g->rgb), free(g->m2d);
    free(g->cov3);
}

static void backward(e3g_splat_ws *ws, const e3g_camera *cam, const scene *s, const float bg[3],
                     const float *wr, const float *wa, grads *g)
{
    e3g_splat_grads out = {g->pos, g->scale, g->rot, g->op, g->rgb, g->m2d, g->cov3};
    e3g_err err;
    int rc = e3g_splat_backward(ws, cam, &s->g, bg, wr, wa, &out, &err);
    if (rc)
        fprintf(stderr, "%s\n", err.msg);
    assert_int_equal(rc, 0);
}

/* 1 and 2 threads: the same bits, forward and backward. */
static void test_threads(void **state)
{
    (void)state;
    e3g_camera cam;
    front_camera(&cam, 150, 99);
    scene s;
    random_scene(&s, 3000, 0.6, 2, 4, 0.005, 0.05, 0.05, 0.95);
    float bg[3] = {1, 1, 1};
    size_t np = (size_t)cam.width * cam.height;
    float *wr = malloc(sizeof(float) * np * 3), *wa = malloc(sizeof(float) * np);
    for (size_t k = 0; k < np * 3; k++)
        wr[k] = (float)t_urange(&g_rng, -1, 1);
    for (size_t k = 0; k < np; k++)
        wa[k] = (float)t_urange(&g_rng, -1, 1);
    render_out o[2];
    grads g[2];
    e3g_splat_ws *ws = e3g_splat_ws_new();
    for (int t = 0; t < 2; t++) {
        e3g_threads_set(t + 1);
        render(ws, &cam, &s, bg, &o[t]);
        grads_alloc(&g[t], s.n);
        backward(ws, &cam, &s, bg, wr, wa, &g[t]);
    }
    e3g_threads_set(0);
    assert_memory_equal(o[0].rgb, o[1].rgb, np * 3 * sizeof(float));
    assert_memory_equal(o[0].alpha, o[1].alpha, np * sizeof(float));
    assert_memory_equal(o[0].depth, o[1].depth, np * sizeof(float));
    assert_memory_equal(g[0].pos, g[1].pos, (size_t)s.n * 3 * sizeof(float));
    assert_memory_equal(g[0].scale, g[1].scale, (size_t)s.n * 3 * sizeof(float));
    assert_memory_equal(g[0].rot, g[1].rot, (size_t)s.n * 4 * sizeof(float));
    assert_memory_equal(g[0].op, g[1].op, (size_t)s.n * sizeof(float));
    assert_memory_equal(g[0].rgb, g[1].rgb, (size_t)s.n * 3 * sizeof(float));
    e3g_splat_stats st;
    e3g_splat_get_stats(ws, &st);
    printf("threads: %lld visible, %lld keys; 1 and 2 threads identical\n",
           (long long)st.n_visible, (long long)st.n_keys);
    for (int t = 0; t < 2; t++)
        render_free(&o[t]), grads_free(&g[t]);
    free(wr), free(wa);
    scene_free(&s);
    e3g_splat_ws_free(ws);
}

/* Loss = sum w . rgb + sum w' . alpha on the double renderer (precomputed covariances pc, or
 * NULL). */
static double ref_loss_cov(const e3g_camera *cam, const scene *s, const double *p,
                           const double *pc, const double bg[3], const float *wr, const float *wa,
                           uint64_t *hash)
{
    size_t np = (size_t)cam->width * cam->height;
    double *rgb = malloc(sizeof(double) * np * 3), *al = malloc(sizeof(double) * np);
    *hash = ref_render(cam, s->n, p, pc, bg, rgb, al, NULL);
    double L = 0;
    for (size_t k = 0; k < np; k++) {
        L += wa[k] * al[k];
        for (int ch = 0; ch < 3; ch++)
            L += wr[3 * k + ch] * rgb[3 * k + ch];
    }
    free(rgb), free(al);
    return L;
}

static double ref_loss(const e3g_camera *cam, const scene *s, const double *p, const double bg[3],
                       const float *wr, const float *wa, uint64_t *hash)
{
    return ref_loss_cov(cam, s, p, NULL, bg, wr, wa, hash);
}

/* Gradients of every parameter against central differences of the double renderer. Scenes keep
 * opacity <= 0.7 (no 0.99 clamp), centres well inside the view (no frustum clamp) and few
 * overlaps (no T stop); a difference step that crosses a 1/255 or tile decision (seen by the
 * decision hash) is dropped, and at most a few may be. */
static void test_gradients(void **state)
{
    (void)state;
    static const char *const names[5] = {"pos", "scale", "rot", "opacity", "rgb"};
    static const int first[5] = {P_POS, P_SCALE, P_ROT, P_OP, P_RGB}, count[5] = {3, 3, 4, 1, 3};
    double num[5] = {0}, den[5] = {0};
    int dropped = 0, total = 0;
    for (int sc = 0; sc < 3; sc++) {
        e3g_camera cam;
        front_camera(&cam, 32, 32);
        if (sc == 2) {
            double eye[3] = {0.2, 0.1, -0.3}, target[3] = {0, 0, 2.5}, up[3] = {0.2, -1, 0};
            e3g_err err;
            assert_int_equal(e3g_camera_look_at(&cam, eye, target, up, &err), 0);
        }
        scene s;
        random_scene(&s, 8 + 6 * sc, 0.3, 2, 3, 0.04, 0.15, 0.2, 0.7);
        float bg[3] = {(float)t_urand(&g_rng), (float)t_urand(&g_rng), (float)t_urand(&g_rng)};
        double bgd[3] = {bg[0], bg[1], bg[2]};
        size_t np = 32 * 32;
        float *wr = malloc(sizeof(float) * np * 3), *wa = malloc(sizeof(float) * np);
        for (size_t k = 0; k < np * 3; k++)
            wr[k] = (float)t_urange(&g_rng, -1, 1);
        for (size_t k = 0; k < np; k++)
            wa[k] = (float)t_urange(&g_rng, -1, 1);
        e3g_splat_ws *ws = e3g_splat_ws_new();
        render_out o;
        render(ws, &cam, &s, bg, &o);
        grads g;
        grads_alloc(&g, s.n);
        backward(ws, &cam, &s, bg, wr, wa, &g);
        const float *an[5] = {g.pos, g.scale, g.rot, g.op, g.rgb};
        double *p = malloc(sizeof(double) * (size_t)s.n * P_N);
        for (int i = 0; i < s.n; i++)
            for (int t = 0; t < 5; t++)
                for (int k = 0; k < count[t]; k++) {
                    memcpy(p, s.p, sizeof(double) * (size_t)s.n * P_N);
                    double h = 1e-6, *x = p + P_N * i + first[t] + k, x0 = *x;
                    uint64_t h1, h2, h0;
                    *x = x0 + h;
                    double Lp = ref_loss(&cam, &s, p, bgd, wr, wa, &h1);
                    *x = x0 - h;
                    double Lm = ref_loss(&cam, &s, p, bgd, wr, wa, &h2);
                    *x = x0;
                    ref_loss(&cam, &s, p, bgd, wr, wa, &h0);
                    total++;
                    if (h1 != h0 || h2 != h0) {
                        dropped++;
                        continue;
                    }
                    double fd = (Lp - Lm) / (2 * h), a = an[t][count[t] * i + k];
                    num[t] += (a - fd) * (a - fd);
                    den[t] += fd * fd;
                }
        free(p);
        grads_free(&g);
        render_free(&o);
        free(wr), free(wa);
        scene_free(&s);
        e3g_splat_ws_free(ws);
    }
    printf("gradients: %d finite differences, %d dropped (crossed a threshold)\n", total,
           dropped);
    for (int t = 0; t < 5; t++) {
        double rel = sqrt(num[t] / den[t]);
        printf("  %-8s relative error %.3g (|fd| %.3g)\n", names[t], rel, sqrt(den[t]));
        assert_true(den[t] > 0);
        assert_true(rel < 1e-2);
    }
    assert_true(dropped <= total / 20);
}

/* The mean2d output is dL/d(u, v): check it against moving the Gaussian in camera x, y. */
static void test_mean2d(void **state)
{
    (void)state;
    e3g_camera cam;
    front_camera(&cam, 32, 32);
    float bg[3] = {0, 0, 0};
    size_t np = 32 * 32;
    float *wr = malloc(sizeof(float) * np * 3);
    for (size_t k = 0; k < np * 3; k++)
        wr[k] = (float)t_urange(&g_rng, -1, 1);
    /* an isotropic Gaussian near the optical axis: its covariance hardly depends on x (through
     * J02 = -fx x / z^2 only), so dL/dx = dL/du fx / z to within a few per cent */
    scene t;
    scene_alloc(&t, 1);
    set_gaussian(&t, 0, 0.01, 0.0, 2.0, 0.1, 0.1, 0.1, q_id, 0.5, 1, 0.5, 0.2);
    scene_sync(&t);
    e3g_splat_ws *ws = e3g_splat_ws_new();
    render_out o;
    render(ws, &cam, &t, bg, &o);
    grads g;
    grads_alloc(&g, 1);
    backward(ws, &cam, &t, bg, wr, NULL, &g);
    double ratio = g.pos[0] / (g.m2d[0] * cam.fx / 2.0);
    printf("mean2d: dL/dx / (dL/du fx/z) = %.4f\n", ratio);
    assert_true(g.m2d[0] != 0 && fabs(ratio - 1) < 0.05);
    grads_free(&g);
    render_free(&o);
    free(wr);
    scene_free(&t);
    e3g_splat_ws_free(ws);
}

static void expect_error(const e3g_camera *cam, const scene *s, const char *needle)
{
    e3g_splat_ws *ws = e3g_splat_ws_new();
    float rgb[32 * 32 * 3], bg[3] = {0, 0, 0};
    e3g_err err = {{0}};
    assert_int_equal(e3g_splat_forward(ws, cam, &s->g, bg, rgb, NULL, NULL, &err), -1);
    if (!strstr(err.msg, needle))
        fprintf(stderr, "message '%s' lacks '%s'\n", err.msg, needle);
    assert_non_null(strstr(err.msg, needle));
    e3g_splat_ws_free(ws);
}

static void test_errors(void **state)
{
    (void)state;
    e3g_camera cam;
    front_camera(&cam, 32, 32);
    scene s;
    random_scene(&s, 5, 0.3, 2, 3, 0.05, 0.1, 0.2, 0.6);
    s.g.pos[3 * 2 + 1] = NAN;
    expect_error(&cam, &s, "position of Gaussian 2 (y)");
    s.g.pos[3 * 2 + 1] = 0;
    s.g.scale[3] = -1;
    expect_error(&cam, &s, "scale of Gaussian 1");
    s.g.scale[3] = INFINITY;
    expect_error(&cam, &s, "scale of Gaussian 1 (x)");
    s.g.scale[3] = 0.1f;
    memset(s.g.rot + 4 * 3, 0, 4 * sizeof(float));
    expect_error(&cam, &s, "zero quaternion");
    s.g.rot[4 * 3] = 1;
    s.g.opacity[4] = 1.5f;
    expect_error(&cam, &s, "opacity of Gaussian 4");
    s.g.opacity[4] = 0.5f;
    /* the preprocessing checks four Gaussians at a time: the remainder lane (4 of 5) and every
     * field; the first bad field in field order is named, as the serial check orders them */
    s.g.rgb[3 * 4 + 2] = NAN;
    expect_error(&cam, &s, "colour of Gaussian 4 (b)");
    s.g.rot[4 * 1 + 3] = -INFINITY;
    expect_error(&cam, &s, "rotation of Gaussian 1 (z)");
    s.g.rot[4 * 1 + 3] = 0.1f, s.g.rgb[3 * 4 + 2] = 0.5f;
    s.g.opacity[2] = -0.01f;
    expect_error(&cam, &s, "opacity of Gaussian 2");
    s.g.opacity[2] = 0.5f;
    {
        float img[32 * 32 * 3], bgz[3] = {0, 0, 0};
        for (int k = 0; k < 32 * 32 * 3; k++)
            img[k] = 7.0f;
        s.g.scale[3 * 4] = NAN;
        e3g_splat_ws *w = e3g_splat_ws_new();
        e3g_err e = {{0}};
        assert_int_equal(e3g_splat_forward(w, &cam, &s.g, bgz, img, NULL, NULL, &e), -1);
        for (int k = 0; k < 32 * 32 * 3; k++) /* nothing written on failure */
            assert_true(img[k] == 7.0f);
        s.g.scale[3 * 4] = 0.1f;
        e3g_splat_ws_free(w);
    }
    e3g_camera bad = cam;
    bad.fx = 0;
    expect_error(&bad, &s, "splat camera");
    /* backward without its forward, or after another camera */
    e3g_splat_ws *ws = e3g_splat_ws_new();
    grads g;
    grads_alloc(&g, s.n);
    e3g_splat_grads out = {g.pos, g.scale, g.rot, g.op, g.rgb, NULL, NULL};
    float d[32 * 32 * 3] = {0}, rgb[32 * 32 * 3], bg[3] = {0, 0, 0};
    e3g_err err = {{0}};
    assert_int_equal(e3g_splat_backward(ws, &cam, &s.g, bg, d, NULL, &out, &err), -1);
    assert_non_null(strstr(err.msg, "forward"));
    assert_int_equal(e3g_splat_forward(ws, &cam, &s.g, bg, rgb, NULL, NULL, &err), 0);
    e3g_camera other = cam;
    other.t[0] = 0.1;
    assert_int_equal(e3g_splat_backward(ws, &other, &s.g, bg, d, NULL, &out, &err), -1);
    assert_int_equal(e3g_splat_backward(ws, &cam, &s.g, bg, d, NULL, &out, &err), 0);
    /* a failed forward leaves the workspace unusable for backward */
    s.g.opacity[0] = NAN;
    assert_int_equal(e3g_splat_forward(ws, &cam, &s.g, bg, rgb, NULL, NULL, &err), -1);
    s.g.opacity[0] = 0.5f;
    assert_int_equal(e3g_splat_backward(ws, &cam, &s.g, bg, d, NULL, &out, &err), -1);
    grads_free(&g);
    e3g_splat_ws_free(ws);
    scene_free(&s);
}

/* Reusing a workspace across sizes gives what a fresh one gives; empty scenes are background. */
static void test_reuse(void **state)
{
    (void)state;
    e3g_camera big, small;
    front_camera(&big, 100, 80);
    front_camera(&small, 40, 30);
    scene s;
    random_scene(&s, 500, 0.6, 2, 4, 0.01, 0.08, 0.1, 0.9);
    float bg[3] = {0.25f, 0.5f, 0.75f};
    e3g_splat_ws *ws = e3g_splat_ws_new(), *fresh = e3g_splat_ws_new();
    render_out a, b, c;
    render(ws, &big, &s, bg, &a);
    render(ws, &small, &s, bg, &b);
    render(fresh, &small, &s, bg, &c);
    assert_memory_equal(b.rgb, c.rgb, 40 * 30 * 3 * sizeof(float));
    render_free(&a), render_free(&b), render_free(&c);
    scene_free(&s);
    scene_alloc(&s, 0);
    render(ws, &small, &s, bg, &a);
    for (int k = 0; k < 40 * 30; k++)
        assert_true(a.rgb[3 * k + 2] == 0.75f && a.alpha[k] == 0.0f);
    render_free(&a);
    scene_free(&s);
    e3g_splat_ws_free(ws);
    e3g_splat_ws_free(fresh);
}

/* ---- precomputed covariances (g->cov3) --------------------------------------------------- */

/* Sets the precomputed covariances c (n x 6) on s, rounding c to float in place first, so the
 * double renderer sees the stored numbers. */
static void scene_set_cov3(scene *s, double *c)
{
    free(s->g.cov3);
    s->g.cov3 = calloc((size_t)s->n * 6 + 1, sizeof(float));
    for (int k = 0; k < 6 * s->n; k++) {
        c[k] = (double)(float)c[k];
        s->g.cov3[k] = (float)c[k];
    }
}

/* Whether the symmetric matrix with stored entries c is positive definite (Cholesky). */
static int spd6(const double c[6])
{
    if (!(c[0] > 0))
        return 0;
    double l10 = c[1] / sqrt(c[0]), l20 = c[2] / sqrt(c[0]), d1 = c[3] - l10 * l10;
    if (!(d1 > 0))
        return 0;
    double l21 = (c[4] - l20 * l10) / sqrt(d1);
    return c[5] - l20 * l20 - l21 * l21 > 0;
}

/* A covariance as the avatar model makes them: B Rq diag(s^2) Rq^T B^T with Rq a random rotation
 * and B a blend that is not orthogonal (identity plus up to +-b per entry, as a blend of LBS
 * matrices); standard deviations in [s0, s1], one of them divided by up to `aniso`. */
static void random_spd(t_rng *r, double s0, double s1, double aniso, double b, double c[6])
{
    double p[P_N] = {0}, S[6], B[3][3], F[3][3];
    float q[4];
    t_random_quat(r, q);
    for (int k = 0; k < 4; k++)
        p[P_ROT + k] = q[k];
    for (int k = 0; k < 3; k++)
        p[P_SCALE + k] = t_urange(r, s0, s1);
    p[P_SCALE + (int)(3 * t_urand(r))] /= t_urange(r, 1, aniso);
    ref_cov3(p, S);
    double Sf[3][3] = {{S[0], S[1], S[2]}, {S[1], S[3], S[4]}, {S[2], S[4], S[5]}};
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            B[i][j] = (i == j) + t_urange(r, -b, b);
    for (int i = 0; i < 3; i++) /* F = B Sigma */
        for (int j = 0; j < 3; j++)
            F[i][j] = B[i][0] * Sf[0][j] + B[i][1] * Sf[1][j] + B[i][2] * Sf[2][j];
    for (int e = 0; e < 6; e++) { /* F B^T */
        int i = sym_idx[e][0], j = sym_idx[e][1];
        c[e] = F[i][0] * B[j][0] + F[i][1] * B[j][1] + F[i][2] * B[j][2];
    }
}

static void random_weights(float *wr, float *wa, size_t np)
{
    for (size_t k = 0; k < np * 3; k++)
        wr[k] = (float)t_urange(&g_rng, -1, 1);
    for (size_t k = 0; k < np; k++)
        wa[k] = (float)t_urange(&g_rng, -1, 1);
}

/* sqrt(sum (a - b)^2 / sum b^2) over n numbers. */
static double rel_err(const float *a, const float *b, size_t n)
{
    double num = 0, den = 0;
    for (size_t k = 0; k < n; k++)
        num += ((double)a[k] - b[k]) * ((double)a[k] - b[k]), den += (double)b[k] * b[k];
    return den > 0 ? sqrt(num / den) : sqrt(num);
}

/* A scene drawn through cov3 = Rq S^2 Rq^T (computed in double from its float scale and rotation,
 * then rounded to float) matches the scale / rotation render: every pixel within 1e-5 but for a
 * few where float rounding moves a 1/255 or T decision (at most 3 beyond 1e-4; measured: none,
 * worst 8e-7), and the gradients: pos, opacity, rgb within 1e-4 (relative, as a norm; measured
 * 6e-7), and dL/dcov3 chained to the scales by hand (dSigma_ij/ds_k = 2 s_k R_ik R_jk) within
 * 1e-4 of dL/dscale. scale and rot are NULL in the
 * cov3 pass: they are not read. */
static void test_cov3_matches_scale_rot(void **state)
{
    (void)state;
    e3g_camera cam;
    front_camera(&cam, 83, 70);
    double eye[3] = {0.4, -0.3, -0.5}, target[3] = {0, 0, 2.5}, up[3] = {0.1, -1, 0};
    e3g_err err;
    assert_int_equal(e3g_camera_look_at(&cam, eye, target, up, &err), 0);
    scene s;
    random_scene(&s, 200, 0.6, 2, 4, 0.01, 0.12, 0.05, 0.95);
    float bg[3] = {0.3f, 0.6f, 0.9f};
    size_t np = (size_t)cam.width * cam.height, n = (size_t)s.n;
    float *wr = malloc(sizeof(float) * np * 3), *wa = malloc(sizeof(float) * np);
    random_weights(wr, wa, np);
    e3g_splat_ws *ws = e3g_splat_ws_new();
    render_out a, b;
    grads ga, gb;
    render(ws, &cam, &s, bg, &a);
    grads_alloc(&ga, s.n);
    backward(ws, &cam, &s, bg, wr, wa, &ga);
    double *c = malloc(sizeof(double) * 6 * n);
    for (size_t i = 0; i < n; i++)
        ref_cov3(s.p + P_N * i, c + 6 * i);
    scene_set_cov3(&s, c);
    float *keep_scale = s.g.scale, *keep_rot = s.g.rot;
    s.g.scale = s.g.rot = NULL;
    render(ws, &cam, &s, bg, &b);
    grads_alloc(&gb, s.n);
    e3g_splat_grads out = {gb.pos, NULL, NULL, gb.op, gb.rgb, NULL, gb.cov3};
    assert_int_equal(e3g_splat_backward(ws, &cam, &s.g, bg, wr, wa, &out, &err), 0);
    s.g.scale = keep_scale, s.g.rot = keep_rot;
    int beyond = 0;
    double worst = 0;
    for (size_t k = 0; k < np; k++) {
        double e = fabs(a.alpha[k] - b.alpha[k]);
        for (int ch = 0; ch < 3; ch++)
            e = fmax(e, fabs(a.rgb[3 * k + ch] - b.rgb[3 * k + ch]));
        if (e > 1e-4)
            beyond++;
        else
            worst = fmax(worst, e);
    }
    /* dL/ds_k from dL/dcov3: sum over stored entries e = (i, j) of dL/dc_e 2 s_k R_ik R_jk */
    float *ds = calloc(n * 3, sizeof(float));
    for (size_t g = 0; g < n; g++) {
        double Rq[3][3];
        ref_quat_matrix(s.p + P_N * g + P_ROT, Rq);
        for (int k = 0; k < 3; k++) {
            double acc = 0, sk = s.p[P_N * g + P_SCALE + k];
            for (int e = 0; e < 6; e++)
                acc += gb.cov3[6 * g + e] * 2 * sk * Rq[sym_idx[e][0]][k] * Rq[sym_idx[e][1]][k];
            ds[3 * g + k] = (float)acc;
        }
    }
    double e_pos = rel_err(gb.pos, ga.pos, 3 * n), e_op = rel_err(gb.op, ga.op, n);
    double e_rgb = rel_err(gb.rgb, ga.rgb, 3 * n), e_s = rel_err(ds, ga.scale, 3 * n);
    printf("cov3 vs scale/rot: worst pixel %.3g, %d beyond 1e-4; gradients: pos %.3g, opacity "
           "%.3g, rgb %.3g, scale via cov3 %.3g (relative)\n", worst, beyond, e_pos, e_op, e_rgb,
           e_s);
    assert_true(beyond <= 3 && worst <= 1e-5);
    assert_true(e_pos < 1e-4 && e_op < 1e-4 && e_rgb < 1e-4 && e_s < 1e-4);
    free(ds), free(c), free(wr), free(wa);
    render_free(&a), render_free(&b), grads_free(&ga), grads_free(&gb);
    scene_free(&s);
    e3g_splat_ws_free(ws);
}

/* dL/dcov3 (and pos, opacity, rgb on the cov3 path) against central differences of the double
 * renderer, on small scenes with random positive definite covariances: anisotropic (one standard
 * deviation up to 10 times smaller) and sheared by a non-orthogonal blend, as the avatar's. A
 * stored entry is stepped by 1e-6 sqrt(c_ii c_jj) (an off-diagonal one moves Sigma_ij and Sigma_ji
 * together, which is what dL/dcov3 is the derivative for); every stepped matrix stays positive
 * definite (checked). Steps that cross a threshold are dropped, as in test_gradients. Relative
 * errors (as norms, diagonal and off-diagonal entries apart) below 1e-3; measured about 1e-6. */
static void test_cov3_gradients(void **state)
{
    (void)state;
    static const char *const names[5] = {"pos", "cov3 xx yy zz", "opacity", "rgb",
                                         "cov3 xy xz yz"};
    double num[5] = {0}, den[5] = {0};
    int dropped = 0, total = 0;
    t_rng rng = {0x5DEECE66Dull};
    for (int sc = 0; sc < 3; sc++) {
        e3g_camera cam;
        front_camera(&cam, 32, 32);
        if (sc == 2) {
            double eye[3] = {0.2, 0.1, -0.3}, target[3] = {0, 0, 2.5}, up[3] = {0.2, -1, 0};
            e3g_err err;
            assert_int_equal(e3g_camera_look_at(&cam, eye, target, up, &err), 0);
        }
        scene s;
        random_scene(&s, 8 + 6 * sc, 0.3, 2, 3, 0.04, 0.15, 0.2, 0.7);
        double *c = malloc(sizeof(double) * 6 * (size_t)s.n);
        for (int i = 0; i < s.n; i++)
            random_spd(&rng, 0.04, 0.15, 10, 0.3, c + 6 * i);
        scene_set_cov3(&s, c);
        float bg[3] = {(float)t_urand(&g_rng), (float)t_urand(&g_rng), (float)t_urand(&g_rng)};
        double bgd[3] = {bg[0], bg[1], bg[2]};
        size_t np = 32 * 32;
        float *wr = malloc(sizeof(float) * np * 3), *wa = malloc(sizeof(float) * np);
        random_weights(wr, wa, np);
        e3g_splat_ws *ws = e3g_splat_ws_new();
        render_out o;
        render(ws, &cam, &s, bg, &o);
        grads g;
        grads_alloc(&g, s.n);
        backward(ws, &cam, &s, bg, wr, wa, &g);
        double *p = malloc(sizeof(double) * (size_t)s.n * P_N);
        double *pc = malloc(sizeof(double) * 6 * (size_t)s.n);
        for (int i = 0; i < s.n; i++)
            for (int t = 0; t < 4; t++) {
                static const int cnt[4] = {3, 6, 1, 3}, first[4] = {P_POS, -1, P_OP, P_RGB};
                for (int k = 0; k < cnt[t]; k++) {
                    memcpy(p, s.p, sizeof(double) * (size_t)s.n * P_N);
                    memcpy(pc, c, sizeof(double) * 6 * (size_t)s.n);
                    double h = 1e-6, *x, a;
                    if (t == 1) {
                        const double *ci = c + 6 * i;
                        int r0 = sym_idx[k][0], r1 = sym_idx[k][1];
                        static const int diag[3] = {0, 3, 5};
                        h = 1e-6 * sqrt(ci[diag[r0]] * ci[diag[r1]]);
                        x = pc + 6 * i + k;
                        a = g.cov3[6 * i + k];
                    } else {
                        x = p + P_N * i + first[t] + k;
                        const float *an = t == 0 ? g.pos : t == 2 ? g.op : g.rgb;
                        a = an[cnt[t] * i + k];
                    }
                    double x0 = *x;
                    uint64_t h1, h2, h0;
                    *x = x0 + h;
                    assert_true(t != 1 || spd6(pc + 6 * i));
                    double Lp = ref_loss_cov(&cam, &s, p, pc, bgd, wr, wa, &h1);
                    *x = x0 - h;
                    assert_true(t != 1 || spd6(pc + 6 * i));
                    double Lm = ref_loss_cov(&cam, &s, p, pc, bgd, wr, wa, &h2);
                    *x = x0;
                    ref_loss_cov(&cam, &s, p, pc, bgd, wr, wa, &h0);
                    total++;
                    if (h1 != h0 || h2 != h0) {
                        dropped++;
                        continue;
                    }
                    double fd = (Lp - Lm) / (2 * h);
                    /* cov3 entries differ in size by Gaussian: compare h-scaled derivatives */
                    double w = t == 1 ? h * h : 1;
                    int cat = t == 1 && sym_idx[k][0] != sym_idx[k][1] ? 4 : t;
                    num[cat] += w * (a - fd) * (a - fd);
                    den[cat] += w * fd * fd;
                }
            }
        free(p), free(pc), free(c);
        grads_free(&g);
        render_free(&o);
        free(wr), free(wa);
        scene_free(&s);
        e3g_splat_ws_free(ws);
    }
    printf("cov3 gradients: %d finite differences, %d dropped (crossed a threshold)\n", total,
           dropped);
    for (int t = 0; t < 5; t++) {
        double rel = sqrt(num[t] / den[t]);
        printf("  %-13s relative error %.3g\n", names[t], rel);
        assert_true(den[t] > 0);
        assert_true(rel < 1e-3);
    }
    assert_true(dropped <= total / 20);
}

/* Validation with precomputed covariances: non-finite entries named by Gaussian and entry (the
 * remainder lane too), the field order kept (position before cov3), scale and rot neither
 * required nor read, backward needing dL/dcov3 and the forward's covariance mode; covariances
 * that are not positive semi-definite: a negative definite one draws nothing, an indefinite one
 * draws finite values. */
static void test_cov3_errors(void **state)
{
    (void)state;
    e3g_camera cam;
    front_camera(&cam, 32, 32);
    t_rng rng = {0xC0FFEEull};
    scene s;
    random_scene(&s, 5, 0.3, 2, 3, 0.05, 0.1, 0.2, 0.6);
    double c[30];
    for (int i = 0; i < 5; i++)
        random_spd(&rng, 0.05, 0.1, 5, 0.3, c + 6 * i);
    scene_set_cov3(&s, c);
    float *keep_scale = s.g.scale, *keep_rot = s.g.rot;
    s.g.scale = s.g.rot = NULL;
    s.g.cov3[6 * 3 + 1] = NAN;
    expect_error(&cam, &s, "covariance (cov3) of Gaussian 3 (xy)");
    s.g.cov3[6 * 3 + 1] = (float)c[6 * 3 + 1];
    s.g.cov3[6 * 4 + 5] = INFINITY; /* the remainder lane of the four-wide checks */
    expect_error(&cam, &s, "covariance (cov3) of Gaussian 4 (zz)");
    s.g.pos[3 * 1] = NAN;
    expect_error(&cam, &s, "position of Gaussian 1 (x)");
    s.g.pos[3 * 1] = (float)s.p[P_N * 1], s.g.cov3[6 * 4 + 5] = (float)c[6 * 4 + 5];
    s.g.opacity[2] = 2;
    expect_error(&cam, &s, "opacity of Gaussian 2");
    s.g.opacity[2] = (float)s.p[P_N * 2 + P_OP];

    e3g_splat_ws *ws = e3g_splat_ws_new();
    float d[32 * 32 * 3], rgb[32 * 32 * 3], al[32 * 32], bg[3] = {0.25f, 0.5f, 0.75f};
    for (int k = 0; k < 32 * 32 * 3; k++)
        d[k] = (float)t_urange(&rng, -1, 1);
    grads g;
    grads_alloc(&g, s.n);
    e3g_err err = {{0}};
    assert_int_equal(e3g_splat_forward(ws, &cam, &s.g, bg, rgb, NULL, NULL, &err), 0);
    e3g_splat_grads out = {g.pos, NULL, NULL, g.op, g.rgb, NULL, NULL};
    assert_int_equal(e3g_splat_backward(ws, &cam, &s.g, bg, d, NULL, &out, &err), -1);
    assert_non_null(strstr(err.msg, "cov3"));
    out.cov3 = g.cov3;
    assert_int_equal(e3g_splat_backward(ws, &cam, &s.g, bg, d, NULL, &out, &err), 0);
    /* the forward had cov3, this backward's Gaussians have none (and the other way round) */
    e3g_gaussians plain = s.g;
    plain.cov3 = NULL, plain.scale = keep_scale, plain.rot = keep_rot;
    out.scale = g.scale, out.rot = g.rot;
    assert_int_equal(e3g_splat_backward(ws, &cam, &plain, bg, d, NULL, &out, &err), -1);
    assert_non_null(strstr(err.msg, "precomputed covariances"));
    assert_int_equal(e3g_splat_forward(ws, &cam, &plain, bg, rgb, NULL, NULL, &err), 0);
    assert_int_equal(e3g_splat_backward(ws, &cam, &s.g, bg, d, NULL, &out, &err), -1);
    assert_non_null(strstr(err.msg, "precomputed covariances"));
    /* with cov3, scale and rot are not read: bad values there are no error */
    s.g.scale = keep_scale, s.g.rot = keep_rot;
    s.g.scale[0] = NAN, s.g.scale[4] = -1;
    memset(s.g.rot + 4, 0, 4 * sizeof(float));
    assert_int_equal(e3g_splat_forward(ws, &cam, &s.g, bg, rgb, NULL, NULL, &err), 0);
    /* negative definite: culled, every pixel is the background */
    for (int i = 0; i < 5; i++) {
        const float neg[6] = {-0.05f, 0.01f, 0, -0.05f, 0, -0.05f};
        memcpy(s.g.cov3 + 6 * i, neg, sizeof neg);
    }
    assert_int_equal(e3g_splat_forward(ws, &cam, &s.g, bg, rgb, al, NULL, &err), 0);
    for (int k = 0; k < 32 * 32; k++)
        assert_true(al[k] == 0 && rgb[3 * k] == bg[0] && rgb[3 * k + 2] == bg[2]);
    /* indefinite: finite everywhere, and the backward too */
    for (int i = 0; i < 5; i++) {
        const float ind[6] = {0.05f, 0, 0, -0.05f, 0, 0.05f};
        memcpy(s.g.cov3 + 6 * i, ind, sizeof ind);
    }
    assert_int_equal(e3g_splat_forward(ws, &cam, &s.g, bg, rgb, al, NULL, &err), 0);
    for (int k = 0; k < 32 * 32 * 3; k++)
        assert_true(isfinite(rgb[k]));
    assert_int_equal(e3g_splat_backward(ws, &cam, &s.g, bg, d, NULL, &out, &err), 0);
    for (int k = 0; k < 5 * 6; k++)
        assert_true(isfinite(g.cov3[k]));
    grads_free(&g);
    e3g_splat_ws_free(ws);
    scene_free(&s);
    /* e3g_gaussians_alloc_cov3: zeroed, a second call starts again, freed with the set */
    e3g_gaussians *h = e3g_gaussians_alloc(3);
    e3g_gaussians_alloc_cov3(h);
    h->cov3[17] = 1;
    e3g_gaussians_alloc_cov3(h);
    for (int k = 0; k < 18; k++)
        assert_true(h->cov3[k] == 0);
    e3g_gaussians_free(h);
}

/* The cov3 path with 1 and 2 threads: the same bits, forward and backward; the scale and rot
 * gradients, given, come back zero. */
static void test_cov3_threads(void **state)
{
    (void)state;
    e3g_camera cam;
    front_camera(&cam, 150, 99);
    t_rng rng = {0xBADC0DEull};
    scene s;
    random_scene(&s, 3000, 0.6, 2, 4, 0.005, 0.05, 0.05, 0.95);
    double *c = malloc(sizeof(double) * 6 * (size_t)s.n);
    for (int i = 0; i < s.n; i++)
        random_spd(&rng, 0.005, 0.05, 10, 0.3, c + 6 * i);
    scene_set_cov3(&s, c);
    float bg[3] = {1, 1, 1};
    size_t np = (size_t)cam.width * cam.height, n = (size_t)s.n;
    float *wr = malloc(sizeof(float) * np * 3), *wa = malloc(sizeof(float) * np);
    random_weights(wr, wa, np);
    render_out o[2];
    grads g[2];
    e3g_splat_ws *ws = e3g_splat_ws_new();
    for (int t = 0; t < 2; t++) {
        e3g_threads_set(t + 1);
        render(ws, &cam, &s, bg, &o[t]);
        grads_alloc(&g[t], s.n);
        for (size_t k = 0; k < 3 * n; k++)
            g[t].scale[k] = 7;
        for (size_t k = 0; k < 4 * n; k++)
            g[t].rot[k] = 7;
        backward(ws, &cam, &s, bg, wr, wa, &g[t]);
    }
    e3g_threads_set(0);
    assert_memory_equal(o[0].rgb, o[1].rgb, np * 3 * sizeof(float));
    assert_memory_equal(o[0].alpha, o[1].alpha, np * sizeof(float));
    assert_memory_equal(o[0].depth, o[1].depth, np * sizeof(float));
    assert_memory_equal(g[0].pos, g[1].pos, n * 3 * sizeof(float));
    assert_memory_equal(g[0].cov3, g[1].cov3, n * 6 * sizeof(float));
    assert_memory_equal(g[0].op, g[1].op, n * sizeof(float));
    assert_memory_equal(g[0].rgb, g[1].rgb, n * 3 * sizeof(float));
    int nonzero = 0;
    for (size_t k = 0; k < 6 * n; k++)
        nonzero += g[0].cov3[k] != 0;
    for (size_t k = 0; k < 3 * n; k++)
        assert_true(g[0].scale[k] == 0);
    for (size_t k = 0; k < 4 * n; k++)
        assert_true(g[0].rot[k] == 0);
    e3g_splat_stats st;
    e3g_splat_get_stats(ws, &st);
    printf("cov3 threads: %lld visible, %lld keys, %d non-zero dL/dcov3; 1 and 2 threads "
           "identical\n", (long long)st.n_visible, (long long)st.n_keys, nonzero);
    assert_true(st.n_visible > 2000 && nonzero > 1000);
    for (int t = 0; t < 2; t++)
        render_free(&o[t]), grads_free(&g[t]);
    free(wr), free(wa), free(c);
    scene_free(&s);
    e3g_splat_ws_free(ws);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_exp),
        cmocka_unit_test(test_single_closed_form),
        cmocka_unit_test(test_tile_margin),
        cmocka_unit_test(test_two_splats),
        cmocka_unit_test(test_early_stop_and_skip),
        cmocka_unit_test(test_against_bruteforce),
        cmocka_unit_test(test_extreme_shapes),
        cmocka_unit_test(test_key_setup),
        cmocka_unit_test(test_threads),
        cmocka_unit_test(test_gradients),
        cmocka_unit_test(test_mean2d),
        cmocka_unit_test(test_errors),
        cmocka_unit_test(test_reuse),
        cmocka_unit_test(test_cov3_matches_scale_rot),
        cmocka_unit_test(test_cov3_gradients),
        cmocka_unit_test(test_cov3_errors),
        cmocka_unit_test(test_cov3_threads),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}

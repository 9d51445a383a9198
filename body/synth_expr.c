/* synth_expr.c — the synthetic body's 10 expression components, displacement fields on the head
 * shell only (zero everywhere else): jaw open (a rotation of the jaw region about the jaw
 * joint), smile, brows up, frown, pucker, cheeks puffed, eyes closed, mouth wide, smirk (left
 * corner up; negative mirrors it) and nose wrinkle. Features are Gaussian bumps placed at the
 * head's landmarks, sized for a 1.70 m body and scaled with stature. */
#include "synth_blend.h"

#include "synth_tube.h"

#include <math.h>
#include <string.h>

typedef struct expr_ctx {
    const e3g_smesh *m;
    const e3g_synth_skel *sk;
    const e3g_synth_face *face;
    double q[3];  /* head coordinates of the vertex (metres for a 1.70 m body); q[0] >= 0 */
    double side;  /* sign of x: features are mirrored */
    double mouth[3];
} expr_ctx;

typedef void (*expr_fn)(const expr_ctx *c, int v, double d[3]);

/* Anisotropic Gaussian around (x, y, z) in head coordinates, x on the vertex's side, faded to
 * exactly zero between 2.5 and 3 sigma so every feature stays local. */
static double bump(const expr_ctx *c, double x, double y, double z, double sx, double sy, double sz)
{
    double u = (c->q[0] - x) / sx, v = (c->q[1] - y) / sy, w = (c->q[2] - z) / sz;
    double r = sqrt(u * u + v * v + w * w);
    return exp(-0.5 * r * r) * e3g_smoothstep(3.0, 2.5, r);
}

static void add(const expr_ctx *c, double d[3], double g, double dx, double dy, double dz)
{
    d[0] += g * dx * c->side * c->sk->s;
    d[1] += g * dy * c->sk->s;
    d[2] += g * dz * c->sk->s;
}

static double corner(const expr_ctx *c)
{
    double hw = c->face->mouth_halfw / c->sk->s;
    return bump(c, hw, c->mouth[1], c->mouth[2] - 0.012, 0.010, 0.009, 0.012);
}

/* 0.2 rad about +x through the jaw joint: the chin goes down and back. */
static void jaw_open(const expr_ctx *c, int v, double d[3])
{
    const double a = 0.2, *p = &c->m->v[3 * v], *J = c->sk->J[E3G_J_JAW];
    double w = e3g_synth_jaw_factor(c->m, c->sk, c->face, v);
    double y = p[1] - J[1], z = p[2] - J[2];
    d[1] = w * (y * cos(a) - z * sin(a) - y);
    d[2] = w * (y * sin(a) + z * cos(a) - z);
}

static void smile(const expr_ctx *c, int v, double d[3])
{
    (void)v;
    add(c, d, corner(c), 0.004, 0.005, -0.002);
    add(c, d, bump(c, 0.045, -0.025, 0.070, 0.016, 0.016, 0.02), 0.0, 0.003, 0.002);
}

static void brows_up(const expr_ctx *c, int v, double d[3])
{
    (void)v;
    add(c, d, bump(c, 0.030, 0.031, 0.094, 0.020, 0.012, 0.02), 0.0, 0.006, 0.0);
}

static void frown(const expr_ctx *c, int v, double d[3])
{
    (void)v;
    add(c, d, bump(c, 0.015, 0.027, 0.095, 0.012, 0.010, 0.02), -0.003, -0.004, 0.001);
    add(c, d, corner(c), 0.0, -0.003, 0.0);
}

static void pucker(const expr_ctx *c, int v, double d[3])
{
    (void)v;
    double g = bump(c, 0.0, c->mouth[1], c->mouth[2], 0.020, 0.012, 0.025) *
               e3g_smoothstep(0.07, 0.09, c->q[2]);
    add(c, d, g, -0.3 * c->q[0], 0.0, 0.006);
}

static void puff(const expr_ctx *c, int v, double d[3])
{
    (void)v;
    double g = bump(c, 0.048, -0.040, 0.055, 0.020, 0.020, 0.025) * 0.008;
    double n = sqrt(c->q[0] * c->q[0] + c->q[1] * c->q[1] + c->q[2] * c->q[2]);
    add(c, d, g / n, c->q[0], c->q[1], c->q[2]);
}

static void eyes_closed(const expr_ctx *c, int v, double d[3])
{
    (void)v;
    add(c, d, bump(c, 0.032, 0.022, 0.085, 0.012, 0.006, 0.015), 0.0, -0.007, 0.002);
    add(c, d, bump(c, 0.032, 0.000, 0.083, 0.012, 0.004, 0.015), 0.0, 0.002, 0.0);
}

static void mouth_wide(const expr_ctx *c, int v, double d[3])
{
    (void)v;
    double g = bump(c, c->q[0], c->mouth[1], c->q[2], 1.0, 0.012, 1.0) *
               e3g_smoothstep(0.045, 0.025, c->q[0]) * e3g_smoothstep(0.06, 0.085, c->q[2]);
    add(c, d, g, 0.25 * c->q[0], 0.0, -0.002);
}

static void smirk(const expr_ctx *c, int v, double d[3])
{
    (void)v;
    if (c->side > 0)
        add(c, d, corner(c), 0.003, 0.005, -0.001);
    else
        add(c, d, corner(c), 0.0, -0.001, 0.0);
}

static void nose_wrinkle(const expr_ctx *c, int v, double d[3])
{
    (void)v;
    add(c, d, bump(c, 0.012, -0.015, 0.105, 0.010, 0.010, 0.015), 0.0, 0.003, -0.001);
    add(c, d, bump(c, 0.0, c->mouth[1] + 0.007, c->mouth[2], 0.012, 0.006, 0.015), 0.0, 0.002, 0.0);
}

void e3g_synth_expr_dirs(const e3g_smesh *m, const e3g_synth_skel *sk, const e3g_synth_face *face,
                         double *dirs, int ncols, int col0)
{
    static const expr_fn fns[E3G_SYNTH_NEXPR] = {jaw_open, smile, brows_up, frown, pucker,
                                                 puff, eyes_closed, mouth_wide, smirk,
                                                 nose_wrinkle};
    expr_ctx c = {.m = m, .sk = sk, .face = face};
    for (int i = 0; i < 3; i++)
        c.mouth[i] = (face->mouth[i] - sk->head_c[i]) / sk->s;
    for (int v = 0; v < m->nv; v++) {
        int on_head = m->vshell[v] == face->shell;
        for (int i = 0; i < 3; i++)
            c.q[i] = (m->v[3 * v + i] - sk->head_c[i]) / sk->s;
        c.side = c.q[0] < 0.0 ? -1.0 : 1.0;
        c.q[0] = fabs(c.q[0]);
        for (int k = 0; k < E3G_SYNTH_NEXPR; k++) {
            double d[3] = {0, 0, 0};
            if (on_head)
                fns[k](&c, v, d);
            for (int i = 0; i < 3; i++)
                dirs[((size_t)v * 3 + i) * ncols + col0 + k] = d[i];
        }
    }
}

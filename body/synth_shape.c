/* synth_shape.c — the synthetic body's 10 shape components, each a smooth displacement field of
 * the rest position (so overlapping shells move together and open no gaps): stature, girth,
 * shoulder width, hip width, arm length, leg length, torso length, head size, chest depth and
 * belly. Unit coefficient = about one standard deviation of the adult trait. Joints follow
 * automatically because they are regressed from the shaped template. */
#include "synth_blend.h"

#include "synth_tube.h"

#include <math.h>
#include <string.h>

typedef struct shape_ctx {
    const e3g_smesh *m;
    const e3g_synth_skel *sk;
} shape_ctx;

typedef void (*shape_fn)(const shape_ctx *c, int v, double d[3]);

static double sgn(double x)
{
    return x < 0.0 ? -1.0 : 1.0;
}

static e3g_shell_kind kind_of(const shape_ctx *c, int v)
{
    return c->m->shells[c->m->vshell[v]].kind;
}

static double Y(const shape_ctx *c, double f)
{
    return e3g_synth_skel_y(c->sk, f);
}

/* Stature, sd 7 cm: uniform scaling about the pelvis. */
static void height(const shape_ctx *c, int v, double d[3])
{
    const double k = 0.070 / 1.70;
    for (int i = 0; i < 3; i++)
        d[i] = k * c->m->v[3 * v + i];
}

/* Girth, about 10 % of the torso's radius: radial from each part's own axis. */
static void girth(const shape_ctx *c, int v, double d[3])
{
    static const double per_kind[] = {
        [E3G_SHELL_TORSO] = 0.10, [E3G_SHELL_NECK] = 0.07, [E3G_SHELL_HEAD] = 0.015,
        [E3G_SHELL_ARM] = 0.08, [E3G_SHELL_LEG] = 0.08, [E3G_SHELL_FOOT] = 0.01,
        [E3G_SHELL_PALM] = 0.03, [E3G_SHELL_FINGER] = 0.03,
    };
    double k = per_kind[kind_of(c, v)];
    for (int i = 0; i < 3; i++)
        d[i] = k * (c->m->v[3 * v + i] - c->m->axis[3 * v + i]);
}

/* Shoulder width, sd 1.2 cm per side: the upper torso widens and the arms move out. */
static void shoulders(const shape_ctx *c, int v, double d[3])
{
    const double *p = &c->m->v[3 * v], S = c->sk->s;
    double w = e3g_smoothstep(0.05 * S, 0.16 * S, fabs(p[0])) *
               e3g_smoothstep(Y(c, 0.70), Y(c, 0.76), p[1]) *
               e3g_smoothstep(Y(c, 0.90), Y(c, 0.86), p[1]);
    d[0] = sgn(p[0]) * 0.012 * S * w;
}

/* Hip width, sd 1.2 cm per side: the pelvis widens, the legs and feet move out rigidly. */
static void hips(const shape_ctx *c, int v, double d[3])
{
    const double *p = &c->m->v[3 * v], S = c->sk->s;
    e3g_shell_kind k = kind_of(c, v);
    double w;
    if (k == E3G_SHELL_LEG || k == E3G_SHELL_FOOT)
        w = 1.0;
    else
        w = e3g_smoothstep(0.02 * S, 0.12 * S, fabs(p[0])) *
            e3g_smoothstep(Y(c, 0.68), Y(c, 0.60), p[1]);
    double side = (k == E3G_SHELL_LEG || k == E3G_SHELL_FOOT)
                      ? (c->m->shells[c->m->vshell[v]].side ? -1.0 : 1.0) : sgn(p[0]);
    d[0] = side * 0.012 * S * w;
}

/* Arm length, sd 4.5 %: arms and hands stretch outward from the shoulder joints. */
static void arms(const shape_ctx *c, int v, double d[3])
{
    e3g_shell_kind k = kind_of(c, v);
    if (k != E3G_SHELL_ARM && k != E3G_SHELL_PALM && k != E3G_SHELL_FINGER)
        return;
    double x = c->m->v[3 * v], xs = c->sk->J[E3G_J_LSHOULDER][0];
    double out = fabs(x) - xs;
    if (out > 0.0)
        d[0] = sgn(x) * 0.045 * out;
}

/* Leg length, sd 4 %: everything below the hip joints stretches downward. */
static void legs(const shape_ctx *c, int v, double d[3])
{
    double below = c->sk->J[E3G_J_LHIP][1] - c->m->v[3 * v + 1];
    if (below > 0.0)
        d[1] = -0.040 * below;
}

/* Torso length, sd 5 %: the trunk between the hips and the armpits stretches, what is above
 * moves up rigidly. */
static void torso(const shape_ctx *c, int v, double d[3])
{
    double y0 = c->sk->J[E3G_J_LHIP][1], y1 = Y(c, 0.78), y = c->m->v[3 * v + 1];
    double t = y < y0 ? 0.0 : y > y1 ? y1 - y0 : y - y0;
    d[1] = 0.05 * t;
}

/* Head size, sd 3.5 %: scaling about the head joint, fading out down the neck. */
static void head(const shape_ctx *c, int v, double d[3])
{
    const double *p = &c->m->v[3 * v], *h = c->sk->J[E3G_J_HEAD], S = c->sk->s;
    double w = e3g_smoothstep(Y(c, 0.845), Y(c, 0.875), p[1]) *
               e3g_smoothstep(0.14 * S, 0.11 * S, fabs(p[0]));
    for (int i = 0; i < 3; i++)
        d[i] = 0.035 * w * (p[i] - h[i]);
}

/* Chest depth, sd 1.5 cm: the front of the chest moves forward. */
static void chest(const shape_ctx *c, int v, double d[3])
{
    if (kind_of(c, v) != E3G_SHELL_TORSO)
        return;
    const double *p = &c->m->v[3 * v], S = c->sk->s;
    d[2] = 0.015 * S * e3g_gauss(p[1] - Y(c, 0.725), 0.045 * c->sk->H) *
           e3g_gauss(fabs(p[0]) - 0.06 * S, 0.06 * S) * e3g_smoothstep(0.0, 0.06 * S, p[2]);
}

/* Belly, sd 2 cm: the abdomen moves forward and a little outward. */
static void belly(const shape_ctx *c, int v, double d[3])
{
    if (kind_of(c, v) != E3G_SHELL_TORSO)
        return;
    const double *p = &c->m->v[3 * v], S = c->sk->s;
    double w = e3g_gauss(p[1] - Y(c, 0.600), 0.045 * c->sk->H) * e3g_gauss(p[0], 0.09 * S) *
               e3g_smoothstep(-0.02 * S, 0.06 * S, p[2]);
    d[0] = 0.005 * S * w * p[0] / (0.1 * S);
    d[2] = 0.020 * S * w;
}

void e3g_synth_shape_dirs(const e3g_smesh *m, const e3g_synth_skel *sk, double *dirs, int ncols,
                          int col0)
{
    static const shape_fn fns[E3G_SYNTH_NSHAPE] = {height, girth, shoulders, hips, arms,
                                                   legs, torso, head, chest, belly};
    shape_ctx c = {m, sk};
    for (int v = 0; v < m->nv; v++)
        for (int k = 0; k < E3G_SYNTH_NSHAPE; k++) {
            double d[3] = {0, 0, 0};
            fns[k](&c, v, d);
            for (int i = 0; i < 3; i++)
                dirs[((size_t)v * 3 + i) * ncols + col0 + k] = d[i];
        }
}

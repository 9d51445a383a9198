/* synth_skin.c — skinning weights of the synthetic body: per shell, a smooth inverse falloff of
 * the distance to the bones of the joints that may move it (a tube's vertices measure from their
 * ring centre, so a limb bends evenly around its joints), normalised and smoothed over the mesh a
 * few times; the head is split between neck (low at the back), head and jaw (along the mouth
 * line). The eye joints get no weight; weights below 1e-3 are dropped. */
#include "synth_rig.h"

#include "synth_tube.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define MAX_ALLOWED 12

typedef struct seg {
    int joint;
    double a[3], b[3];
} seg;

typedef struct skin_rule {
    int joints[MAX_ALLOWED];
    int n;
    int use_axis; /* measure from the ring centre instead of the surface point */
    double eps;   /* blend width, metres for a 1.70 m body */
} skin_rule;

static void add_joint(skin_rule *r, int j)
{
    r->joints[r->n++] = j;
}

/* Which joints may move each kind of shell. */
static void rule_for(const e3g_shell *sh, skin_rule *r)
{
    memset(r, 0, sizeof *r);
    int L = sh->side;
    r->eps = 0.025;
    switch (sh->kind) {
    case E3G_SHELL_TORSO:
        for (int j = 0; j < 3; j++)
            add_joint(r, j);
        add_joint(r, E3G_J_SPINE1), add_joint(r, E3G_J_SPINE2), add_joint(r, E3G_J_SPINE3);
        add_joint(r, E3G_J_NECK), add_joint(r, E3G_J_LCOLLAR), add_joint(r, E3G_J_RCOLLAR);
        add_joint(r, E3G_J_LSHOULDER), add_joint(r, E3G_J_RSHOULDER);
        r->eps = 0.035;
        break;
    case E3G_SHELL_NECK:
        add_joint(r, E3G_J_SPINE3), add_joint(r, E3G_J_NECK), add_joint(r, E3G_J_HEAD);
        r->use_axis = 1;
        r->eps = 0.02;
        break;
    case E3G_SHELL_HEAD: /* head_row */
        break;
    case E3G_SHELL_ARM:
        add_joint(r, E3G_J_SPINE3), add_joint(r, E3G_J_LCOLLAR + L);
        add_joint(r, E3G_J_LSHOULDER + L), add_joint(r, E3G_J_LELBOW + L);
        add_joint(r, E3G_J_LWRIST + L);
        r->use_axis = 1;
        break;
    case E3G_SHELL_LEG:
        add_joint(r, E3G_J_PELVIS), add_joint(r, E3G_J_LHIP + L), add_joint(r, E3G_J_LKNEE + L);
        add_joint(r, E3G_J_LANKLE + L);
        r->use_axis = 1;
        break;
    case E3G_SHELL_FOOT:
        add_joint(r, E3G_J_LANKLE + L), add_joint(r, E3G_J_LFOOT + L);
        r->eps = 0.02;
        break;
    case E3G_SHELL_PALM:
        add_joint(r, E3G_J_LWRIST + L);
        for (int f = 0; f < E3G_NFINGERS; f++)
            add_joint(r, e3g_synth_finger_joint(L, f, 0));
        r->eps = 0.012;
        break;
    case E3G_SHELL_FINGER:
        add_joint(r, E3G_J_LWRIST + L);
        for (int k = 0; k < 3; k++)
            add_joint(r, e3g_synth_finger_joint(L, sh->finger, k));
        r->use_axis = 1;
        r->eps = 0.007;
        break;
    }
}

static void put_seg(seg *s, int *n, int j, const double *a, const double *b)
{
    s[*n].joint = j;
    memcpy(s[*n].a, a, sizeof s[*n].a);
    memcpy(s[*n].b, b, sizeof s[*n].b);
    (*n)++;
}

/* The bones each joint drives: to its tip, plus the pelvis to both hips, spine3 to both collars
 * and each wrist to every knuckle. */
static int bones(const e3g_synth_skel *sk, seg *out)
{
    int n = 0;
    for (int j = 0; j < E3G_NJOINTS; j++)
        if (j != E3G_J_JAW && j != E3G_J_LEYE && j != E3G_J_REYE)
            put_seg(out, &n, j, sk->J[j], sk->tip[j]);
    for (int side = 0; side < 2; side++) {
        put_seg(out, &n, E3G_J_PELVIS, sk->J[E3G_J_PELVIS], sk->J[E3G_J_LHIP + side]);
        put_seg(out, &n, E3G_J_SPINE3, sk->J[E3G_J_SPINE3], sk->J[E3G_J_LCOLLAR + side]);
        for (int f = 0; f < E3G_NFINGERS; f++)
            put_seg(out, &n, E3G_J_LWRIST + side, sk->J[E3G_J_LWRIST + side],
                    sk->J[e3g_synth_finger_joint(side, f, 0)]);
    }
    return n;
}

static double seg_dist(const seg *s, const double *p)
{
    double ab[3], ap[3], t = 0.0, den = 0.0;
    for (int c = 0; c < 3; c++) {
        ab[c] = s->b[c] - s->a[c];
        ap[c] = p[c] - s->a[c];
        t += ab[c] * ap[c];
        den += ab[c] * ab[c];
    }
    t = den > 0.0 ? t / den : 0.0;
    t = t < 0.0 ? 0.0 : t > 1.0 ? 1.0 : t;
    double d2 = 0.0;
    for (int c = 0; c < 3; c++) {
        double e = ap[c] - t * ab[c];
        d2 += e * e;
    }
    return sqrt(d2);
}

/* The head follows the neck only low at the back and underneath, never at the chin. */
static void head_row(const e3g_smesh *m, int v, const e3g_synth_skel *sk, double *w)
{
    const double *p = &m->v[3 * v], S = sk->s;
    double yh = sk->J[E3G_J_HEAD][1], zl = (p[2] - sk->head_c[2]) / S;
    double neck = e3g_smoothstep(yh + 0.010 * S, yh - 0.035 * S, p[1]) *
                  e3g_smoothstep(0.06, 0.02, zl);
    w[E3G_J_NECK] = neck;
    w[E3G_J_HEAD] = 1.0 - neck;
}

/* Wider blends where a joint swings far (the shoulder lowers the arm 70 degrees from the
 * T-pose): the bend then spreads over the deltoid instead of folding at one ring. */
static double blend_scale(int j)
{
    switch (j) {
    case E3G_J_LSHOULDER: case E3G_J_RSHOULDER:
        return 2.0;
    case E3G_J_LCOLLAR: case E3G_J_RCOLLAR:
        return 1.5;
    case E3G_J_LHIP: case E3G_J_RHIP:
        return 1.4;
    default:
        return 1.0;
    }
}

static void falloff_row(const e3g_smesh *m, int v, const skin_rule *r, const seg *segs, int nseg,
                        double S, double *w)
{
    const double *p = r->use_axis ? &m->axis[3 * v] : &m->v[3 * v];
    double sum = 0.0;
    for (int a = 0; a < r->n; a++) {
        int j = r->joints[a];
        double eps = r->eps * S * blend_scale(j);
        double d = INFINITY;
        for (int s = 0; s < nseg; s++)
            if (segs[s].joint == j)
                d = fmin(d, seg_dist(&segs[s], p));
        double q = d * d + eps * eps;
        w[j] = 1.0 / (q * q);
        sum += w[j];
    }
    for (int j = 0; j < E3G_NJOINTS; j++)
        w[j] /= sum;
}

/* w <- (w + mean of neighbours) / 2, a few times; shells are not connected to each other. */
static void smooth(const e3g_smesh *m, double *w, int iters)
{
    int32_t *off, *adj;
    e3g_smesh_adjacency(m, &off, &adj);
    size_t n = (size_t)m->nv * E3G_NJOINTS;
    double *tmp = e3g_malloc(n * sizeof(double));
    for (int it = 0; it < iters; it++) {
        for (int v = 0; v < m->nv; v++) {
            double *o = &tmp[(size_t)v * E3G_NJOINTS];
            int deg = off[v + 1] - off[v];
            for (int j = 0; j < E3G_NJOINTS; j++) {
                double acc = 0.0;
                for (int e = off[v]; e < off[v + 1]; e++)
                    acc += w[(size_t)adj[e] * E3G_NJOINTS + j];
                double self = w[(size_t)v * E3G_NJOINTS + j];
                o[j] = deg ? 0.5 * self + 0.5 * acc / deg : self;
            }
        }
        memcpy(w, tmp, n * sizeof(double));
    }
    free(tmp);
    free(off);
    free(adj);
}

static void prune_normalise(double *w)
{
    double sum = 0.0;
    for (int j = 0; j < E3G_NJOINTS; j++) {
        if (w[j] < 1e-3)
            w[j] = 0.0;
        sum += w[j];
    }
    for (int j = 0; j < E3G_NJOINTS; j++)
        w[j] /= sum;
}

void e3g_synth_skin(const e3g_smesh *m, const e3g_synth_skel *sk, const e3g_synth_face *face,
                    double *weights)
{
    seg segs[E3G_NJOINTS + 16];
    int nseg = bones(sk, segs);
    memset(weights, 0, (size_t)m->nv * E3G_NJOINTS * sizeof(double));
    for (int s = 0; s < m->nshells; s++) {
        skin_rule r;
        rule_for(&m->shells[s], &r);
        for (int v = m->shells[s].v0; v < m->shells[s].v0 + m->shells[s].nv; v++) {
            double *w = &weights[(size_t)v * E3G_NJOINTS];
            if (m->shells[s].kind == E3G_SHELL_HEAD)
                head_row(m, v, sk, w);
            else
                falloff_row(m, v, &r, segs, nseg, sk->s, w);
        }
    }
    smooth(m, weights, 4);
    for (int v = 0; v < m->nv; v++) {
        double *w = &weights[(size_t)v * E3G_NJOINTS];
        double jaw = e3g_synth_jaw_factor(m, sk, face, v);
        w[E3G_J_JAW] = w[E3G_J_HEAD] * jaw;
        w[E3G_J_HEAD] *= 1.0 - jaw;
        prune_normalise(w);
    }
}

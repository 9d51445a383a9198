/* synth_regressor.c — joint regressor of the synthetic body. Each joint's row averages a set of
 * vertices around it — the ring of its limb's tube crossing the joint; for the collars the
 * chest within a ball; for the jaw and the eyes the head surface within a cylinder through the
 * joint (left-right for the jaw, front-back for the eyes) — with the uniform average corrected
 * by the least change that makes it exactly the joint (a small non-negative least-norm problem
 * solved by an active set). Rows are non-negative and sum to 1, so joints follow the surface. */
#include "synth_rig.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef enum { SEL_SLAB, SEL_BALL, SEL_CYL } sel_mode;

typedef struct sel_rule {
    e3g_shell_kind kind;
    int side, finger;
    sel_mode mode;
    double axis[3]; /* slab normal / cylinder axis (unit) */
    double size;    /* slab half thickness, ball radius or cylinder radius (metres) */
} sel_rule;

static int find_shell(const e3g_smesh *m, e3g_shell_kind kind, int side, int finger)
{
    for (int s = 0; s < m->nshells; s++) {
        const e3g_shell *sh = &m->shells[s];
        if (sh->kind == kind && sh->side == side &&
            (kind != E3G_SHELL_FINGER || sh->finger == finger))
            return s;
    }
    return -1;
}

static void unit_dir(const double *a, const double *b, double *d)
{
    double n = 0.0;
    for (int c = 0; c < 3; c++) {
        d[c] = b[c] - a[c];
        n += d[c] * d[c];
    }
    n = sqrt(n);
    for (int c = 0; c < 3; c++)
        d[c] /= n;
}

static void set_axis(sel_rule *r, double x, double y, double z)
{
    r->axis[0] = x, r->axis[1] = y, r->axis[2] = z;
}

/* Where to look for joint j's vertices. */
static void rule_for(const e3g_synth_skel *sk, int j, sel_rule *r)
{
    memset(r, 0, sizeof *r);
    r->mode = SEL_SLAB;
    r->finger = -1;
    r->size = 0.015 * sk->s;
    set_axis(r, 0, 1, 0);
    if (j >= E3G_J_LHAND0) {
        int side = j >= E3G_J_RHAND0, k = (j - E3G_J_LHAND0) % 15;
        r->kind = E3G_SHELL_FINGER;
        r->side = side;
        r->finger = k / 3;
        unit_dir(sk->J[j], sk->tip[j], r->axis);
        r->size = 0.006 * sk->s;
        return;
    }
    switch (j) {
    case E3G_J_PELVIS: case E3G_J_SPINE1: case E3G_J_SPINE2: case E3G_J_SPINE3:
        r->kind = E3G_SHELL_TORSO;
        break;
    case E3G_J_LCOLLAR: case E3G_J_RCOLLAR:
        r->kind = E3G_SHELL_TORSO;
        r->mode = SEL_BALL;
        r->size = 0.08 * sk->s;
        break;
    case E3G_J_LHIP: case E3G_J_RHIP: case E3G_J_LKNEE: case E3G_J_RKNEE:
        r->kind = E3G_SHELL_LEG;
        r->side = (j == E3G_J_RHIP || j == E3G_J_RKNEE);
        unit_dir(sk->J[j], sk->tip[j], r->axis);
        break;
    case E3G_J_LANKLE: case E3G_J_RANKLE:
        r->kind = E3G_SHELL_LEG;
        r->side = j == E3G_J_RANKLE;
        unit_dir(sk->J[j - 3], sk->J[j], r->axis); /* along the shank */
        break;
    case E3G_J_LFOOT: case E3G_J_RFOOT:
        r->kind = E3G_SHELL_FOOT;
        r->side = j == E3G_J_RFOOT;
        set_axis(r, 0, 0, 1);
        break;
    case E3G_J_NECK:
        r->kind = E3G_SHELL_NECK;
        unit_dir(sk->J[E3G_J_NECK], sk->J[E3G_J_HEAD], r->axis);
        break;
    case E3G_J_HEAD: /* the neck's top, inside the head: untouched by expressions */
        r->kind = E3G_SHELL_NECK;
        break;
    case E3G_J_JAW: /* both sides of the face in front of the ears, where the jaw hinges */
        r->kind = E3G_SHELL_HEAD;
        r->mode = SEL_CYL;
        set_axis(r, 1, 0, 0);
        r->size = 0.012 * sk->s;
        break;
    case E3G_J_LEYE: case E3G_J_REYE:
        r->kind = E3G_SHELL_HEAD;
        r->mode = SEL_CYL;
        set_axis(r, 0, 0, 1);
        r->size = 0.012 * sk->s;
        break;
    default: /* shoulders, elbows, wrists */
        r->kind = E3G_SHELL_ARM;
        r->side = (j - E3G_J_LSHOULDER) % 2;
        set_axis(r, 1, 0, 0);
        break;
    }
}

static int selected(const sel_rule *r, const double *p, const double *J)
{
    double d[3] = {p[0] - J[0], p[1] - J[1], p[2] - J[2]};
    double along = d[0] * r->axis[0] + d[1] * r->axis[1] + d[2] * r->axis[2];
    double d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    switch (r->mode) {
    case SEL_SLAB:
        return fabs(along) < r->size;
    case SEL_BALL:
        return d2 < r->size * r->size;
    case SEL_CYL:
        return d2 - along * along < r->size * r->size;
    }
    return 0;
}

/* Solves the 4x4 system M y = b in place (Gaussian elimination, partial pivoting). */
static int solve4(double M[4][4], double b[4])
{
    double scale = 0.0;
    for (int i = 0; i < 4; i++)
        scale = fmax(scale, fabs(M[i][i]));
    for (int c = 0; c < 4; c++) {
        int p = c;
        for (int i = c + 1; i < 4; i++)
            if (fabs(M[i][c]) > fabs(M[p][c]))
                p = i;
        if (fabs(M[p][c]) < 1e-14 * scale)
            return -1;
        for (int k = 0; k < 4; k++) {
            double t = M[c][k];
            M[c][k] = M[p][k];
            M[p][k] = t;
        }
        double t = b[c];
        b[c] = b[p];
        b[p] = t;
        for (int i = c + 1; i < 4; i++) {
            double f = M[i][c] / M[c][c];
            for (int k = c; k < 4; k++)
                M[i][k] -= f * M[c][k];
            b[i] -= f * b[c];
        }
    }
    for (int c = 3; c >= 0; c--) {
        for (int k = c + 1; k < 4; k++)
            b[c] -= M[c][k] * b[k];
        b[c] /= M[c][c];
    }
    return 0;
}

/* Weights w over the n vertices idx: least ||w - uniform|| with sum w = 1, sum w (v - J) = 0,
 * w >= 0. Vertices that go negative leave the free set; fails when too few remain. */
static int fit_row(const e3g_smesh *m, const int *idx, int n, const double *J, double *w)
{
    char *free_ = e3g_malloc((size_t)n);
    memset(free_, 1, (size_t)n);
    int nfree = n, rc = -1;
    for (int it = 0; it < 64 && nfree >= 4; it++) {
        double M[4][4] = {{0}}, r[4] = {1.0, 0, 0, 0};
        for (int i = 0; i < n; i++) {
            if (!free_[i])
                continue;
            const double *p = &m->v[3 * idx[i]];
            double a[4] = {1.0, p[0] - J[0], p[1] - J[1], p[2] - J[2]};
            for (int x = 0; x < 4; x++) {
                r[x] -= a[x] / nfree;
                for (int y = 0; y < 4; y++)
                    M[x][y] += a[x] * a[y];
            }
        }
        if (solve4(M, r) < 0)
            break;
        int neg = 0;
        for (int i = 0; i < n; i++) {
            w[i] = 0.0;
            if (!free_[i])
                continue;
            const double *p = &m->v[3 * idx[i]];
            w[i] = 1.0 / nfree + r[0] + r[1] * (p[0] - J[0]) + r[2] * (p[1] - J[1]) +
                   r[3] * (p[2] - J[2]);
            neg += w[i] < 0.0;
        }
        if (!neg) {
            rc = 0;
            break;
        }
        for (int i = 0; i < n; i++)
            if (free_[i] && w[i] < 0.0) {
                free_[i] = 0;
                nfree--;
            }
    }
    free(free_);
    return rc;
}

static int regress_joint(const e3g_smesh *m, const e3g_synth_skel *sk, int j, double *row,
                         int *idx, double *w)
{
    sel_rule r;
    rule_for(sk, j, &r);
    int s = find_shell(m, r.kind, r.side, r.finger);
    if (s < 0)
        return -1;
    const e3g_shell *sh = &m->shells[s];
    for (int attempt = 0; attempt < 10; attempt++, r.size *= 1.3) {
        int n = 0;
        for (int v = sh->v0; v < sh->v0 + sh->nv; v++)
            if (selected(&r, &m->v[3 * v], sk->J[j]))
                idx[n++] = v;
        if (n >= 8 && fit_row(m, idx, n, sk->J[j], w) == 0) {
            for (int i = 0; i < n; i++)
                row[idx[i]] = w[i];
            return 0;
        }
    }
    return -1;
}

int e3g_synth_regressor(const e3g_smesh *m, const e3g_synth_skel *sk, double *reg, e3g_err *err)
{
    memset(reg, 0, (size_t)E3G_NJOINTS * m->nv * sizeof(double));
    int *idx = e3g_malloc((size_t)m->nv * sizeof(int));
    double *w = e3g_malloc((size_t)m->nv * sizeof(double));
    int rc = 0;
    for (int j = 0; j < E3G_NJOINTS && rc == 0; j++)
        if (regress_joint(m, sk, j, &reg[(size_t)j * m->nv], idx, w) < 0)
            rc = e3g_fail(err, "synthetic body: joint regressor: no vertex set around joint %d "
                          "(%s) reproduces it; expected the joint inside its part's surface",
                          j, e3g_joint_names[j]);
    free(idx);
    free(w);
    return rc;
}

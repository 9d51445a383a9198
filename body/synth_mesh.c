/* synth_mesh.c — growable mesh of closed ring-grid shells for the synthetic body. A shell is
 * sampled from a surface function, triangulated along the shorter quad diagonal, closed by a
 * fan at each pole, oriented outward by its signed volume, and given its own UV chart
 * (u around proportional to the column, v along proportional to arc length). */
#include "synth_mesh.h"

#include "e3g.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

void e3g_smesh_init(e3g_smesh *m)
{
    memset(m, 0, sizeof *m);
}

void e3g_smesh_free(e3g_smesh *m)
{
    free(m->v);
    free(m->axis);
    free(m->ring);
    free(m->col);
    free(m->vshell);
    free(m->f);
    free(m->ft);
    free(m->vt);
    free(m->shells);
    memset(m, 0, sizeof *m);
}

static int grow(int cap, int need)
{
    while (cap < need)
        cap = cap ? cap * 2 : 1024;
    return cap;
}

static void reserve(e3g_smesh *m, int nv, int nf, int nvt)
{
    if (m->nv + nv > m->cap_v) {
        m->cap_v = grow(m->cap_v, m->nv + nv);
        size_t n = (size_t)m->cap_v;
        m->v = e3g_realloc(m->v, n * 3 * sizeof(double));
        m->axis = e3g_realloc(m->axis, n * 3 * sizeof(double));
        m->ring = e3g_realloc(m->ring, n * sizeof(int32_t));
        m->col = e3g_realloc(m->col, n * sizeof(int32_t));
        m->vshell = e3g_realloc(m->vshell, n * sizeof(int32_t));
    }
    if (m->nf + nf > m->cap_f) {
        m->cap_f = grow(m->cap_f, m->nf + nf);
        m->f = e3g_realloc(m->f, (size_t)m->cap_f * 3 * sizeof(int32_t));
        m->ft = e3g_realloc(m->ft, (size_t)m->cap_f * 3 * sizeof(int32_t));
    }
    if (m->nvt + nvt > m->cap_vt) {
        m->cap_vt = grow(m->cap_vt, m->nvt + nvt);
        m->vt = e3g_realloc(m->vt, (size_t)m->cap_vt * 2 * sizeof(double));
    }
    if (m->nshells + 1 > m->cap_s) {
        m->cap_s = grow(m->cap_s, m->nshells + 1);
        m->shells = e3g_realloc(m->shells, (size_t)m->cap_s * sizeof(e3g_shell));
    }
}

int e3g_smesh_vid(const e3g_smesh *m, int s, int k, int i)
{
    const e3g_shell *sh = &m->shells[s];
    if (k == 0)
        return sh->v0;
    if (k == sh->nr - 1)
        return sh->v0 + sh->nv - 1;
    return sh->v0 + 1 + (k - 1) * sh->nu + ((i % sh->nu) + sh->nu) % sh->nu;
}

/* UV index of (ring k, column i, i in 0..nu); for poles, i names the fan triangle. */
static int tid(const e3g_shell *sh, int k, int i)
{
    if (k == 0)
        return sh->vt0 + i;
    if (k == sh->nr - 1)
        return sh->vt0 + sh->nu + (sh->nr - 2) * (sh->nu + 1) + i;
    return sh->vt0 + sh->nu + (k - 1) * (sh->nu + 1) + i;
}

static double dist3(const double *a, const double *b)
{
    double d0 = a[0] - b[0], d1 = a[1] - b[1], d2 = a[2] - b[2];
    return sqrt(d0 * d0 + d1 * d1 + d2 * d2);
}

static void sample(e3g_smesh *m, int s, e3g_shell_fn fn, const void *ctx)
{
    const e3g_shell *sh = &m->shells[s];
    for (int k = 0; k < sh->nr; k++) {
        int ncol = (k == 0 || k == sh->nr - 1) ? 1 : sh->nu;
        for (int i = 0; i < ncol; i++) {
            int v = e3g_smesh_vid(m, s, k, i);
            fn(ctx, k, i, &m->v[3 * v], &m->axis[3 * v]);
            m->ring[v] = k;
            m->col[v] = i;
            m->vshell[v] = s;
        }
    }
}

static void put_face(e3g_smesh *m, int a, int b, int c, int ta, int tb, int tc)
{
    int32_t *f = &m->f[3 * m->nf], *t = &m->ft[3 * m->nf];
    f[0] = a, f[1] = b, f[2] = c;
    t[0] = ta, t[1] = tb, t[2] = tc;
    m->nf++;
}

static void triangulate(e3g_smesh *m, int s)
{
    const e3g_shell *sh = &m->shells[s];
    int nu = sh->nu, last = sh->nr - 1;
    for (int i = 0; i < nu; i++)
        put_face(m, e3g_smesh_vid(m, s, 0, 0), e3g_smesh_vid(m, s, 1, i),
                 e3g_smesh_vid(m, s, 1, i + 1), tid(sh, 0, i), tid(sh, 1, i), tid(sh, 1, i + 1));
    for (int k = 1; k < last - 1; k++) {
        for (int i = 0; i < nu; i++) {
            int a = e3g_smesh_vid(m, s, k, i), b = e3g_smesh_vid(m, s, k, i + 1);
            int c = e3g_smesh_vid(m, s, k + 1, i + 1), d = e3g_smesh_vid(m, s, k + 1, i);
            int ta = tid(sh, k, i), tb = tid(sh, k, i + 1);
            int tc = tid(sh, k + 1, i + 1), td = tid(sh, k + 1, i);
            if (dist3(&m->v[3 * a], &m->v[3 * c]) <= dist3(&m->v[3 * b], &m->v[3 * d])) {
                put_face(m, a, c, b, ta, tc, tb);
                put_face(m, a, d, c, ta, td, tc);
            } else {
                put_face(m, a, d, b, ta, td, tb);
                put_face(m, b, d, c, tb, td, tc);
            }
        }
    }
    int p = e3g_smesh_vid(m, s, last, 0);
    for (int i = 0; i < nu; i++)
        put_face(m, p, e3g_smesh_vid(m, s, last - 1, i + 1), e3g_smesh_vid(m, s, last - 1, i),
                 tid(sh, last, i), tid(sh, last - 1, i + 1), tid(sh, last - 1, i));
}

/* Chart: v from the mean arc length between rings, u from the column; the width is the mean
 * ring circumference, so the chart's area is about the surface's. */
static void chart(e3g_smesh *m, int s)
{
    e3g_shell *sh = &m->shells[s];
    int nu = sh->nu, nr = sh->nr;
    double *vk = e3g_malloc((size_t)nr * sizeof(double));
    double len = 0.0, wsum = 0.0;
    vk[0] = 0.0;
    for (int k = 0; k + 1 < nr; k++) {
        double step = 0.0;
        for (int i = 0; i < nu; i++)
            step += dist3(&m->v[3 * e3g_smesh_vid(m, s, k, i)],
                          &m->v[3 * e3g_smesh_vid(m, s, k + 1, i)]);
        step /= nu;
        vk[k + 1] = vk[k] + step;
        if (k >= 1) {
            double circ = 0.0;
            for (int i = 0; i < nu; i++)
                circ += dist3(&m->v[3 * e3g_smesh_vid(m, s, k, i)],
                              &m->v[3 * e3g_smesh_vid(m, s, k, i + 1)]);
            double wk = 0.5 * (vk[k + 1] - vk[k - 1]);
            len += circ * wk;
            wsum += wk;
        }
    }
    sh->uv_w = (wsum > 0.0 ? len / wsum : 1.0) * sh->uv_scale;
    sh->uv_h = vk[nr - 1] * sh->uv_scale;
    for (int k = 0; k < nr; k++) {
        int pole = (k == 0 || k == nr - 1);
        int ncol = pole ? nu : nu + 1;
        for (int i = 0; i < ncol; i++) {
            double *t = &m->vt[2 * tid(sh, k, i)];
            t[0] = (i + (pole ? 0.5 : 0.0)) / nu * sh->uv_w;
            t[1] = vk[k] * sh->uv_scale;
        }
    }
    free(vk);
}

static double signed_volume(const e3g_smesh *m, const e3g_shell *sh)
{
    double vol = 0.0;
    for (int t = sh->f0; t < sh->f0 + sh->nf; t++) {
        const double *a = &m->v[3 * m->f[3 * t]], *b = &m->v[3 * m->f[3 * t + 1]];
        const double *c = &m->v[3 * m->f[3 * t + 2]];
        vol += a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) +
               a[2] * (b[0] * c[1] - b[1] * c[0]);
    }
    return vol / 6.0;
}

static double uv_area(const e3g_smesh *m, const e3g_shell *sh)
{
    double area = 0.0;
    for (int t = sh->f0; t < sh->f0 + sh->nf; t++) {
        const double *a = &m->vt[2 * m->ft[3 * t]], *b = &m->vt[2 * m->ft[3 * t + 1]];
        const double *c = &m->vt[2 * m->ft[3 * t + 2]];
        area += (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
    }
    return 0.5 * area;
}

/* Outward faces (positive volume), then counter-clockwise UV triangles (mirror u if not), so
 * tangent frames built from UVs have the same handedness on every chart. */
static void orient(e3g_smesh *m, int s)
{
    e3g_shell *sh = &m->shells[s];
    if (signed_volume(m, sh) < 0.0) {
        for (int t = sh->f0; t < sh->f0 + sh->nf; t++) {
            int32_t x = m->f[3 * t + 1];
            m->f[3 * t + 1] = m->f[3 * t + 2];
            m->f[3 * t + 2] = x;
            x = m->ft[3 * t + 1];
            m->ft[3 * t + 1] = m->ft[3 * t + 2];
            m->ft[3 * t + 2] = x;
        }
    }
    if (uv_area(m, sh) < 0.0)
        for (int t = sh->vt0; t < sh->vt0 + sh->nvt; t++)
            m->vt[2 * t] = sh->uv_w - m->vt[2 * t];
}

int e3g_smesh_add_shell(e3g_smesh *m, e3g_shell_kind kind, int side, int finger, int nr, int nu,
                        double uv_scale, e3g_shell_fn fn, const void *ctx)
{
    int nv = 2 + (nr - 2) * nu, nf = 2 * nu * (nr - 2), nvt = 2 * nu + (nr - 2) * (nu + 1);
    reserve(m, nv, nf, nvt);
    int s = m->nshells++;
    e3g_shell *sh = &m->shells[s];
    memset(sh, 0, sizeof *sh);
    sh->kind = kind;
    sh->side = side;
    sh->finger = finger;
    sh->nr = nr;
    sh->nu = nu;
    sh->v0 = m->nv;
    sh->nv = nv;
    sh->f0 = m->nf;
    sh->nf = nf;
    sh->vt0 = m->nvt;
    sh->nvt = nvt;
    sh->uv_scale = uv_scale;
    m->nv += nv;
    m->nvt += nvt;
    sample(m, s, fn, ctx);
    triangulate(m, s);
    chart(m, s);
    orient(m, s);
    return s;
}

static int cmp_edge(const void *pa, const void *pb)
{
    const int32_t *a = pa, *b = pb;
    if (a[0] != b[0])
        return a[0] < b[0] ? -1 : 1;
    return (a[1] > b[1]) - (a[1] < b[1]);
}

void e3g_smesh_adjacency(const e3g_smesh *m, int32_t **off_out, int32_t **adj_out)
{
    size_t ne = (size_t)m->nf * 6;
    int32_t *e = e3g_malloc(ne * 2 * sizeof(int32_t));
    for (int t = 0; t < m->nf; t++)
        for (int j = 0; j < 3; j++) {
            int32_t a = m->f[3 * t + j], b = m->f[3 * t + (j + 1) % 3];
            int32_t *p = &e[(size_t)(6 * t + 2 * j) * 2];
            p[0] = a, p[1] = b, p[2] = b, p[3] = a;
        }
    qsort(e, ne, 2 * sizeof(int32_t), cmp_edge);
    int32_t *off = e3g_calloc((size_t)m->nv + 1, sizeof(int32_t));
    int32_t *adj = e3g_malloc(ne * sizeof(int32_t));
    size_t n = 0;
    for (size_t i = 0; i < ne; i++) {
        if (i > 0 && e[2 * i] == e[2 * i - 2] && e[2 * i + 1] == e[2 * i - 1])
            continue;
        adj[n++] = e[2 * i + 1];
        off[e[2 * i] + 1]++;
    }
    for (int v = 0; v < m->nv; v++)
        off[v + 1] += off[v];
    free(e);
    *off_out = off;
    *adj_out = adj;
}

/* subdiv_fixture.c — the hand-built cube body shared by the subdiv unit tests (osd_bridge,
 * dense_build, the e3g-subdiv program): see subdiv_fixture.h. Test code only. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "subdiv_fixture.h"

#include "testutil.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

char t_subdiv_dir[64];

/* ---- a deterministic generator ---- */

static uint64_t g_rng = 88172645463325252ull;
double t_cube_urand(void) /* [0, 1) */
{
    g_rng ^= g_rng << 13;
    g_rng ^= g_rng >> 7;
    g_rng ^= g_rng << 17;
    return (double)(g_rng >> 11) / 9007199254740992.0;
}

/* ---- the test body: a cube with n x n cells per face, projected to the unit sphere ---- */

/* Cube face c (0..5): axis c/2, sign +/-; (u, v) axes chosen so u x v is the outward normal. */
static void face_axes(int c, int *axis, int *sign, int *ua, int *va)
{
    *axis = c / 2;
    *sign = c % 2 ? -1 : 1;
    *ua = (*axis + (*sign > 0 ? 1 : 2)) % 3;
    *va = (*axis + (*sign > 0 ? 2 : 1)) % 3;
}

/* Builds the body; skip_face >= 0 leaves that cube face out (an open surface). Random shapedirs,
 * posedirs, skinning weights (rows summing to 1), part labels and joint regressor. */
e3g_body *t_cube_body(int n, int skip_face, int sphere)
{
    int side = 2 * n + 1, nchart = skip_face >= 0 ? 5 : 6;
    int *id = malloc(sizeof(int) * side * side * side);
    for (int i = 0; i < side * side * side; i++) id[i] = -1;
    int nf = nchart * 2 * n * n, nvt = nchart * (n + 1) * (n + 1);
    double *pos = malloc(sizeof(double) * 3 * side * side * side);
    int32_t *faces = malloc(sizeof(int32_t) * 3 * nf), *ft = malloc(sizeof(int32_t) * 3 * nf);
    double *vt = malloc(sizeof(double) * 2 * nvt);
    int nv = 0, f = 0, t0 = 0, chart = 0;
    for (int c = 0; c < 6; c++) {
        if (c == skip_face) continue;
        int axis, sign, ua, va;
        face_axes(c, &axis, &sign, &ua, &va);
        int grid[64][64];
        for (int i = 0; i <= n; i++)
            for (int j = 0; j <= n; j++) {
                int p[3];
                p[axis] = sign * n;
                p[ua] = 2 * i - n;
                p[va] = 2 * j - n;
                int key = ((p[0] + n) * side + (p[1] + n)) * side + (p[2] + n);
                if (id[key] < 0) {
                    id[key] = nv;
                    for (int q = 0; q < 3; q++) pos[3 * nv + q] = p[q] / (double)n;
                    nv++;
                }
                grid[i][j] = id[key];
                int t = t0 + i * (n + 1) + j;
                vt[2 * t] = ((chart % 3) + 0.05 + 0.9 * i / n) / 3.0;
                vt[2 * t + 1] = ((chart / 3) + 0.05 + 0.9 * j / n) / 2.0;
            }
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) {
                int a[4][2] = {{i, j}, {i + 1, j}, {i + 1, j + 1}, {i, j + 1}};
                int tri[2][3] = {{0, 1, 2}, {0, 2, 3}};
                for (int h = 0; h < 2; h++, f++)
                    for (int k = 0; k < 3; k++) {
                        int *g = a[tri[h][k]];
                        faces[3 * f + k] = grid[g[0]][g[1]];
                        ft[3 * f + k] = t0 + g[0] * (n + 1) + g[1];
                    }
            }
        t0 += (n + 1) * (n + 1);
        chart++;
    }
    e3g_body *b = e3g_body_alloc(nv, nf, nvt, NSD, 10);
    for (int v = 0; v < nv; v++) {
        double r = sphere ? sqrt(pos[3 * v] * pos[3 * v] + pos[3 * v + 1] * pos[3 * v + 1] +
                                 pos[3 * v + 2] * pos[3 * v + 2])
                          : 1.0;
        for (int q = 0; q < 3; q++) b->v_template[3 * v + q] = pos[3 * v + q] / r;
    }
    memcpy(b->faces, faces, sizeof(int32_t) * 3 * nf);
    memcpy(b->ft, ft, sizeof(int32_t) * 3 * nf);
    memcpy(b->vt, vt, sizeof(double) * 2 * nvt);
    for (size_t i = 0; i < (size_t)nv * 3 * NSD; i++) b->shapedirs[i] = t_cube_urand() - 0.5;
    for (size_t i = 0; i < (size_t)nv * 3 * E3G_NPOSE_FEAT; i++)
        b->posedirs[i] = 0.1 * (t_cube_urand() - 0.5);
    for (int v = 0; v < nv; v++) {
        double s = 0;
        for (int j = 0; j < 4; j++) { /* a few joints per vertex, like real skinning */
            int jj = (int)(t_cube_urand() * E3G_NJOINTS);
            double w = t_cube_urand() + 0.01;
            b->weights[v * E3G_NJOINTS + jj] += w;
            s += w;
        }
        for (int j = 0; j < E3G_NJOINTS; j++) b->weights[v * E3G_NJOINTS + j] /= s;
        b->parts[v] = (int32_t)(t_cube_urand() * 4);
    }
    for (int j = 0; j < E3G_NJOINTS; j++) b->J_regressor[j * nv + (j * 7) % nv] = 1.0;
    free(id);
    free(pos);
    free(faces);
    free(ft);
    free(vt);
    return b;
}

e3g_dense *t_dense_build(const e3g_body *b, e3g_osd_scheme s, int level, int posedirs)
{
    e3g_dense_opts o;
    e3g_dense_opts_default(&o);
    o.scheme = s;
    o.level = level;
    o.posedirs = posedirs;
    e3g_err err = {{0}};
    e3g_dense *d = NULL;
    int rc = e3g_dense_build(b, &o, &d, &err);
    if (rc) fprintf(stderr, "build: %s\n", err.msg);
    assert_int_equal(rc, 0);
    return d;
}

int t_subdiv_setup(void **state)
{
    (void)state;
    return t_tmpdir(t_subdiv_dir, sizeof t_subdiv_dir, "subdiv");
}

int t_subdiv_teardown(void **state)
{
    (void)state;
    return t_rmtree(t_subdiv_dir);
}

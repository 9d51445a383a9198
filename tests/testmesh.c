/* testmesh.c — the hand-built textured cube of testmesh.h (test code only). */
#include "testmesh.h"

e3g_mesh *t_mesh_cube(void)
{
    static const int quads[6][4] = {{0, 1, 3, 2}, {4, 6, 7, 5}, {0, 4, 5, 1},
                                    {2, 3, 7, 6}, {0, 2, 6, 4}, {1, 5, 7, 3}};
    e3g_mesh *m = e3g_mesh_alloc(8, 12, 24);
    for (int v = 0; v < 8; v++)
        for (int k = 0; k < 3; k++)
            m->verts[3 * v + k] = ((v >> k) & 1) ? 0.75 : -0.25 - 0.1 * k;
    for (int q = 0; q < 6; q++) {
        double u0 = (q % 3) / 3.0 + 0.01, v0 = (q / 3) / 2.0 + 0.01, s = 0.3;
        double corner[4][2] = {{u0, v0}, {u0 + s, v0}, {u0 + s, v0 + s}, {u0, v0 + s}};
        for (int c = 0; c < 4; c++) {
            m->uv[2 * (4 * q + c)] = corner[c][0];
            m->uv[2 * (4 * q + c) + 1] = corner[c][1];
        }
        int tri[2][3] = {{0, 1, 2}, {0, 2, 3}};
        for (int t = 0; t < 2; t++)
            for (int c = 0; c < 3; c++) {
                m->faces[3 * (2 * q + t) + c] = quads[q][tri[t][c]];
                m->uv_faces[3 * (2 * q + t) + c] = 4 * q + tri[t][c];
            }
    }
    return m;
}

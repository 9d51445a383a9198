/* synth_mesh.h — the synthetic body's mesh while it is being built: closed shells (one per body
 * part), each a grid of rings around an axis with a pole at each end, which is also its UV chart
 * (u around, v along; the seam column and the poles carry extra UV entries).
 * Internal to subdiv/synth_*.c. */
#ifndef E3G_SYNTH_MESH_H
#define E3G_SYNTH_MESH_H

#include <stdint.h>

/* Which body part a shell is; used by skinning, labels and the shape components. */
typedef enum {
    E3G_SHELL_TORSO, E3G_SHELL_NECK, E3G_SHELL_HEAD, E3G_SHELL_ARM, E3G_SHELL_LEG,
    E3G_SHELL_FOOT, E3G_SHELL_PALM, E3G_SHELL_FINGER
} e3g_shell_kind;

typedef struct e3g_shell {
    e3g_shell_kind kind;
    int side;         /* 0 left / midline, 1 right */
    int finger;       /* E3G_FINGER_* for finger shells, else -1 */
    int nr, nu;       /* rings (0 and nr-1 are poles) and vertices around */
    int v0, nv;       /* vertex range */
    int f0, nf;       /* face range */
    int vt0, nvt;     /* UV range */
    double uv_w, uv_h; /* chart size before packing (metres of surface, times uv_scale) */
    double uv_scale;  /* texture-density weight of this chart (face charts get more) */
} e3g_shell;

typedef struct e3g_smesh {
    int nv, nf, nvt, nshells;
    int cap_v, cap_f, cap_vt, cap_s;
    double *v;       /* nv x 3 */
    double *axis;    /* nv x 3: the point on the shell's axis this vertex's ring is around */
    int32_t *ring;   /* nv: ring index within its shell */
    int32_t *col;    /* nv: index around (0 for poles) */
    int32_t *vshell; /* nv: shell id */
    int32_t *f;      /* nf x 3 */
    int32_t *ft;     /* nf x 3 */
    double *vt;      /* nvt x 2 */
    e3g_shell *shells;
} e3g_smesh;

/* Surface of a shell: position and axis point of vertex (ring k, column i); at the poles
 * (k = 0, k = nr - 1) it is called with i = 0 only. */
typedef void (*e3g_shell_fn)(const void *ctx, int k, int i, double pos[3], double axis[3]);

void e3g_smesh_init(e3g_smesh *m);
void e3g_smesh_free(e3g_smesh *m);
/* Appends a closed shell of nr rings x nu columns; oriented outward (signed volume > 0) and
 * its chart laid out in chart-local units (u in [0, uv_w], v in [0, uv_h]). Returns shell id. */
int e3g_smesh_add_shell(e3g_smesh *m, e3g_shell_kind kind, int side, int finger, int nr, int nu,
                        double uv_scale, e3g_shell_fn fn, const void *ctx);
/* Vertex index of (ring k, column i) of shell s. */
int e3g_smesh_vid(const e3g_smesh *m, int s, int k, int i);

/* Vertex adjacency (CSR): neighbours of vertex a are adj[off[a] .. off[a + 1]). Caller frees. */
void e3g_smesh_adjacency(const e3g_smesh *m, int32_t **off, int32_t **adj);

#endif

/* body.h — the parametric body model in the SMPL-X key layout, and LBS exactly as the reference
 * `smplx` Python package computes it. The same struct holds the official SMPL-X model and the
 * project's synthetic body; later stages cannot tell them apart except by vertex count.
 * All arrays are C order, double precision in memory. */
#ifndef E3G_BODY_H
#define E3G_BODY_H

#include "e3g.h"
#include "npy.h"

#define E3G_NJOINTS 55
#define E3G_NPOSE_FEAT 486 /* 54 joints x 9 */

/* Part labels (per vertex, per anchor). */
enum { E3G_PART_BODY = 0, E3G_PART_FACE = 1, E3G_PART_LHAND = 2, E3G_PART_RHAND = 3 };

extern const char *const e3g_joint_names[E3G_NJOINTS];
extern const int32_t e3g_smplx_parents[E3G_NJOINTS];

typedef struct e3g_body {
    int nv;                 /* vertices */
    int nf;                 /* triangles */
    int nvt;                /* UV coordinates */
    double *v_template;     /* nv x 3 */
    int32_t *faces;         /* nf x 3 (key "f") */
    double *vt;             /* nvt x 2 */
    int32_t *ft;            /* nf x 3 */
    int n_shapedirs;        /* last extent of shapedirs: 400 (300+100) or 20 (v1.0: 10+10) */
    int shape_space;        /* first expression column: 300, or 10 for v1.0 */
    double *shapedirs;      /* nv x 3 x n_shapedirs */
    double *posedirs;       /* nv x 3 x 486 */
    double *J_regressor;    /* 55 x nv, dense */
    double *weights;        /* nv x 55 */
    int32_t parents[E3G_NJOINTS]; /* from kintree_table row 0; parents[0] = -1 */
    double hands_components_l[45 * 45], hands_components_r[45 * 45]; /* rows are components */
    double hands_mean_l[45], hands_mean_r[45];
    int32_t *parts;         /* nv part labels; from "part_labels" if the file has it, else derived
                               from the skinning weights (see body.c) */
} e3g_body;

/* Loading validates keys, shapes, dtypes, index ranges, the kinematic tree and finite values;
 * unknown extra keys are ignored and object arrays are skipped (never unpickled). */
int e3g_body_load(const char *path, e3g_body **out, e3g_err *err);
int e3g_body_from_npz(const e3g_npz *z, e3g_body **out, e3g_err *err);
/* Writes the SMPL-X key layout (+ "part_labels"); float arrays as <f4 unless f64 is set. */
int e3g_body_save(const e3g_body *b, const char *path, int f64, e3g_err *err);
e3g_body *e3g_body_alloc(int nv, int nf, int nvt, int n_shapedirs, int shape_space);
void e3g_body_free(e3g_body *b);

/* Pose and shape parameters, as in the smplx package's forward(). */
typedef struct e3g_pose_params {
    double betas[300];
    int n_betas;            /* how many of betas are used (<= shape_space) */
    double expression[100];
    int n_expression;       /* <= n_shapedirs - shape_space */
    double global_orient[3];
    double body_pose[63];
    double jaw_pose[3], leye_pose[3], reye_pose[3];
    double left_hand_pose[45], right_hand_pose[45]; /* axis-angle, or PCA coefficients */
    int hand_pca;           /* 0: full 45-d axis-angle; n > 0: the first n entries are PCA coefs */
    int flat_hand_mean;     /* 1: do not add hands_mean */
    double transl[3];
} e3g_pose_params;

void e3g_pose_params_zero(e3g_pose_params *p);
/* The 123 numbers of the paper's code (smplx.json "params_123", dataset/scans.h): scale (ignored,
 * as the reference), transl 3, global_orient 3, body_pose 63, betas 10, left and right hand 12
 * PCA coefficients each, jaw 3, leye 3, reye 3, expression 10; hands_mean added. */
#define E3G_POSE_NPARAMS 123
void e3g_pose_params_from_123(const double v[E3G_POSE_NPARAMS], e3g_pose_params *p);
/* Reads the JSON layout documented in the README (missing keys mean zeros; wrong lengths are
 * errors naming the file and key). */
int e3g_pose_params_load_json(const char *path, e3g_pose_params *p, e3g_err *err);

/* Rodrigues as smplx's batch_rodrigues: angle = |r + 1e-8|, axis = r / angle. R row-major. */
void e3g_rodrigues(const double r[3], double R[9]);

/* full_pose (55 x 3 axis-angle) with PCA hands expanded and hands_mean added as smplx does. */
int e3g_body_full_pose(const e3g_body *b, const e3g_pose_params *p, double full_pose[165],
                       e3g_err *err);
/* v_shaped = v_template + shapedirs . [betas | expression]   (nv x 3) */
void e3g_body_shape(const e3g_body *b, const e3g_pose_params *p, double *v_shaped);
/* J = J_regressor . v_shaped   (55 x 3) */
void e3g_body_regress_joints(const e3g_body *b, const double *v_shaped, double *J);
/* Rigid chain: rot (55 x 9) and rest joints J (55 x 3) -> A (55 x 12, row-major 3x4, the
 * relative transforms with translation t - R J) and posed joints (55 x 3). */
void e3g_rigid_chain(const double *rot, const double *J, const int32_t *parents, double *A,
                     double *posed_joints);
/* The whole forward pass: vertices (nv x 3) and joints (55 x 3), transl added last. Either output
 * may be NULL. A (55 x 12) is written too when non-NULL, for posing other things (Gaussians). */
int e3g_body_lbs(const e3g_body *b, const e3g_pose_params *p, double *verts, double *joints,
                 double *A, e3g_err *err);

#endif

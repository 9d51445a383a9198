/* scans.h — the scans stage's library (e3g-scans): synthetic clothed subjects made from the body
 * model (scans_synth.c with scans_params.c, scans_layers.c, scans_paint.c), the THuman2.0-layout
 * reader (thuman.c), and what both write per subject into OUT/<id>/:
 *   mesh.obj + mesh.mtl (map_Kd texture.png), texture.png, smplx.json.
 * smplx.json holds the 123 numbers of the paper's code as named arrays in this order — scale (1),
 * transl (3), global_orient (3), body_pose (63), betas (10), left_hand_pose (12 PCA),
 * right_hand_pose (12 PCA), jaw_pose (3), leye_pose (3), reye_pose (3), expression (10) — and again
 * flat as "params_123", plus "hand_pca": 12 and "flat_hand_mean": false. Convention: those
 * parameters, posed by e3g_body_lbs with transl added last (scale 1), give the body under
 * mesh.obj; so synthetic subjects have transl 0 and normalised THuman2.0 scans transl
 * (0, 0.35, 0) (the normalisation's offset; the fit's own scale and transl are kept as
 * "source_scale" / "source_transl").
 * A novel pose (e3g-scans --pose P.json, synthetic subjects only) replaces the subject's pose and
 * keeps its identity: see e3g_scan_pose below. */
#ifndef E3G_SCANS_H
#define E3G_SCANS_H

#include "body.h"
#include "e3g.h"
#include "fsutil.h"
#include "mesh.h"

#define E3G_SCANS_NPARAMS E3G_POSE_NPARAMS /* 123 */
#define E3G_SCANS_HAND_PCA 12
#define E3G_SCANS_NBETAS 10
#define E3G_SCANS_NEXPR 10
/* The paper's normalisation of THuman2.0 scans: v' = (v - transl) / scale + (0, 0.35, 0). */
#define E3G_SCANS_Y_OFFSET 0.35

typedef struct e3g_scan_params {
    double scale, transl[3], global_orient[3], body_pose[63], betas[10];
    double left_hand_pose[12], right_hand_pose[12], jaw_pose[3], leye_pose[3], reye_pose[3];
    double expression[10];
    double source_scale, source_transl[3]; /* THuman2.0 fits; 1 and 0 for synthetic subjects */
} e3g_scan_params;

/* The 123 numbers in the order above. */
void e3g_scan_params_pack(const e3g_scan_params *p, double out[E3G_SCANS_NPARAMS]);
/* As body-model pose parameters (PCA hands, hands_mean added). */
void e3g_scan_params_to_pose(const e3g_scan_params *p, e3g_pose_params *pose);
int e3g_scan_params_write_json(const char *path, const char *id, const char *source,
                               const e3g_scan_params *p, e3g_err *err);

/* One subject in memory: the mesh (texture name ignored), its RGB texture (row 0 on top). */
typedef struct e3g_scan {
    e3g_mesh *mesh;
    float *rgb;
    int tex_w, tex_h;
    e3g_scan_params params;
} e3g_scan;

void e3g_scan_clear(e3g_scan *s);
/* Writes OUT/<id>/{texture.png, mesh.obj, mesh.mtl, smplx.json}, each atomically; on failure
 * removes what it wrote of this subject. */
int e3g_scan_write(const char *out_dir, const char *id, const char *source, const e3g_scan *s,
                   e3g_err *err);

/* ---- synthetic subjects ---- */

/* A novel pose for synthetic subjects, read from the pose JSON of `e3g-body pose` (README). It
 * replaces global_orient, body_pose, jaw_pose, leye_pose, reye_pose and transl always (a key P
 * lacks means zeros, as e3g-body pose reads it, so every subject stands exactly in P); each hand
 * and the expression only when P has the key (else the subject keeps its own). P's hands must be
 * 12 PCA coefficients ("hand_pca": 12, hands_mean added: flat_hand_mean absent or false), as
 * smplx.json stores them; 45-d axis-angle hands have no exact 12-PCA form and are refused, and so
 * are betas (the subject keeps its shape) and more than 10 expression coefficients. */
typedef struct e3g_scan_pose {
    double global_orient[3], body_pose[63], jaw_pose[3], leye_pose[3], reye_pose[3], transl[3];
    int has_left_hand, has_right_hand, has_expression;
    double left_hand_pose[12], right_hand_pose[12], expression[10]; /* zero-padded */
} e3g_scan_pose;

/* Errors name the file and the key. */
int e3g_scan_pose_load(const char *path, e3g_scan_pose *pose, e3g_err *err);
/* Puts the pose into p (see e3g_scan_pose); betas, scale and source_* are left alone. */
void e3g_scan_pose_apply(const e3g_scan_pose *pose, e3g_scan_params *p);

typedef struct e3g_synth_subject_opts {
    uint64_t seed;     /* [pipeline] seed */
    int texture_size;  /* atlas side in texels */
    const e3g_scan_pose *pose; /* NULL: the subject's own random pose */
} e3g_synth_subject_opts;

/* Subject `index` (id s%04d): deterministic in (seed, index, body), whatever the thread. With
 * o->pose the same subject (shape, look, texture.png byte for byte) in that pose: the clothing is
 * cut, sized and painted on the body in the subject's own pose, then moved onto the body in
 * o->pose (each clothing vertex over the same body vertex, at the same lift along the normal), and
 * a skirt hangs around the legs of o->pose with its own length and flare; so the OBJ differs only
 * in its vertex positions. params holds the parameters actually used. */
int e3g_synth_subject(const e3g_body *body, const e3g_synth_subject_opts *o, int index,
                      e3g_scan *out, e3g_err *err);

/* ---- THuman2.0 ---- */

/* The scan ids of a THuman2.0-layout folder: every sub-folder, sorted by name (e3g_list_dirs;
 * free with e3g_free_names). */
int e3g_thuman_list(const char *dir, char ***ids, int *n, e3g_err *err);
/* Loads DIR/<id>/<id>.obj, its texture (the .mtl's map_Kd, else material0.{jpeg,jpg,png} beside
 * the OBJ) and the SMPL-X fit (SMPLX_DIR/<id>/smplx_param.pkl, or DIR/<id>/smplx_param.pkl when
 * smplx_dir is NULL or ""), and normalises the vertices: (v - transl) / scale + (0, 0.35, 0). */
int e3g_thuman_load(const char *dir, const char *smplx_dir, const char *id, e3g_scan *out,
                    e3g_err *err);
/* Reads the fit's pickle into params (keys as THuman2.0: betas, global_orient, body_pose, transl,
 * left_hand_pose, right_hand_pose (12 PCA), jaw_pose, leye_pose, reye_pose, expression, scale). */
int e3g_thuman_read_fit(const char *pkl_path, e3g_scan_params *p, e3g_err *err);

#endif

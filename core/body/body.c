/* body.c — the body model in the SMPL-X key layout: allocation, loading with validation (official
 * SMPL-X files of both shapedirs conventions, or our own re-saved layout), saving, and the forward
 * pass (Rodrigues, blendshapes, joint regression, pose correctives, rigid chain, blending) done
 * exactly as the reference `smplx` package's lbs() does it, in double precision. Parameters come
 * from body_params.c; nothing here knows where a body came from. */
#include "body.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

const char *const e3g_joint_names[E3G_NJOINTS] = {
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist", "jaw", "left_eye_smplhf", "right_eye_smplhf",
    "left_index1", "left_index2", "left_index3", "left_middle1", "left_middle2", "left_middle3",
    "left_pinky1", "left_pinky2", "left_pinky3", "left_ring1", "left_ring2", "left_ring3",
    "left_thumb1", "left_thumb2", "left_thumb3",
    "right_index1", "right_index2", "right_index3", "right_middle1", "right_middle2",
    "right_middle3", "right_pinky1", "right_pinky2", "right_pinky3", "right_ring1", "right_ring2",
    "right_ring3", "right_thumb1", "right_thumb2", "right_thumb3",
};

const int32_t e3g_smplx_parents[E3G_NJOINTS] = {
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 15, 15, 15,
    20, 25, 26, 20, 28, 29, 20, 31, 32, 20, 34, 35, 20, 37, 38, /* left hand */
    21, 40, 41, 21, 43, 44, 21, 46, 47, 21, 49, 50, 21, 52, 53, /* right hand */
};

/* smplx's SMPLX class: 300 shape + 100 expression components; files with fewer than 400 columns
 * (the v1.0 layout, 20) have expression components at columns 10..19 (expr_start_idx = 10). */
#define SMPLX_SHAPE_SPACE 300
#define SMPLX_EXPR_SPACE 100
#define V10_SHAPE_SPACE 10
#define V10_EXPR_SPACE 10
#define WEIGHT_SUM_TOL 1e-3
#define WEIGHT_NEG_TOL 1e-6 /* float32 files may round a zero weight to a tiny negative */

/* ---------------------------------------------------------------- allocation */

e3g_body *e3g_body_alloc(int nv, int nf, int nvt, int n_shapedirs, int shape_space)
{
    e3g_body *b = e3g_calloc(1, sizeof *b);
    b->nv = nv;
    b->nf = nf;
    b->nvt = nvt;
    b->n_shapedirs = n_shapedirs;
    b->shape_space = shape_space;
    size_t v = (size_t)nv;
    b->v_template = e3g_calloc(v * 3, sizeof(double));
    b->faces = e3g_calloc((size_t)nf * 3, sizeof(int32_t));
    b->vt = e3g_calloc((size_t)nvt * 2, sizeof(double));
    b->ft = e3g_calloc((size_t)nf * 3, sizeof(int32_t));
    b->shapedirs = e3g_calloc(v * 3 * (size_t)n_shapedirs, sizeof(double));
    b->posedirs = e3g_calloc(v * 3 * E3G_NPOSE_FEAT, sizeof(double));
    b->J_regressor = e3g_calloc(E3G_NJOINTS * v, sizeof(double));
    b->weights = e3g_calloc(v * E3G_NJOINTS, sizeof(double));
    b->parts = e3g_calloc(v, sizeof(int32_t));
    memcpy(b->parents, e3g_smplx_parents, sizeof b->parents);
    return b;
}

void e3g_body_free(e3g_body *b)
{
    if (!b)
        return;
    free(b->v_template);
    free(b->faces);
    free(b->vt);
    free(b->ft);
    free(b->shapedirs);
    free(b->posedirs);
    free(b->J_regressor);
    free(b->weights);
    free(b->parts);
    free(b);
}

/* ---------------------------------------------------------------- loading */

/* Largest expression count the model supports, as smplx caps num_expression_coeffs (never
 * negative: shape_space <= n_shapedirs). */
static int max_expression(const e3g_body *b)
{
    int room = b->n_shapedirs - b->shape_space;
    int cap = b->n_shapedirs >= SMPLX_SHAPE_SPACE + SMPLX_EXPR_SPACE ? SMPLX_EXPR_SPACE
                                                                       : V10_EXPR_SPACE;
    return room < cap ? room : cap;
}

static int shape_space_for(int n_shapedirs)
{
    if (n_shapedirs >= SMPLX_SHAPE_SPACE + SMPLX_EXPR_SPACE)
        return SMPLX_SHAPE_SPACE;
    return n_shapedirs < V10_SHAPE_SPACE ? n_shapedirs : V10_SHAPE_SPACE;
}

static int check_finite(const char *path, const char *key, const double *x, size_t n,
                        e3g_err *err)
{
    for (size_t i = 0; i < n; i++)
        if (!isfinite(x[i]))
            return e3g_fail(err, "%s: key '%s': expected finite values, found %g at flat index %zu",
                            path, key, x[i], i);
    return 0;
}

static int check_indices(const char *path, const char *key, const int32_t *idx, int nf, int limit,
                         const char *what, e3g_err *err)
{
    for (int i = 0; i < nf * 3; i++)
        if (idx[i] < 0 || idx[i] >= limit)
            return e3g_fail(err, "%s: key '%s': expected %s indices in [0, %d), face %d has %d",
                            path, key, what, limit, i / 3, idx[i]);
    return 0;
}

/* One element of an integer-valued array of any dtype. Unsigned values beyond int64 come back
 * as INT64_MAX (only ever a "no parent" marker). Returns -1 for a non-whole float. */
static int array_int_at(const e3g_array *a, int64_t i, int64_t *v)
{
    const void *d = a->data;
    double f;
    switch (a->dtype) {
    case E3G_I4: *v = ((const int32_t *)d)[i]; return 0;
    case E3G_U4: *v = ((const uint32_t *)d)[i]; return 0;
    case E3G_I8: *v = ((const int64_t *)d)[i]; return 0;
    case E3G_U8: {
        uint64_t u = ((const uint64_t *)d)[i];
        *v = u > (uint64_t)INT64_MAX ? INT64_MAX : (int64_t)u;
        return 0;
    }
    case E3G_U1: *v = ((const uint8_t *)d)[i]; return 0;
    case E3G_B1: *v = ((const uint8_t *)d)[i] != 0; return 0;
    case E3G_F4: f = ((const float *)d)[i]; break;
    case E3G_F8: f = ((const double *)d)[i]; break;
    default: return -1;
    }
    if (!isfinite(f) || f != floor(f) || fabs(f) > 9e15)
        return -1;
    *v = (int64_t)f;
    return 0;
}

/* kintree_table (2,55), row 0 = parents. Real files mark the root's parent with a large number
 * (uint32 4294967295) or -1; either maps to -1. The rest must be the SMPL-X tree, listed so that
 * parent[i] < i, which the rigid chain relies on. */
static int load_parents(const e3g_npz *z, const char *path, int32_t parents[E3G_NJOINTS],
                        e3g_err *err)
{
    const char *key = "kintree_table";
    const e3g_array *a = e3g_npz_get(z, key);
    if (!a)
        return e3g_fail(err, "%s: key '%s': missing (expected an integer array of shape (2,%d))",
                        path, key, E3G_NJOINTS);
    if (a->ndim != 2 || a->shape[0] != 2 || a->shape[1] != E3G_NJOINTS)
        return e3g_fail(err, "%s: key '%s': expected shape (2,%d), got ndim %d", path, key,
                        E3G_NJOINTS, a->ndim);
    for (int i = 0; i < E3G_NJOINTS; i++) {
        int64_t p;
        if (array_int_at(a, i, &p) != 0)
            return e3g_fail(err, "%s: key '%s': expected integer parents, entry %d is not", path,
                            key, i);
        if (i == 0) {
            if (p >= 0 && p < 2147483647LL)
                return e3g_fail(err, "%s: key '%s': expected the root (joint 0) to have no parent "
                                "(-1 or 4294967295), got %lld", path, key, (long long)p);
            parents[0] = -1;
            continue;
        }
        if (p < 0 || p >= i)
            return e3g_fail(err, "%s: key '%s': expected parent[%d] in [0, %d) (a tree listed "
                            "root first), got %lld", path, key, i, i, (long long)p);
        parents[i] = (int32_t)p;
        if (parents[i] != e3g_smplx_parents[i])
            return e3g_fail(err, "%s: key '%s': expected the SMPL-X kinematic tree: joint %d "
                            "(%s) has parent %d, expected %d (%s)", path, key, i,
                            e3g_joint_names[i], parents[i], e3g_smplx_parents[i],
                            e3g_joint_names[e3g_smplx_parents[i]]);
    }
    return 0;
}

static int check_weights(const char *path, const double *w, int nv, e3g_err *err)
{
    for (int v = 0; v < nv; v++) {
        double s = 0;
        for (int j = 0; j < E3G_NJOINTS; j++) {
            double x = w[(size_t)v * E3G_NJOINTS + j];
            if (x < -WEIGHT_NEG_TOL)
                return e3g_fail(err, "%s: key 'weights': expected non-negative weights, vertex %d "
                                "joint %d has %g", path, v, j, x);
            s += x;
        }
        if (fabs(s - 1.0) > WEIGHT_SUM_TOL)
            return e3g_fail(err, "%s: key 'weights': expected each row to sum to 1 (within %g), "
                            "vertex %d sums to %.9g", path, WEIGHT_SUM_TOL, v, s);
    }
    return 0;
}

static int joint_part(int j)
{
    if (j == 20 || (j >= 25 && j <= 39))
        return E3G_PART_LHAND;
    if (j == 21 || (j >= 40 && j <= 54))
        return E3G_PART_RHAND;
    if (j == 15 || j == 22 || j == 23 || j == 24)
        return E3G_PART_FACE;
    return E3G_PART_BODY;
}

/* Part labels for files without "part_labels" (official SMPL-X files have none): each vertex takes
 * the part of the joint with its largest skinning weight (ties: the lowest joint index):
 * left_wrist (20) and the left finger joints 25..39 -> left hand; right_wrist (21) and 40..54 ->
 * right hand; head (15), jaw (22) and the eyes (23, 24) -> face; every other joint -> body. */
static void derive_parts(const double *w, int nv, int32_t *parts)
{
    for (int v = 0; v < nv; v++) {
        const double *row = w + (size_t)v * E3G_NJOINTS;
        int best = 0;
        for (int j = 1; j < E3G_NJOINTS; j++)
            if (row[j] > row[best])
                best = j;
        parts[v] = joint_part(best);
    }
}

static int load_parts(const e3g_npz *z, const char *path, e3g_body *b, e3g_err *err)
{
    b->parts = NULL;
    if (!e3g_npz_has(z, "part_labels")) {
        b->parts = e3g_malloc((size_t)b->nv * sizeof(int32_t));
        derive_parts(b->weights, b->nv, b->parts);
        return 0;
    }
    int64_t sh[1] = {b->nv};
    if (e3g_npz_get_i32(z, "part_labels", 1, sh, &b->parts, err) != 0)
        return -1;
    for (int v = 0; v < b->nv; v++)
        if (b->parts[v] < E3G_PART_BODY || b->parts[v] > E3G_PART_RHAND)
            return e3g_fail(err, "%s: key 'part_labels': expected labels 0..3 (body, face, left "
                            "hand, right hand), vertex %d has %d", path, v, b->parts[v]);
    return 0;
}

/* Fetches a (45,45) or (45) hand array into a fixed buffer. */
static int load_hand(const e3g_npz *z, const char *key, int ndim, double *dst, e3g_err *err)
{
    int64_t sh[2] = {45, 45};
    double *tmp = NULL;
    if (e3g_npz_get_f64(z, key, ndim, sh, &tmp, err) != 0)
        return -1;
    memcpy(dst, tmp, (ndim == 2 ? 45 * 45 : 45) * sizeof(double));
    free(tmp);
    return 0;
}

/* Fetches every array into b (sizes taken from v_template and f); shapes are checked by the
 * getters, values by validate(). */
static int load_arrays(const e3g_npz *z, const char *path, e3g_body *b, e3g_err *err)
{
    int64_t sh[3] = {-1, 3};
    if (e3g_npz_get_f64(z, "v_template", 2, sh, &b->v_template, err) != 0)
        return -1;
    b->nv = (int)sh[0];
    if (sh[0] < 1 || sh[0] > 100000000)
        return e3g_fail(err, "%s: key 'v_template': expected 1..1e8 vertices, got %lld", path,
                        (long long)sh[0]);
    int64_t nv = sh[0];
    sh[0] = -1, sh[1] = 3;
    if (e3g_npz_get_i32(z, "f", 2, sh, &b->faces, err) != 0)
        return -1;
    b->nf = (int)sh[0];
    if (b->nf < 1)
        return e3g_fail(err, "%s: key 'f': expected at least one face, got none", path);
    sh[0] = -1, sh[1] = 2;
    if (e3g_npz_get_f64(z, "vt", 2, sh, &b->vt, err) != 0)
        return -1;
    b->nvt = (int)sh[0];
    sh[0] = b->nf, sh[1] = 3;
    if (e3g_npz_get_i32(z, "ft", 2, sh, &b->ft, err) != 0)
        return -1;
    sh[0] = nv, sh[1] = 3, sh[2] = -1;
    if (e3g_npz_get_f64(z, "shapedirs", 3, sh, &b->shapedirs, err) != 0)
        return -1;
    b->n_shapedirs = (int)sh[2];
    b->shape_space = shape_space_for(b->n_shapedirs);
    sh[0] = nv, sh[1] = 3, sh[2] = E3G_NPOSE_FEAT;
    if (e3g_npz_get_f64(z, "posedirs", 3, sh, &b->posedirs, err) != 0)
        return -1;
    sh[0] = E3G_NJOINTS, sh[1] = nv;
    if (e3g_npz_get_f64(z, "J_regressor", 2, sh, &b->J_regressor, err) != 0)
        return -1;
    sh[0] = nv, sh[1] = E3G_NJOINTS;
    if (e3g_npz_get_f64(z, "weights", 2, sh, &b->weights, err) != 0)
        return -1;
    if (load_parents(z, path, b->parents, err) != 0)
        return -1;
    if (load_hand(z, "hands_componentsl", 2, b->hands_components_l, err) != 0 ||
        load_hand(z, "hands_componentsr", 2, b->hands_components_r, err) != 0 ||
        load_hand(z, "hands_meanl", 1, b->hands_mean_l, err) != 0 ||
        load_hand(z, "hands_meanr", 1, b->hands_mean_r, err) != 0)
        return -1;
    return 0;
}

static int validate(const char *path, const e3g_body *b, e3g_err *err)
{
    size_t v3 = (size_t)b->nv * 3, vj = (size_t)b->nv * E3G_NJOINTS;
    if (check_indices(path, "f", b->faces, b->nf, b->nv, "vertex", err) != 0 ||
        check_indices(path, "ft", b->ft, b->nf, b->nvt, "UV", err) != 0)
        return -1;
    if (check_finite(path, "v_template", b->v_template, v3, err) != 0 ||
        check_finite(path, "vt", b->vt, (size_t)b->nvt * 2, err) != 0 ||
        check_finite(path, "shapedirs", b->shapedirs, v3 * (size_t)b->n_shapedirs, err) != 0 ||
        check_finite(path, "posedirs", b->posedirs, v3 * E3G_NPOSE_FEAT, err) != 0 ||
        check_finite(path, "J_regressor", b->J_regressor, vj, err) != 0 ||
        check_finite(path, "weights", b->weights, vj, err) != 0 ||
        check_finite(path, "hands_componentsl", b->hands_components_l, 45 * 45, err) != 0 ||
        check_finite(path, "hands_componentsr", b->hands_components_r, 45 * 45, err) != 0 ||
        check_finite(path, "hands_meanl", b->hands_mean_l, 45, err) != 0 ||
        check_finite(path, "hands_meanr", b->hands_mean_r, 45, err) != 0)
        return -1;
    return check_weights(path, b->weights, b->nv, err);
}

int e3g_body_from_npz(const e3g_npz *z, e3g_body **out, e3g_err *err)
{
    const char *path = z->path[0] ? z->path : "<body model>";
    *out = NULL;
    e3g_body *b = e3g_calloc(1, sizeof *b);
    if (load_arrays(z, path, b, err) != 0 || validate(path, b, err) != 0 ||
        load_parts(z, path, b, err) != 0) {
        e3g_body_free(b);
        return -1;
    }
    *out = b;
    return 0;
}

int e3g_body_load(const char *path, e3g_body **out, e3g_err *err)
{
    e3g_npz *z = NULL;
    *out = NULL;
    if (e3g_npz_load(path, &z, err) != 0)
        return -1;
    int rc = e3g_body_from_npz(z, out, err);
    e3g_npz_free(z);
    return rc;
}

/* ---------------------------------------------------------------- saving */

int e3g_body_save(const e3g_body *b, const char *path, int f64, e3g_err *err)
{
    e3g_dtype ft = f64 ? E3G_F8 : E3G_F4;
    e3g_npz *z = e3g_npz_new();
    int64_t nv = b->nv, nf = b->nf, nvt = b->nvt;
    e3g_npz_add_f64(z, "v_template", ft, b->v_template, 2, (int64_t[]){nv, 3});
    e3g_npz_add_i32(z, "f", b->faces, 2, (int64_t[]){nf, 3});
    e3g_npz_add_f64(z, "vt", ft, b->vt, 2, (int64_t[]){nvt, 2});
    e3g_npz_add_i32(z, "ft", b->ft, 2, (int64_t[]){nf, 3});
    e3g_npz_add_f64(z, "shapedirs", ft, b->shapedirs, 3, (int64_t[]){nv, 3, b->n_shapedirs});
    e3g_npz_add_f64(z, "posedirs", ft, b->posedirs, 3, (int64_t[]){nv, 3, E3G_NPOSE_FEAT});
    e3g_npz_add_f64(z, "J_regressor", ft, b->J_regressor, 2, (int64_t[]){E3G_NJOINTS, nv});
    e3g_npz_add_f64(z, "weights", ft, b->weights, 2, (int64_t[]){nv, E3G_NJOINTS});
    /* Row 0 parents (root -1 as int32; real SMPL-X writes uint32 4294967295, the loader takes
     * both), row 1 the joint ids, as in the official files. */
    int32_t kintree[2 * E3G_NJOINTS];
    for (int j = 0; j < E3G_NJOINTS; j++) {
        kintree[j] = b->parents[j];
        kintree[E3G_NJOINTS + j] = j;
    }
    e3g_npz_add_i32(z, "kintree_table", kintree, 2, (int64_t[]){2, E3G_NJOINTS});
    e3g_npz_add_f64(z, "hands_componentsl", ft, b->hands_components_l, 2, (int64_t[]){45, 45});
    e3g_npz_add_f64(z, "hands_componentsr", ft, b->hands_components_r, 2, (int64_t[]){45, 45});
    e3g_npz_add_f64(z, "hands_meanl", ft, b->hands_mean_l, 1, (int64_t[]){45});
    e3g_npz_add_f64(z, "hands_meanr", ft, b->hands_mean_r, 1, (int64_t[]){45});
    e3g_npz_add_i32(z, "part_labels", b->parts, 1, (int64_t[]){nv});
    int rc = e3g_npz_save(z, path, 1, err);
    e3g_npz_free(z);
    return rc;
}

/* ---------------------------------------------------------------- forward pass */

void e3g_rodrigues(const double r[3], double R[9])
{
    /* smplx: angle = norm(r + 1e-8) (the epsilon added to every component), dir = r / angle. */
    double e0 = r[0] + 1e-8, e1 = r[1] + 1e-8, e2 = r[2] + 1e-8;
    double angle = sqrt(e0 * e0 + e1 * e1 + e2 * e2);
    double x = r[0] / angle, y = r[1] / angle, z = r[2] / angle;
    double s = sin(angle), c1 = 1.0 - cos(angle);
    double K[9] = {0, -z, y, z, 0, -x, -y, x, 0};
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            double kk = 0;
            for (int k = 0; k < 3; k++)
                kk += K[i * 3 + k] * K[k * 3 + j];
            R[i * 3 + j] = (i == j ? 1.0 : 0.0) + s * K[i * 3 + j] + c1 * kk;
        }
}

/* Left or right hand: PCA coefficients times the first n component rows, or the 45 axis-angle
 * values; then hands_mean unless flat (smplx adds its pose_mean in both modes). */
static void hand_pose(const double *in, int n_pca, const double *components, const double *mean,
                      int flat, double out[45])
{
    for (int k = 0; k < 45; k++) {
        double x = 0;
        if (n_pca > 0)
            for (int i = 0; i < n_pca; i++)
                x += in[i] * components[i * 45 + k];
        else
            x = in[k];
        out[k] = flat ? x : x + mean[k];
    }
}

int e3g_body_full_pose(const e3g_body *b, const e3g_pose_params *p, double full_pose[165],
                       e3g_err *err)
{
    if (p->hand_pca < 0 || p->hand_pca > 45)
        return e3g_fail(err, "pose parameters: hand_pca: expected 0 (full axis-angle) or 1..45 "
                        "PCA components, got %d", p->hand_pca);
    memcpy(full_pose + 0, p->global_orient, 3 * sizeof(double));
    memcpy(full_pose + 3, p->body_pose, 63 * sizeof(double));
    memcpy(full_pose + 66, p->jaw_pose, 3 * sizeof(double));
    memcpy(full_pose + 69, p->leye_pose, 3 * sizeof(double));
    memcpy(full_pose + 72, p->reye_pose, 3 * sizeof(double));
    hand_pose(p->left_hand_pose, p->hand_pca, b->hands_components_l, b->hands_mean_l,
              p->flat_hand_mean, full_pose + 75);
    hand_pose(p->right_hand_pose, p->hand_pca, b->hands_components_r, b->hands_mean_r,
              p->flat_hand_mean, full_pose + 120);
    return 0;
}

void e3g_body_shape(const e3g_body *b, const e3g_pose_params *p, double *v_shaped)
{
    /* Clamped defensively: this returns void; e3g_body_lbs rejects out-of-range counts. */
    int nb = p->n_betas < 0 ? 0 : p->n_betas > b->shape_space ? b->shape_space : p->n_betas;
    int ne = p->n_expression < 0 ? 0 : p->n_expression;
    if (ne > max_expression(b))
        ne = max_expression(b);
    if (nb > 300)
        nb = 300;
    size_t S = (size_t)b->n_shapedirs;
    for (size_t i = 0; i < (size_t)b->nv * 3; i++) {
        const double *dirs = b->shapedirs + i * S;
        double off = 0;
        for (int k = 0; k < nb; k++)
            off += dirs[k] * p->betas[k];
        for (int k = 0; k < ne; k++)
            off += dirs[b->shape_space + k] * p->expression[k];
        v_shaped[i] = b->v_template[i] + off;
    }
}

void e3g_body_regress_joints(const e3g_body *b, const double *v_shaped, double *J)
{
    for (int j = 0; j < E3G_NJOINTS; j++) {
        const double *row = b->J_regressor + (size_t)j * b->nv;
        double s[3] = {0, 0, 0};
        for (int v = 0; v < b->nv; v++) {
            if (row[v] == 0.0)
                continue;
            for (int c = 0; c < 3; c++)
                s[c] += row[v] * v_shaped[(size_t)v * 3 + c];
        }
        memcpy(J + j * 3, s, sizeof s);
    }
}

/* out = a . b for 3x4 rigid transforms (implicit last row 0 0 0 1). */
static void compose(const double a[12], const double b[12], double out[12])
{
    for (int r = 0; r < 3; r++) {
        const double *ar = a + r * 4;
        for (int c = 0; c < 4; c++)
            out[r * 4 + c] = ar[0] * b[c] + ar[1] * b[4 + c] + ar[2] * b[8 + c] +
                             (c == 3 ? ar[3] : 0.0);
    }
}

void e3g_rigid_chain(const double *rot, const double *J, const int32_t *parents, double *A,
                     double *posed_joints)
{
    /* World transform of each joint: G_i = G_parent . [R_i | J_i - J_parent] (the root's local
     * translation is J_0 itself); parents[i] < i, so every parent is ready before its child. */
    double G[E3G_NJOINTS][12];
    for (int i = 0; i < E3G_NJOINTS; i++) {
        int p = parents[i];
        double L[12];
        for (int r = 0; r < 3; r++) {
            memcpy(L + r * 4, rot + i * 9 + r * 3, 3 * sizeof(double));
            L[r * 4 + 3] = p < 0 ? J[i * 3 + r] : J[i * 3 + r] - J[p * 3 + r];
        }
        if (p < 0)
            memcpy(G[i], L, sizeof L);
        else
            compose(G[p], L, G[i]);
    }
    /* A_i = G_i with translation t_i - R_i J_i: the motion of a rest-pose point bound to i. */
    for (int i = 0; i < E3G_NJOINTS; i++) {
        const double *Ji = J + i * 3;
        for (int r = 0; r < 3; r++) {
            const double *g = G[i] + r * 4;
            if (posed_joints)
                posed_joints[i * 3 + r] = g[3];
            if (A) {
                memcpy(A + i * 12 + r * 4, g, 3 * sizeof(double));
                A[i * 12 + r * 4 + 3] = g[3] - (g[0] * Ji[0] + g[1] * Ji[1] + g[2] * Ji[2]);
            }
        }
    }
}

/* v_posed = v_shaped + posedirs . pose_feature, in place. */
static void add_pose_offsets(const e3g_body *b, const double *pf, double *v)
{
    int any = 0;
    for (int k = 0; k < E3G_NPOSE_FEAT; k++)
        any |= pf[k] != 0.0;
    if (!any)
        return;
    for (size_t i = 0; i < (size_t)b->nv * 3; i++) {
        const double *dirs = b->posedirs + i * E3G_NPOSE_FEAT;
        double off = 0;
        for (int k = 0; k < E3G_NPOSE_FEAT; k++)
            off += dirs[k] * pf[k];
        v[i] += off;
    }
}

/* v = (sum_j w_vj A_j) . [v_posed; 1] + transl, per vertex. */
static void blend(const e3g_body *b, const double *A, const double *vp, const double transl[3],
                  double *out)
{
    for (int v = 0; v < b->nv; v++) {
        const double *w = b->weights + (size_t)v * E3G_NJOINTS;
        double T[12] = {0};
        for (int j = 0; j < E3G_NJOINTS; j++) {
            if (w[j] == 0.0)
                continue;
            for (int k = 0; k < 12; k++)
                T[k] += w[j] * A[j * 12 + k];
        }
        const double *x = vp + (size_t)v * 3;
        for (int r = 0; r < 3; r++)
            out[(size_t)v * 3 + r] =
                T[r * 4] * x[0] + T[r * 4 + 1] * x[1] + T[r * 4 + 2] * x[2] + T[r * 4 + 3] +
                transl[r];
    }
}

static int check_counts(const e3g_body *b, const e3g_pose_params *p, e3g_err *err)
{
    if (p->n_betas < 0 || p->n_betas > b->shape_space || p->n_betas > 300)
        return e3g_fail(err, "pose parameters: betas: expected at most %d values (the model's "
                        "shape components), got %d", b->shape_space, p->n_betas);
    int me = max_expression(b);
    if (p->n_expression < 0 || p->n_expression > me)
        return e3g_fail(err, "pose parameters: expression: expected at most %d values (the "
                        "model's expression components), got %d", me, p->n_expression);
    return 0;
}

int e3g_body_lbs(const e3g_body *b, const e3g_pose_params *p, double *verts, double *joints,
                 double *A, e3g_err *err)
{
    double full_pose[165], rot[E3G_NJOINTS * 9], J[E3G_NJOINTS * 3], pf[E3G_NPOSE_FEAT];
    double Aw[E3G_NJOINTS * 12], pj[E3G_NJOINTS * 3];
    if (check_counts(b, p, err) != 0 || e3g_body_full_pose(b, p, full_pose, err) != 0)
        return -1;
    for (int j = 0; j < E3G_NJOINTS; j++)
        e3g_rodrigues(full_pose + j * 3, rot + j * 9);
    /* pose_feature: (R_j - I) for joints 1..54, each 3x3 flattened row-major. */
    for (int j = 1; j < E3G_NJOINTS; j++)
        for (int k = 0; k < 9; k++)
            pf[(j - 1) * 9 + k] = rot[j * 9 + k] - (k % 4 == 0 ? 1.0 : 0.0);

    double *vp = e3g_malloc((size_t)b->nv * 3 * sizeof(double));
    e3g_body_shape(b, p, vp);
    e3g_body_regress_joints(b, vp, J);
    add_pose_offsets(b, pf, vp);
    e3g_rigid_chain(rot, J, b->parents, Aw, pj);
    if (verts)
        blend(b, Aw, vp, p->transl, verts);
    if (joints)
        for (int j = 0; j < E3G_NJOINTS * 3; j++)
            joints[j] = pj[j] + p->transl[j % 3];
    if (A)
        memcpy(A, Aw, sizeof Aw);
    free(vp);
    return 0;
}

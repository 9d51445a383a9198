/* deform.c — the part-aware deformation of decoded Gaussians (deform.h): the canonical side (A0^-1,
 * P0), a target pose (A with transl, c_g = S + P - P0), the per-Gaussian forward (x_d, R) and its
 * analytic backward to x_c (also through the volume weights of body Gaussians) and r, and the
 * covariance R diag(s^2) R^T with its backward. Double arithmetic, float32 results, fixed-chunk
 * parallel loops (bit-identical for any thread count). It does not compute base scales (scales.c)
 * or give gradients to the pose, shape or the template. */
#include "deform.h"
#include "deform_internal.h"

#include "threads.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define NJ E3G_NJOINTS
#define CHUNK 1024                /* Gaussians per parallel chunk */
#define RODRIGUES_TAYLOR 0.05     /* |r| below which the Rodrigues coefficients use series */

struct e3g_deformer {
    const e3g_body *body;
    const e3g_dense *dense;
    const e3g_skin_volume *vol;
    int64_t n;
    double A0inv[NJ * 12];        /* 3x4 row-major: the inverse of each canonical transform */
    double *P0;                   /* n x 3 canonical pose correctives, NULL when all zero */
};

/* ---------------------------------------------------------------- small linear algebra */

/* out = a b, 3x3 row-major. */
static void mat3_mul(const double a[9], const double b[9], double out[9])
{
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            out[i * 3 + j] = a[i * 3] * b[j] + a[i * 3 + 1] * b[3 + j] + a[i * 3 + 2] * b[6 + j];
}

/* out = a^T b. */
static void mat3_tmul(const double a[9], const double b[9], double out[9])
{
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            out[i * 3 + j] = a[i] * b[j] + a[3 + i] * b[3 + j] + a[6 + i] * b[6 + j];
}

/* out = a b^T. */
static void mat3_mult(const double a[9], const double b[9], double out[9])
{
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            out[i * 3 + j] = a[i * 3] * b[j * 3] + a[i * 3 + 1] * b[j * 3 + 1] +
                             a[i * 3 + 2] * b[j * 3 + 2];
}

/* The 3x3 part of a 3x4 row-major transform. */
static void affine_linear(const double A[12], double L[9])
{
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            L[i * 3 + j] = A[i * 4 + j];
}

/* y = A [x; 1] for a 3x4 transform. */
static void affine_apply(const double A[12], const double x[3], double y[3])
{
    for (int i = 0; i < 3; i++)
        y[i] = A[i * 4] * x[0] + A[i * 4 + 1] * x[1] + A[i * 4 + 2] * x[2] + A[i * 4 + 3];
}

/* The inverse of [L | t; 0 0 0 1] (general, by cofactors). Returns -1 for a singular L. */
static int affine_inverse(const double A[12], double out[12])
{
    double a = A[0], b = A[1], c = A[2], d = A[4], e = A[5], f = A[6], g = A[8], h = A[9],
           k = A[10];
    double c00 = e * k - f * h, c01 = -(d * k - f * g), c02 = d * h - e * g;
    double det = a * c00 + b * c01 + c * c02;
    if (!(fabs(det) > 1e-300) || !isfinite(det))
        return -1;
    double inv[9] = {c00, -(b * k - c * h), b * f - c * e,
                     c01, a * k - c * g, -(a * f - c * d),
                     c02, -(a * h - b * g), a * e - b * d};
    for (int i = 0; i < 9; i++)
        inv[i] /= det;
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++)
            out[i * 4 + j] = inv[i * 3 + j];
        out[i * 4 + 3] = -(inv[i * 3] * A[3] + inv[i * 3 + 1] * A[7] + inv[i * 3 + 2] * A[11]);
    }
    return 0;
}

/* sum_j w_j A_j over the joints with a non-zero weight, in joint order. */
static void blend(const double *A, const double w[NJ], double out[12])
{
    memset(out, 0, 12 * sizeof *out);
    for (int j = 0; j < NJ; j++) {
        if (w[j] == 0.0)
            continue;
        const double *a = A + j * 12;
        for (int e = 0; e < 12; e++)
            out[e] += w[j] * a[e];
    }
}

/* ---------------------------------------------------------------- Rodrigues */

/* a = sin t / t, b = (1 - cos t) / t^2 and ca = (da/dt) / t, cb = (db/dt) / t from t^2. */
static void rodrigues_coeffs(double t2, double *a, double *b, double *ca, double *cb)
{
    double t = sqrt(t2);
    if (t < RODRIGUES_TAYLOR) {
        /* Series to t^6; the next terms are below 1e-18 here. */
        *a = 1 - t2 / 6 * (1 - t2 / 20 * (1 - t2 / 42));
        *b = 0.5 - t2 / 24 * (1 - t2 / 30 * (1 - t2 / 56));
        *ca = -1.0 / 3 + t2 * (1.0 / 30 - t2 * (1.0 / 840 - t2 / 45360));
        *cb = -1.0 / 12 + t2 * (1.0 / 180 - t2 * (1.0 / 6720 - t2 / 453600));
        return;
    }
    double s = sin(t), c = cos(t);
    *a = s / t;
    *b = (1 - c) / t2;
    *ca = (t * c - s) / (t2 * t);
    *cb = (t * s - 2 * (1 - c)) / (t2 * t2);
}

void e3g_deform_rodrigues(const double r[3], double Q[9], double *dQ)
{
    double a, b, ca, cb;
    rodrigues_coeffs(r[0] * r[0] + r[1] * r[1] + r[2] * r[2], &a, &b, &ca, &cb);
    double K[9] = {0, -r[2], r[1], r[2], 0, -r[0], -r[1], r[0], 0}, K2[9];
    mat3_mul(K, K, K2);
    for (int e = 0; e < 9; e++)
        Q[e] = (e % 4 == 0 ? 1.0 : 0.0) + a * K[e] + b * K2[e];
    if (!dQ)
        return;
    for (int m = 0; m < 3; m++) {
        /* E = d K / d r_m = [e_m]x; d(K^2)/d r_m = E K + K E. */
        double E[9] = {0}, EK[9], KE[9];
        int p = (m + 1) % 3, q = (m + 2) % 3;
        E[q * 3 + p] = 1;
        E[p * 3 + q] = -1;
        mat3_mul(E, K, EK);
        mat3_mul(K, E, KE);
        for (int e = 0; e < 9; e++)
            dQ[e * 3 + m] = ca * r[m] * K[e] + a * E[e] + cb * r[m] * K2[e] +
                            b * (EK[e] + KE[e]);
    }
}

/* ---------------------------------------------------------------- poses */

/* pose_feature (R_j - I for joints 1..54, row-major) of p, as body.c computes it for vertices.
 * Returns whether any entry is non-zero, or -1 on an error. */
static int pose_feature(const e3g_body *b, const e3g_pose_params *p, double pf[E3G_NPOSE_FEAT],
                        e3g_err *err)
{
    double full[165], rot[9];
    if (e3g_body_full_pose(b, p, full, err) != 0)
        return -1;
    int any = 0;
    for (int j = 1; j < NJ; j++) {
        e3g_rodrigues(full + j * 3, rot);
        for (int k = 0; k < 9; k++) {
            double x = rot[k] - (k % 4 == 0 ? 1.0 : 0.0);
            pf[(j - 1) * 9 + k] = x;
            any |= x != 0.0;
        }
    }
    return any;
}

/* The target joint transforms with transl added to their translation column, as the reference's
 * SMPL-X layer returns them. */
static int joint_transforms(const e3g_body *b, const e3g_pose_params *p, double A[NJ * 12],
                            e3g_err *err)
{
    if (e3g_body_lbs(b, p, NULL, NULL, A, err) != 0)
        return -1;
    for (int j = 0; j < NJ; j++)
        for (int r = 0; r < 3; r++)
            A[j * 12 + r * 4 + 3] += p->transl[r];
    return 0;
}

static int check_field(const char *what, const char *field, const double *x, int n, e3g_err *err)
{
    for (int i = 0; i < n; i++)
        if (!isfinite(x[i]))
            return e3g_fail(err, "%s: pose parameters: %s[%d] is %g, expected a finite value",
                            what, field, i, x[i]);
    return 0;
}

static int check_params(const char *what, const e3g_pose_params *p, e3g_err *err)
{
    int nb = p->n_betas < 0 ? 0 : p->n_betas > 300 ? 300 : p->n_betas;
    int ne = p->n_expression < 0 ? 0 : p->n_expression > 100 ? 100 : p->n_expression;
    int nh = p->hand_pca > 0 && p->hand_pca <= 45 ? p->hand_pca : 45;
    if (check_field(what, "betas", p->betas, nb, err) ||
        check_field(what, "expression", p->expression, ne, err) ||
        check_field(what, "global_orient", p->global_orient, 3, err) ||
        check_field(what, "body_pose", p->body_pose, 63, err) ||
        check_field(what, "jaw_pose", p->jaw_pose, 3, err) ||
        check_field(what, "leye_pose", p->leye_pose, 3, err) ||
        check_field(what, "reye_pose", p->reye_pose, 3, err) ||
        check_field(what, "left_hand_pose", p->left_hand_pose, nh, err) ||
        check_field(what, "right_hand_pose", p->right_hand_pose, nh, err) ||
        check_field(what, "transl", p->transl, 3, err))
        return -1;
    return 0;
}

/* Per-triangle offsets: out = sign_s * shapedirs . coef + posedirs . pf - P0 (each term only
 * where given). */
typedef struct offset_job {
    const e3g_dense *dense;
    const double *coef;           /* K, or NULL */
    const double *pf;             /* 486, or NULL */
    const double *P0;             /* n x 3, or NULL */
    double *out;
} offset_job;

static void offset_chunk(void *ctx, int64_t begin, int64_t end, int64_t chunk)
{
    (void)chunk;
    const offset_job *J = ctx;
    const e3g_dense *d = J->dense;
    int K = d->num_betas + d->num_expression;
    for (int64_t g = begin; g < end; g++)
        for (int c = 0; c < 3; c++) {
            double s = 0;
            if (J->coef) {
                const float *sd = d->anchor_shapedirs + (g * 3 + c) * K;
                for (int k = 0; k < K; k++)
                    s += (double)sd[k] * J->coef[k];
            }
            if (J->pf) {
                const float *pd = d->anchor_posedirs + (g * 3 + c) * E3G_NPOSE_FEAT;
                double q = 0;
                for (int k = 0; k < E3G_NPOSE_FEAT; k++)
                    q += (double)pd[k] * J->pf[k];
                s += q;
            }
            if (J->P0)
                s -= J->P0[g * 3 + c];
            J->out[g * 3 + c] = s;
        }
}

/* ---------------------------------------------------------------- the deformer */

e3g_deformer *e3g_deformer_new(const e3g_body *body, const e3g_dense *dense,
                               const e3g_skin_volume *vol, const e3g_pose_params *canonical,
                               e3g_err *err)
{
    const char *what = "deformer";
    if (!body || !dense || !vol) {
        e3g_fail(err, "%s: expected a body model, a dense template and a skinning volume", what);
        return NULL;
    }
    if (dense->nf < 1 || !dense->anchor_position || !dense->anchor_frame ||
        !dense->anchor_part || !dense->anchor_weights || !dense->anchor_shapedirs) {
        e3g_fail(err, "%s: dense template: expected anchors (anchor_position, anchor_frame, "
                 "anchor_part, anchor_weights, anchor_shapedirs) for %d triangles", what,
                 dense->nf);
        return NULL;
    }
    if (dense->has_posedirs && !dense->anchor_posedirs) {
        e3g_fail(err, "%s: dense template: has_posedirs set but anchor_posedirs missing", what);
        return NULL;
    }
    int max_expr = body->n_shapedirs - body->shape_space;
    if (dense->num_betas < 0 || dense->num_betas > body->shape_space ||
        dense->num_expression < 0 || dense->num_expression > max_expr) {
        e3g_fail(err, "%s: dense template: K split num_betas %d + num_expression %d does not fit "
                 "the body (at most %d shape and %d expression components)", what,
                 dense->num_betas, dense->num_expression, body->shape_space, max_expr);
        return NULL;
    }
    for (int j = 0; j < NJ; j++)
        if (dense->parents[j] != body->parents[j]) {
            e3g_fail(err, "%s: dense template: kintree_parents[%d] = %d, the body has %d", what,
                     j, dense->parents[j], body->parents[j]);
            return NULL;
        }
    for (int64_t g = 0; g < dense->nf; g++)
        if (dense->anchor_part[g] < E3G_PART_BODY || dense->anchor_part[g] > E3G_PART_RHAND) {
            e3g_fail(err, "%s: dense template: anchor_part[%lld] = %d, expected 0..3", what,
                     (long long)g, dense->anchor_part[g]);
            return NULL;
        }

    e3g_pose_params zero;
    if (!canonical) {
        /* The zero pose proper: flat hands (hands_mean not added), so A0 = [I | 0], P0 = 0. */
        e3g_pose_params_zero(&zero);
        zero.flat_hand_mean = 1;
        canonical = &zero;
    }
    double A0[NJ * 12], pf[E3G_NPOSE_FEAT];
    if (check_params("deformer: canonical pose", canonical, err) != 0)
        return NULL;
    int any = joint_transforms(body, canonical, A0, err) != 0
                  ? -1 : pose_feature(body, canonical, pf, err);
    if (any < 0) {
        e3g_failwrap(err, "%s: canonical pose", what);
        return NULL;
    }
    e3g_deformer *d = e3g_calloc(1, sizeof *d);
    d->body = body;
    d->dense = dense;
    d->vol = vol;
    d->n = dense->nf;
    for (int j = 0; j < NJ; j++)
        if (affine_inverse(A0 + j * 12, d->A0inv + j * 12) != 0) {
            e3g_fail(err, "%s: canonical pose: joint %d (%s) has a singular transform", what, j,
                     e3g_joint_names[j]);
            free(d);
            return NULL;
        }
    if (any && dense->anchor_posedirs) {
        d->P0 = e3g_malloc((size_t)d->n * 3 * sizeof(double));
        offset_job J = {dense, NULL, pf, NULL, d->P0};
        e3g_parallel_for(d->n, CHUNK, offset_chunk, &J);
    }
    return d;
}

void e3g_deformer_free(e3g_deformer *d)
{
    if (!d)
        return;
    free(d->P0);
    free(d);
}

int64_t e3g_deformer_count(const e3g_deformer *d) { return d->n; }

const double *e3g_deformer_canonical_inverse(const e3g_deformer *d) { return d->A0inv; }

int e3g_deform_pose_prepare(const e3g_deformer *d, const e3g_pose_params *p,
                            e3g_deform_pose *out, e3g_err *err)
{
    const e3g_dense *dn = d->dense;
    double pf[E3G_NPOSE_FEAT], A[NJ * 12];
    out->n = 0;
    out->offset = NULL;
    if (check_params("deform pose", p, err) != 0)
        return -1;
    int any = joint_transforms(d->body, p, A, err) != 0 ? -1 : pose_feature(d->body, p, pf, err);
    if (any < 0)
        return e3g_failwrap(err, "deform pose");
    /* [betas | expression] as far as the template keeps columns; absent values are zeros. */
    int K = dn->num_betas + dn->num_expression;
    double *coef = e3g_calloc((size_t)K + 1, sizeof *coef);
    for (int k = 0; k < dn->num_betas && k < p->n_betas; k++)
        coef[k] = p->betas[k];
    for (int k = 0; k < dn->num_expression && k < p->n_expression; k++)
        coef[dn->num_betas + k] = p->expression[k];
    memcpy(out->A, A, sizeof A);
    out->n = d->n;
    out->offset = e3g_malloc((size_t)d->n * 3 * sizeof(double));
    offset_job J = {dn, coef, any && dn->anchor_posedirs ? pf : NULL, d->P0, out->offset};
    e3g_parallel_for(d->n, CHUNK, offset_chunk, &J);
    free(coef);
    return 0;
}

void e3g_deform_pose_release(e3g_deform_pose *p)
{
    if (!p)
        return;
    free(p->offset);
    p->offset = NULL;
    p->n = 0;
}

/* ---------------------------------------------------------------- one Gaussian */

/* The forward quantities of Gaussian g that the backward needs again. */
typedef struct fwd {
    double w[NJ];
    double jac[3 * NJ];           /* d w / d x_c for body Gaussians (when asked for) */
    int body;
    double Tinv[12], T[12];
    double xs[3];
    double Ti3[9], T3[9], M[9], R0[9];
} fwd;

static void forward_common(const e3g_deformer *d, const e3g_deform_pose *p, int64_t g,
                           const double xc[3], int want_jac, fwd *f)
{
    const e3g_dense *dn = d->dense;
    f->body = dn->anchor_part[g] == E3G_PART_BODY;
    if (f->body && want_jac)
        e3g_skin_volume_sample_grad(d->vol, xc, f->w, f->jac);
    else if (f->body)
        e3g_skin_volume_sample(d->vol, xc, f->w);
    else
        memcpy(f->w, dn->anchor_weights + g * NJ, sizeof f->w);
    blend(d->A0inv, f->w, f->Tinv);
    blend(p->A, f->w, f->T);
    affine_apply(f->Tinv, xc, f->xs);
    for (int c = 0; c < 3; c++)
        f->xs[c] += p->offset[g * 3 + c];
    affine_linear(f->Tinv, f->Ti3);
    affine_linear(f->T, f->T3);
    mat3_mul(f->T3, f->Ti3, f->M);
    /* R0: the anchor frame's rows (tangent, bitangent, normal) as columns. */
    const double *fr = dn->anchor_frame + g * 9;
    for (int i = 0; i < 3; i++)
        for (int k = 0; k < 3; k++)
            f->R0[i * 3 + k] = fr[k * 3 + i];
}

void e3g_deform_one(const e3g_deformer *d, const e3g_deform_pose *p, int64_t g,
                    const double xc[3], const double r[3], double xd[3], double R[9])
{
    fwd f;
    forward_common(d, p, g, xc, 0, &f);
    affine_apply(f.T, f.xs, xd);
    double Q[9], MR0[9];
    e3g_deform_rodrigues(r, Q, NULL);
    mat3_mul(f.M, f.R0, MR0);
    mat3_mul(MR0, Q, R);
}

void e3g_deform_one_backward(const e3g_deformer *d, const e3g_deform_pose *p, int64_t g,
                             const double xc[3], const double r[3], const double gxd[3],
                             const double gR[9], double gxc[3], double gr[3])
{
    fwd f;
    forward_common(d, p, g, xc, 1, &f);
    double Q[9], dQ[27], MR0[9], N[9];
    e3g_deform_rodrigues(r, Q, dQ);
    mat3_mul(f.M, f.R0, MR0);
    mat3_mul(f.R0, Q, N);

    /* R = M R0 Q: dL/dQ = (M R0)^T gR, then through Rodrigues. */
    double gQ[9];
    mat3_tmul(MR0, gR, gQ);
    for (int m = 0; m < 3; m++) {
        double s = 0;
        for (int e = 0; e < 9; e++)
            s += gQ[e] * dQ[e * 3 + m];
        gr[m] = s;
    }
    /* dL/dM = gR N^T with N = R0 Q; M = T3 Ti3. */
    double gM[9], gT3[9], gTi3[9];
    mat3_mult(gR, N, gM);
    mat3_mult(gM, f.Ti3, gT3);
    mat3_tmul(f.T3, gM, gTi3);
    /* x_d = T [x_s; 1]: dL/dx_s = T3^T gxd, dL/dT = gxd [x_s; 1]^T. */
    double gxs[3], gT[12], gTi[12];
    for (int k = 0; k < 3; k++)
        gxs[k] = f.T3[k] * gxd[0] + f.T3[3 + k] * gxd[1] + f.T3[6 + k] * gxd[2];
    for (int i = 0; i < 3; i++) {
        for (int k = 0; k < 3; k++) {
            gT[i * 4 + k] = gT3[i * 3 + k] + gxd[i] * f.xs[k];
            gTi[i * 4 + k] = gTi3[i * 3 + k] + gxs[i] * xc[k];
        }
        gT[i * 4 + 3] = gxd[i];
        gTi[i * 4 + 3] = gxs[i];
    }
    /* x_s = Tinv [x_c; 1] + c_g: the direct term. */
    for (int k = 0; k < 3; k++)
        gxc[k] = f.Ti3[k] * gxs[0] + f.Ti3[3 + k] * gxs[1] + f.Ti3[6 + k] * gxs[2];
    if (!f.body)
        return;
    /* Through the volume weights: dL/dw_j = <gT, A_j> + <gTinv, A0inv_j>. A joint with w_j = 0
     * can still have a one-sided partial (x_c on a voxel face), so the Jacobian decides. */
    for (int j = 0; j < NJ; j++) {
        const double *jc = f.jac;
        if (f.w[j] == 0.0 && jc[j] == 0.0 && jc[NJ + j] == 0.0 && jc[2 * NJ + j] == 0.0)
            continue;
        const double *A = p->A + j * 12, *Ai = d->A0inv + j * 12;
        double gw = 0;
        for (int e = 0; e < 12; e++)
            gw += gT[e] * A[e] + gTi[e] * Ai[e];
        for (int a = 0; a < 3; a++)
            gxc[a] += gw * jc[a * NJ + j];
    }
}

/* ---------------------------------------------------------------- the float API */

static int check_inputs(const e3g_deformer *d, const e3g_deform_pose *p, const float *xc,
                        const float *r, e3g_err *err)
{
    if (!p->offset || p->n != d->n)
        return e3g_fail(err, "deform: the pose holds %lld Gaussians, the deformer %lld (prepare "
                        "it with e3g_deform_pose_prepare on this deformer)", (long long)p->n,
                        (long long)d->n);
    for (int64_t g = 0; g < d->n; g++)
        for (int c = 0; c < 3; c++) {
            if (!isfinite(xc[g * 3 + c]))
                return e3g_fail(err, "deform: Gaussian %lld: xc[%d] is %g, expected a finite "
                                "value", (long long)g, c, xc[g * 3 + c]);
            if (!isfinite(r[g * 3 + c]))
                return e3g_fail(err, "deform: Gaussian %lld: r[%d] is %g, expected a finite "
                                "value", (long long)g, c, r[g * 3 + c]);
        }
    return 0;
}

typedef struct deform_job {
    const e3g_deformer *d;
    const e3g_deform_pose *p;
    const float *xc, *r, *dxd, *dR;
    float *xd, *R, *dxc, *dr;
} deform_job;

static void forward_chunk(void *ctx, int64_t begin, int64_t end, int64_t chunk)
{
    (void)chunk;
    const deform_job *J = ctx;
    for (int64_t g = begin; g < end; g++) {
        double xc[3], r[3], xd[3], R[9];
        for (int c = 0; c < 3; c++) {
            xc[c] = J->xc[g * 3 + c];
            r[c] = J->r[g * 3 + c];
        }
        e3g_deform_one(J->d, J->p, g, xc, r, xd, R);
        for (int c = 0; c < 3; c++)
            J->xd[g * 3 + c] = (float)xd[c];
        for (int e = 0; e < 9; e++)
            J->R[g * 9 + e] = (float)R[e];
    }
}

static void backward_chunk(void *ctx, int64_t begin, int64_t end, int64_t chunk)
{
    (void)chunk;
    const deform_job *J = ctx;
    for (int64_t g = begin; g < end; g++) {
        double xc[3], r[3], gxd[3] = {0, 0, 0}, gR[9] = {0}, gxc[3], gr[3];
        for (int c = 0; c < 3; c++) {
            xc[c] = J->xc[g * 3 + c];
            r[c] = J->r[g * 3 + c];
            if (J->dxd)
                gxd[c] = J->dxd[g * 3 + c];
        }
        if (J->dR)
            for (int e = 0; e < 9; e++)
                gR[e] = J->dR[g * 9 + e];
        e3g_deform_one_backward(J->d, J->p, g, xc, r, gxd, gR, gxc, gr);
        for (int c = 0; c < 3; c++) {
            J->dxc[g * 3 + c] = (float)gxc[c];
            J->dr[g * 3 + c] = (float)gr[c];
        }
    }
}

int e3g_deform_forward(const e3g_deformer *d, const e3g_deform_pose *p, const float *xc,
                       const float *r, float *xd, float *R, e3g_err *err)
{
    if (check_inputs(d, p, xc, r, err) != 0)
        return -1;
    deform_job J = {d, p, xc, r, NULL, NULL, xd, R, NULL, NULL};
    e3g_parallel_for(d->n, CHUNK, forward_chunk, &J);
    return 0;
}

int e3g_deform_backward(const e3g_deformer *d, const e3g_deform_pose *p, const float *xc,
                        const float *r, const float *dxd, const float *dR, float *dxc, float *dr,
                        e3g_err *err)
{
    if (check_inputs(d, p, xc, r, err) != 0)
        return -1;
    deform_job J = {d, p, xc, r, dxd, dR, NULL, NULL, dxc, dr};
    e3g_parallel_for(d->n, CHUNK, backward_chunk, &J);
    return 0;
}

/* ---------------------------------------------------------------- covariance */

typedef struct cov_job {
    const float *R, *s, *dcov;
    float *cov, *dR, *ds;
} cov_job;

static void cov_chunk(void *ctx, int64_t begin, int64_t end, int64_t chunk)
{
    (void)chunk;
    const cov_job *J = ctx;
    static const int ii[6] = {0, 0, 0, 1, 1, 2}, jj[6] = {0, 1, 2, 1, 2, 2};
    for (int64_t g = begin; g < end; g++) {
        const float *R = J->R + g * 9;
        double s2[3];
        for (int k = 0; k < 3; k++)
            s2[k] = (double)J->s[g * 3 + k] * J->s[g * 3 + k];
        for (int e = 0; e < 6; e++) {
            const float *a = R + ii[e] * 3, *b = R + jj[e] * 3;
            J->cov[g * 6 + e] = (float)((double)a[0] * b[0] * s2[0] + (double)a[1] * b[1] * s2[1] +
                                        (double)a[2] * b[2] * s2[2]);
        }
    }
}

static void cov_backward_chunk(void *ctx, int64_t begin, int64_t end, int64_t chunk)
{
    (void)chunk;
    const cov_job *J = ctx;
    for (int64_t g = begin; g < end; g++) {
        const float *Rf = J->R + g * 9, *dc = J->dcov + g * 6;
        double R[9], s[3], G[9];
        for (int e = 0; e < 9; e++)
            R[e] = Rf[e];
        for (int k = 0; k < 3; k++)
            s[k] = J->s[g * 3 + k];
        /* L = sum_ij G_ij Sigma_ij with G symmetric: an off-diagonal stored entry is half on
         * each side. Then dL/dR = 2 G R D and dL/ds_k = 2 s_k (R^T G R)_kk, D = diag(s^2). */
        G[0] = dc[0], G[4] = dc[3], G[8] = dc[5];
        G[1] = G[3] = 0.5 * dc[1];
        G[2] = G[6] = 0.5 * dc[2];
        G[5] = G[7] = 0.5 * dc[4];
        double GR[9];
        mat3_mul(G, R, GR);
        if (J->dR)
            for (int i = 0; i < 3; i++)
                for (int k = 0; k < 3; k++)
                    J->dR[g * 9 + i * 3 + k] = (float)(2 * GR[i * 3 + k] * s[k] * s[k]);
        if (J->ds)
            for (int k = 0; k < 3; k++) {
                double q = R[k] * GR[k] + R[3 + k] * GR[3 + k] + R[6 + k] * GR[6 + k];
                J->ds[g * 3 + k] = (float)(2 * s[k] * q);
            }
    }
}

void e3g_deform_cov(int64_t n, const float *R, const float *s, float *cov)
{
    cov_job J = {R, s, NULL, cov, NULL, NULL};
    e3g_parallel_for(n, 4 * CHUNK, cov_chunk, &J);
}

void e3g_deform_cov_backward(int64_t n, const float *R, const float *s, const float *dcov,
                             float *dR, float *ds)
{
    if (!dR && !ds)
        return;
    cov_job J = {R, s, dcov, NULL, dR, ds};
    e3g_parallel_for(n, 4 * CHUNK, cov_backward_chunk, &J);
}

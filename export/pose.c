/* pose.c — avatar files posed as train poses them (pose.h): deformation, posed base scales and
 * covariance through core/body's code (the same calls, in the same order, as e3g_am_pose), then
 * each covariance's eigendecomposition into the unit quaternion and scales that file formats
 * hold. Not here: where poses come from, file writing, rendering. */
#include "pose.h"

#include "scales.h"
#include "threads.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define POSE_CHUNK 4096
#define JACOBI_MAX_SWEEPS 50

/* A <- P^T A P and V <- V P for the plane rotation P of (p, q) that zeroes A[p][q]
 * (Numerical Recipes' jacobi: P_pp = P_qq = c, P_pq = s, P_qp = -s). */
static void jacobi_rotate(double A[3][3], double V[3][3], int p, int q)
{
    double theta = (A[q][q] - A[p][p]) / (2.0 * A[p][q]);
    double t = fabs(theta) > 1e150 ? 0.5 / theta
                                   : (theta >= 0 ? 1.0 : -1.0) /
                                         (fabs(theta) + sqrt(theta * theta + 1.0));
    double c = 1.0 / sqrt(t * t + 1.0), s = t * c;
    double P[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    P[p][p] = c, P[q][q] = c, P[p][q] = s, P[q][p] = -s;
    double AP[3][3], B[3][3], VP[3][3];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            AP[i][j] = A[i][0] * P[0][j] + A[i][1] * P[1][j] + A[i][2] * P[2][j];
            VP[i][j] = V[i][0] * P[0][j] + V[i][1] * P[1][j] + V[i][2] * P[2][j];
        }
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            B[i][j] = P[0][i] * AP[0][j] + P[1][i] * AP[1][j] + P[2][i] * AP[2][j];
    B[p][q] = B[q][p] = 0.0; /* zero by construction; drop the rounding residue */
    /* Symmetrise: the two triangles agree up to rounding, and the next sweep reads both. */
    for (int i = 0; i < 3; i++)
        for (int j = i + 1; j < 3; j++)
            B[i][j] = B[j][i] = 0.5 * (B[i][j] + B[j][i]);
    memcpy(A, B, sizeof B);
    memcpy(V, VP, sizeof VP);
}

void e3g_sym3_eigen(const double cov[6], double l[3], double Vout[9])
{
    double A[3][3] = {{cov[0], cov[1], cov[2]}, {cov[1], cov[3], cov[4]}, {cov[2], cov[4], cov[5]}};
    double V[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    static const int pairs[3][2] = {{0, 1}, {0, 2}, {1, 2}};
    for (int sweep = 0; sweep < JACOBI_MAX_SWEEPS; sweep++) {
        if (A[0][1] == 0 && A[0][2] == 0 && A[1][2] == 0)
            break;
        for (int k = 0; k < 3; k++) {
            int p = pairs[k][0], q = pairs[k][1];
            double g = 100.0 * fabs(A[p][q]);
            if (A[p][q] == 0)
                continue;
            /* An off-diagonal entry below the diagonals' rounding is zero (NR's test). */
            if (sweep > 3 && fabs(A[p][p]) + g == fabs(A[p][p]) &&
                fabs(A[q][q]) + g == fabs(A[q][q])) {
                A[p][q] = A[q][p] = 0.0;
                continue;
            }
            jacobi_rotate(A, V, p, q);
        }
    }
    /* Descending eigenvalues, their eigenvectors as columns. */
    int idx[3] = {0, 1, 2};
    for (int i = 0; i < 3; i++)
        for (int j = i + 1; j < 3; j++)
            if (A[idx[j]][idx[j]] > A[idx[i]][idx[i]]) {
                int t = idx[i];
                idx[i] = idx[j], idx[j] = t;
            }
    for (int c = 0; c < 3; c++) {
        l[c] = A[idx[c]][idx[c]];
        for (int r = 0; r < 3; r++)
            Vout[r * 3 + c] = V[r][idx[c]];
    }
    double det = Vout[0] * (Vout[4] * Vout[8] - Vout[5] * Vout[7]) -
                 Vout[1] * (Vout[3] * Vout[8] - Vout[5] * Vout[6]) +
                 Vout[2] * (Vout[3] * Vout[7] - Vout[4] * Vout[6]);
    if (det < 0)
        for (int r = 0; r < 3; r++)
            Vout[r * 3 + 2] = -Vout[r * 3 + 2];
}

void e3g_cov_to_scale_rot(const float cov[6], float scale[3], float q[4])
{
    double c[6], l[3], V[9];
    for (int k = 0; k < 6; k++)
        c[k] = cov[k];
    e3g_sym3_eigen(c, l, V);
    float Vf[9];
    for (int k = 0; k < 9; k++)
        Vf[k] = (float)V[k];
    for (int k = 0; k < 3; k++)
        scale[k] = (float)sqrt(l[k] > 0 ? l[k] : 0.0);
    e3g_quat_from_matrix(Vf, q);
}

typedef struct scale_rot_job {
    const float *cov;
    float *scale, *rot;
} scale_rot_job;

static void scale_rot_chunk(void *ctx, int64_t begin, int64_t end, int64_t chunk)
{
    (void)chunk;
    const scale_rot_job *J = ctx;
    for (int64_t i = begin; i < end; i++)
        e3g_cov_to_scale_rot(J->cov + 6 * i, J->scale + 3 * i, J->rot + 4 * i);
}

int e3g_pose_avatar_prepared(const e3g_deformer *d, const e3g_avatar *a,
                             const e3g_deform_pose *dp, e3g_gaussians **out, e3g_err *err)
{
    *out = NULL;
    int64_t n = a->n;
    if (n != e3g_deformer_count(d))
        return e3g_fail(err, "pose: the avatar has %lld Gaussians, the template %lld",
                        (long long)n, (long long)e3g_deformer_count(d));
    e3g_gaussians *g = e3g_gaussians_alloc(n);
    e3g_gaussians_alloc_cov3(g);
    float *R = e3g_malloc((size_t)n * 9 * sizeof *R);
    float *s = e3g_malloc((size_t)n * 3 * sizeof *s);
    float *base = e3g_malloc((size_t)n * sizeof *base);
    /* train/avatar_model.c e3g_am_pose, step for step. */
    int rc = e3g_deform_forward(d, dp, a->position, a->rotation, g->pos, R, err);
    if (rc == 0)
        rc = e3g_posed_scales(g->pos, n, base, err);
    if (rc == 0) {
        for (int64_t i = 0; i < n; i++) {
            for (int k = 0; k < 3; k++)
                s[3 * i + k] = (a->scale_factor[3 * i + k] + 1.0f) * base[i];
            g->opacity[i] = a->opacity[i];
        }
        memcpy(g->rgb, a->rgb, (size_t)n * 3 * sizeof(float));
        e3g_deform_cov(n, R, s, g->cov3);
        scale_rot_job J = {g->cov3, g->scale, g->rot};
        e3g_parallel_for(n, POSE_CHUNK, scale_rot_chunk, &J);
    }
    free(R), free(s), free(base);
    if (rc != 0) {
        e3g_gaussians_free(g);
        return e3g_failwrap(err, "pose");
    }
    *out = g;
    return 0;
}

void e3g_pose_skin_weights(const e3g_dense *dense, const e3g_skin_volume *vol,
                           const e3g_avatar *a, float *w)
{
    for (int64_t i = 0; i < a->n; i++) {
        double x[3] = {a->position[3 * i], a->position[3 * i + 1], a->position[3 * i + 2]};
        double v[E3G_NJOINTS];
        if (dense->anchor_part[i] == E3G_PART_BODY)
            e3g_skin_volume_sample(vol, x, v);
        else
            memcpy(v, dense->anchor_weights + i * E3G_NJOINTS, sizeof v);
        for (int j = 0; j < E3G_NJOINTS; j++)
            w[i * E3G_NJOINTS + j] = (float)v[j];
    }
}

int e3g_pose_avatar(const e3g_deformer *d, const e3g_avatar *a, const e3g_pose_params *p,
                    e3g_gaussians **out, e3g_err *err)
{
    *out = NULL;
    e3g_deform_pose dp;
    if (e3g_deform_pose_prepare(d, p, &dp, err) != 0)
        return e3g_failwrap(err, "pose");
    int rc = e3g_pose_avatar_prepared(d, a, &dp, out, err);
    e3g_deform_pose_release(&dp);
    return rc;
}

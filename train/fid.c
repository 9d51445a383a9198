/* fid.c — FID and KID of fid.h on double feature arrays: means and unbiased covariances, the
 * trace of the square root of Sa Sb through two symmetric eigendecompositions (LAPACK dsyevd, from
 * OpenBLAS), and KID's polynomial-kernel MMD over seeded subsets, one subset per work item.
 * BLAS runs on one thread so that its blocking, and so its rounding, is fixed. What this does not
 * do: compute features (inception.h), cache statistics of a reference set, or check that the two
 * sets came from the same network. */
#include "fid.h"

#include "e3g_math.h"
#include "threads.h"

#include <cblas.h>
#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

/* LAPACK's symmetric eigensolver (divide and conquer), exported by OpenBLAS; the trailing lengths
 * are gfortran's hidden lengths of the two character arguments. */
extern void dsyevd_(const char *jobz, const char *uplo, const int *n, double *a, const int *lda,
                    double *w, double *work, const int *lwork, int *iwork, const int *liwork,
                    int *info, size_t jobz_len, size_t uplo_len);

static int check_set(const char *what, const char *name, const double *f, int n, int min_n, int d,
                     e3g_err *err)
{
    if (!f)
        return e3g_fail(err, "%s: feature set %s missing", what, name);
    if (n < min_n || d < 1)
        return e3g_fail(err, "%s: feature set %s has %d rows of %d features: expected at least "
                        "%d rows and 1 feature", what, name, n, d, min_n);
    for (int64_t i = 0; i < (int64_t)n * d; i++)
        if (!isfinite(f[i]))
            return e3g_fail(err, "%s: feature set %s: row %lld, feature %lld = %g: expected "
                            "finite values", what, name, (long long)(i / d),
                            (long long)(i % d), f[i]);
    return 0;
}

/* ------------------------------------------------------------------ FID */

/* mu (d) and the unbiased covariance (d x d, both triangles) of the n x d rows of f. */
static void mean_cov(const double *f, int n, int d, double *mu, double *cov)
{
    memset(mu, 0, (size_t)d * sizeof(double));
    for (int i = 0; i < n; i++)
        for (int j = 0; j < d; j++)
            mu[j] += f[(size_t)i * d + j];
    for (int j = 0; j < d; j++)
        mu[j] /= n;
    double *c = e3g_malloc((size_t)n * d * sizeof(double));
    for (int i = 0; i < n; i++)
        for (int j = 0; j < d; j++)
            c[(size_t)i * d + j] = f[(size_t)i * d + j] - mu[j];
    cblas_dsyrk(CblasRowMajor, CblasUpper, CblasTrans, d, n, 1.0 / (n - 1), c, d, 0.0, cov, d);
    for (int i = 0; i < d; i++)
        for (int j = 0; j < i; j++)
            cov[(size_t)i * d + j] = cov[(size_t)j * d + i];
    free(c);
}

/* Eigenvalues (ascending, into w) and, with vectors, eigenvectors of the symmetric d x d a
 * (overwritten: row-major a is column-major a^T = a, so the columns of the column-major result
 * are the rows here: row k of a is eigenvector k). Returns LAPACK's info. */
static int sym_eig(double *a, int d, int vectors, double *w)
{
    const char jobz = vectors ? 'V' : 'N', uplo = 'U';
    int lwork = -1, liwork = -1, info = 0, iw = 0;
    double wq = 0.0;
    dsyevd_(&jobz, &uplo, &d, a, &d, w, &wq, &lwork, &iw, &liwork, &info, 1, 1);
    if (info)
        return info;
    lwork = (int)wq + 1;
    liwork = iw > 1 ? iw : 1;
    double *work = e3g_malloc((size_t)lwork * sizeof(double));
    int *iwork = e3g_malloc((size_t)liwork * sizeof(int));
    dsyevd_(&jobz, &uplo, &d, a, &d, w, work, &lwork, iwork, &liwork, &info, 1, 1);
    free(work);
    free(iwork);
    return info;
}

/* Eigenvalues of a semi-definite matrix at or below d eps max|w| (negative ones included) are
 * zeros blurred by rounding: set to 0, so that their square roots (of order sqrt(eps) each) do
 * not enter the trace. */
static void clamp_rounding(double *w, int d)
{
    double top = 0.0;
    for (int k = 0; k < d; k++)
        top = fmax(top, fabs(w[k]));
    double tol = d * DBL_EPSILON * top;
    for (int k = 0; k < d; k++)
        if (w[k] <= tol)
            w[k] = 0.0;
}

/* tr((Sa Sb)^(1/2)) = sum sqrt(eig(Sa^(1/2) Sb Sa^(1/2))) (fid.h says why). sa is destroyed.
 * Returns NAN if LAPACK fails. */
static double trace_sqrt_product(double *sa, const double *sb, int d)
{
    double *w = e3g_malloc((size_t)d * sizeof(double));
    double *half = e3g_malloc((size_t)d * d * sizeof(double));
    double *t = e3g_malloc((size_t)d * d * sizeof(double));
    double tr = NAN;
    if (sym_eig(sa, d, 1, w))
        goto done;
    /* Sa^(1/2) = V diag(sqrt(max(w, 0))) V^T = U^T U with U = diag(w^(1/4)) V^T, whose row k
     * is eigenvector k (row k of sa) times w_k^(1/4): symmetric and semi-definite by
     * construction. */
    clamp_rounding(w, d);
    for (int k = 0; k < d; k++) {
        double s = sqrt(sqrt(w[k]));
        for (int j = 0; j < d; j++)
            sa[(size_t)k * d + j] *= s;
    }
    cblas_dsyrk(CblasRowMajor, CblasUpper, CblasTrans, d, d, 1.0, sa, d, 0.0, half, d);
    for (int i = 0; i < d; i++)
        for (int j = 0; j < i; j++)
            half[(size_t)i * d + j] = half[(size_t)j * d + i];
    /* M = Sa^(1/2) Sb Sa^(1/2), symmetrised against rounding, into sa. */
    cblas_dgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, d, d, d, 1.0, half, d, sb, d, 0.0, t,
                d);
    cblas_dgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, d, d, d, 1.0, t, d, half, d, 0.0, sa,
                d);
    for (int i = 0; i < d; i++)
        for (int j = 0; j < i; j++) {
            double m = 0.5 * (sa[(size_t)i * d + j] + sa[(size_t)j * d + i]);
            sa[(size_t)i * d + j] = sa[(size_t)j * d + i] = m;
        }
    if (sym_eig(sa, d, 0, w))
        goto done;
    clamp_rounding(w, d);
    tr = 0.0;
    for (int k = 0; k < d; k++)
        tr += sqrt(w[k]);
done:
    free(w);
    free(half);
    free(t);
    return tr;
}

double e3g_fid(const double *fa, int na, const double *fb, int nb, int d, e3g_err *err)
{
    if (check_set("fid", "a", fa, na, 2, d, err) || check_set("fid", "b", fb, nb, 2, d, err))
        return NAN;
    openblas_set_num_threads(1);
    double *mua = e3g_malloc((size_t)d * sizeof(double)), *mub = e3g_malloc((size_t)d * sizeof(double));
    double *sa = e3g_malloc((size_t)d * d * sizeof(double)), *sb = e3g_malloc((size_t)d * d * sizeof(double));
    mean_cov(fa, na, d, mua, sa);
    mean_cov(fb, nb, d, mub, sb);
    double dist = 0.0, tra = 0.0, trb = 0.0;
    for (int j = 0; j < d; j++) {
        double m = mua[j] - mub[j];
        dist += m * m;
        tra += sa[(size_t)j * d + j];
        trb += sb[(size_t)j * d + j];
    }
    double trs = trace_sqrt_product(sa, sb, d);
    free(mua);
    free(mub);
    free(sa);
    free(sb);
    if (isnan(trs)) {
        e3g_fail(err, "fid: the eigendecomposition of a %d x %d covariance did not converge", d,
                 d);
        return NAN;
    }
    return dist + tra + trb - 2.0 * trs;
}

/* ------------------------------------------------------------------ KID */

/* The first m entries of a partial Fisher-Yates shuffle of 0..n-1 (fid.h's draw). */
static void draw_subset(uint64_t *state, int n, int m, int *perm, int *out)
{
    for (int i = 0; i < n; i++)
        perm[i] = i;
    for (int i = 0; i < m; i++) {
        int64_t j = i + (int64_t)(e3g_splitmix_unit(state) * (double)(n - i));
        if (j > n - 1)
            j = n - 1;
        int t = perm[i];
        perm[i] = perm[j];
        perm[j] = t;
        out[i] = perm[i];
    }
}

typedef struct {
    const double *fa, *fb;
    int d, m;
    const int *idx;     /* per subset: m rows of a, then m rows of b */
    double *mmd;        /* per subset */
} kid_ctx;

static double cubic_kernel(double dot, int d)
{
    double k = dot / d + 1.0;
    return k * k * k;
}

/* Sum of the kernel over the upper triangle (i < j) of the Gram matrix g (m x m), or over all of
 * it. */
static double kernel_sum(const double *g, int m, int d, int off_diagonal_upper)
{
    double s = 0.0;
    for (int i = 0; i < m; i++)
        for (int j = off_diagonal_upper ? i + 1 : 0; j < m; j++)
            s += cubic_kernel(g[(size_t)i * m + j], d);
    return s;
}

static void kid_item(void *vc, int64_t s0, int64_t s1, int64_t chunk)
{
    (void)chunk;
    const kid_ctx *c = vc;
    int m = c->m, d = c->d;
    double *x = e3g_malloc((size_t)m * d * sizeof(double)), *y = e3g_malloc((size_t)m * d * sizeof(double));
    double *g = e3g_malloc((size_t)m * m * sizeof(double));
    for (int64_t s = s0; s < s1; s++) {
        const int *ia = c->idx + (size_t)s * 2 * m, *ib = ia + m;
        for (int i = 0; i < m; i++) {
            memcpy(x + (size_t)i * d, c->fa + (size_t)ia[i] * d, (size_t)d * sizeof(double));
            memcpy(y + (size_t)i * d, c->fb + (size_t)ib[i] * d, (size_t)d * sizeof(double));
        }
        cblas_dsyrk(CblasRowMajor, CblasUpper, CblasNoTrans, m, d, 1.0, x, d, 0.0, g, m);
        double kxx = 2.0 * kernel_sum(g, m, d, 1);
        cblas_dsyrk(CblasRowMajor, CblasUpper, CblasNoTrans, m, d, 1.0, y, d, 0.0, g, m);
        double kyy = 2.0 * kernel_sum(g, m, d, 1);
        cblas_dgemm(CblasRowMajor, CblasNoTrans, CblasTrans, m, m, d, 1.0, x, d, y, d, 0.0, g, m);
        double kxy = kernel_sum(g, m, d, 0);
        c->mmd[s] = (kxx + kyy) / ((double)m * (m - 1)) - 2.0 * kxy / ((double)m * m);
    }
    free(x);
    free(y);
    free(g);
}

int e3g_kid(const double *fa, int na, const double *fb, int nb, int d, int subsets,
            int subset_size, uint64_t seed, double *mean, double *std, e3g_err *err)
{
    if (!mean || !std)
        return e3g_fail(err, "kid: missing output");
    if (check_set("kid", "a", fa, na, 2, d, err) || check_set("kid", "b", fb, nb, 2, d, err))
        return -1;
    int m = subset_size < na ? subset_size : na;
    m = m < nb ? m : nb;
    if (subsets < 1 || m < 2)
        return e3g_fail(err, "kid: %d subsets of size %d (subset_size %d, sets of %d and %d): "
                        "expected at least 1 subset of at least 2", subsets, m, subset_size, na,
                        nb);
    openblas_set_num_threads(1);
    /* The draw is one sequential stream: all subsets' indices first, then the work in parallel. */
    int *idx = e3g_malloc((size_t)subsets * 2 * m * sizeof(int));
    int *perm = e3g_malloc((size_t)(na > nb ? na : nb) * sizeof(int));
    uint64_t state = seed;
    for (int s = 0; s < subsets; s++) {
        draw_subset(&state, na, m, perm, idx + (size_t)s * 2 * m);
        draw_subset(&state, nb, m, perm, idx + (size_t)s * 2 * m + m);
    }
    free(perm);
    double *mmd = e3g_malloc((size_t)subsets * sizeof(double));
    kid_ctx c = {fa, fb, d, m, idx, mmd};
    e3g_parallel_for(subsets, 1, kid_item, &c);
    double sum = 0.0, var = 0.0;
    for (int s = 0; s < subsets; s++)
        sum += mmd[s];
    *mean = sum / subsets;
    for (int s = 0; s < subsets; s++)
        var += (mmd[s] - *mean) * (mmd[s] - *mean);
    *std = sqrt(var / subsets);
    free(mmd);
    free(idx);
    return 0;
}

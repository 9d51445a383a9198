/* fid.h — the two feature-set distances the paper reports, on plain arrays of features (from
 * inception.h, or any other network): the Frechet Inception Distance as pytorch-fid computes it
 * and the Kernel Inception Distance as torch-fidelity computes it. Double precision throughout,
 * single-threaded LAPACK / BLAS (OpenBLAS), KID's subsets spread over the thread pool: results do
 * not depend on the thread count. Not done: the 10-split protocols of other papers, the Inception
 * Score, precision / recall. */
#ifndef E3G_FID_H
#define E3G_FID_H

#include "e3g.h"

#include <stdint.h>

/* FID between two feature sets (na x d and nb x d, row-major):
 * ||mu_a - mu_b||^2 + tr(Sa + Sb - 2 (Sa Sb)^(1/2)), covariances unbiased (numpy cov, ddof 1), as
 * pytorch-fid. tr((Sa Sb)^(1/2)) is computed as sum_i sqrt(l_i), l_i the eigenvalues of the
 * symmetric positive semi-definite M = Sa^(1/2) Sb Sa^(1/2) (Sa^(1/2) from the symmetric
 * eigendecomposition of Sa): Sa Sb = Sa^(1/2) (Sa^(1/2) Sb) and M = (Sa^(1/2) Sb) Sa^(1/2) are the
 * two products of the same pair, which have the same eigenvalues (also when Sa is singular), and
 * the trace of the principal square root is the sum of the roots of the eigenvalues. Eigenvalues
 * (of Sa, and of M) at or below d eps max|eigenvalue| are zeros blurred by rounding and count as
 * 0: with fewer rows than dimensions (rank-deficient covariances) each would otherwise add a
 * noise of order sqrt(eps) to the trace, as it does in scipy's sqrtm. So the result is
 * pytorch-fid's up to that noise, without sqrtm's complex parts and "singular product" retries. NAN with err on bad input (na or nb < 2,
 * d < 1, non-finite features). */
double e3g_fid(const double *fa, int na, const double *fb, int nb, int d, e3g_err *err);

/* KID (Binkowski et al. 2018, as torch-fidelity / clean-fid): polynomial kernel
 * k(x, y) = (x.y / d + 1)^3, unbiased MMD^2 of two subsets of size m = min(subset_size, na, nb):
 *   sum_{i != j} (k(x_i, x_j) + k(y_i, y_j)) / (m (m - 1)) - 2 sum_{i, j} k(x_i, y_j) / m^2,
 * averaged over `subsets` subsets; *mean and *std (population, ddof 0, as torch-fidelity's
 * np.std) of the per-subset values.
 * The draw: one splitmix64 stream (core/base/e3g_math.h) started at `seed`; for each subset in
 * turn, the subset of a, then that of b, each the first m entries of a partial Fisher-Yates
 * shuffle of 0..n-1: for i = 0..m-1, u = e3g_splitmix_unit (top 53 bits / 2^53),
 * j = i + floor(u (n - i)) (n - 1 if rounding reaches n), swap entries i and j. Subsets draw
 * without replacement within one subset, independently across subsets (torch-fidelity's
 * rng.choice(n, m, replace=False) per subset, with another generator).
 * Returns 0, or -1 with err (subsets < 1, m < 2, d < 1, non-finite features). */
int e3g_kid(const double *fa, int na, const double *fb, int nb, int d, int subsets,
            int subset_size, uint64_t seed, double *mean, double *std, e3g_err *err);

#endif

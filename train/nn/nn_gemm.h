/* nn_gemm.h — the single-precision products of the Winograd convolution (ops_winograd.c) on
 * operands already in the layouts the micro-kernels read, so nothing is packed at call time:
 *   panel layout    a matrix of `rows` x (nblk * NN_GEMM_NR) stored as nblk panels of rows x NR,
 *                   element (r, j) at p[(j / NR) * nn_gemm_panel_floats(rows) + r * NR + j % NR]
 *                   (the transforms write their tiles this way: one panel = NR tiles of every
 *                   channel; panels are one row longer than they need, so that the same row of
 *                   successive panels does not fall in one L1 cache set when rows * 64 bytes is
 *                   a multiple of 4 KiB)
 *   packed A        an M x K matrix in groups of MR rows, element (m, k) at
 *                   a[(m / MR) * K * MR + k * MR + m % MR], rows M..round_up(M, MR) zero
 * Single-threaded calls; the caller splits work by shape. The order of every sum is fixed by the
 * shapes (K order, one fused multiply-add per term on AVX2+FMA, plain multiply then add on the
 * portable path), so a call gives the same bits on a machine whatever else runs; the two paths
 * differ from each other in the low bits, and a machine always takes the same one (AVX2+FMA
 * where the CPU has both). Not a general BLAS: no transposes, no alpha or beta. */
#ifndef E3G_NN_GEMM_H
#define E3G_NN_GEMM_H

#include <stddef.h>

#define NN_GEMM_MR 6
#define NN_GEMM_NR 16

/* Floats from one panel of `rows` rows to the next. */
static inline size_t nn_gemm_panel_floats(int rows) { return (size_t)(rows + 1) * NN_GEMM_NR; }

/* Floats of a packed A of M x K (rows rounded up to MR). */
size_t nn_gemm_packed_floats(int M, int K);

/* C (panel layout, M x nblk*NR) = A (packed, M x K) * B (panel layout, K x nblk*NR). */
void nn_gemm_panels(int M, int K, int nblk, const float *A, const float *B, float *C);

/* C (M x N) = A B^T over nblk*NR columns, A in panel layout (M x nblk*NR), B in panel
 * layout (N x nblk*NR): the weight gradient's sum over tiles. C's element (m, n) is at
 * C[m * ldc + (n / NR) * ldg + n % NR] (row-major: ldg = NR). scratch:
 * nn_gemm_dot_scratch_floats(N) floats of the caller's (per thread). */
void nn_gemm_dot(int M, int N, int nblk, const float *A, const float *B, float *C, int ldc,
                 int ldg, float *scratch);
size_t nn_gemm_dot_scratch_floats(int N);
/* Panels summed per pass of nn_gemm_dot (its sums are chunked; part of the order). */
int nn_gemm_dot_chunk(int N);

/* Test-only: 1 takes the portable path even where AVX2+FMA is present (0: the default). */
void nn_gemm_force_portable_for_tests(int on);
/* 1 where the AVX2+FMA kernels run (the CPU has both and the test hook is off). */
int nn_gemm_uses_avx2(void);

#endif

/* gemm.c — the register-blocked products of nn_gemm.h: a 6 x 16 outer-product micro-kernel
 * (12 AVX2 accumulators, one broadcast of A and two loads of B per step of K) over B panels that
 * the Winograd transforms wrote in place, and a 4 x 3 dot-product kernel along the tile lanes for
 * the weight gradient (both operands in panel layout, so neither is transposed). K is blocked in
 * chunks of KC and rows in groups of MC so a chunk of A stays in L2 while a panel of B sits in
 * L1; each C tile is loaded into the accumulators before the next chunk, so the sum's order (and
 * so the bits) does not depend on the blocking. Compiled for AVX2+FMA by function attributes
 * (never AVX-512) with a portable C path for other CPUs; chosen per call from the CPU's flags.
 * Does not thread, transpose or scale: ops_winograd.c owns the splits. */
#include "nn_gemm.h"

#include <string.h>

#if defined(__GNUC__) && defined(__x86_64__)
#define NN_GEMM_X86 1
#include <immintrin.h>
#define AVX2_FMA __attribute__((target("avx2,fma")))
#endif

#define MR NN_GEMM_MR
#define NR NN_GEMM_NR
#define KC 256 /* K chunk: a 6 x KC slice of A is 6 KiB, a KC x 16 panel of B 16 KiB (L1) */
#define MC 16  /* row groups per chunk of A: 96 x KC floats = 96 KiB (L2) */
#define JB 32  /* panels per chunk of the dot kernel: 4 + 3 rows of 32 panels = 28 KiB (L1) */

static int force_portable;

void nn_gemm_force_portable_for_tests(int on) { force_portable = on; }

int nn_gemm_uses_avx2(void)
{
#if NN_GEMM_X86
    __builtin_cpu_init();
    return !force_portable && __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
#else
    return 0;
#endif
}

size_t nn_gemm_packed_floats(int M, int K)
{
    return (size_t)((M + MR - 1) / MR) * MR * (size_t)K;
}

/* ------------------------------------------------------------------ portable path */

/* c (rows x NR, rows of NR floats) (+)= a (packed group, kc steps) * b (kc x NR). */
static void panel_tile_c(int kc, const float *a, const float *b, float *c, int rows, int load)
{
    float acc[MR][NR];
    for (int i = 0; i < MR; i++)
        for (int j = 0; j < NR; j++)
            acc[i][j] = load && i < rows ? c[i * NR + j] : 0.0f;
    for (int k = 0; k < kc; k++, a += MR, b += NR)
        for (int i = 0; i < MR; i++)
            for (int j = 0; j < NR; j++)
                acc[i][j] += a[i] * b[j];
    for (int i = 0; i < rows; i++)
        memcpy(c + i * NR, acc[i], sizeof acc[i]);
}

static void dot_c(int M, int N, int nblk, const float *A, const float *B, float *C, int ldc)
{
    size_t sa = nn_gemm_panel_floats(M), sb = nn_gemm_panel_floats(N);
    for (int m = 0; m < M; m++)
        for (int n = 0; n < N; n++) {
            float s = 0.0f;
            for (int j = 0; j < nblk; j++)
                for (int l = 0; l < NR; l++)
                    s += A[j * sa + (size_t)m * NR + l] * B[j * sb + (size_t)n * NR + l];
            C[(size_t)m * ldc + n] = s;
        }
}

/* ------------------------------------------------------------------ AVX2 + FMA path */

#if NN_GEMM_X86
/* One row of the 6 x 16 tile: c0, c1 += a[i] * (b0, b1). */
#define ROW_STEP(i, c0, c1)                                                                       \
    do {                                                                                          \
        __m256 ai = _mm256_broadcast_ss(a + (i));                                                 \
        c0 = _mm256_fmadd_ps(ai, b0, c0);                                                         \
        c1 = _mm256_fmadd_ps(ai, b1, c1);                                                         \
    } while (0)

AVX2_FMA
static void panel_tile_avx2(int kc, const float *a, const float *b, float *c, int rows, int load)
{
    float edge[MR * NR];
    float *t = c;
    if (rows < MR) {   /* a short group: through a full-size copy, the missing rows unused */
        memset(edge, 0, sizeof edge);
        if (load)
            memcpy(edge, c, (size_t)rows * NR * sizeof(float));
        t = edge;
    }
    __m256 c00, c01, c10, c11, c20, c21, c30, c31, c40, c41, c50, c51;
    if (load) {
        c00 = _mm256_loadu_ps(t), c01 = _mm256_loadu_ps(t + 8);
        c10 = _mm256_loadu_ps(t + 16), c11 = _mm256_loadu_ps(t + 24);
        c20 = _mm256_loadu_ps(t + 32), c21 = _mm256_loadu_ps(t + 40);
        c30 = _mm256_loadu_ps(t + 48), c31 = _mm256_loadu_ps(t + 56);
        c40 = _mm256_loadu_ps(t + 64), c41 = _mm256_loadu_ps(t + 72);
        c50 = _mm256_loadu_ps(t + 80), c51 = _mm256_loadu_ps(t + 88);
    } else {
        c00 = c01 = c10 = c11 = c20 = c21 = _mm256_setzero_ps();
        c30 = c31 = c40 = c41 = c50 = c51 = _mm256_setzero_ps();
    }
    for (int k = 0; k < kc; k++, a += MR, b += NR) {
        __m256 b0 = _mm256_loadu_ps(b), b1 = _mm256_loadu_ps(b + 8);
        ROW_STEP(0, c00, c01);
        ROW_STEP(1, c10, c11);
        ROW_STEP(2, c20, c21);
        ROW_STEP(3, c30, c31);
        ROW_STEP(4, c40, c41);
        ROW_STEP(5, c50, c51);
    }
    _mm256_storeu_ps(t, c00), _mm256_storeu_ps(t + 8, c01);
    _mm256_storeu_ps(t + 16, c10), _mm256_storeu_ps(t + 24, c11);
    _mm256_storeu_ps(t + 32, c20), _mm256_storeu_ps(t + 40, c21);
    _mm256_storeu_ps(t + 48, c30), _mm256_storeu_ps(t + 56, c31);
    _mm256_storeu_ps(t + 64, c40), _mm256_storeu_ps(t + 72, c41);
    _mm256_storeu_ps(t + 80, c50), _mm256_storeu_ps(t + 88, c51);
    if (t != c)
        memcpy(c, edge, (size_t)rows * NR * sizeof(float));
}
#undef ROW_STEP

/* Lanes 0..7 summed in a fixed tree. */
AVX2_FMA
static inline float hsum8(__m256 v)
{
    __m128 s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
    s = _mm_add_ps(s, _mm_movehl_ps(s, s));
    s = _mm_add_ss(s, _mm_shuffle_ps(s, s, 1));
    return _mm_cvtss_f32(s);
}

/* out[i][j] = sum over blocks and lanes of a_i * b_j; a_i, b_j: rows of panel 0, the next
 * panel sa (sb) floats on. Rows past the matrix's edge point at a real row; the caller ignores
 * their sums. */
AVX2_FMA
static void dot_tile_avx2(int nblk, const float *a0, const float *a1, const float *a2,
                          const float *a3, size_t sa, const float *p0, const float *p1,
                          const float *p2, size_t sb, float out[4][3])
{
    __m256 c00 = _mm256_setzero_ps(), c01 = c00, c02 = c00, c10 = c00, c11 = c00, c12 = c00;
    __m256 c20 = c00, c21 = c00, c22 = c00, c30 = c00, c31 = c00, c32 = c00;
    for (int j = 0; j < nblk; j++) {
        size_t oa = j * sa, ob = j * sb;
        for (int h = 0; h < NR; h += 8) {
            __m256 b0 = _mm256_loadu_ps(p0 + ob + h), b1 = _mm256_loadu_ps(p1 + ob + h);
            __m256 b2 = _mm256_loadu_ps(p2 + ob + h);
            __m256 v = _mm256_loadu_ps(a0 + oa + h);
            c00 = _mm256_fmadd_ps(v, b0, c00), c01 = _mm256_fmadd_ps(v, b1, c01);
            c02 = _mm256_fmadd_ps(v, b2, c02);
            v = _mm256_loadu_ps(a1 + oa + h);
            c10 = _mm256_fmadd_ps(v, b0, c10), c11 = _mm256_fmadd_ps(v, b1, c11);
            c12 = _mm256_fmadd_ps(v, b2, c12);
            v = _mm256_loadu_ps(a2 + oa + h);
            c20 = _mm256_fmadd_ps(v, b0, c20), c21 = _mm256_fmadd_ps(v, b1, c21);
            c22 = _mm256_fmadd_ps(v, b2, c22);
            v = _mm256_loadu_ps(a3 + oa + h);
            c30 = _mm256_fmadd_ps(v, b0, c30), c31 = _mm256_fmadd_ps(v, b1, c31);
            c32 = _mm256_fmadd_ps(v, b2, c32);
        }
    }
    out[0][0] = hsum8(c00), out[0][1] = hsum8(c01), out[0][2] = hsum8(c02);
    out[1][0] = hsum8(c10), out[1][1] = hsum8(c11), out[1][2] = hsum8(c12);
    out[2][0] = hsum8(c20), out[2][1] = hsum8(c21), out[2][2] = hsum8(c22);
    out[3][0] = hsum8(c30), out[3][1] = hsum8(c31), out[3][2] = hsum8(c32);
}

/* In chunks of JB panels (the 4 rows of A stay in L1 across the columns), each chunk's sums
 * added to the previous chunks' in chunk order. */
static void dot_avx2(int M, int N, int nblk, const float *A, const float *B, float *C, int ldc)
{
    size_t sa = nn_gemm_panel_floats(M), sb = nn_gemm_panel_floats(N);
    for (int j0 = 0; j0 < nblk; j0 += JB) {
        int jn = nblk - j0 < JB ? nblk - j0 : JB;
        for (int m0 = 0; m0 < M; m0 += 4) {
            const float *a[4];
            for (int i = 0; i < 4; i++)
                a[i] = A + j0 * sa + (size_t)(m0 + i < M ? m0 + i : M - 1) * NR;
            for (int n0 = 0; n0 < N; n0 += 3) {
                const float *b[3];
                for (int j = 0; j < 3; j++)
                    b[j] = B + j0 * sb + (size_t)(n0 + j < N ? n0 + j : N - 1) * NR;
                float out[4][3];
                dot_tile_avx2(jn, a[0], a[1], a[2], a[3], sa, b[0], b[1], b[2], sb, out);
                for (int i = 0; i < 4 && m0 + i < M; i++)
                    for (int j = 0; j < 3 && n0 + j < N; j++) {
                        float *c = C + (size_t)(m0 + i) * ldc + n0 + j;
                        *c = j0 ? *c + out[i][j] : out[i][j];
                    }
            }
        }
    }
}
#endif

/* ------------------------------------------------------------------ entry points */

void nn_gemm_panels(int M, int K, int nblk, const float *A, const float *B, float *C)
{
    int groups = (M + MR - 1) / MR;
#if NN_GEMM_X86
    int avx2 = nn_gemm_uses_avx2();
#endif
    for (int k0 = 0; k0 < K; k0 += KC) {
        int kc = K - k0 < KC ? K - k0 : KC;
        for (int g0 = 0; g0 < groups; g0 += MC) {
            int g1 = g0 + MC < groups ? g0 + MC : groups;
            for (int j = 0; j < nblk; j++) {
                const float *b = B + j * nn_gemm_panel_floats(K) + (size_t)k0 * NR;
                for (int gi = g0; gi < g1; gi++) {
                    const float *a = A + (size_t)gi * K * MR + (size_t)k0 * MR;
                    float *c = C + j * nn_gemm_panel_floats(M) + (size_t)gi * MR * NR;
                    int rows = M - gi * MR < MR ? M - gi * MR : MR;
#if NN_GEMM_X86
                    if (avx2) {
                        panel_tile_avx2(kc, a, b, c, rows, k0 > 0);
                        continue;
                    }
#endif
                    panel_tile_c(kc, a, b, c, rows, k0 > 0);
                }
            }
        }
    }
}

void nn_gemm_dot(int M, int N, int nblk, const float *A, const float *B, float *C, int ldc)
{
#if NN_GEMM_X86
    if (nn_gemm_uses_avx2()) {
        dot_avx2(M, N, nblk, A, B, C, ldc);
        return;
    }
#endif
    dot_c(M, N, nblk, A, B, C, ldc);
}

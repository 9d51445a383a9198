/* gemm.c — the register-blocked products of nn_gemm.h: a 6 x 16 outer-product micro-kernel
 * (12 AVX2 accumulators, six broadcasts of A and two loads of B per step of K) over B panels
 * that the Winograd transforms wrote in place. K is blocked in chunks of KC and rows in groups of
 * MC so a chunk of A stays in L2 while a panel of B sits in L1; each C tile is loaded into the
 * accumulators before the next chunk, so the sum's order (and so the bits) does not depend on
 * the blocking. The weight gradient (a sum over tiles, which both operands hold along their
 * panel lanes) runs the same 6 x 16 outer products, broadcasting A from its panel rows and
 * reading B from chunks of its panels transposed (8 x 8 in registers) into 32 KiB of the
 * caller's scratch; a dot product along the lanes instead needs a horizontal sum per C element,
 * which costs more than the products at 16 to 64 tiles per image. Compiled for AVX2+FMA by function attributes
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
#define JB 32  /* most panels per chunk of the weight gradient's transposed B */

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

static void dot_c(int M, int N, int nblk, const float *A, const float *B, float *C, int ldc,
                  int ldg)
{
    size_t sa = nn_gemm_panel_floats(M), sb = nn_gemm_panel_floats(N);
    for (int m = 0; m < M; m++)
        for (int n = 0; n < N; n++) {
            float s = 0.0f;
            for (int j = 0; j < nblk; j++)
                for (int l = 0; l < NR; l++)
                    s += A[j * sa + (size_t)m * NR + l] * B[j * sb + (size_t)n * NR + l];
            C[(size_t)m * ldc + (size_t)(n / NR) * ldg + n % NR] = s;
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

/* Bt (rows k = 16 j + l of jn panels, ldb floats each) = the panels of B transposed: Bt[k][n] =
 * B[panel j][n][l], columns N..ldb zero. 8 x 8 blocks through registers. */
AVX2_FMA
static void transpose_panels(int N, int jn, const float *B, size_t sb, float *Bt, int ldb)
{
    for (int j = 0; j < jn; j++) {
        const float *P = B + j * sb;
        float *T = Bt + (size_t)j * NR * ldb;
        int n0 = 0;
        for (; n0 + 8 <= N; n0 += 8)
            for (int l0 = 0; l0 < NR; l0 += 8) {
                __m256 r0 = _mm256_loadu_ps(P + (n0 + 0) * NR + l0);
                __m256 r1 = _mm256_loadu_ps(P + (n0 + 1) * NR + l0);
                __m256 r2 = _mm256_loadu_ps(P + (n0 + 2) * NR + l0);
                __m256 r3 = _mm256_loadu_ps(P + (n0 + 3) * NR + l0);
                __m256 r4 = _mm256_loadu_ps(P + (n0 + 4) * NR + l0);
                __m256 r5 = _mm256_loadu_ps(P + (n0 + 5) * NR + l0);
                __m256 r6 = _mm256_loadu_ps(P + (n0 + 6) * NR + l0);
                __m256 r7 = _mm256_loadu_ps(P + (n0 + 7) * NR + l0);
                __m256 t0 = _mm256_unpacklo_ps(r0, r1), t1 = _mm256_unpackhi_ps(r0, r1);
                __m256 t2 = _mm256_unpacklo_ps(r2, r3), t3 = _mm256_unpackhi_ps(r2, r3);
                __m256 t4 = _mm256_unpacklo_ps(r4, r5), t5 = _mm256_unpackhi_ps(r4, r5);
                __m256 t6 = _mm256_unpacklo_ps(r6, r7), t7 = _mm256_unpackhi_ps(r6, r7);
                __m256 u0 = _mm256_shuffle_ps(t0, t2, 0x44), u1 = _mm256_shuffle_ps(t0, t2, 0xEE);
                __m256 u2 = _mm256_shuffle_ps(t1, t3, 0x44), u3 = _mm256_shuffle_ps(t1, t3, 0xEE);
                __m256 u4 = _mm256_shuffle_ps(t4, t6, 0x44), u5 = _mm256_shuffle_ps(t4, t6, 0xEE);
                __m256 u6 = _mm256_shuffle_ps(t5, t7, 0x44), u7 = _mm256_shuffle_ps(t5, t7, 0xEE);
                float *o = T + (size_t)l0 * ldb + n0;
                _mm256_storeu_ps(o + 0 * (size_t)ldb, _mm256_permute2f128_ps(u0, u4, 0x20));
                _mm256_storeu_ps(o + 1 * (size_t)ldb, _mm256_permute2f128_ps(u1, u5, 0x20));
                _mm256_storeu_ps(o + 2 * (size_t)ldb, _mm256_permute2f128_ps(u2, u6, 0x20));
                _mm256_storeu_ps(o + 3 * (size_t)ldb, _mm256_permute2f128_ps(u3, u7, 0x20));
                _mm256_storeu_ps(o + 4 * (size_t)ldb, _mm256_permute2f128_ps(u0, u4, 0x31));
                _mm256_storeu_ps(o + 5 * (size_t)ldb, _mm256_permute2f128_ps(u1, u5, 0x31));
                _mm256_storeu_ps(o + 6 * (size_t)ldb, _mm256_permute2f128_ps(u2, u6, 0x31));
                _mm256_storeu_ps(o + 7 * (size_t)ldb, _mm256_permute2f128_ps(u3, u7, 0x31));
            }
        for (int l = 0; l < NR; l++) {
            for (int n = n0; n < N; n++)
                T[(size_t)l * ldb + n] = P[n * NR + l];
            for (int n = N; n < ldb; n++)
                T[(size_t)l * ldb + n] = 0.0f;
        }
    }
}

#define OUTER_STEP(i, c0, c1)                                                                     \
    do {                                                                                          \
        __m256 ai = _mm256_broadcast_ss(a + ra[i] + l);                                           \
        c0 = _mm256_fmadd_ps(ai, b0, c0);                                                         \
        c1 = _mm256_fmadd_ps(ai, b1, c1);                                                         \
    } while (0)

/* c (rows x cols of a 6 x 16 tile, row stride ldc) (+)= sum over jn panels and their lanes l of
 * A[row i][16 j + l] * Bt[16 j + l][0..16): A in panel layout (row i of panel j at
 * a + j * sa + i * NR), Bt rows of ldb floats. */
AVX2_FMA
static void outer_tile_avx2(int jn, const float *a, size_t sa, const float *bt, int ldb, float *c,
                            int ldc, int rows, int cols, int load)
{
    float edge[MR * NR];
    float *t = c;
    int ldt = ldc;
    if (rows < MR || cols < NR) {   /* a partial tile: through a full-size copy */
        memset(edge, 0, sizeof edge);
        for (int i = 0; load && i < rows; i++)
            memcpy(edge + i * NR, c + (size_t)i * ldc, (size_t)cols * sizeof(float));
        t = edge, ldt = NR;
    }
    size_t ra[MR];
    for (int i = 0; i < MR; i++)
        ra[i] = (size_t)(i < rows ? i : 0) * NR;
    __m256 c00, c01, c10, c11, c20, c21, c30, c31, c40, c41, c50, c51;
    if (load) {
        c00 = _mm256_loadu_ps(t), c01 = _mm256_loadu_ps(t + 8);
        c10 = _mm256_loadu_ps(t + ldt), c11 = _mm256_loadu_ps(t + ldt + 8);
        c20 = _mm256_loadu_ps(t + 2 * ldt), c21 = _mm256_loadu_ps(t + 2 * ldt + 8);
        c30 = _mm256_loadu_ps(t + 3 * ldt), c31 = _mm256_loadu_ps(t + 3 * ldt + 8);
        c40 = _mm256_loadu_ps(t + 4 * ldt), c41 = _mm256_loadu_ps(t + 4 * ldt + 8);
        c50 = _mm256_loadu_ps(t + 5 * ldt), c51 = _mm256_loadu_ps(t + 5 * ldt + 8);
    } else {
        c00 = c01 = c10 = c11 = c20 = c21 = _mm256_setzero_ps();
        c30 = c31 = c40 = c41 = c50 = c51 = _mm256_setzero_ps();
    }
    for (int j = 0; j < jn; j++, a += sa)
        for (int l = 0; l < NR; l++, bt += ldb) {
            __m256 b0 = _mm256_loadu_ps(bt), b1 = _mm256_loadu_ps(bt + 8);
            OUTER_STEP(0, c00, c01);
            OUTER_STEP(1, c10, c11);
            OUTER_STEP(2, c20, c21);
            OUTER_STEP(3, c30, c31);
            OUTER_STEP(4, c40, c41);
            OUTER_STEP(5, c50, c51);
        }
    _mm256_storeu_ps(t, c00), _mm256_storeu_ps(t + 8, c01);
    _mm256_storeu_ps(t + ldt, c10), _mm256_storeu_ps(t + ldt + 8, c11);
    _mm256_storeu_ps(t + 2 * ldt, c20), _mm256_storeu_ps(t + 2 * ldt + 8, c21);
    _mm256_storeu_ps(t + 3 * ldt, c30), _mm256_storeu_ps(t + 3 * ldt + 8, c31);
    _mm256_storeu_ps(t + 4 * ldt, c40), _mm256_storeu_ps(t + 4 * ldt + 8, c41);
    _mm256_storeu_ps(t + 5 * ldt, c50), _mm256_storeu_ps(t + 5 * ldt + 8, c51);
    if (t != c)
        for (int i = 0; i < rows; i++)
            memcpy(c + (size_t)i * ldc, edge + i * NR, (size_t)cols * sizeof(float));
}
#undef OUTER_STEP

/* The weight gradient as outer products: chunks of panels of B transposed into bt (tile rows of
 * N rounded up to 16), then 6 x 16 tiles of C over the chunk, each chunk loading C where the
 * last one left it. */
static void dot_outer_avx2(int M, int N, int nblk, const float *A, const float *B, float *C,
                           int ldc, int ldg, float *bt)
{
    size_t sa = nn_gemm_panel_floats(M), sb = nn_gemm_panel_floats(N);
    int ldb = (N + NR - 1) / NR * NR, jb = nn_gemm_dot_chunk(N);
    for (int j0 = 0; j0 < nblk; j0 += jb) {
        int jn = nblk - j0 < jb ? nblk - j0 : jb;
        transpose_panels(N, jn, B + j0 * sb, sb, bt, ldb);
        for (int m0 = 0; m0 < M; m0 += MR)
            for (int n0 = 0; n0 < N; n0 += NR)
                outer_tile_avx2(jn, A + j0 * sa + (size_t)m0 * NR, sa, bt + n0, ldb,
                                C + (size_t)m0 * ldc + (size_t)(n0 / NR) * ldg, ldc,
                                M - m0 < MR ? M - m0 : MR,
                                N - n0 < NR ? N - n0 : NR, j0 > 0);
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

int nn_gemm_dot_chunk(int N)
{
    int ldb = (N + NR - 1) / NR * NR, jb = 512 / ldb; /* 16 x jb x ldb floats: 32 KiB */
    return jb < 1 ? 1 : jb > JB ? JB : jb;
}

size_t nn_gemm_dot_scratch_floats(int N)
{
    return (size_t)nn_gemm_dot_chunk(N) * NR * ((N + NR - 1) / NR * NR);
}

void nn_gemm_dot(int M, int N, int nblk, const float *A, const float *B, float *C, int ldc,
                 int ldg, float *scratch)
{
#if NN_GEMM_X86
    if (nn_gemm_uses_avx2()) {
        dot_outer_avx2(M, N, nblk, A, B, C, ldc, ldg, scratch);
        return;
    }
#endif
    (void)scratch;
    dot_c(M, N, nblk, A, B, C, ldc, ldg);
}

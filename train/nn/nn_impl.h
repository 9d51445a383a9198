/* nn_impl.h — what the op files share and users never see: the tape node, the graph struct, and
 * small helpers (recording a node, allocating a gradient, failing a step), and the test-only hook
 * of the conv band size. Not installed. */
#ifndef E3G_NN_IMPL_H
#define E3G_NN_IMPL_H

#include "nn.h"
#include "threads.h"

/* Hot loops compiled twice, for AVX2 and for the baseline, the loader picking one (GCC's
 * target_clones). No FMA in either (ISO C mode leaves contraction off), so both give the same
 * bits. */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
#define NN_SIMD_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define NN_SIMD_CLONES
#endif

/* e^x in float without a library call, so loops around it become vector code (Cephes' expf:
 * x = n ln2 + r, |r| <= ln2 / 2, a degree-6 polynomial for e^r, 2^n through the exponent bits;
 * within 2 ulp of expf). x is clamped to [-87, 88]: no infinities, no denormal results. */
static inline float nn_expf(float x)
{
    x = x > -87.0f ? x : -87.0f;
    x = x < 88.0f ? x : 88.0f;
    /* round to nearest by the 1.5 * 2^23 trick (no library call, no branch) */
    float n = (x * 1.44269504088896341f + 12582912.0f) - 12582912.0f;
    float r = x - n * 0.693359375f - n * -2.12194440e-4f;
    float p = 1.9875691500e-4f;
    p = p * r + 1.3981999507e-3f;
    p = p * r + 8.3334519073e-3f;
    p = p * r + 4.1665795894e-2f;
    p = p * r + 1.6666665459e-1f;
    p = p * r + 5.0000001201e-1f;
    p = p * r * r + r + 1.0f;
    union {
        int32_t i;
        float f;
    } scale = {.i = ((int32_t)n + 127) * (1 << 23)};
    return p * scale.f;
}

typedef struct nn_node nn_node;
typedef void (*nn_backward_fn)(e3g_nn_graph *g, nn_node *nd);

/* One recorded op: its backward reads the inputs, the output (with out->g filled) and what the
 * forward saved, and accumulates into the inputs' gradients. */
struct nn_node {
    nn_backward_fn backward;
    e3g_nn_tensor *in[3];
    e3g_nn_tensor *out;
    float *saved[3];
    int i[6];
    float f[4];
    const void *ptr;
};

#define NN_OP_SCRATCH_SLOTS 4

typedef struct nn_block {
    char *mem;
    size_t cap, used;
} nn_block;

struct e3g_nn_graph {
    nn_block main;           /* the planned arena */
    nn_block *extra;         /* overflow blocks of a step that did not fit */
    int nextra, capextra;
    size_t used, peak;       /* bytes handed out this step / most ever in one step */
    int grew;
    nn_node *nodes;
    int nnodes, capnodes;
    int record;
    e3g_nn_gather_fn gather;    /* e3g_nn_graph_set_gather */
    void *gather_ctx;
    int gather_items, gather_local, gather_total;
    float *op_scratch[NN_OP_SCRATCH_SLOTS];   /* nn_op_scratch */
    size_t op_cap[NN_OP_SCRATCH_SLOTS];
    char err[1024];
};

/* Records the first error of the step; returns NULL so ops can `return nn_fail(...)`. */
e3g_nn_tensor *nn_fail(e3g_nn_graph *g, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
/* Aligned, zeroed arena memory. */
void *nn_alloc(e3g_nn_graph *g, size_t bytes);
/* Aligned arena memory left uninitialised, for buffers an op overwrites in full. */
void *nn_alloc_raw(e3g_nn_graph *g, size_t bytes);
/* An output tensor whose needs_grad is the OR of the inputs'. */
e3g_nn_tensor *nn_out(e3g_nn_graph *g, int n, int c, int h, int w, e3g_nn_tensor *a,
                      e3g_nn_tensor *b, e3g_nn_tensor *c2);
/* Appends a node if the graph records and out needs a gradient; NULL otherwise. */
nn_node *nn_record(e3g_nn_graph *g, nn_backward_fn bw, e3g_nn_tensor *out, e3g_nn_tensor *a,
                   e3g_nn_tensor *b, e3g_nn_tensor *c);
/* t->g, allocated zeroed on first use; NULL if t does not need a gradient. */
float *nn_grad(e3g_nn_graph *g, e3g_nn_tensor *t);
/* As nn_grad, but a gradient allocated by this call is left uninitialised and *fresh set to 1:
 * the caller then writes every element (=) instead of accumulating (+=), saving the zeroing
 * pass over the biggest buffers of a step. *fresh 0: accumulate as usual. */
float *nn_grad_fresh(e3g_nn_graph *g, e3g_nn_tensor *t, int *fresh);
int nn_same_shape(const e3g_nn_tensor *a, const e3g_nn_tensor *b);

/* Per-item partials of an op's batch (part: items rows of len doubles) -> the rows of every item
 * of the global batch in item order (part itself without a gather, else arena memory), their
 * count in *total. NULL (error recorded) when a gather is set for another item count. */
const double *nn_items_gather(e3g_nn_graph *g, const double *part, int items, int64_t len,
                              int *total);
/* sum[j] = rows[0][j] + rows[1][j] + ... in item order, in double. */
void nn_items_sum(const double *rows, int total, int64_t len, double *sum);

/* Scratch of one op call, shared by its threads: slot 0..NN_OP_SCRATCH_SLOTS-1, at least
 * `floats` floats, contents undefined, valid until the next call with that slot (ops run one
 * at a time, forward and backward alike). Outside the arena: big transient buffers (the
 * Winograd transforms of a whole batch) would otherwise stay allocated for the whole step.
 * Grown on first use, so a repeated step allocates nothing. */
float *nn_op_scratch(e3g_nn_graph *g, int slot, size_t floats);

/* Per-thread scratch that persists between calls (grown on first use, so a repeated step
 * allocates nothing): slot 0..3, at least `floats` floats, contents undefined. For work inside a
 * parallel chunk, where an arena buffer per chunk would cost chunks x size. */
float *nn_workspace(int slot, size_t floats);

/* Fixed chunk for elementwise loops: boundaries depend on the size only. */
#define NN_ELEM_CHUNK 16384

/* Test-only hook (ops_conv.c): target output pixels per conv work item, so the tests can force
 * many small bands; cols <= 0 restores the default 2048. */
void e3g_nn_set_conv_band_cols_for_tests(int cols);

/* ops_winograd.c: the 3x3 stride-1 pad-1 convolution by Winograd F(4x4, 3x3), which conv2d
 * takes when nn_conv_winograd_applies; band_cols: target output pixels per work item. Inputs
 * checked by conv2d. The test-only hook turns it off (on 0) to compare with im2col. */
int nn_conv_winograd_applies(const e3g_nn_tensor *x, const e3g_nn_tensor *w, int stride, int pad);
e3g_nn_tensor *nn_conv3x3_winograd(e3g_nn_graph *g, e3g_nn_tensor *x, e3g_nn_tensor *w,
                                   e3g_nn_tensor *b, int band_cols);
void e3g_nn_set_conv_winograd_for_tests(int on);

/* Test-only hook (ops_attn.c): 1 computes attention the plain way, keeping the T x T softmax
 * of every head for backward; 0 (the default) in blocks with memory linear in the tokens. */
void e3g_nn_set_attention_naive_for_tests(int on);

#endif

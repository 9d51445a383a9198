/* bench_nn_dnnl.c — the same conv2d forward+backward shapes as bench_nn, through oneDNN's C API
 * (Debian libdnnl-dev, OpenMP threads: OMP_NUM_THREADS), to compare with train/nn's im2col +
 * OpenBLAS path. Two layouts: plain NCHW (what an NCHW library would hand over) and the layouts
 * oneDNN picks itself ("any", reorders not timed). Only a measurement: train/nn does not use
 * oneDNN. Prints `name: value unit` lines. */
#include <dnnl.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define CK(x)                                                                  \
    do {                                                                       \
        dnnl_status_t s_ = (x);                                                \
        if (s_ != dnnl_success) {                                              \
            fprintf(stderr, "bench_nn_dnnl: %s failed (%d)\n", #x, (int)s_);   \
            exit(1);                                                           \
        }                                                                      \
    } while (0)

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static dnnl_memory_t mem_for(const dnnl_memory_desc_t *md, dnnl_engine_t eng)
{
    dnnl_memory_t m;
    CK(dnnl_memory_create(&m, md, eng, DNNL_MEMORY_ALLOCATE));
    void *p;
    CK(dnnl_memory_get_data_handle(m, &p));
    size_t n = dnnl_memory_desc_get_size(md) / sizeof(float);
    for (size_t i = 0; i < n; i++)
        ((float *)p)[i] = (float)((i * 2654435761u) % 1000) * 1e-3f - 0.5f;
    return m;
}

static void bench(dnnl_engine_t eng, dnnl_stream_t st, const char *name, int N, int C, int O,
                  int k, int S, int any, int reps)
{
    dnnl_dims_t sd = {N, C, S, S}, wd = {O, C, k, k}, bd = {O}, dd = {N, O, S, S};
    dnnl_dims_t strides = {1, 1}, pad = {k / 2, k / 2};
    dnnl_memory_desc_t src, wei, bia, dst;
    CK(dnnl_memory_desc_init_by_tag(&src, 4, sd, dnnl_f32, any ? dnnl_format_tag_any : dnnl_nchw));
    CK(dnnl_memory_desc_init_by_tag(&wei, 4, wd, dnnl_f32, any ? dnnl_format_tag_any : dnnl_oihw));
    CK(dnnl_memory_desc_init_by_tag(&bia, 1, bd, dnnl_f32, dnnl_x));
    CK(dnnl_memory_desc_init_by_tag(&dst, 4, dd, dnnl_f32, any ? dnnl_format_tag_any : dnnl_nchw));
    dnnl_convolution_desc_t fd, bdd, bwd;
    CK(dnnl_convolution_forward_desc_init(&fd, dnnl_forward_training, dnnl_convolution_direct,
                                          &src, &wei, &bia, &dst, strides, pad, pad));
    dnnl_primitive_desc_t fpd, dpd, wpd;
    CK(dnnl_primitive_desc_create(&fpd, &fd, NULL, eng, NULL));
    CK(dnnl_convolution_backward_data_desc_init(&bdd, dnnl_convolution_direct, &src, &wei, &dst,
                                                strides, pad, pad));
    CK(dnnl_primitive_desc_create(&dpd, &bdd, NULL, eng, fpd));
    CK(dnnl_convolution_backward_weights_desc_init(&bwd, dnnl_convolution_direct, &src, &wei,
                                                   &bia, &dst, strides, pad, pad));
    CK(dnnl_primitive_desc_create(&wpd, &bwd, NULL, eng, fpd));
    const dnnl_memory_desc_t *msrc = dnnl_primitive_desc_query_md(fpd, dnnl_query_src_md, 0);
    const dnnl_memory_desc_t *mwei = dnnl_primitive_desc_query_md(fpd, dnnl_query_weights_md, 0);
    const dnnl_memory_desc_t *mdst = dnnl_primitive_desc_query_md(fpd, dnnl_query_dst_md, 0);
    const dnnl_memory_desc_t *mdsrc = dnnl_primitive_desc_query_md(dpd, dnnl_query_diff_src_md, 0);
    const dnnl_memory_desc_t *mddst = dnnl_primitive_desc_query_md(wpd, dnnl_query_diff_dst_md, 0);
    const dnnl_memory_desc_t *mdwei = dnnl_primitive_desc_query_md(wpd, dnnl_query_diff_weights_md, 0);
    const dnnl_memory_desc_t *mdsrc_w = dnnl_primitive_desc_query_md(wpd, dnnl_query_src_md, 0);
    const dnnl_memory_desc_t *mwei_d = dnnl_primitive_desc_query_md(dpd, dnnl_query_weights_md, 0);
    const dnnl_memory_desc_t *mddst_d = dnnl_primitive_desc_query_md(dpd, dnnl_query_diff_dst_md, 0);
    dnnl_memory_t Ms = mem_for(msrc, eng), Mw = mem_for(mwei, eng), Mb = mem_for(&bia, eng);
    dnnl_memory_t Md = mem_for(mdst, eng), Mds = mem_for(mdsrc, eng), Mdd = mem_for(mddst, eng);
    dnnl_memory_t Mdw = mem_for(mdwei, eng), Mdb = mem_for(&bia, eng);
    dnnl_memory_t Msw = mem_for(mdsrc_w, eng), Mwd = mem_for(mwei_d, eng), Mddd = mem_for(mddst_d, eng);
    dnnl_primitive_t pf, pdd, pw;
    CK(dnnl_primitive_create(&pf, fpd));
    CK(dnnl_primitive_create(&pdd, dpd));
    CK(dnnl_primitive_create(&pw, wpd));
    dnnl_exec_arg_t af[] = {{DNNL_ARG_SRC, Ms}, {DNNL_ARG_WEIGHTS, Mw}, {DNNL_ARG_BIAS, Mb},
                            {DNNL_ARG_DST, Md}};
    dnnl_exec_arg_t ad[] = {{DNNL_ARG_DIFF_DST, Mddd}, {DNNL_ARG_WEIGHTS, Mwd},
                            {DNNL_ARG_DIFF_SRC, Mds}};
    dnnl_exec_arg_t aw[] = {{DNNL_ARG_SRC, Msw}, {DNNL_ARG_DIFF_DST, Mdd},
                            {DNNL_ARG_DIFF_WEIGHTS, Mdw}, {DNNL_ARG_DIFF_BIAS, Mdb}};
    double best = 1e30;
    for (int i = 0; i <= reps; i++) {
        double t = now();
        CK(dnnl_primitive_execute(pf, st, 4, af));
        CK(dnnl_primitive_execute(pdd, st, 3, ad));
        CK(dnnl_primitive_execute(pw, st, 4, aw));
        CK(dnnl_stream_wait(st));
        t = now() - t;
        if (i > 0 && t < best)
            best = t;
    }
    double fl = 6.0 * O * (double)C * k * k * N * S * S;
    printf("dnnl_conv_%s_%s_fwd_bwd: %.1f GFLOP/s\n", name, any ? "any" : "nchw", fl / best * 1e-9);
    fflush(stdout);
    dnnl_memory_t all[] = {Ms, Mw, Mb, Md, Mds, Mdd, Mdw, Mdb, Msw, Mwd, Mddd};
    for (size_t i = 0; i < sizeof all / sizeof all[0]; i++)
        dnnl_memory_destroy(all[i]);
    dnnl_primitive_destroy(pf), dnnl_primitive_destroy(pdd), dnnl_primitive_destroy(pw);
    dnnl_primitive_desc_destroy(fpd), dnnl_primitive_desc_destroy(dpd);
    dnnl_primitive_desc_destroy(wpd);
}

int main(void)
{
    const char *r = getenv("E3G_BENCH_REPS");
    int reps = r && atoi(r) > 0 ? atoi(r) : 3;
    dnnl_engine_t eng;
    dnnl_stream_t st;
    CK(dnnl_engine_create(&eng, dnnl_cpu, 0));
    CK(dnnl_stream_create(&st, eng, dnnl_stream_default_flags));
    for (int any = 0; any < 2; any++) {
        bench(eng, st, "dec_g_16to64_128", 4, 16, 64, 3, 128, any, reps);
        bench(eng, st, "dec_a_16to128_128", 4, 16, 128, 3, 128, any, reps);
        bench(eng, st, "unet_64to64_64", 4, 64, 64, 3, 64, any, reps);
        bench(eng, st, "unet_128to128_64", 4, 128, 128, 3, 64, any, reps);
        bench(eng, st, "unet_1x1_128to128_64", 4, 128, 128, 1, 64, any, reps);
    }
    dnnl_stream_destroy(st);
    dnnl_engine_destroy(eng);
    return 0;
}

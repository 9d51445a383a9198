# train/nn: the CPU neural-network library (tensors, tape, ops, Adam, UNet, decoders). Needs
# core/base, core/io (checkpoints are npz) and OpenBLAS — no geometry or image library.
nn_sources = files('graph.c', 'params.c', 'ops_conv.c', 'ops_winograd.c', 'gemm.c', 'ops_norm.c', 'ops_elem.c',
                   'ops_attn.c', 'ops_sample.c', 'ops_loss.c', 'ops_vgg.c', 'optim.c', 'unet.c')
# -fno-trapping-math: no FP traps are ever enabled, so compares may be if-converted (the clamps
# of nn_expf, nn_impl.h) and such loops become vector code; it changes no result (no
# reassociation, no contraction: bit-exact determinism stays).
e3g_nn = static_library('e3g_nn', nn_sources, dependencies : [base_dep, io_dep, openblas_dep],
                        c_args : cc.get_supported_arguments('-fno-trapping-math'))
nn_dep = declare_dependency(link_with : e3g_nn, include_directories : include_directories('.'),
                            dependencies : [base_dep, io_dep, openblas_dep])

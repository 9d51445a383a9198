# Benchmarks: `./e3gen bench [NAME]` runs bench_NAME (all when no name). Each prints
# `name: value unit` lines. Not part of the test suite.
benchmarks = {
  'subdiv' : ['bench_subdiv.c'],
  'bake' : ['bench_bake.c', '../../bake/uvmap.c', '../../bake/volume.c'],
  'views' : ['bench_views.c', '../../bake/views.c', '../../bake/views_shard.c'],
  'raster' : ['bench_raster.c'],
}
foreach name, srcs : benchmarks
  executable('bench_' + name, srcs, dependencies : subdiv_dep)
endforeach
# nn: links the neural-network library of train/nn.
executable('bench_nn', 'bench_nn.c', dependencies : nn_dep)
# nn_dnnl: the same conv shapes through oneDNN, for comparison only; built when libdnnl-dev is.
dnnl_lib = cc.find_library('dnnl', has_headers : ['dnnl.h'], required : false)
if dnnl_lib.found()
  executable('bench_nn_dnnl', 'bench_nn_dnnl.c', dependencies : dnnl_lib)
endif

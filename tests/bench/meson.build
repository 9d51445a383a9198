# Benchmarks: `./e3gen bench [NAME]` runs bench_NAME (all when no name). Each prints
# `name: value unit` lines. Not part of the test suite.
benchmarks = {
  'subdiv' : [subdiv_dep, synth_dep],
  'bake' : [bake_dep, subdiv_dep, synth_dep],
  'views' : [views_dep, subdiv_dep, synth_dep],
  'raster' : [splat_dep, image_dep],
  'nn' : [nn_dep],
  'train' : [train_dep],
  'deform' : [body_dep, bake_dep, subdiv_dep, synth_dep],
}
foreach name, deps : benchmarks
  executable('bench_' + name, 'bench_' + name + '.c', dependencies : deps)
endforeach
# nn_dnnl: the same conv shapes through oneDNN, for comparison only; built when libdnnl-dev is.
dnnl_lib = cc.find_library('dnnl', has_headers : ['dnnl.h'], required : false)
if dnnl_lib.found()
  executable('bench_nn_dnnl', 'bench_nn_dnnl.c', dependencies : dnnl_lib)
endif
# export: the export formats on the fitted avatars of a finished default run (bytes, time, PSNR
# of the decoded renders; splat-transform beside them). glb_dep is a disabler without tinygltf,
# Draco or meshoptimizer: then this benchmark is not built.
executable('bench_export', 'bench_export.c', 'draco_decode_bridge.cpp',
  dependencies : [export_pose_dep, glb_dep, spz_dep, draco_dep, meshopt_dep, jansson_dep],
  c_args : ['-DE3G_BENCH_SOURCE_ROOT="' + meson.project_source_root() + '"'])

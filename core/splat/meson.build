# core/splat: 3D Gaussians (arrays, quaternions, Inria PLY) and the tile rasterizer, forward and
# backward.
splat_lib = static_library('e3g_splat',
  files('gaussians.c', 'gaussians_ply.c', 'splat_common.c', 'splat_forward.c', 'splat_backward.c'),
  dependencies : [base_dep, camera_dep])
splat_dep = declare_dependency(link_with : splat_lib, include_directories : include_directories('.'),
  dependencies : [base_dep, camera_dep])

# bake/: the bake stage, e3g-bake — Embree on the dense template: the UV map, the skinning volume
# and the anchors' initial scales. The library is shared with the tests and benchmarks.
bake_lib = static_library('e3g_bake', files('uvmap_bake.c', 'volume_bake.c'),
  dependencies : [body_dep])
bake_dep = declare_dependency(link_with : bake_lib, include_directories : include_directories('.'),
  dependencies : [body_dep])

e3g_bake_exe = executable('e3g-bake', 'bake_main.c', dependencies : bake_dep)
stage_programs += {'e3g-bake' : e3g_bake_exe}

# bake/: the stage programs that use Embree on the dense template and the scans. One line per
# program; the bake library (UV map, skinning volume) is shared with the tests and benchmarks.
bake_lib = static_library('e3g_bake', files('uvmap.c', 'volume.c'),
  include_directories : inc, dependencies : subdiv_dep)
bake_dep = declare_dependency(link_with : bake_lib, include_directories : include_directories('.'),
  dependencies : subdiv_dep)

e3g_bake_exe = executable('e3g-bake', 'bake_main.c', dependencies : bake_dep)

# views (e3g-views): multi-view renders of the scans, identity shards, contact sheet.
views_lib = static_library('e3g_views', files('views.c', 'views_shard.c', 'contact_sheet.c'),
  include_directories : inc, dependencies : core_dep)
views_dep = declare_dependency(link_with : views_lib, include_directories : include_directories('.'),
  dependencies : core_dep)
e3g_views_exe = executable('e3g-views', 'views_main.c', dependencies : views_dep)

# scans (e3g-scans): synthetic clothed subjects and the THuman2.0 reader.
scans_lib = static_library('e3g_scans',
  files('scans_params.c', 'scans_layers.c', 'scans_paint.c', 'scans_synth.c', 'thuman.c'),
  include_directories : inc, dependencies : core_dep)
scans_dep = declare_dependency(link_with : scans_lib, include_directories : include_directories('.'),
  dependencies : core_dep)
e3g_scans_exe = executable('e3g-scans', 'scans_main.c', dependencies : scans_dep)

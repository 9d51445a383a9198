# dataset/: dataset preprocessing — e3g-scans (synthetic clothed subjects, the THuman2.0 reader)
# and e3g-views (Embree multi-view renders, identity shards, the contact sheet).
scans_lib = static_library('e3g_scans',
  files('scans_params.c', 'scans_layers.c', 'scans_paint.c', 'scans_synth.c', 'thuman.c'),
  dependencies : [body_dep, mesh_dep, image_dep])
scans_dep = declare_dependency(link_with : scans_lib, include_directories : include_directories('.'),
  dependencies : [body_dep, mesh_dep, image_dep])
e3g_scans_exe = executable('e3g-scans', 'scans_main.c', dependencies : scans_dep)

views_lib = static_library('e3g_views', files('views.c', 'views_shard.c', 'contact_sheet.c'),
  dependencies : [body_dep, mesh_dep, image_dep, camera_dep, geom_dep])
views_dep = declare_dependency(link_with : views_lib, include_directories : include_directories('.'),
  dependencies : [body_dep, mesh_dep, image_dep, camera_dep, geom_dep])
e3g_views_exe = executable('e3g-views', 'views_main.c', dependencies : views_dep)

stage_programs += {'e3g-scans' : e3g_scans_exe, 'e3g-views' : e3g_views_exe}

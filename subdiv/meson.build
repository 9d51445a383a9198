subdiv_lib = static_library('e3g_subdiv',
  files('synth_body.c', 'synth_skeleton.c', 'synth_mesh.c', 'synth_tube.c', 'synth_parts.c',
        'synth_head.c', 'synth_atlas.c', 'synth_skin.c', 'synth_regressor.c', 'synth_hands.c',
        'synth_shape.c', 'synth_expr.c',
        'preview.c', 'dense.c', 'osd_bridge.cpp'),
  include_directories : inc, dependencies : [core_dep, osd_dep])
subdiv_dep = declare_dependency(link_with : subdiv_lib, dependencies : [core_dep, osd_dep])

e3g_body_exe = executable('e3g-body', 'body_main.c', dependencies : subdiv_dep)
e3g_subdiv_exe = executable('e3g-subdiv', 'subdiv_main.c', dependencies : subdiv_dep)

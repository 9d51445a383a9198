# body/: the body stage, e3g-body — validates an SMPL-X model or builds the project's synthetic
# body (synth_*.c, a library of its own: subdiv's tests and benchmarks build bodies too), and
# renders previews.
synth_lib = static_library('e3g_synth',
  files('synth_body.c', 'synth_skeleton.c', 'synth_mesh.c', 'synth_tube.c', 'synth_parts.c',
        'synth_head.c', 'synth_atlas.c', 'synth_skin.c', 'synth_regressor.c', 'synth_hands.c',
        'synth_shape.c', 'synth_expr.c'),
  dependencies : [body_dep])
synth_dep = declare_dependency(link_with : synth_lib, include_directories : include_directories('.'),
  dependencies : [body_dep])

preview_lib = static_library('e3g_preview', files('preview.c'),
  dependencies : [body_dep, image_dep])
preview_dep = declare_dependency(link_with : preview_lib, include_directories : include_directories('.'),
  dependencies : [body_dep, image_dep])

e3g_body_exe = executable('e3g-body', 'body_main.c', dependencies : [synth_dep, preview_dep])
stage_programs += {'e3g-body' : e3g_body_exe}

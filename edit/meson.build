# edit/: e3g-edit — part masks on the UV layout, attribute transfer and local editing of avatars.
# e3g_edit: the regions (parts.c), re-decoding, transfer and direct edits (edit.c) and the texture
# optimisation (texture.c), on the train library's decoders and backward and the evaluation
# renderer of e3g-sample (train/render_eval.c).
edit_lib = static_library('e3g_edit', files('parts.c', 'edit.c', 'texture.c'),
                          dependencies : [sample_dep, geom_dep])
edit_dep = declare_dependency(link_with : edit_lib, include_directories : include_directories('.'),
                              dependencies : [sample_dep, geom_dep])
e3g_edit_exe = executable('e3g-edit', 'edit_main.c', dependencies : edit_dep)
stage_programs += {'e3g-edit' : e3g_edit_exe}

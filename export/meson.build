# export/: e3g-render, the viewer of outputs (core splat rasterizer); the export stage's
# e3g-export joins it here.
e3g_render_exe = executable('e3g-render', 'render_main.c', dependencies : core_dep)

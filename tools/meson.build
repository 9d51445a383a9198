# tools/: user tools beside the stages (e3g-render, the viewer of Gaussian outputs) and build
# tools (e3g-embed embeds the default config into the driver).
e3g_render_exe = executable('e3g-render', 'render_main.c',
  dependencies : [splat_dep, io_dep, image_dep, camera_dep])

embed = executable('e3g-embed', 'embed.c', native : true)

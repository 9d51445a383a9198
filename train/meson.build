# train/: the training stage and the libraries it stands on.
subdir('nn')

# The code cache (16-bit codes and Adam moments, train/codes.npz): no network, so its own library.
codecache_lib = static_library('e3g_codecache', files('codecache.c'),
  dependencies : [base_dep, io_dep])
codecache_dep = declare_dependency(link_with : codecache_lib,
  include_directories : include_directories('.'), dependencies : [base_dep, io_dep])

# Line charts as PNG (train/loss.png): its own library so the code cache needs no image library.
plot_lib = static_library('e3g_plot', files('plot.c'), dependencies : [base_dep, image_dep])
plot_dep = declare_dependency(link_with : plot_lib, include_directories : include_directories('.'),
  dependencies : [base_dep, image_dep])

# train/: the training stage (e3g-train) and the libraries it stands on.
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

# e3g_train: the train-level modules on top of train/nn: the perceptual loss, the training data,
# the avatar model and the fitting loop. Add a module by adding its file to train_sources.
# comm.c: the process group of `mpirun -n N e3g-train` (MPI when meson finds one; without it the
# same calls for one process, so the build and the tests need no MPI).
train_sources = files('perceptual.c', 'subjects.c', 'avatar_model.c', 'fit.c', 'comm.c', 'diffusion.c', 'model.c', 'inception.c', 'fid.c')
train_deps = [nn_dep, io_dep, body_dep, splat_dep, image_dep, camera_dep, codecache_dep, plot_dep]
mpi_dep = dependency('mpi', language : 'c', required : false)
train_c_args = []
if mpi_dep.found()
  train_deps += [mpi_dep]
  train_c_args += ['-DE3G_HAVE_MPI']
endif
e3g_train = static_library('e3g_train', train_sources, dependencies : train_deps,
                           c_args : train_c_args)
train_dep = declare_dependency(link_with : e3g_train,
                               include_directories : include_directories('.'),
                               dependencies : train_deps)
e3g_train_exe = executable('e3g-train', 'train_main.c', dependencies : train_dep)
stage_programs += {'e3g-train' : e3g_train_exe}

# e3g-sample: avatars drawn from the prior of train/model.npz and the memorisation measures
# (train/sample.h), on the evaluation renderer (render_eval.h); a library of its own so that the
# unit tests link it and train_sources stays as it is.
sample_lib = static_library('e3g_sample', files('render_eval.c', 'sample.c'),
                            dependencies : train_dep)
sample_dep = declare_dependency(link_with : sample_lib,
                                include_directories : include_directories('.'),
                                dependencies : train_dep)
e3g_sample_exe = executable('e3g-sample', 'sample_main.c', dependencies : sample_dep)
stage_programs += {'e3g-sample' : e3g_sample_exe}

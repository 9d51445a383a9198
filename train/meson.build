# train/: the training stage and the libraries it stands on.
subdir('nn')

# e3g_train: the train-level modules on top of train/nn (perceptual loss; the avatar model and
# fitting join here). Add a module by adding its file to train_sources.
train_sources = files('perceptual.c')
e3g_train = static_library('e3g_train', train_sources, dependencies : [nn_dep, io_dep])
train_dep = declare_dependency(link_with : e3g_train,
                               include_directories : include_directories('.'),
                               dependencies : [nn_dep, io_dep])

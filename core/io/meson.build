# core/io: npy/npz files (zlib) and the restricted pickle reader.
io_lib = static_library('e3g_io', files('npy.c', 'unpickle.c'),
  dependencies : [base_dep, zlib_dep])
io_dep = declare_dependency(link_with : io_lib, include_directories : include_directories('.'),
  dependencies : [base_dep, zlib_dep])

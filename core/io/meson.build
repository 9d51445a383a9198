# core/io: npy/npz files (zlib), the value and layout checks of artifact loaders, and the
# restricted pickle reader.
io_lib = static_library('e3g_io', files('npy.c', 'unpickle.c', 'array_checks.c'),
  dependencies : [base_dep, zlib_dep])
io_dep = declare_dependency(link_with : io_lib, include_directories : include_directories('.'),
  dependencies : [base_dep, zlib_dep])

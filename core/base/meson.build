# core/base: errors, logging and progress, files, hashing, threads, config and its schema,
# option parsing, JSON helpers, near-miss suggestions. The driver links this library only.
base_deps = [m_dep, threads_dep, inih_dep, jansson_dep, xxhash_dep]
base_lib = static_library('e3g_base',
  files('e3g.c', 'fsutil.c', 'log.c', 'hash.c', 'threads.c', 'config.c', 'config_schema.c',
        'cli.c', 'json_util.c', 'suggest.c'),
  dependencies : base_deps)
base_dep = declare_dependency(link_with : base_lib, include_directories : include_directories('.'),
  dependencies : base_deps)

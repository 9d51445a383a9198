project('e3gen', ['c', 'cpp'],
  version : '0.1.0',
  license : 'MIT',
  meson_version : '>= 1.0',
  default_options : ['c_std=c17', 'cpp_std=c++17', 'warning_level=2', 'buildtype=release',
                     'b_ndebug=false'])

cc = meson.get_compiler('c')
cxx = meson.get_compiler('cpp')

add_project_arguments('-D_GNU_SOURCE', '-D_FILE_OFFSET_BITS=64', language : ['c', 'cpp'])
# -O2 from buildtype=release; no -ffast-math anywhere: bit-exact determinism matters more.

if get_option('sanitize')
  san = ['-fsanitize=address,undefined', '-fno-omit-frame-pointer', '-fno-sanitize-recover=undefined']
  add_project_arguments(san, language : ['c', 'cpp'])
  add_project_link_arguments(san, language : ['c', 'cpp'])
endif

m_dep = cc.find_library('m')
threads_dep = dependency('threads')
zlib_dep = dependency('zlib')
inih_dep = dependency('inih')
jansson_dep = dependency('jansson')
xxhash_dep = dependency('libxxhash')
oiio_dep = dependency('OpenImageIO')
embree_dep = cc.find_library('embree3', has_headers : ['embree3/rtcore.h'])
osd_dep = declare_dependency(dependencies : cxx.find_library('osdCPU'),
                             include_directories : include_directories('/usr/include/opensubdiv', is_system : true))
cmocka_dep = dependency('cmocka', required : false)

inc = include_directories('.', 'core')

# Embedding the default config into the driver: a tiny generator, built for this machine.
embed = executable('e3g-embed', 'tools/embed.c', native : true)

subdir('core')
subdir('subdiv')
subdir('bake')
subdir('pipeline')
subdir('export')
subdir('train')
subdir('tests')

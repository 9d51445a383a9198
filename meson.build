project('e3gen', ['c', 'cpp'],
  version : '0.1.0',
  license : 'MIT',
  meson_version : '>= 1.0',
  default_options : ['c_std=c17', 'cpp_std=c++17', 'warning_level=2', 'buildtype=release',
                     'b_ndebug=false'])

cc = meson.get_compiler('c')
cxx = meson.get_compiler('cpp')

add_project_arguments('-D_GNU_SOURCE', '-D_FILE_OFFSET_BITS=64', language : ['c', 'cpp'])
# -O3 from buildtype=release; no -ffast-math anywhere: bit-exact determinism matters more.

if get_option('sanitize')
  san = ['-fsanitize=address,undefined', '-fno-omit-frame-pointer', '-fno-sanitize-recover=undefined']
  add_project_arguments(san, language : ['c', 'cpp'])
  add_project_link_arguments(san, language : ['c', 'cpp'])
endif

# External dependencies, found once here; each library below declares only the ones it uses
# (docs/design.md, "Libraries").
m_dep = cc.find_library('m')
threads_dep = dependency('threads')
zlib_dep = dependency('zlib')
inih_dep = dependency('inih')
jansson_dep = dependency('jansson')
xxhash_dep = dependency('libxxhash')
oiio_dep = dependency('OpenImageIO')
embree_dep = cc.find_library('embree3', has_headers : ['embree3/rtcore.h'])
# Debian's openmesh.pc has a wrong libdir; find the library itself.
openmesh_dep = cxx.find_library('OpenMeshCore', has_headers : ['OpenMesh/Core/IO/MeshIO.hh'])
osd_dep = declare_dependency(dependencies : cxx.find_library('osdCPU'),
                             include_directories : include_directories('/usr/include/opensubdiv', is_system : true))
openblas_dep = dependency('openblas')
cmocka_dep = dependency('cmocka', required : false)

# Stage programs register themselves here (name -> executable); the driver's program table is
# generated from it (pipeline/meson.build), so the stage graph names programs, never folders.
stage_programs = {}

subdir('core')     # the shared libraries: base, io, image, mesh, camera, geom, body, splat
subdir('body')     # e3g-body and the synthetic body
subdir('subdiv')   # e3g-subdiv (OpenSubdiv)
subdir('bake')     # e3g-bake (Embree)
subdir('dataset')  # e3g-scans, e3g-views
subdir('train')    # train/nn (the neural-network library)
subdir('export')   # e3g-export (tinygltf, Draco, meshoptimizer bridges; SPZ, PLY, previews)
subdir('edit')     # e3g-edit (part masks, attribute transfer, local editing)
subdir('tools')    # e3g-render; build tools
subdir('pipeline') # the e3gen driver
subdir('tests')

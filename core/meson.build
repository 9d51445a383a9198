core_sources = files(
  'e3g.c', 'fsutil.c', 'log.c', 'hash.c', 'threads.c',
  'npy.c', 'config.c', 'config_schema.c',
  'body.c', 'body_params.c', 'json_util.c',
  'camera.c', 'meshrender.c',
  'oiio_bridge.cpp',
  'gaussians.c', 'gaussians_ply.c', 'camera_json.c',
  'mesh.c', 'openmesh_bridge.cpp',
  'unpickle.c',
  'embree_device.c', 'knn.c', 'skinning.c', 'scales.c',
  'splat_common.c', 'splat_forward.c', 'splat_backward.c',
  'cli.c',
)
core_deps = [m_dep, threads_dep, zlib_dep, inih_dep, jansson_dep, xxhash_dep, oiio_dep, embree_dep]
# OpenMesh (core/openmesh_bridge.cpp): Debian's openmesh.pc has a wrong libdir; find the library.
core_deps += cxx.find_library('OpenMeshCore', has_headers : ['OpenMesh/Core/IO/MeshIO.hh'])
e3g_core = static_library('e3g_core', core_sources,
  include_directories : inc, dependencies : core_deps)
core_dep = declare_dependency(link_with : e3g_core, include_directories : inc,
  dependencies : core_deps)

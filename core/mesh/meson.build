# core/mesh: textured triangle meshes (OBJ with per-corner UVs) through OpenMesh.
mesh_lib = static_library('e3g_mesh', files('mesh.c', 'openmesh_bridge.cpp'),
  dependencies : [base_dep, openmesh_dep])
mesh_dep = declare_dependency(link_with : mesh_lib, include_directories : include_directories('.'),
  dependencies : [base_dep, openmesh_dep])

# core/geom: geometry queries on Embree — the device, KNN and closest-point queries, mesh ray
# casting — and vertex normals.
geom_lib = static_library('e3g_geom', files('embree_device.c', 'knn.c', 'knn_grid.c', 'meshrender.c',
  'normals.c'),
  dependencies : [base_dep, camera_dep, embree_dep])
geom_dep = declare_dependency(link_with : geom_lib, include_directories : include_directories('.'),
  dependencies : [base_dep, camera_dep, embree_dep])

# export/: e3g-export — avatar files posed and written for engines and viewers (no neural network).
# Each writer is its own library, declared in its own block below; e3g-export links them all.

tinygltf_dep = dependency('tinygltf', required : false)
draco_dep = dependency('draco', required : false)
meshopt_dep = cxx.find_library('meshoptimizer', has_headers : ['meshoptimizer.h'], required : false)

# --- SPZ (export/spz.c): our own encoder and decoder ---

# --- glTF (export/glb.c, gltf_bridge.cpp, draco_bridge.cpp): tinygltf, meshoptimizer, Draco ---

# --- posing, motions, previews and the e3g-export program ---
# e3g_export_pose: posing avatar files (pose.c), motions (motion.c) and previews (preview.c) on
# core/body and core/splat alone: no neural network (train/nn) is linked into e3g-export.
export_pose_lib = static_library('e3g_export_pose', files('pose.c', 'motion.c', 'preview.c'),
  dependencies : [body_dep, splat_dep, image_dep, camera_dep, io_dep])
export_pose_dep = declare_dependency(link_with : export_pose_lib,
  include_directories : include_directories('.'),
  dependencies : [body_dep, splat_dep, image_dep, camera_dep, io_dep])
# The writers' libraries join here as they are built (export_writer_deps += [...]).
export_writer_deps = []
e3g_export_exe = executable('e3g-export', 'export_main.c',
  dependencies : [export_pose_dep] + export_writer_deps)
stage_programs += {'e3g-export' : e3g_export_exe}

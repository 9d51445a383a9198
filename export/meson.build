# export/: e3g-export — avatar files posed and written for engines and viewers (no neural network).
# Each writer is its own library, declared in its own block below; e3g-export links them all.

tinygltf_dep = dependency('tinygltf', required : false)
draco_dep = dependency('draco', required : false)
meshopt_dep = cxx.find_library('meshoptimizer', has_headers : ['meshoptimizer.h'], required : false)

# --- SPZ (export/spz.c): our own encoder and decoder ---
spz_lib = static_library('e3g_spz', files('spz.c'), dependencies : [splat_dep, zlib_dep])
spz_dep = declare_dependency(link_with : spz_lib, include_directories : include_directories('.'),
  dependencies : [splat_dep, zlib_dep])

# --- glTF (export/glb.c, gltf_bridge.cpp, draco_bridge.cpp): tinygltf, meshoptimizer, Draco ---
# glb_dep: the .glb writer (export/glb.h). Needs all three libraries; without them glb_dep is a
# disabler, so whatever uses it (e3g-export, the glb tests) is skipped at configure time.
if tinygltf_dep.found() and draco_dep.found() and meshopt_dep.found()
  glb_lib = static_library('e3g_glb', files('glb.c', 'gltf_bridge.cpp', 'draco_bridge.cpp'),
    dependencies : [splat_dep, spz_dep, tinygltf_dep, draco_dep, meshopt_dep])
  glb_dep = declare_dependency(link_with : glb_lib, include_directories : include_directories('.'),
    dependencies : [splat_dep, spz_dep])
else
  glb_dep = disabler()
endif

# --- posing, motions, previews and the e3g-export program ---
# e3g_export_pose: posing avatar files (pose.c), motions (motion.c) and previews (preview.c) on
# core/body and core/splat alone: no neural network (train/nn) is linked into e3g-export.
export_pose_lib = static_library('e3g_export_pose', files('pose.c', 'motion.c', 'preview.c'),
  dependencies : [body_dep, splat_dep, image_dep, camera_dep, io_dep])
export_pose_dep = declare_dependency(link_with : export_pose_lib,
  include_directories : include_directories('.'),
  dependencies : [body_dep, splat_dep, image_dep, camera_dep, io_dep])
# The writers: each one found is linked and named to export_main.c (E3G_HAVE_<FORMAT>); one that
# is not (its libraries missing) is a clear error when a config asks for its format.
export_writer_deps = [spz_dep]
export_c_args = ['-DE3G_HAVE_SPZ']
if not is_disabler(glb_dep)
  export_writer_deps += [glb_dep]
  export_c_args += ['-DE3G_HAVE_GLB']
endif
e3g_export_exe = executable('e3g-export', 'export_main.c',
  dependencies : [export_pose_dep] + export_writer_deps, c_args : export_c_args)
stage_programs += {'e3g-export' : e3g_export_exe}

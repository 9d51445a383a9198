# export/: e3g-export — avatar files posed and written for engines and viewers (no neural network).
# Each writer is its own library, declared in its own block below; e3g-export links them all.

tinygltf_dep = dependency('tinygltf', required : false)
draco_dep = dependency('draco', required : false)
meshopt_dep = cxx.find_library('meshoptimizer', has_headers : ['meshoptimizer.h'], required : false)

# --- SPZ (export/spz.c): our own encoder and decoder ---

# --- glTF (export/glb.c, gltf_bridge.cpp, draco_bridge.cpp): tinygltf, meshoptimizer, Draco ---

# --- posing, motions, previews and the e3g-export program ---

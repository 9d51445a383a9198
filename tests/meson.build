test_env = environment()
test_env.set('E3G_SOURCE_ROOT', meson.project_source_root())
test_env.set('E3G_BUILD_ROOT', meson.project_build_root())
test_env.set('E3G_PYTHON', '/usr/bin/python3')

# Helpers shared by the unit tests (test code only, built only for them):
# testutil.c: temp folders, fixture scripts and a seeded RNG (every unit test links it);
# testgeom.c: brute-force k nearest / closest triangle and random point sets with ties;
# testsynth.c: the synthetic body and its level-0 dense template, built once per program;
# testmesh.c: a hand-built textured cube (core/mesh, dataset/thuman);
# testartifact.c: npz variants, loader-error and failed-save checks of the artifact tests.
# (Fixtures of one folder's tests live in that folder, below.)
testutil_dep = declare_dependency(
  link_with : static_library('e3g_testutil', 'testutil.c', dependencies : base_dep,
                             build_by_default : false),
  include_directories : include_directories('.'))
testgeom_dep = declare_dependency(
  link_with : static_library('e3g_testgeom', 'testgeom.c', dependencies : [geom_dep, testutil_dep],
                             build_by_default : false),
  dependencies : geom_dep)
testsynth_dep = declare_dependency(
  link_with : static_library('e3g_testsynth', 'testsynth.c',
                             dependencies : [synth_dep, subdiv_dep, testutil_dep],
                             build_by_default : false),
  dependencies : [synth_dep, subdiv_dep])
testmesh_dep = declare_dependency(
  link_with : static_library('e3g_testmesh', 'testmesh.c', dependencies : mesh_dep,
                             build_by_default : false),
  dependencies : mesh_dep)
testartifact_dep = declare_dependency(
  link_with : static_library('e3g_testartifact', 'testartifact.c',
                             dependencies : [io_dep, cmocka_dep, testutil_dep],
                             build_by_default : false),
  dependencies : io_dep)
# core/body/body_fixture.c: make_body_fixture.py's models, parameter sets and numpy LBS answers in a
# scratch folder, with the helpers that read them, shared by the body, body_params and e3g-body tests.
body_fixture_dep = declare_dependency(
  link_with : static_library('e3g_testbody', 'core/body/body_fixture.c',
                             dependencies : [body_dep, cmocka_dep, testutil_dep],
                             build_by_default : false),
  include_directories : include_directories('core/body'),
  dependencies : body_dep)
# subdiv/subdiv_fixture.c: the hand-built cube body (UV seams, open variant) and a checked
# refinement, shared by the osd_bridge, dense_build and e3g-subdiv tests.
subdiv_fixture_dep = declare_dependency(
  link_with : static_library('e3g_testsubdiv', 'subdiv/subdiv_fixture.c',
                             dependencies : [subdiv_dep, cmocka_dep, testutil_dep],
                             build_by_default : false),
  include_directories : include_directories('subdiv'),
  dependencies : subdiv_dep)

# export/spz_bounds.c: the derived error bounds of an SPZ round trip, shared by the SPZ unit test
# and tests/export/spz_tool.c (which checks SPZ files other encoders wrote).
testspz_dep = declare_dependency(
  link_with : static_library('e3g_testspz', 'export/spz_bounds.c', dependencies : splat_dep,
                             build_by_default : false),
  include_directories : include_directories('export'),
  dependencies : [spz_dep])

# Unit tests (cmocka). The folders mirror the code: tests/core/io/test_npy.c tests core/io/npy.c,
# tests/bake/test_volume_bake.c tests bake/volume.c: one file per module, linked with the
# libraries it tests (value: the minimal deps). The test's name is the file's name without test_.
# Suite 'unit' also runs under -Dsanitize=true.
unit_tests = {
  'core/base/test_config' : [base_dep],
  'core/base/test_fsutil' : [base_dep],
  'core/base/test_hash' : [base_dep],
  'core/base/test_log' : [base_dep],
  'core/base/test_threads' : [base_dep],
  'core/base/test_cli' : [base_dep],
  'core/base/test_suggest' : [base_dep],
  'core/base/test_json_util' : [base_dep],
  'core/base/test_e3g_math' : [base_dep],
  'core/base/test_config_schema' : [base_dep],
  'core/io/test_npy' : [io_dep],
  'core/io/test_unpickle' : [io_dep],
  'core/body/test_body' : [body_dep, body_fixture_dep],
  'core/body/test_body_params' : [body_dep, body_fixture_dep],
  'body/test_body_main' : [body_dep, body_fixture_dep],
  'core/body/test_scales' : [body_dep, testgeom_dep],
  'core/body/test_skinning' : [body_dep, bake_dep, testsynth_dep],
  'core/body/test_deform' : [body_dep, bake_dep, testsynth_dep],
  'core/geom/test_knn' : [geom_dep, testgeom_dep, testsynth_dep],
  'core/geom/test_meshrender' : [geom_dep],
  'core/camera/test_camera' : [camera_dep],
  'core/image/test_image' : [image_dep],
  'body/test_preview' : [preview_dep, synth_dep],
  'core/body/test_anchors' : [body_dep, testartifact_dep],
  'core/body/test_avatar' : [body_dep, testartifact_dep],
  'core/body/test_uvmap' : [body_dep, testartifact_dep],
  'core/body/test_skin_volume' : [body_dep, testartifact_dep],
  'core/image/test_viewset' : [image_dep, testartifact_dep],
  'core/splat/test_splat' : [splat_dep],
  'core/splat/test_gaussians' : [splat_dep, body_dep],
  'core/splat/test_gaussians_ply' : [splat_dep, io_dep],
  'core/camera/test_camera_json' : [camera_dep],
  'body/test_synth_body' : [synth_dep],
  'subdiv/test_osd_bridge' : [subdiv_dep, subdiv_fixture_dep],
  'subdiv/test_dense_build' : [subdiv_dep, synth_dep, subdiv_fixture_dep],
  'subdiv/test_subdiv_main' : [body_dep, subdiv_fixture_dep],
  'core/body/test_dense' : [body_dep],
  'bake/test_uvmap_bake' : [bake_dep, testsynth_dep, testgeom_dep],
  'bake/test_volume_bake' : [bake_dep, testsynth_dep, testgeom_dep],
  'core/mesh/test_mesh' : [mesh_dep, testmesh_dep],
  'dataset/test_thuman' : [scans_dep, testmesh_dep],
  'dataset/test_views' : [views_dep, splat_dep, subdiv_dep, synth_dep],
  'dataset/test_views_shard' : [views_dep],
  'train/nn/test_nn' : [nn_dep],
  'train/test_perceptual' : [train_dep, testartifact_dep],
  'train/test_avatar_model' : [train_dep, bake_dep, testsynth_dep],
  'train/test_codecache' : [codecache_dep, testartifact_dep],
  'train/test_plot' : [plot_dep, testartifact_dep],
  'train/test_diffusion' : [train_dep],
  'core/io/test_array_checks' : [io_dep],
  'train/test_inception' : [train_dep, testartifact_dep],
  'train/test_sample' : [sample_dep, bake_dep, testsynth_dep],
  'train/nn/test_nn_fast' : [nn_dep],
  'export/test_glb' : [glb_dep, testspz_dep],
  'export/test_pose' : [export_pose_dep, train_dep, bake_dep, testsynth_dep],
  'export/test_motion' : [export_pose_dep, testartifact_dep],
  'export/test_spz' : [spz_dep, testspz_dep],
  'edit/test_edit' : [edit_dep, bake_dep, testsynth_dep],
}
if cmocka_dep.found()
  foreach path, deps : unit_tests
    name = path.split('/')[-1].substring(5)
    exe = executable('test_' + name, path + '.c',
                     dependencies : deps + [cmocka_dep, testutil_dep])
    test(name, exe, suite : 'unit', env : test_env, timeout : 300, is_parallel : false)
  endforeach
endif

# Stage tests: shell scripts that run the built programs (helpers in tests/lib.sh).
stage_tests = {
  'driver' : ['pipeline/test_driver.sh', 600,
              [e3gen_exe, e3g_body_exe, e3g_subdiv_exe, e3g_bake_exe, e3g_scans_exe,
               e3g_views_exe]],
  'driver_stages' : ['pipeline/test_driver_stages.sh', 120, [e3gen_exe]],
  'bake_stage' : ['bake/test_bake_stage.sh', 300,
                  [e3gen_exe, e3g_body_exe, e3g_subdiv_exe, e3g_bake_exe]],
  'render_cli' : ['tools/test_render_cli.sh', 300, [e3g_render_exe]],
  'views_stage' : ['dataset/test_views_stage.sh', 300,
                   [e3gen_exe, e3g_body_exe, e3g_scans_exe, e3g_views_exe]],
  'scans_stage' : ['dataset/test_scans_stage.sh', 300, [e3g_scans_exe, e3g_body_exe]],
  'train_stage' : ['train/test_train_stage.sh', 900,
                   [e3g_body_exe, e3g_subdiv_exe, e3g_bake_exe, e3g_scans_exe, e3g_views_exe,
                    e3g_train_exe]],
  'train_mpi' : ['train/test_train_mpi.sh', 900,
                 [e3g_body_exe, e3g_subdiv_exe, e3g_bake_exe, e3g_scans_exe, e3g_views_exe,
                  e3g_train_exe]],
  'prior_knobs' : ['train/test_prior_knobs.sh', 300,
                   [e3g_body_exe, e3g_subdiv_exe, e3g_bake_exe, e3g_scans_exe, e3g_views_exe,
                    e3g_train_exe]],
  'sample_stage' : ['train/test_sample_stage.sh', 300,
                    [e3g_body_exe, e3g_subdiv_exe, e3g_bake_exe, e3g_scans_exe, e3g_views_exe,
                     e3g_train_exe, e3g_sample_exe]],
  'edit_stage' : ['edit/test_edit_stage.sh', 300,
                  [e3gen_exe, e3g_body_exe, e3g_subdiv_exe, e3g_bake_exe, e3g_scans_exe,
                   e3g_views_exe, e3g_train_exe, e3g_edit_exe]],
  # export_make_avatar (tests/export/make_avatar.c): avatar files from the anchors, no training
  'export_stage' : ['export/test_export_stage.sh', 300,
                    [e3gen_exe, e3g_body_exe, e3g_subdiv_exe, e3g_bake_exe, e3g_export_exe,
                     e3g_render_exe,
                     executable('export_make_avatar', 'export/make_avatar.c',
                                dependencies : [body_dep, testutil_dep],
                                build_by_default : false)]],
}
foreach name, t : stage_tests
  test(name, find_program(t[0]), suite : 'stage', env : test_env, timeout : t[1],
       is_parallel : false, depends : t[2])
endforeach

# libFuzzer target for the npy/npz reader, built with clang and run for a bounded number of runs.
test('fuzz_npy', find_program('fuzz/run_fuzz.sh'), suite : 'fuzz', env : test_env, timeout : 300,
     is_parallel : false)

subdir('bench')

# The library layout of docs/design.md, checked against build.ninja and compile_commands.json.
test('layout', find_program('layout/test_layout.py'), suite : 'stage', env : test_env,
     timeout : 60, is_parallel : false)

# export/glb.h, the .glb writer: glb_fixture writes random Gaussians in every compression for
# test_glb.sh, which checks them with the Khronos validator and third-party decoders (node + the
# npm tools of tests/npm); test_glb (cmocka) covers names, options, bad input and the container.
glb_fixture_exe = executable('glb_fixture', 'export/glb_fixture.c',
  dependencies : [glb_dep, testutil_dep], build_by_default : false)
test('glb_files', find_program('export/test_glb.sh'), suite : 'stage', env : test_env, timeout : 120,
     is_parallel : false, depends : [glb_fixture_exe])

# SPZ against other implementations (npm spz-js, Niantic's reference library as WebAssembly,
# splat-transform); spz_tool writes and checks the files (test code only).
spz_tool_exe = executable('spz_tool', 'export/spz_tool.c', dependencies : testspz_dep,
                          build_by_default : false)
test('spz_interop', find_program('export/test_spz_interop.sh'), suite : 'stage', env : test_env,
     timeout : 60, is_parallel : false, depends : [spz_tool_exe])

# A real engine loads what we write: Babylon.js and three.js in headless Chromium
# (tests/export/engine); engine_scene writes the scene and our rasterizer's renders (test code only).
# With the .glb writer (glb_dep not a disabler) it also writes the .glb exports.
engine_scene_deps = [spz_dep, splat_dep, camera_dep, image_dep]
engine_scene_args = []
if not is_disabler(glb_dep)
  engine_scene_deps += glb_dep
  engine_scene_args += '-DE3G_HAVE_GLB'
endif
engine_scene_exe = executable('engine_scene', 'export/engine/engine_scene.c',
                              dependencies : engine_scene_deps, c_args : engine_scene_args,
                              build_by_default : false)
test('engine_load', find_program('export/engine/test_engine.sh'), suite : 'stage', env : test_env,
     timeout : 120, is_parallel : false, depends : [engine_scene_exe])

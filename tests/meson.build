test_env = environment()
test_env.set('E3G_SOURCE_ROOT', meson.project_source_root())
test_env.set('E3G_BUILD_ROOT', meson.project_build_root())
test_env.set('E3G_PYTHON', '/usr/bin/python3')

# Unit tests (cmocka), one executable per module; suite 'unit' also runs under -Dsanitize=true.
unit_tests = {
  'npy' : ['test_npy.c'],
  'core' : ['test_core.c'],
  'body' : ['test_body.c'],
  'synth_body' : ['test_synth_body.c'],
  'render' : ['test_render.c'],
  'subdiv' : ['test_subdiv.c'],
  'unpickle' : ['test_unpickle.c'],
  'scans' : ['test_scans.c', '../bake/thuman.c', '../bake/scans_params.c', '../bake/scans_synth.c',
             '../bake/scans_layers.c', '../bake/scans_paint.c'],
  'bake' : ['test_bake.c', '../bake/uvmap.c', '../bake/volume.c'],
  'gaussians' : ['test_gaussians.c'],
  'splat' : ['test_splat.c'],
}
if cmocka_dep.found()
  foreach name, srcs : unit_tests
    exe = executable('test_' + name, srcs, dependencies : [subdiv_dep, cmocka_dep])
    test(name, exe, suite : 'unit', env : test_env, timeout : 300, is_parallel : false)
  endforeach
endif
# views: links the views library of bake/.
if cmocka_dep.found()
  test('views', executable('test_views', 'test_views.c', dependencies : [views_dep, cmocka_dep]),
       suite : 'unit', env : test_env, timeout : 300, is_parallel : false)
endif

# nn: links the neural-network library of train/nn.
if cmocka_dep.found()
  test('nn', executable('test_nn', 'test_nn.c', dependencies : [nn_dep, cmocka_dep]),
       suite : 'unit', env : test_env, timeout : 300, is_parallel : false)
endif

# Driver and stage tests: shell scripts that run the built programs.
test('driver', find_program('test_driver.sh'), suite : 'stage', env : test_env, timeout : 600,
     is_parallel : false,
     depends : [e3gen_exe, e3g_body_exe, e3g_subdiv_exe])
test('bake_stage', find_program('test_bake_stage.sh'), suite : 'stage', env : test_env,
     timeout : 300, is_parallel : false,
     depends : [e3gen_exe, e3g_body_exe, e3g_subdiv_exe, e3g_bake_exe])
test('render_cli', find_program('test_render_cli.sh'), suite : 'stage', env : test_env,
     timeout : 300, is_parallel : false, depends : [e3g_render_exe])
test('views_stage', find_program('test_views_stage.sh'), suite : 'stage', env : test_env,
     timeout : 300, is_parallel : false,
     depends : [e3gen_exe, e3g_body_exe, e3g_scans_exe, e3g_views_exe])

# The scans stage program end to end (synthetic subjects, a THuman2.0-layout folder).
test('scans_stage', find_program('test_scans_stage.sh'), suite : 'stage', env : test_env,
     timeout : 300, is_parallel : false, depends : [e3g_scans_exe, e3g_body_exe])

# libFuzzer target for the npy/npz reader, built with clang and run for a bounded number of runs.
test('fuzz_npy', find_program('fuzz/run_fuzz.sh'), suite : 'fuzz', env : test_env, timeout : 300,
     is_parallel : false)

subdir('bench')

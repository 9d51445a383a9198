test_env = environment()
test_env.set('E3G_SOURCE_ROOT', meson.project_source_root())
test_env.set('E3G_BUILD_ROOT', meson.project_build_root())
test_env.set('E3G_PYTHON', '/usr/bin/python3')

# Unit tests (cmocka): tests/test_NAME.c linked with the libraries it tests; suite 'unit' also
# runs under -Dsanitize=true.
unit_tests = {
  'npy' : [core_dep],
  'core' : [core_dep],
  'body' : [subdiv_dep],
  'synth_body' : [subdiv_dep],
  'render' : [subdiv_dep],
  'subdiv' : [subdiv_dep],
  'unpickle' : [core_dep],
  'scans' : [scans_dep, subdiv_dep],
  'bake' : [bake_dep],
  'gaussians' : [core_dep],
  'splat' : [core_dep],
  'views' : [views_dep, subdiv_dep],
  'nn' : [nn_dep],
  'cli' : [core_dep],
}
if cmocka_dep.found()
  # tests/testutil.c: temp folders, fixture scripts and a seeded RNG shared by the unit tests.
  testutil_dep = declare_dependency(
    link_with : static_library('e3g_testutil', 'testutil.c', dependencies : core_dep),
    include_directories : include_directories('.'))
  foreach name, deps : unit_tests
    exe = executable('test_' + name, 'test_' + name + '.c',
                     dependencies : deps + [cmocka_dep, testutil_dep])
    test(name, exe, suite : 'unit', env : test_env, timeout : 300, is_parallel : false)
  endforeach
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

# pipeline/: the e3gen driver (stage graph, stamps, run / status / clean). Links core/base only.
default_config_c = custom_target('default_config.c',
  input : meson.project_source_root() / 'configs/default.ini',
  output : 'default_config.c',
  command : [embed, 'e3g_default_config', '@INPUT@', '@OUTPUT@'])

# Where meson put each stage program, relative to the build root: the driver finds a program in
# the build tree from this table, so the stage graph names programs only.
program_rows = ''
foreach name, exe : stage_programs
  rel = exe.full_path().replace(meson.project_build_root() + '/', '')
  program_rows += '    {"@0@", "@1@"},\n'.format(name, rel)
endforeach
programs_conf = configuration_data()
programs_conf.set('ROWS', program_rows)
stage_programs_c = configure_file(input : 'stage_programs.c.in', output : 'stage_programs.c',
  configuration : programs_conf)

e3gen_exe = executable('e3gen',
  files('main.c', 'graph.c', 'stamp.c'), default_config_c, stage_programs_c,
  dependencies : base_dep)

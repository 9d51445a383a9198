default_config_c = custom_target('default_config.c',
  input : meson.project_source_root() / 'configs/default.ini',
  output : 'default_config.c',
  command : [embed, 'e3g_default_config', '@INPUT@', '@OUTPUT@'])

e3gen_exe = executable('e3gen',
  files('main.c', 'graph.c', 'stamp.c'), default_config_c,
  dependencies : core_dep)

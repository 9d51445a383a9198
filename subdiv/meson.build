# subdiv/: the subdiv stage, e3g-subdiv — refines the body model with OpenSubdiv Far
# (osd_bridge.cpp) into the dense template (core/body/dense.h).
subdiv_lib = static_library('e3g_subdiv', files('dense_build.c', 'osd_bridge.cpp'),
  dependencies : [body_dep, osd_dep])
subdiv_dep = declare_dependency(link_with : subdiv_lib, include_directories : include_directories('.'),
  dependencies : [body_dep, osd_dep])

e3g_subdiv_exe = executable('e3g-subdiv', 'subdiv_main.c', dependencies : subdiv_dep)
stage_programs += {'e3g-subdiv' : e3g_subdiv_exe}

# core/image: reading and writing images (PNG, EXR, JPEG) through OpenImageIO.
image_lib = static_library('e3g_image', files('oiio_bridge.cpp'),
  dependencies : [base_dep, oiio_dep])
image_dep = declare_dependency(link_with : image_lib, include_directories : include_directories('.'),
  dependencies : [base_dep, oiio_dep])

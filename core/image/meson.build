# core/image: reading and writing images (PNG, EXR, JPEG) through OpenImageIO, and the view set
# of one identity (views/<id>/cameras.json + the images it lists).
image_lib = static_library('e3g_image', files('oiio_bridge.cpp', 'viewset.c'),
  dependencies : [base_dep, camera_dep, oiio_dep])
image_dep = declare_dependency(link_with : image_lib, include_directories : include_directories('.'),
  dependencies : [base_dep, camera_dep, oiio_dep])

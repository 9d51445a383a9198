# core/camera: OpenCV pinhole cameras (projection, rays, look-at) and camera JSON.
camera_lib = static_library('e3g_camera', files('camera.c', 'camera_json.c'),
  dependencies : [base_dep])
camera_dep = declare_dependency(link_with : camera_lib, include_directories : include_directories('.'),
  dependencies : [base_dep])

# core/body: the SMPL-X body model and LBS, the dense template and the bake's artifacts (anchors,
# skinning volume, UV map: structs with validating load and save),
# per-Gaussian skinning weights and initial scales (KNN through core/geom), the deformation of
# Gaussians (forward and backward), the avatar file.
body_lib = static_library('e3g_body',
  files('anchors.c', 'avatar.c', 'body.c', 'body_params.c', 'deform.c', 'dense.c', 'skinning.c',
        'scales.c', 'skin_volume.c', 'uvmap.c'),
  dependencies : [base_dep, io_dep, geom_dep])
body_dep = declare_dependency(link_with : body_lib, include_directories : include_directories('.'),
  dependencies : [base_dep, io_dep, geom_dep])

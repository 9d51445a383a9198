# core/: the libraries two or more stages share, one folder and one static library each. A
# library's dependency object exports its folder's headers, so a file can include only the
# headers of the libraries its target declares. Order: each library after the ones it uses.
subdir('base')    # errors, logging + progress, files, hashing, threads, config, options, JSON
subdir('io')      # npy/npz, the restricted unpickler (zlib)
subdir('camera')  # OpenCV pinhole cameras and their JSON
subdir('image')   # PNG/EXR/JPEG through OpenImageIO; view sets (cameras.json + images)
subdir('mesh')    # textured OBJ through OpenMesh
subdir('geom')    # Embree device, KNN / closest point, mesh ray casting
subdir('body')    # SMPL-X model and LBS, the dense template and bake artifacts, skinning, scales
subdir('splat')   # Gaussians, Inria PLY, the rasterizer

// engine_modules.mjs — the ES modules each engine's part of engine_page.mjs imports (bare
// specifiers, resolved by the import map of engine_harness.mjs). Shared by the page, which
// imports them, and the harness, which walks their static imports to list every module the page
// will need up front (<link rel="modulepreload">: fetched in parallel instead of level by level).
// Babylon's glTF loader is imported with only the extensions our files use (its index.js would
// pull in every extension: 650 modules instead of 420).
export const BABYLON_MODULES = [
    '@babylonjs/core/Engines/engine.js',
    '@babylonjs/core/scene.js',
    '@babylonjs/core/Cameras/targetCamera.js',
    '@babylonjs/core/Maths/math.vector.js',
    '@babylonjs/core/Maths/math.color.js',
    '@babylonjs/core/Loading/sceneLoader.js',
    '@babylonjs/core/Meshes/Compression/meshoptCompression.js',
    '@babylonjs/core/Meshes/Compression/dracoDecoder.js',
    '@babylonjs/loaders/SPLAT/splatFileLoader.js',
    '@babylonjs/loaders/glTF/glTFFileLoader.js',
    '@babylonjs/loaders/glTF/2.0/glTFLoader.js',
    '@babylonjs/loaders/glTF/2.0/Extensions/KHR_gaussian_splatting.js',
    '@babylonjs/loaders/glTF/2.0/Extensions/EXT_meshopt_compression.js',
    '@babylonjs/loaders/glTF/2.0/Extensions/KHR_draco_mesh_compression.js',
    '@babylonjs/loaders/glTF/2.0/Extensions/KHR_mesh_quantization.js',
];
export const THREE_MODULES = [
    'three/webgpu',
    'three/addons/objects/GaussianSplat.js',
    'three/addons/loaders/SPZLoader.js',
    'three/addons/loaders/GaussianSplatPLYLoader.js',
    'three/addons/loaders/GLTFLoader.js',
    'three/addons/loaders/GLTFGaussianSplatLoaderExtension.js',
    'three/addons/loaders/DRACOLoader.js',
    'meshoptimizer/decoder',
];

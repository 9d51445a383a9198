// engine_page.mjs — runs in headless Chromium, served by engine_harness.mjs: loads one splat file
// (.ply, .spz or .glb) in Babylon.js or three.js, places the engine's camera where our camera
// (core/camera: OpenCV axes, x_c = R x + t, u = fx x/z + cx) is, renders one frame after the
// engine's depth sort has settled, and returns what the engine reports (its splat count), the
// image as a PNG data URL, and a self-check of the camera mapping: probe points projected through
// the engine's own matrices against our pinhole formula (in pixels).
//
// Both engines may move the loaded file into their own world (Babylon flips y for .ply/.spz and
// mirrors glTF's right-handed frame); the camera is built from the world matrix W of the file's
// frame (the splat mesh for .ply / .spz; for .glb the glTF scene root, since the splat node's own
// transform, e.g. KHR_mesh_quantization's dequantisation, is part of the file) as
// view = F E W^-1 (E our world-to-camera, F the change from OpenCV's camera axes to the engine's),
// so the same camera JSON works for every format.
//
// .glb decoders come from node_modules, never a CDN: meshoptimizer's decoder (the classic script
// for Babylon's MeshoptCompression, the ES module for three's GLTFLoader) and Google's Draco
// decoder as three.js ships it in examples/jsm/libs/draco/ (the full build: the glTF-only build
// in libs/draco/gltf/ refuses point clouds, "Unsupported geometry type").

const NEAR = 0.2; // our rasterizer's near plane (camera z <= 0.2 is culled)
const FAR = 1000;

// 4x4 helpers, row-major arrays of 16 (column-vector convention: p' = M p).
const mul = (a, b) => {
    const r = new Array(16).fill(0);
    for (let i = 0; i < 4; i++)
        for (let j = 0; j < 4; j++)
            for (let k = 0; k < 4; k++) r[4 * i + j] += a[4 * i + k] * b[4 * k + j];
    return r;
};
const transpose = (m) => m.map((_, i) => m[4 * (i % 4) + Math.floor(i / 4)]);
function invert(m) { // general 4x4 inverse (Gauss-Jordan)
    const a = m.slice(), inv = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1];
    for (let c = 0; c < 4; c++) {
        let p = c;
        for (let r = c + 1; r < 4; r++) if (Math.abs(a[4 * r + c]) > Math.abs(a[4 * p + c])) p = r;
        for (let k = 0; k < 4; k++) {
            [a[4 * c + k], a[4 * p + k]] = [a[4 * p + k], a[4 * c + k]];
            [inv[4 * c + k], inv[4 * p + k]] = [inv[4 * p + k], inv[4 * c + k]];
        }
        const d = a[4 * c + c];
        for (let k = 0; k < 4; k++) { a[4 * c + k] /= d; inv[4 * c + k] /= d; }
        for (let r = 0; r < 4; r++) {
            if (r === c) continue;
            const f = a[4 * r + c];
            for (let k = 0; k < 4; k++) { a[4 * r + k] -= f * a[4 * c + k]; inv[4 * r + k] -= f * inv[4 * c + k]; }
        }
    }
    return inv;
}
const det3 = (m) => m[0] * (m[5] * m[10] - m[6] * m[9]) - m[1] * (m[4] * m[10] - m[6] * m[8]) +
    m[2] * (m[4] * m[9] - m[5] * m[8]);
const apply = (m, p) => [0, 1, 2, 3].map((i) => m[4 * i] * p[0] + m[4 * i + 1] * p[1] + m[4 * i + 2] * p[2] + m[4 * i + 3]);

// Our camera JSON: world_to_camera, or camera_to_world (either flat 16 or 4 rows of 4).
function extrinsics(cam) {
    const flat = (m) => (Array.isArray(m[0]) ? m.flat() : m);
    if (cam.world_to_camera) return flat(cam.world_to_camera);
    return invert(flat(cam.camera_to_world));
}

// Probe points in front of our camera: their file coordinates and our pixel positions.
function probes(cam, E) {
    const Einv = invert(E), out = [];
    for (const [x, y, z] of [[0, 0, 2], [0.5, -0.3, 3], [-0.7, 0.4, 2.5], [0.2, 0.6, 5], [-1, -1, 4]]) {
        out.push({ file: apply(Einv, [x, y, z]).slice(0, 3), u: cam.fx * x / z + cam.cx, v: cam.fy * y / z + cam.cy });
    }
    return out;
}

// The view matrix the engine needs (column-vector convention), given the mesh's world matrix W
// and F, our camera axes expressed in the engine's camera axes.
function engineView(E, W, F) {
    const V = mul(mul(F, E), invert(W));
    if (Math.abs(det3(V) - 1) > 1e-4) throw new Error(`camera mapping is not a rotation (det ${det3(V)})`);
    return V;
}

async function waitFrames(n) {
    for (let i = 0; i < n; i++) await new Promise((r) => requestAnimationFrame(r));
}

// One engine instance per kind for the whole page (shader programs are compiled once per engine;
// under SwiftShader that is most of a job's time); each job gets a fresh scene, disposed after it.
let babylon = null;
async function babylonEngine(canvas) {
    if (babylon) return babylon;
    const { BABYLON_MODULES } = await import('/engine_modules.mjs');
    const m = await Promise.all(BABYLON_MODULES.map((x) => import(x)));
    const { Engine } = m[0], { Scene } = m[1], { TargetCamera } = m[2], vec = m[3], { Color4 } = m[4];
    const { ImportMeshAsync } = m[5], { MeshoptCompression } = m[6], { DracoDecoder } = m[7];
    const engine = new Engine(canvas, false, { preserveDrawingBuffer: true, antialias: false }, false);
    engine.setHardwareScalingLevel(1);
    babylon = { engine, canvas, Scene, TargetCamera, Color4, ImportMeshAsync, MeshoptCompression, DracoDecoder, ...vec };
    return babylon;
}

async function runBabylon(job, canvas) {
    const B = await babylonEngine(canvas);
    const { engine, Matrix, Vector3, Quaternion } = B;
    // Decoders from node_modules, not Babylon's CDN: meshoptimizer's own decoder (a classic
    // script defining MeshoptDecoder) and Google's glTF Draco decoder as three.js ships it.
    B.MeshoptCompression.Configuration = { decoder: { url: job.meshoptScriptUrl } };
    B.DracoDecoder.DefaultConfiguration = { wasmUrl: `${job.dracoPath}draco_wasm_wrapper.js`,
        wasmBinaryUrl: `${job.dracoPath}draco_decoder.wasm`, fallbackUrl: `${job.dracoPath}draco_decoder.js` };
    const cam = job.cameraJson;
    const scene = new B.Scene(engine);
    try {
        const [r, g, b] = job.background;
        scene.clearColor = new B.Color4(r, g, b, 1);
        const camera = new B.TargetCamera('cam', new Vector3(0, 0, -5), scene);
        scene.activeCamera = camera;
        const ext = job.file.slice(job.file.lastIndexOf('.'));
        const t0 = performance.now();
        const result = await B.ImportMeshAsync(job.url, scene, {
            pluginExtension: ext,
            // Babylon's default for .spz fetches Niantic's WASM reader from unpkg: serve the npm copy.
            pluginOptions: { splat: { spzLibraryUrl: job.spzLibraryUrl } },
        });
        const splats = result.meshes.filter((m) => m.splatCount !== undefined && m.splatCount !== null);
        if (splats.length !== 1) throw new Error(`expected one Gaussian splatting mesh, got ${splats.length} (of ${result.meshes.length} meshes)`);
        const mesh = splats[0];
        // The frame in which the file's coordinates are our world's: the mesh itself for .ply /
        // .spz, the glTF scene root for .glb (the splat node's own transform, e.g. the
        // dequantisation of KHR_mesh_quantization, is part of the file's content).
        const frame = /\.glb$/i.test(job.file) ? mesh.parent : mesh;
        const W = frame ? transpose(Array.from(frame.computeWorldMatrix(true).m)) : [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1];
        const E = extrinsics(cam);
        const V = engineView(E, W, [1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]); // y up
        const C = invert(V); // camera to Babylon world: columns are the camera axes
        camera.position = new Vector3(C[3], C[7], C[11]);
        const rotRowVec = Matrix.FromValues(C[0], C[4], C[8], 0, C[1], C[5], C[9], 0, C[2], C[6], C[10], 0, 0, 0, 0, 1);
        camera.rotationQuaternion = Quaternion.FromRotationMatrix(rotRowVec);
        // Intrinsics with the principal point (row-vector convention: clip = [x y z 1] P).
        const Wd = cam.width, Hd = cam.height, half = engine.isNDCHalfZRange;
        const P = Matrix.FromValues(
            2 * cam.fx / Wd, 0, 0, 0,
            0, 2 * cam.fy / Hd, 0, 0,
            2 * cam.cx / Wd - 1, 1 - 2 * cam.cy / Hd, half ? FAR / (FAR - NEAR) : (FAR + NEAR) / (FAR - NEAR), 1,
            0, 0, half ? -FAR * NEAR / (FAR - NEAR) : -2 * FAR * NEAR / (FAR - NEAR), 0);
        camera.freezeProjectionMatrix(P);
        // Render until the shaders are compiled (asynchronously) and the worker's depth sort has
        // settled for this camera; then one more frame to read.
        await scene.whenReadyAsync();
        let ready = false;
        for (let i = 0; i < 600 && !ready; i++) {
            scene.render();
            await waitFrames(1);
            ready = i >= 2 && mesh.isReady(true) && mesh._isDepthSortSettled;
        }
        if (!ready) throw new Error('Babylon: the splat mesh never became ready (shaders or depth sort)');
        scene.render();
        const loadMs = performance.now() - t0;
        const vp = scene.getTransformMatrix();
        let probeErr = 0;
        for (const p of probes(cam, E)) {
            const w = apply(W, p.file);
            const q = Vector3.TransformCoordinates(new Vector3(w[0], w[1], w[2]), vp);
            probeErr = Math.max(probeErr, Math.hypot((q.x + 1) * Wd / 2 - p.u, (1 - q.y) * Hd / 2 - p.v));
        }
        const png = canvas.toDataURL('image/png');
        return { count: mesh.renderedSplatCount, paddedCount: mesh.splatCount, png, probeErrPx: probeErr, loadMs, renderer: engine.getGlInfo().renderer };
    } finally {
        scene.dispose();
    }
}

let three = null;
async function threeRenderer(job, canvas) {
    if (three) return three;
    const { THREE_MODULES } = await import('/engine_modules.mjs');
    const m = await Promise.all(THREE_MODULES.map((x) => import(x)));
    const THREE = m[0], { GaussianSplat } = m[1], { SPZLoader } = m[2], { GaussianSplatPLYLoader } = m[3];
    const { GLTFLoader } = m[4], { GLTFGaussianSplatLoaderExtension } = m[5], { DRACOLoader } = m[6], { MeshoptDecoder } = m[7];
    const renderer = new THREE.WebGPURenderer({ canvas, antialias: false, forceWebGL: job.threeForceWebGL !== false });
    renderer.setPixelRatio(1);
    await renderer.init();
    // Decoders from node_modules: meshoptimizer's ES module, Google's glTF Draco decoder as
    // three.js ships it.
    await MeshoptDecoder.ready;
    const draco = new DRACOLoader().setDecoderPath(job.dracoPath);
    const gltf = new GLTFLoader().setMeshoptDecoder(MeshoptDecoder).setDRACOLoader(draco);
    gltf.register((parser) => new GLTFGaussianSplatLoaderExtension(parser));
    three = { THREE, renderer, GaussianSplat, spz: new SPZLoader(), ply: new GaussianSplatPLYLoader(), gltf };
    return three;
}

async function runThree(job, canvas) {
    const T = await threeRenderer(job, canvas);
    const { THREE, renderer } = T;
    const cam = job.cameraJson;
    renderer.setSize(cam.width, cam.height, false);
    // Splat colours are display values (as in the reference rasterizer and ours); three's splat
    // material treats them as linear, so the output must not be sRGB-encoded again.
    renderer.outputColorSpace = job.threeOutputColorSpace === 'srgb' ? THREE.SRGBColorSpace : THREE.LinearSRGBColorSpace;
    const [r, g, b] = job.background;
    const scene = new THREE.Scene();
    scene.background = new THREE.Color().setRGB(r, g, b, renderer.outputColorSpace);
    const t0 = performance.now();
    const ext = job.file.slice(job.file.lastIndexOf('.')).toLowerCase();
    let mesh, frame;
    if (ext === '.spz' || ext === '.ply') {
        mesh = frame = new T.GaussianSplat(await T[ext.slice(1)].loadAsync(job.url));
        scene.add(mesh);
    } else {
        const gltf = await T.gltf.loadAsync(job.url);
        scene.add(gltf.scene);
        const found = [];
        gltf.scene.traverse((o) => { if (o.isGaussianSplat) found.push(o); });
        if (found.length !== 1) throw new Error(`expected one GaussianSplat in the glTF scene, got ${found.length}`);
        mesh = found[0];
        frame = gltf.scene; // the file's frame: the splat node's own transform is content
    }
    try {
        scene.updateMatrixWorld(true);
        const W = transpose(frame.matrixWorld.elements); // three: column-major storage
        const E = extrinsics(cam);
        const V = engineView(E, W, [1, 0, 0, 0, 0, -1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1]); // y up, looks down -z
        const camera = new THREE.PerspectiveCamera();
        camera.matrixAutoUpdate = false;
        camera.matrixWorldAutoUpdate = false;
        camera.matrixWorld.fromArray(transpose(invert(V)));
        camera.matrixWorldInverse.fromArray(transpose(V));
        const n = NEAR;
        camera.projectionMatrix.makePerspective(-n * cam.cx / cam.fx, n * (cam.width - cam.cx) / cam.fx,
            n * cam.cy / cam.fy, -n * (cam.height - cam.cy) / cam.fy, NEAR, FAR, renderer.coordinateSystem);
        camera.projectionMatrixInverse.copy(camera.projectionMatrix).invert();
        for (let i = 0; i < 4; i++) { // the sort runs in onBeforeRender; a few frames settle it
            await renderer.renderAsync(scene, camera);
            await waitFrames(1);
        }
        const loadMs = performance.now() - t0;
        const vp = new THREE.Matrix4().multiplyMatrices(camera.projectionMatrix, camera.matrixWorldInverse);
        let probeErr = 0;
        for (const p of probes(cam, E)) {
            const w = apply(W, p.file);
            const q = new THREE.Vector3(w[0], w[1], w[2]).applyMatrix4(vp);
            probeErr = Math.max(probeErr, Math.hypot((q.x + 1) * cam.width / 2 - p.u, (1 - q.y) * cam.height / 2 - p.v));
        }
        renderer.render(scene, camera); // synchronous, so the drawing buffer is still there to read
        const png = canvas.toDataURL('image/png');
        const count = mesh.splatGeometry.getAttribute('position').count;
        const backend = renderer.backend.isWebGPUBackend ? 'WebGPU' : 'WebGL 2';
        return { count, png, probeErrPx: probeErr, loadMs, renderer: `three.js WebGPURenderer (${backend} backend)` };
    } finally {
        scene.traverse((o) => { if (o.geometry) o.geometry.dispose(); if (o.material) o.material.dispose(); if (o.dispose && o !== scene) o.dispose(); });
    }
}

// One canvas per engine kind, kept for the page's life (its context belongs to that engine).
const canvases = {};
function canvasFor(kind, cam) {
    let canvas = canvases[kind];
    if (!canvas) {
        canvas = canvases[kind] = document.createElement('canvas');
        document.body.appendChild(canvas);
    }
    if (canvas.width !== cam.width || canvas.height !== cam.height) {
        canvas.width = cam.width;
        canvas.height = cam.height;
        canvas.style.width = `${cam.width}px`;
        canvas.style.height = `${cam.height}px`;
    }
    return canvas;
}

window.runJob = async (job) => {
    const kind = job.engine === 'three' ? 'three' : 'babylon';
    const canvas = canvasFor(kind, job.cameraJson);
    return kind === 'three' ? runThree(job, canvas) : runBabylon(job, canvas);
};
window.pageReady = true;

// engine_page.mjs — runs in headless Chromium, served by engine_harness.mjs: loads one splat file
// (.ply, .spz or .glb) in Babylon.js or three.js, places the engine's camera where our camera
// (core/camera: OpenCV axes, x_c = R x + t, u = fx x/z + cx) is, renders one frame after the
// engine's depth sort has settled, and returns what the engine reports (its splat count), the
// image as a PNG data URL, and a self-check of the camera mapping: probe points projected through
// the engine's own matrices against our pinhole formula (in pixels).
//
// Both engines may move the loaded file into their own world (Babylon flips y for .ply/.spz and
// mirrors glTF's right-handed frame); the camera is built from the mesh's world matrix W as
// view = F E W^-1 (E our world-to-camera, F the change from OpenCV's camera axes to the engine's),
// so the same camera JSON works for every format.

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

async function runBabylon(job, canvas) {
    const { Engine } = await import('@babylonjs/core/Engines/engine.js');
    const { Scene } = await import('@babylonjs/core/scene.js');
    const { TargetCamera } = await import('@babylonjs/core/Cameras/targetCamera.js');
    const { Matrix, Vector3, Quaternion } = await import('@babylonjs/core/Maths/math.vector.js');
    const { Color4 } = await import('@babylonjs/core/Maths/math.color.js');
    const { ImportMeshAsync } = await import('@babylonjs/core/Loading/sceneLoader.js');
    await import('@babylonjs/loaders/SPLAT/splatFileLoader.js');
    if (/\.(glb|gltf)$/i.test(job.file)) await import('@babylonjs/loaders/glTF/2.0/index.js');
    const cam = job.cameraJson;
    const engine = new Engine(canvas, false, { preserveDrawingBuffer: true, antialias: false }, false);
    engine.setHardwareScalingLevel(1);
    const scene = new Scene(engine);
    const [r, g, b] = job.background;
    scene.clearColor = new Color4(r, g, b, 1);
    const camera = new TargetCamera('cam', new Vector3(0, 0, -5), scene);
    scene.activeCamera = camera;
    const ext = job.file.slice(job.file.lastIndexOf('.'));
    const t0 = performance.now();
    const result = await ImportMeshAsync(job.url, scene, {
        pluginExtension: ext,
        // Babylon's default for .spz fetches Niantic's WASM reader from unpkg: serve the npm copy.
        pluginOptions: { splat: { spzLibraryUrl: job.spzLibraryUrl } },
    });
    const splats = result.meshes.filter((m) => m.splatCount !== undefined && m.splatCount !== null);
    if (splats.length !== 1) throw new Error(`expected one Gaussian splatting mesh, got ${splats.length} (of ${result.meshes.length} meshes)`);
    const mesh = splats[0];
    const W = transpose(Array.from(mesh.computeWorldMatrix(true).m)); // Babylon: row vectors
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
    const out = { count: mesh.renderedSplatCount, paddedCount: mesh.splatCount, png, probeErrPx: probeErr, loadMs, renderer: engine.getGlInfo().renderer };
    engine.dispose();
    return out;
}

async function runThree(job, canvas) {
    const THREE = await import('three/webgpu');
    const { GaussianSplat } = await import('three/addons/objects/GaussianSplat.js');
    const cam = job.cameraJson;
    const renderer = new THREE.WebGPURenderer({ canvas, antialias: false, forceWebGL: job.threeForceWebGL !== false });
    renderer.setPixelRatio(1);
    renderer.setSize(cam.width, cam.height, false);
    await renderer.init();
    // Splat colours are display values (as in the reference rasterizer and ours); three's splat
    // material treats them as linear, so the output must not be sRGB-encoded again.
    renderer.outputColorSpace = job.threeOutputColorSpace === 'srgb' ? THREE.SRGBColorSpace : THREE.LinearSRGBColorSpace;
    const [r, g, b] = job.background;
    const scene = new THREE.Scene();
    scene.background = new THREE.Color().setRGB(r, g, b, renderer.outputColorSpace);
    const t0 = performance.now();
    const ext = job.file.slice(job.file.lastIndexOf('.')).toLowerCase();
    let mesh;
    if (ext === '.spz') {
        const { SPZLoader } = await import('three/addons/loaders/SPZLoader.js');
        mesh = new GaussianSplat(await new SPZLoader().loadAsync(job.url));
        scene.add(mesh);
    } else if (ext === '.ply') {
        const { GaussianSplatPLYLoader } = await import('three/addons/loaders/GaussianSplatPLYLoader.js');
        mesh = new GaussianSplat(await new GaussianSplatPLYLoader().loadAsync(job.url));
        scene.add(mesh);
    } else {
        const { GLTFLoader } = await import('three/addons/loaders/GLTFLoader.js');
        const { GLTFGaussianSplatLoaderExtension } = await import('three/addons/loaders/GLTFGaussianSplatLoaderExtension.js');
        const loader = new GLTFLoader();
        loader.register((parser) => new GLTFGaussianSplatLoaderExtension(parser));
        const gltf = await loader.loadAsync(job.url);
        scene.add(gltf.scene);
        const found = [];
        gltf.scene.traverse((o) => { if (o.isGaussianSplat) found.push(o); });
        if (found.length !== 1) throw new Error(`expected one GaussianSplat in the glTF scene, got ${found.length}`);
        mesh = found[0];
    }
    scene.updateMatrixWorld(true);
    const W = transpose(mesh.matrixWorld.elements); // three: column-major storage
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
    renderer.dispose();
    return { count, png, probeErrPx: probeErr, loadMs, renderer: `three.js WebGPURenderer (${backend} backend)` };
}

window.runJob = async (job) => {
    const canvas = document.createElement('canvas');
    canvas.width = job.cameraJson.width;
    canvas.height = job.cameraJson.height;
    canvas.style.width = `${canvas.width}px`;
    canvas.style.height = `${canvas.height}px`;
    document.body.appendChild(canvas);
    try {
        return job.engine === 'three' ? await runThree(job, canvas) : await runBabylon(job, canvas);
    } finally {
        canvas.remove();
    }
};
window.pageReady = true;

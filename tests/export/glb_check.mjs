// glb_check.mjs — checks the .glb files glb_fixture wrote with third-party code only: the Khronos
// glTF validator (npm gltf-validator; MESH_PRIMITIVE_INVALID_ATTRIBUTE ignored, it flags every
// extension-prefixed attribute), three.js's meshopt decoder (three/examples/jsm/libs/
// meshopt_decoder.module.js) for EXT_meshopt_compression views, npm draco3d for
// KHR_draco_mesh_compression, and for KHR_gaussian_splatting_compression_spz_2 the SPZ stream
// pulled out of its bufferView, read by npm spz-js (raw, SPZ's RUB axes: the inputs are compared
// with x and z negated) and by Niantic's reference library (npm @adobe/spz, asked for glTF's LUF
// axes, as the extension says readers must). Decoded values are compared with the inputs (raw
// float32 files) within each compression's stated quantisation error (export/glb.h; SPZ: the
// bounds of tests/export/spz_bounds.c), the skin's joint nodes with the bind transforms, and
// W_j * IBM_j with one common dequantisation for every joint.
//   node glb_check.mjs DIR NODE_MODULES      prints "ok - " / "not ok - " lines, exit 1 on failure
import fs from 'node:fs';
import path from 'node:path';
import { createRequire } from 'node:module';
import { pathToFileURL } from 'node:url';

const [dir, nodeModules] = process.argv.slice(2);
const require = createRequire(path.join(nodeModules, 'x.js'));
const validator = require('gltf-validator');
const draco3d = require('draco3d');
const { MeshoptDecoder } = await import(pathToFileURL(
    path.join(nodeModules, 'three/examples/jsm/libs/meshopt_decoder.module.js')).href);
await MeshoptDecoder.ready;
const draco = await draco3d.createDecoderModule({});
const spzjs = await import(pathToFileURL(path.join(nodeModules, 'spz-js/dist/index.js')).href);
const nianticPath = path.join(nodeModules, '@adobe/spz/dist/spz.js');
const niantic = fs.existsSync(nianticPath) ? await (await import(pathToFileURL(nianticPath).href)).default({ print: () => {} }) : null;  // it logs every header it reads
if (!niantic) console.log('# @adobe/spz absent: the reference SPZ decoder\'s checks are skipped');

let fails = 0;
const ok = (cond, what) => {
    console.log(`${cond ? 'ok' : 'not ok'} - ${what}`);
    if (!cond) fails++;
    return cond;
};

const manifest = JSON.parse(fs.readFileSync(path.join(dir, 'manifest.json'), 'utf8'));
const n = manifest.n;
const f32 = (name) => { const b = fs.readFileSync(path.join(dir, name));
    return new Float32Array(b.buffer, b.byteOffset, b.length / 4); };
const u16 = (name) => { const b = fs.readFileSync(path.join(dir, name));
    return new Uint16Array(b.buffer, b.byteOffset, b.length / 2); };
const inputs = {
    plain: { pos: f32('pos.f32'), rot: f32('rot.f32'), scale: f32('scale.f32'),
             opacity: f32('opacity.f32'), rgb: f32('rgb.f32') },
    sh1: { pos: f32('pos3.f32'), rot: f32('rot3.f32'), scale: f32('scale3.f32'),
           opacity: f32('opacity3.f32'), rgb: f32('rgb3.f32'), shRest: f32('sh_rest.f32') },
};
inputs.skinned = inputs.plain;
const joints = u16('joints.u16'), weights = f32('weights.f32'), bind = f32('bind.f32');
const bodyPos = f32('body_pos.f32');
const C0 = 0.28209479177387814;

// ---- GLB and accessors ----
function parseGlb(buf) {
    if (buf.readUInt32LE(0) !== 0x46546c67 || buf.readUInt32LE(4) !== 2) throw new Error('not GLB 2');
    if (buf.readUInt32LE(8) !== buf.length) throw new Error('GLB length mismatch');
    const jlen = buf.readUInt32LE(12);
    const json = JSON.parse(buf.subarray(20, 20 + jlen).toString('utf8'));
    const blen = buf.readUInt32LE(20 + jlen);
    const bin = buf.subarray(28 + jlen, 28 + jlen + blen);
    return { json, bin };
}
const NCOMP = { SCALAR: 1, VEC2: 2, VEC3: 3, VEC4: 4, MAT4: 16 };
const CSIZE = { 5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4 };
function viewBytes(g, vi) {
    const v = g.json.bufferViews[vi];
    const mo = v.extensions && v.extensions.EXT_meshopt_compression;
    if (!mo) return { data: g.bin.subarray(v.byteOffset || 0, (v.byteOffset || 0) + v.byteLength), stride: v.byteStride };
    const src = g.bin.subarray(mo.byteOffset || 0, (mo.byteOffset || 0) + mo.byteLength);
    const out = new Uint8Array(mo.count * mo.byteStride);
    MeshoptDecoder.decodeGltfBuffer(out, mo.count, mo.byteStride, src, mo.mode, mo.filter || 'NONE');
    return { data: Buffer.from(out.buffer), stride: mo.byteStride };
}
function readComponent(dv, off, ct, norm) {
    switch (ct) {
    case 5126: return dv.readFloatLE(off);
    case 5121: { const v = dv.readUInt8(off); return norm ? v / 255 : v; }
    case 5123: { const v = dv.readUInt16LE(off); return norm ? v / 65535 : v; }
    case 5120: { const v = dv.readInt8(off); return norm ? Math.max(v / 127, -1) : v; }
    case 5122: { const v = dv.readInt16LE(off); return norm ? Math.max(v / 32767, -1) : v; }
    case 5125: return dv.readUInt32LE(off);
    }
    throw new Error('component type ' + ct);
}
function readAccessor(g, ai) {
    const a = g.json.accessors[ai];
    const k = NCOMP[a.type], cs = CSIZE[a.componentType];
    const { data, stride } = viewBytes(g, a.bufferView);
    const st = stride || k * cs;
    const out = new Float64Array(a.count * k);
    for (let i = 0; i < a.count; i++)
        for (let c = 0; c < k; c++)
            out[i * k + c] = readComponent(data, (a.byteOffset || 0) + i * st + c * cs, a.componentType, a.normalized);
    return out;
}
// Draco: decode once per primitive, then each attribute by unique id (as float or uint8 data)
function decodeDraco(g, ext) {
    const v = g.json.bufferViews[ext.bufferView];
    const bytes = g.bin.subarray(v.byteOffset || 0, (v.byteOffset || 0) + v.byteLength);
    const dec = new draco.Decoder();
    const db = new draco.DecoderBuffer();
    db.Init(new Int8Array(bytes.buffer, bytes.byteOffset, bytes.length), bytes.length);
    const type = dec.GetEncodedGeometryType(db);
    const geom = type === draco.TRIANGULAR_MESH ? new draco.Mesh() : new draco.PointCloud();
    const st = type === draco.TRIANGULAR_MESH ? dec.DecodeBufferToMesh(db, geom) : dec.DecodeBufferToPointCloud(db, geom);
    if (!st.ok()) throw new Error('draco: ' + st.error_msg());
    const np = geom.num_points();
    const attrs = {};
    for (const [name, id] of Object.entries(ext.attributes)) {
        const att = dec.GetAttributeByUniqueId(geom, id);
        const k = att.num_components(), len = np * k;
        const acc = g.json.accessors[g.prim.attributes[name]];
        const isU8 = acc.componentType === 5121;
        const ptr = draco._malloc(len * 4);
        dec.GetAttributeDataArrayForAllPoints(geom, att, isU8 ? draco.DT_UINT8 : draco.DT_FLOAT32, isU8 ? len : len * 4, ptr);
        const raw = isU8 ? new Uint8Array(draco.HEAPU8.buffer, ptr, len) : new Float32Array(draco.HEAPF32.buffer, ptr, len);
        attrs[name] = Float64Array.from(raw, (x) => (isU8 && acc.normalized ? x / 255 : x));
        draco._free(ptr);
    }
    let faces = 0;
    if (type === draco.TRIANGULAR_MESH) faces = geom.num_faces();
    draco.destroy(geom); draco.destroy(db); draco.destroy(dec);
    return { np, attrs, faces };
}
function primitiveAttrs(g, prim) {
    g.prim = prim;
    const dext = prim.extensions && prim.extensions.KHR_draco_mesh_compression;
    if (dext) {
        const d = decodeDraco(g, dext);
        for (const [name, ai] of Object.entries(prim.attributes))
            if (g.json.accessors[ai].count !== d.np) throw new Error(`${name}: accessor count ${g.json.accessors[ai].count} != decoded ${d.np}`);
        return { attrs: d.attrs, faces: d.faces };
    }
    const attrs = {};
    for (const [name, ai] of Object.entries(prim.attributes)) attrs[name] = readAccessor(g, ai);
    return { attrs, faces: 0 };
}

// ---- 4x4 helpers (row-major arrays of 16) ----
const mul = (a, b) => { const o = new Array(16).fill(0);
    for (let r = 0; r < 4; r++) for (let c = 0; c < 4; c++) for (let k = 0; k < 4; k++) o[r * 4 + c] += a[r * 4 + k] * b[k * 4 + c];
    return o; };
function trs(node) {
    const t = node.translation || [0, 0, 0], q = node.rotation || [0, 0, 0, 1], s = node.scale || [1, 1, 1];
    const [x, y, z, w] = q;
    const R = [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
               2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
               2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)];
    return [R[0] * s[0], R[1] * s[1], R[2] * s[2], t[0], R[3] * s[0], R[4] * s[1], R[5] * s[2], t[1],
            R[6] * s[0], R[7] * s[1], R[8] * s[2], t[2], 0, 0, 0, 1];
}
function worldMatrices(json) {
    const parent = new Array(json.nodes.length).fill(-1);
    json.nodes.forEach((nd, i) => (nd.children || []).forEach((c) => { parent[c] = i; }));
    const W = [];
    const world = (i) => W[i] || (W[i] = parent[i] < 0 ? trs(json.nodes[i]) : mul(world(parent[i]), trs(json.nodes[i])));
    json.nodes.forEach((_, i) => world(i));
    return W;
}
const maxAbs = (a, b) => { let m = 0; for (let i = 0; i < a.length; i++) m = Math.max(m, Math.abs(a[i] - b[i])); return m; };

// ---- expectations ----
function expected(inp) {
    const quat = new Float64Array(n * 4), sh0 = new Float64Array(n * 3), col = new Float64Array(n * 4);
    for (let i = 0; i < n; i++) {
        const q = inp.rot.subarray(i * 4, i * 4 + 4);
        const nq = Math.hypot(q[0], q[1], q[2], q[3]), sg = q[0] < 0 ? -1 / nq : 1 / nq;
        quat.set([q[1] * sg, q[2] * sg, q[3] * sg, q[0] * sg], i * 4);
        for (let k = 0; k < 3; k++) {
            const c = inp.rgb[i * 3 + k];
            sh0[i * 3 + k] = Math.fround((c - 0.5) / C0);
            col[i * 4 + k] = Math.min(1, Math.max(0, c));
        }
        col[i * 4 + 3] = inp.opacity[i];
    }
    return { quat, sh0, col };
}
const range = (a, k) => { let r = 0;
    for (let c = 0; c < k; c++) { let lo = Infinity, hi = -Infinity;
        for (let i = c; i < a.length; i += k) { lo = Math.min(lo, a[i]); hi = Math.max(hi, a[i]); }
        r = Math.max(r, hi - lo); }
    return r; };
// per-vector bound of the EXPONENTIAL filter: max |component| * 2^(1 - bits)
const expErr = (dec, ref, k, bits, scale = 1) => { let worst = 0;
    for (let i = 0; i < ref.length / k; i++) { let m = 0, e = 0;
        for (let c = 0; c < k; c++) { m = Math.max(m, Math.abs(ref[i * k + c])); e = Math.max(e, Math.abs(dec[i * k + c] * scale - ref[i * k + c])); }
        worst = Math.max(worst, e - (m * 2 ** (1 - bits) + 1e-6 * (1 + m))); }
    return worst; };   // <= 0 when every vector is inside its bound

// ---- skins ----
// The joint nodes against the bind transforms, and D = W_j * IBM_j (the position dequantisation),
// one uniform transform for every joint; returns D.
function skinD(tag, g, json, W) {
    let D = null;
    const skin = json.skins[json.nodes[0].skin];
    const ibm = readAccessor(g, skin.inverseBindMatrices);
    let bindErr = 0, dErr = 0;
    skin.joints.forEach((node, j) => {
        bindErr = Math.max(bindErr, maxAbs(W[node], Array.from(bind.subarray(j * 16, j * 16 + 16))));
        const I = [...Array(16)].map((_, e) => ibm[j * 16 + (e % 4) * 4 + Math.floor(e / 4)]);  // column-major
        const Dj = mul(W[node], I);
        if (j === 0) D = Dj; else dErr = Math.max(dErr, maxAbs(Dj, D));
    });
    ok(skin.joints.length === manifest.joints && bindErr < 1e-5, `${tag}: joint nodes reproduce the bind transforms (max error ${bindErr.toExponential(2)})`);
    ok(dErr < 1e-5 && maxAbs([D[1], D[2], D[4], D[6], D[8], D[9], D[12], D[13], D[14]], Array(9).fill(0)) < 1e-5,
       `${tag}: W_j * IBM_j is one uniform dequantisation for all joints (spread ${dErr.toExponential(2)})`);
    return D;
}
// JOINTS_0 / WEIGHTS_0 (decoded values in dec) against the inputs, and the Draco body mesh.
function skinAttrs(tag, g, json, f, dec) {
    const c = f.compression;
    const J = dec.JOINTS_0, Wt = dec.WEIGHTS_0;
    let jbad = 0, we = 0, sumErr = 0;
    for (let i = 0; i < n; i++) {
        let s = 0;
        for (let k = 0; k < 4; k++) {
            if (Wt[i * 4 + k] > 0 && J[i * 4 + k] !== joints[i * 4 + k]) jbad++;
            we = Math.max(we, Math.abs(Wt[i * 4 + k] - weights[i * 4 + k]));
            s += Wt[i * 4 + k];
        }
        sumErr = Math.max(sumErr, Math.abs(s - 1));
    }
    const wb = c === 'none' ? 1e-6 : 2 / 255;
    ok(jbad === 0 && we <= wb && sumErr < 1e-5, `${tag}: JOINTS_0 equal, WEIGHTS_0 error ${we.toExponential(2)} <= ${wb.toExponential(2)}, sums 1 (${sumErr.toExponential(1)})`);
    // the Draco body mesh: same face count, every decoded vertex on an input vertex
    const bodyPrim = json.meshes[1].primitives[0];
    const body = primitiveAttrs(g, bodyPrim);
    const bp = body.attrs.POSITION;
    const bb = range(bodyPos, 3) / (2 * (2 ** f.draco_position_bits - 1)) + 1e-6;
    let worst = 0;
    for (let v = 0; v < bp.length / 3; v++) {
        let best = Infinity;
        for (let u = 0; u < manifest.body_nv; u++)
            best = Math.min(best, Math.max(...[0, 1, 2].map((k) => Math.abs(bp[v * 3 + k] - bodyPos[u * 3 + k]))));
        worst = Math.max(worst, best);
    }
    ok(bodyPrim.mode === 4 && body.faces === manifest.body_nf && json.accessors[bodyPrim.indices].count === 3 * manifest.body_nf && worst <= bb,
       `${tag}: Draco body mesh: ${body.faces} faces, vertices within ${bb.toExponential(2)} (${worst.toExponential(2)})`);
}

// ---- SPZ (KHR_gaussian_splatting_compression_spz_2) ----
// cloud: a decoded GaussianCloud (positions; log scales; rotations x y z w; logit alphas; SH DC
// colours; sh coefficient-major). flip: the cloud is in SPZ's RUB axes, the inputs in glTF's: x and
// z negated, the quaternion (w, -x, y, -z), degree-1 SH of x and z negated. Bounds as
// tests/export/spz_bounds.c derives them (version 2). Returns the first failure or null.
function rotBoundV2(q) {  // 1 - |q.q'| for unit q (w x y z)
    const d = 0.5 / 127.5, w = Math.abs(q[0]);
    let X = 0;
    for (let k = 1; k < 4; k++) X += 2 * Math.abs(q[k]) * d + d * d;
    let dw = Math.sqrt(X);
    if (w > 0 && X / w < dw) dw = X / w;
    const e = Math.sqrt(3) * d + dw;
    return 2 * e * e;
}
function spzCompare(inp, cloud, fracBits, flip) {
    const clamp = (x, lo, hi) => (x < lo ? lo : x > hi ? hi : x);
    if (cloud.numPoints !== n) return `count ${cloud.numPoints} vs ${n}`;
    const K = inp.shRest ? 9 : 0;
    if ((cloud.sh ? cloud.sh.length : 0) !== K * n) return `${cloud.sh.length / n} SH values per point vs ${K}`;
    const sx = flip ? [-1, 1, -1] : [1, 1, 1], sh1 = flip ? [1, -1, -1] : [1, 1, 1];  // SH_1: y, z, x
    const bPos = 2 ** -(fracBits + 1), bRgb = C0 / (2 * 38.25) + 1e-6;
    const rgbLo = 0.5 - C0 * 127.5 / 38.25, rgbHi = 0.5 + C0 * 127.5 / 38.25;
    const worst = { pos: 0, rgb: 0, lnScale: 0, opacity: 0, rotDeg: 0, sh: 0 };
    for (let i = 0; i < n; i++) {
        for (let k = 0; k < 3; k++) {
            const p = sx[k] * inp.pos[3 * i + k], d = Math.abs(cloud.positions[3 * i + k] - p);
            worst.pos = Math.max(worst.pos, d);
            if (d > bPos + Math.abs(p) * 2 ** -23) return `Gaussian ${i} position ${k}: ${cloud.positions[3 * i + k]} vs ${p}`;
            const c = clamp(inp.rgb[3 * i + k], rgbLo, rgbHi), r = 0.5 + C0 * cloud.colors[3 * i + k];
            worst.rgb = Math.max(worst.rgb, Math.abs(r - c));
            if (Math.abs(r - c) > bRgb) return `Gaussian ${i} rgb ${k}: ${r} vs ${c}`;
            const ls = clamp(Math.log(inp.scale[3 * i + k]), -10, 255 / 16 - 10), dl = Math.abs(cloud.scales[3 * i + k] - ls);
            worst.lnScale = Math.max(worst.lnScale, dl);
            if (dl > 1 / 32 + 1e-6) return `Gaussian ${i} log scale ${k}: ${cloud.scales[3 * i + k]} vs ${ls}`;
        }
        const o = 1 / (1 + Math.exp(-cloud.alphas[i])), dop = Math.abs(o - inp.opacity[i]);
        worst.opacity = Math.max(worst.opacity, dop);
        if (dop > 1 / 510 + 1e-6) return `Gaussian ${i} opacity ${o} vs ${inp.opacity[i]}`;
        const r = cloud.rotations, q0 = inp.rot.subarray(4 * i, 4 * i + 4), nq = Math.hypot(...q0);
        const q = [q0[0] / nq, sx[0] * q0[1] / nq, q0[2] / nq, sx[2] * q0[3] / nq];
        const dq = [r[4 * i + 3], r[4 * i], r[4 * i + 1], r[4 * i + 2]];
        const dot = Math.min(1, Math.abs(dq[0] * q[0] + dq[1] * q[1] + dq[2] * q[2] + dq[3] * q[3]) / Math.hypot(...dq));
        worst.rotDeg = Math.max(worst.rotDeg, 2 * Math.acos(dot) * 180 / Math.PI);
        if (1 - dot > rotBoundV2(q) + 1e-6) return `Gaussian ${i} rotation: 1 - |q.q'| = ${1 - dot}`;
        for (let k = 0; k < K / 3; k++)
            for (let ch = 0; ch < 3; ch++) {
                const x = clamp(sh1[k] * inp.shRest[i * K + ch * 3 + k], -1, 127 / 128);
                const d = Math.abs(cloud.sh[i * K + k * 3 + ch] - x);
                worst.sh = Math.max(worst.sh, d);
                if (d > 4.5 / 128 + 1e-6) return `Gaussian ${i} SH ${k}/${ch}: ${cloud.sh[i * K + k * 3 + ch]} vs ${x}`;
            }
    }
    console.log('#   max errors ' + Object.entries(worst).map(([k, v]) => `${k} ${v.toPrecision(3)}`).join(', '));
    return null;
}
async function checkSpz(tag, g, prim, ext, inp) {
    const se = ext.extensions && ext.extensions.KHR_gaussian_splatting_compression_spz_2;
    if (!ok(se && Number.isInteger(se.bufferView), `${tag}: KHR_gaussian_splatting.extensions.KHR_gaussian_splatting_compression_spz_2.bufferView`)) return;
    ok(g.json.extensionsUsed.includes('KHR_gaussian_splatting_compression_spz_2') && g.json.extensionsRequired.includes('KHR_gaussian_splatting_compression_spz_2'),
       `${tag}: KHR_gaussian_splatting_compression_spz_2 used and required`);
    const names = ['POSITION', 'KHR_gaussian_splatting:ROTATION', 'KHR_gaussian_splatting:SCALE', 'KHR_gaussian_splatting:OPACITY',
                   'KHR_gaussian_splatting:SH_DEGREE_0_COEF_0', 'COLOR_0'];
    if (inp.shRest) names.push(...[0, 1, 2].map((k) => `KHR_gaussian_splatting:SH_DEGREE_1_COEF_${k}`));
    const types = { POSITION: 'VEC3', 'KHR_gaussian_splatting:ROTATION': 'VEC4', 'KHR_gaussian_splatting:OPACITY': 'SCALAR', COLOR_0: 'VEC4' };
    const bad = names.filter((a) => { const acc = g.json.accessors[prim.attributes[a]];
        return !acc || acc.bufferView !== undefined || acc.count !== n || acc.componentType !== 5126 || acc.type !== (types[a] || 'VEC3'); });
    ok(bad.length === 0, `${tag}: accessors without data, float, count ${n}, for every SPZ attribute${bad.length ? ' (not: ' + bad.join(', ') + ')' : ''}`);
    const v = g.json.bufferViews[se.bufferView];
    const bytes = new Uint8Array(g.bin.subarray(v.byteOffset || 0, (v.byteOffset || 0) + v.byteLength));
    const raw = await spzjs.decompressGzipped(bytes);
    const dv = new DataView(raw.buffer, raw.byteOffset);
    ok(dv.getUint32(0, true) === 0x5053474e && dv.getUint32(4, true) === 2 && dv.getUint32(8, true) === n,
       `${tag}: the bufferView holds a gzipped SPZ, version 2, ${n} points`);
    const fracBits = raw[13];
    let cloud = null;
    try { cloud = await spzjs.loadSpz(bytes); } catch (e) { ok(false, `${tag}: spz-js loads the SPZ (${e.message})`); }
    if (cloud) {
        const why = spzCompare(inp, cloud, fracBits, true);
        ok(why === null, `${tag}: spz-js decodes it (RUB) to the inputs with x, z negated, within the SPZ bounds${why ? ': ' + why : ''}`);
        // POSITION min / max: those of the decoded positions, in glTF axes
        const pa = g.json.accessors[prim.attributes.POSITION];
        let mm = 0;
        for (let k = 0; k < 3; k++) {
            const s = k === 1 ? 1 : -1;
            let lo = Infinity, hi = -Infinity;
            for (let i = 0; i < n; i++) { const p = s * cloud.positions[3 * i + k]; lo = Math.min(lo, p); hi = Math.max(hi, p); }
            mm = Math.max(mm, Math.abs(lo - pa.min[k]), Math.abs(hi - pa.max[k]));
        }
        ok(mm <= 1e-6, `${tag}: POSITION min / max are the decoded bounds (off by ${mm.toExponential(1)})`);
    }
    if (niantic) {
        let c = null;
        try { c = niantic.loadSpzFromBuffer(bytes, { to: niantic.CoordinateSystem.LUF }); } catch (e) { ok(false, `${tag}: the reference decoder loads it (${e})`); }
        if (c) {
            const why = spzCompare(inp, c, fracBits, false);
            ok(why === null, `${tag}: Niantic's reference decoder, asked for LUF, gives the inputs within the SPZ bounds${why ? ': ' + why : ''}`);
        }
    }
}

for (const f of manifest.files) {
    const tag = f.file;
    const buf = fs.readFileSync(path.join(dir, f.file));
    const report = await validator.validateBytes(new Uint8Array(buf), { maxIssues: 0, ignoredIssues: ['MESH_PRIMITIVE_INVALID_ATTRIBUTE'] });
    const errs = report.issues.messages.filter((m) => m.severity === 0);
    const warns = report.issues.messages.filter((m) => m.severity === 1);
    if (!ok(errs.length === 0 && warns.length === 0, `${tag}: validator: ${errs.length} errors, ${warns.length} warnings`))
        for (const m of [...errs, ...warns]) console.log(`#   ${m.code} ${m.pointer || ''}: ${m.message}`);

    const g = parseGlb(buf);
    const json = g.json;
    const prim = json.meshes[0].primitives[0];
    const ext = prim.extensions && prim.extensions.KHR_gaussian_splatting;
    ok(prim.mode === 0 && ext && ext.kernel === 'ellipse' && ext.colorSpace === 'srgb_rec709_display',
       `${tag}: POINTS primitive with KHR_gaussian_splatting {kernel: ellipse, colorSpace}`);
    const inp = inputs[f.variant];
    const exp = expected(inp);
    if (f.compression === 'spz') {
        await checkSpz(tag, g, prim, ext, inp);
        if (f.variant === 'skinned') {  // float positions: D must be the identity
            const D = skinD(tag, g, json, worldMatrices(json));
            ok(maxAbs(D, [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]) < 1e-5, `${tag}: W_j * IBM_j is the identity (SPZ positions are floats)`);
            skinAttrs(tag, g, json, f, { JOINTS_0: readAccessor(g, prim.attributes.JOINTS_0), WEIGHTS_0: readAccessor(g, prim.attributes.WEIGHTS_0) });
        }
        continue;
    }
    let dec;
    try { dec = primitiveAttrs(g, prim).attrs; } catch (e) { ok(false, `${tag}: decodes (${e.message})`); continue; }
    ok(json.accessors[prim.attributes.POSITION].count === n, `${tag}: ${n} Gaussians`);

    // the dequantisation D: node TRS (plain) or W_j * IBM_j, the same for every joint (skinned)
    const W = worldMatrices(json);
    let D = W[0];
    if (f.variant === 'skinned') D = skinD(tag, g, json, W);
    const S = D[0];
    const world = new Float64Array(n * 3);
    for (let i = 0; i < n; i++) for (let k = 0; k < 3; k++) world[i * 3 + k] = D[k * 4 + 3] + S * dec.POSITION[i * 3 + k];

    const c = f.compression;
    const b = c === 'meshopt' ? f.position_bits : 16;
    // quantized / meshopt: a b-bit grid over E = max(largest bbox extent, largest Gaussian scale),
    // stored right-aligned (unsigned short normalised, 0..2^b - 1, the widest axis reaching the top)
    const E = Math.max(range(inp.pos, 3), inp.scale.reduce((m, v) => Math.max(m, v), 0));
    const posBound = c === 'none' ? 1e-6 : c === 'draco' ? range(inp.pos, 3) / (2 * (2 ** f.draco_position_bits - 1)) + 1e-6
                   : E / (2 * (2 ** b - 1)) + 2e-6;
    if (c === 'quantized' || c === 'meshopt') {
        const pacc = json.accessors[prim.attributes.POSITION];
        const qmax = Math.round(dec.POSITION.reduce((m, v) => Math.max(m, v), 0) * 65535);
        ok(pacc.componentType === 5123 && pacc.normalized === true, `${tag}: POSITION unsigned short normalised`);
        ok(Math.max(...pacc.max) === 2 ** b - 1 && qmax === 2 ** b - 1, `${tag}: POSITION integers reach 2^${b} - 1 and no further (max ${Math.max(...pacc.max)}, data ${qmax})`);
    }
    const pe = maxAbs(world, inp.pos);
    ok(pe <= posBound, `${tag}: POSITION error ${pe.toExponential(2)} <= ${posBound.toExponential(2)}`);

    // rotation: xyzw, compared after normalising (q and -q are the same rotation)
    const rot = dec['KHR_gaussian_splatting:ROTATION'];
    const qs = 1 / (2 * Math.SQRT2 * (2 ** (f.rotation_bits - 1) - 1));
    const rotBound = c === 'none' ? 1e-6 : c === 'quantized' ? 2 / 32767 : c === 'meshopt' ? 3 * qs + 2 / 32767
                   : 2 * range(exp.quat, 4) / (2 * (2 ** f.draco_generic_bits - 1)) + 1e-6;
    let re = 0;
    for (let i = 0; i < n; i++) {
        const q = rot.subarray(i * 4, i * 4 + 4), nq = Math.hypot(...q);
        const r = exp.quat.subarray(i * 4, i * 4 + 4);
        let ep = 0, em = 0;
        for (let k = 0; k < 4; k++) { ep = Math.max(ep, Math.abs(q[k] / nq - r[k])); em = Math.max(em, Math.abs(q[k] / nq + r[k])); }
        re = Math.max(re, Math.min(ep, em));
    }
    ok(re <= rotBound, `${tag}: ROTATION (xyzw) error ${re.toExponential(2)} <= ${rotBound.toExponential(2)}`);

    const sc = dec['KHR_gaussian_splatting:SCALE'];
    if (c === 'meshopt') {
        ok(expErr(sc, inp.scale, 3, f.scale_bits, S) <= 0, `${tag}: SCALE within max_axis * 2^(1-${f.scale_bits}) (EXPONENTIAL filter)`);
    } else {
        const sb = c === 'none' ? 1e-7 : c === 'quantized' ? S / 65534 + 1e-7 : range(inp.scale, 3) / (2 * (2 ** f.draco_generic_bits - 1)) + 1e-7;
        const se = maxAbs(Float64Array.from(sc, (v) => v * S), inp.scale);
        ok(se <= sb, `${tag}: SCALE error ${se.toExponential(2)} <= ${sb.toExponential(2)}`);
    }
    const op = dec['KHR_gaussian_splatting:OPACITY'];
    const ob = c === 'none' ? 1e-7 : c === 'draco' ? range(inp.opacity, 1) / (2 * (2 ** f.draco_generic_bits - 1)) + 1e-7 : 1 / 510 + 1e-7;
    const oe = maxAbs(op, inp.opacity);
    ok(oe <= ob, `${tag}: OPACITY error ${oe.toExponential(2)} <= ${ob.toExponential(2)}`);

    const shChecks = [['KHR_gaussian_splatting:SH_DEGREE_0_COEF_0', exp.sh0]];
    if (f.variant === 'sh1')
        for (let k = 0; k < 3; k++)
            shChecks.push([`KHR_gaussian_splatting:SH_DEGREE_1_COEF_${k}`,
                           Float64Array.from({ length: n * 3 }, (_, e) => inp.shRest[Math.floor(e / 3) * 9 + (e % 3) * 3 + k])]);
    for (const [name, ref] of shChecks) {
        if (!ok(dec[name] !== undefined, `${tag}: has ${name}`)) continue;
        if (c === 'meshopt') { ok(expErr(dec[name], ref, 3, f.sh_bits) <= 0, `${tag}: ${name} within max_component * 2^(1-${f.sh_bits})`); continue; }
        const shb = c === 'draco' ? range(ref, 3) / (2 * (2 ** f.draco_generic_bits - 1)) + 1e-6 : 1e-6;
        const she = maxAbs(dec[name], ref);
        ok(she <= shb, `${tag}: ${name} error ${she.toExponential(2)} <= ${shb.toExponential(2)}`);
    }
    const colB = c === 'none' ? 1e-7 : 1 / 510 + 1e-7;
    const ce = maxAbs(dec.COLOR_0, exp.col);
    ok(ce <= colB, `${tag}: COLOR_0 = (clamp(rgb), opacity), error ${ce.toExponential(2)} <= ${colB.toExponential(2)}`);

    if (f.variant === 'skinned') skinAttrs(tag, g, json, f, dec);
}
console.log(`# ${manifest.files.length} files checked`);
process.exit(fails ? 1 : 0);

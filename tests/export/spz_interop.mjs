// spz_interop.mjs — our SPZ files read by independent decoders, and SPZ files written by an
// independent encoder for our decoder to read (test_spz_interop.sh runs it):
//   node spz_interop.mjs NODE_MODULES REF.f32 OUT_PREFIX FILE.spz VERSION [FILE.spz VERSION ...]
// For each FILE it decodes with npm spz-js (versions <= 2; a version-3 file must be refused, as
// spz-js 1.2.5 reads 1-2 only) and with Niantic's reference library compiled to WebAssembly
// (npm @adobe/spz, a dependency of @babylonjs/loaders; skipped with a note where absent), and
// checks the count and every value against REF.f32 (spz_tool's exact values) within the
// quantisation bounds of tests/export/spz_bounds.c, recomputed here. Then, from the REF values,
// the reference library writes OUT_PREFIX_v2.spz and OUT_PREFIX_v3.spz (spz_tool check reads
// them with our decoder). Prints "ok - " / "not ok - " lines; exit status 1 on any failure.
import fs from 'node:fs';
import path from 'node:path';
import { pathToFileURL } from 'node:url';

const [nodeModules, refPath, outPrefix, ...pairs] = process.argv.slice(2);
const C0 = 0.28209479177387814;
let failures = 0;
const ok = (cond, what, detail = '') => {
    console.log(`${cond ? 'ok' : 'not ok'} - ${what}${cond || !detail ? '' : ': ' + detail}`);
    if (!cond) failures++;
};

function readRef(p) {
    const b = fs.readFileSync(p);
    const head = new Int32Array(b.buffer, b.byteOffset, 2);
    const n = head[0], K = head[1];
    const f = new Float32Array(b.buffer.slice(b.byteOffset + 8, b.byteOffset + b.length));
    let o = 0;
    const take = (len) => { const a = f.subarray(o, o + len); o += len; return a; };
    return { n, K, pos: take(3 * n), scale: take(3 * n), rot: take(4 * n), opacity: take(n),
             rgb: take(3 * n), sh: take(K * n) };
}

// 1 - |q.q'| bound for unit q (w x y z), as spz_rot_bound in spz_bounds.c.
function rotBound(q, version) {
    const n = Math.hypot(q[0], q[1], q[2], q[3]);
    const u = q.map((x) => x / n);
    if (version <= 2) {
        const d = 0.5 / 127.5, w = Math.abs(u[0]);
        let X = 0;
        for (let k = 1; k < 4; k++) X += 2 * Math.abs(u[k]) * d + d * d;
        let dw = Math.sqrt(X);
        if (w > 0 && X / w < dw) dw = X / w;
        const e = Math.sqrt(3) * d + dw;
        return 2 * e * e;
    }
    const d = 0.5 * Math.SQRT1_2 / 511;
    let il = 0;
    for (let k = 1; k < 4; k++) if (Math.abs(u[k]) > Math.abs(u[il])) il = k;
    let X = 0;
    for (let k = 0; k < 4; k++) if (k !== il) X += 2 * Math.abs(u[k]) * d + d * d;
    const e = Math.sqrt(3) * d + Math.min(Math.sqrt(X), X / Math.abs(u[il]));
    return 2 * e * e;
}

const clamp = (x, lo, hi) => (x < lo ? lo : x > hi ? hi : x);
const sigmoid = (x) => 1 / (1 + Math.exp(-x));

// cloud: the PLY-native GaussianCloud both decoders return (positions; log scales; rotations
// x y z w; logit alphas; SH DC colours; sh coefficient-major). Returns the first failure or null.
function compare(ref, cloud, version, fracBits, tag) {
    if (cloud.numPoints !== ref.n) return `count ${cloud.numPoints} vs ${ref.n}`;
    const K3 = cloud.sh ? cloud.sh.length / Math.max(ref.n, 1) : 0;
    if (K3 !== ref.K) return `${K3} SH values per point vs ${ref.K}`;
    const bPos = 2 ** -(fracBits + 1), bRgb = C0 / (2 * 38.25) + 1e-6;
    const rgbLo = 0.5 - C0 * 127.5 / 38.25, rgbHi = 0.5 + C0 * 127.5 / 38.25;
    const worst = { pos: 0, opacity: 0, rgb: 0, lnScale: 0, rotDeg: 0, sh: 0 };
    for (let i = 0; i < ref.n; i++) {
        for (let k = 0; k < 3; k++) {
            const p = ref.pos[3 * i + k], d = Math.abs(cloud.positions[3 * i + k] - p);
            worst.pos = Math.max(worst.pos, d);
            if (d > bPos * (1 + 1e-9) + Math.abs(p) * 2 ** -23) return `point ${i} position ${k}: ${cloud.positions[3 * i + k]} vs ${p}`;
            const c = clamp(ref.rgb[3 * i + k], rgbLo, rgbHi);
            const r = 0.5 + C0 * cloud.colors[3 * i + k], dr = Math.abs(r - c);
            worst.rgb = Math.max(worst.rgb, dr);
            if (dr > bRgb) return `point ${i} rgb ${k}: ${r} vs ${c}`;
            const s = ref.scale[3 * i + k];
            const ls = s > 0 ? clamp(Math.log(s), -10, 255 / 16 - 10) : -10;
            const dl = Math.abs(cloud.scales[3 * i + k] - ls);
            worst.lnScale = Math.max(worst.lnScale, dl);
            if (dl > 1 / 32 + 1e-6) return `point ${i} log scale ${k}: ${cloud.scales[3 * i + k]} vs ${ls}`;
        }
        const o = sigmoid(cloud.alphas[i]), dop = Math.abs(o - ref.opacity[i]);
        worst.opacity = Math.max(worst.opacity, dop);
        if (dop > 1 / 510 + 1e-6) return `point ${i} opacity: ${o} vs ${ref.opacity[i]}`;
        const r = cloud.rotations, q = ref.rot.subarray(4 * i, 4 * i + 4);
        const dq = [r[4 * i + 3], r[4 * i], r[4 * i + 1], r[4 * i + 2]];
        const dot = Math.abs(dq[0] * q[0] + dq[1] * q[1] + dq[2] * q[2] + dq[3] * q[3]) /
            (Math.hypot(...dq) * Math.hypot(...q));
        const cosh = Math.min(1, dot);
        worst.rotDeg = Math.max(worst.rotDeg, 2 * Math.acos(cosh) * 180 / Math.PI);
        if (1 - cosh > rotBound(Array.from(q), version) + 1e-6) return `point ${i} rotation: 1 - |q.q'| = ${1 - cosh}`;
        const K = ref.K / 3;
        for (let k = 0; k < K; k++)
            for (let ch = 0; ch < 3; ch++) {
                const x = clamp(ref.sh[i * ref.K + ch * K + k], -1, 127 / 128);
                const d = Math.abs(cloud.sh[i * ref.K + k * 3 + ch] - x);
                worst.sh = Math.max(worst.sh, d);
                if (d > ((k < 3 ? 8 : 16) / 2 + 0.5) / 128 + 1e-6) return `point ${i} sh ${k}/${ch}: ${cloud.sh[i * ref.K + k * 3 + ch]} vs ${x}`;
            }
    }
    console.log(`# ${tag}: max errors ` + Object.entries(worst).map(([k, v]) => `${k} ${v.toPrecision(3)}`).join(', '));
    return null;
}

const ref = readRef(refPath);
const spzjs = await import(pathToFileURL(path.join(nodeModules, 'spz-js/dist/index.js')).href);
let niantic = null;
const nianticPath = path.join(nodeModules, '@adobe/spz/dist/spz.js');
if (fs.existsSync(nianticPath)) {
    const create = (await import(pathToFileURL(nianticPath).href)).default;
    niantic = await create();
} else {
    console.log('# @adobe/spz (Niantic\'s reference library as WebAssembly) absent: its checks skipped');
}

for (let j = 0; j < pairs.length; j += 2) {
    const file = pairs[j], version = Number(pairs[j + 1]);
    const bytes = new Uint8Array(fs.readFileSync(file));
    const raw = await spzjs.decompressGzipped(bytes);
    const fracBits = raw[13];
    const name = path.basename(file);
    // spz-js logs its refusals with console.error; keep them out of the test output.
    const errLog = console.error;
    console.error = () => {};
    let cloud = null, thrown = null;
    try { cloud = await spzjs.loadSpz(bytes); } catch (e) { thrown = e; }
    console.error = errLog;
    if (version <= 2) {
        ok(cloud !== null, `spz-js 1.2.5 loads our ${name} (version ${version})`, String(thrown));
        if (cloud) {
            const why = compare(ref, cloud, version, fracBits, `spz-js, ${name}`);
            ok(why === null, `spz-js decodes ${name} to the same count and values within the quantisation bounds`, why);
        }
    } else {
        ok(cloud === null, `spz-js 1.2.5 refuses the version-${version} ${name} (it reads 1-2 only)`);
    }
    if (niantic) {
        let c = null;
        try { c = niantic.loadSpzFromBuffer(bytes, { to: niantic.CoordinateSystem.UNSPECIFIED }); } catch (e) { thrown = e; }
        ok(c !== null && c.numPoints === ref.n, `Niantic's reference decoder (@adobe/spz) loads our ${name}`, String(thrown));
        if (c) {
            const why = compare(ref, c, version, fracBits, `reference decoder, ${name}`);
            ok(why === null, `the reference decoder reads ${name} to the same count and values within the quantisation bounds`, why);
        }
    }
}

// The reference encoder writes the REF values (PLY-native cloud, x y z w rotations).
if (niantic) {
    const n = ref.n, K = ref.K, Kc = K / 3;
    const cloud = { numPoints: n, shDegree: [0, 9, 24, 45].indexOf(K), antialiased: false, extensions: [],
                    positions: new Float32Array(ref.pos), scales: new Float32Array(3 * n),
                    rotations: new Float32Array(4 * n), alphas: new Float32Array(n),
                    colors: new Float32Array(3 * n), sh: new Float32Array(K * n) };
    for (let i = 0; i < n; i++) {
        for (let k = 0; k < 3; k++) {
            cloud.scales[3 * i + k] = Math.log(ref.scale[3 * i + k]);
            cloud.colors[3 * i + k] = (ref.rgb[3 * i + k] - 0.5) / C0;
        }
        const o = ref.opacity[i];
        cloud.alphas[i] = Math.log(o / (1 - o));
        const q = ref.rot.subarray(4 * i, 4 * i + 4);
        cloud.rotations.set([q[1], q[2], q[3], q[0]], 4 * i);
        for (let k = 0; k < Kc; k++)
            for (let ch = 0; ch < 3; ch++) cloud.sh[i * K + k * 3 + ch] = ref.sh[i * K + ch * Kc + k];
    }
    for (const v of [2, 3]) {
        const out = niantic.saveSpzToBuffer(cloud, { version: v, from: niantic.CoordinateSystem.UNSPECIFIED,
                                                     sh1Bits: 5, shRestBits: 4 });
        fs.writeFileSync(`${outPrefix}_v${v}.spz`, out);
        ok(out.length > 0 && out[0] === 0x1f && out[1] === 0x8b, `the reference encoder writes a gzipped version-${v} SPZ`);
    }
}
process.exit(failures ? 1 : 0);

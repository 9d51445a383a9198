// engine_harness.mjs — loads splat files in real engines in headless Chromium and reports what
// they report. Usage:
//   node engine_harness.mjs NODE_MODULES JOBS.json REPORT.json
// JOBS.json: [{"engine": "babylon" | "three", "file": "scene.spz" (.ply, .spz or .glb),
//              "camera": "camera.json" (core/camera's JSON), "background": [r, g, b],
//              "png": "shot.png"}, ...]; paths relative to JOBS.json's folder.
// One browser launch and one page for all jobs: the engines' modules load once (all of them
// preloaded, see engine_modules.mjs), one engine instance per kind, a fresh scene per job. Files
// are served on 127.0.0.1 (an ephemeral port) from the jobs' folder and NODE_MODULES (Babylon.js
// 9.33, three.js r187, Niantic's SPZ reader, meshoptimizer's decoder, the Draco decoder three.js
// ships, as npm installed them); every request that does not go to that server is aborted, so
// nothing reaches the network. WebGL 2 comes from SwiftShader (--use-angle=swiftshader
// --enable-unsafe-swiftshader): the same software rasteriser on any machine.
// REPORT.json: one entry per job: {engine, file, ok, count, probe_err_px, load_ms, renderer,
// error}; the screenshot is written to the job's png. Exit status 0 when every job loaded and
// rendered (the caller checks counts and images), 1 otherwise; 77 (skip) when Chromium or
// puppeteer-core is missing. E3G_ENGINE_DEBUG=1: timings and the browser's CPU seconds on stderr.
import fs from 'node:fs';
import http from 'node:http';
import path from 'node:path';
import { pathToFileURL } from 'node:url';

const [nodeModules, jobsPath, reportPath] = process.argv.slice(2);
const CHROMIUM = process.env.E3G_CHROMIUM || '/usr/bin/chromium';
if (!fs.existsSync(CHROMIUM)) {
    console.log(`SKIP: ${CHROMIUM} not found (Debian: apt-get install chromium; or set E3G_CHROMIUM)`);
    process.exit(77);
}
const puppeteerPath = path.join(nodeModules, 'puppeteer-core/lib/puppeteer/puppeteer-core.js');
if (!fs.existsSync(puppeteerPath)) {
    console.log(`SKIP: puppeteer-core absent in ${nodeModules} (./e3gen test installs tests/npm)`);
    process.exit(77);
}
const puppeteer = (await import(pathToFileURL(puppeteerPath).href)).default;

const T0 = Date.now();
const tlog = (w) => process.env.E3G_ENGINE_DEBUG && console.error(`# ${w}: ${Date.now() - T0} ms`);
// The browser starts while this process builds the page and its server (launch and the first
// page take seconds under SwiftShader; nothing below needs them).
const launching = puppeteer.launch({
    executablePath: CHROMIUM,
    headless: true,
    pipe: true, // CDP over a pipe rather than a WebSocket
    // No network but loopback: every host name but 127.0.0.1 fails to resolve, and any other
    // request goes to a proxy on a closed port (loopback bypasses proxies). (--in-process-gpu
    // measured 2-3 s slower here.)
    args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader',
           '--proxy-server=http://127.0.0.1:9', '--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1',
           '--disable-gpu-driver-bug-workarounds', '--force-color-profile=srgb',
           '--no-first-run', '--disable-background-networking', '--disable-extensions'],
});
const firstPage = launching.then(async (b) => (await b.pages())[0] || b.newPage());
launching.catch(() => {});
firstPage.catch(() => {});

const jobsDir = path.dirname(path.resolve(jobsPath));
const jobs = JSON.parse(fs.readFileSync(jobsPath, 'utf8'));
const here = path.dirname(new URL(import.meta.url).pathname);

const TYPES = { '.js': 'text/javascript', '.mjs': 'text/javascript', '.cjs': 'text/javascript', '.html': 'text/html',
                '.json': 'application/json', '.wasm': 'application/wasm' };
const importMap = {
    imports: {
        '@babylonjs/core/': '/nm/@babylonjs/core/',
        '@babylonjs/loaders/': '/nm/@babylonjs/loaders/',
        'babylonjs-gltf2interface': '/nm/babylonjs-gltf2interface/babylon.glTF2Interface.js',
        three: '/nm/three/build/three.module.js',
        'three/webgpu': '/nm/three/build/three.webgpu.js',
        'three/tsl': '/nm/three/build/three.tsl.js',
        'three/addons/': '/nm/three/examples/jsm/',
        'meshoptimizer/decoder': '/nm/meshoptimizer/meshopt_decoder.mjs',
    },
};
// Every module the engines of these jobs import, found by following static imports from the
// entries of engine_modules.mjs (import map applied), listed as <link rel="modulepreload"> so
// Chromium fetches them all at once rather than one import level after another.
const { BABYLON_MODULES, THREE_MODULES } = await import(pathToFileURL(path.join(here, 'engine_modules.mjs')).href);
const IMPORT_RE = /(?:^|[;\n}])\s*(?:import|export)\s*(?:[^'"();]*?\sfrom\s*)?["']([^"']+)["']/g;
function moduleClosure(entries) {
    const toUrl = (spec, from) => {
        if (spec.startsWith('.')) return new URL(spec, 'http://h' + from).pathname;
        for (const [k, v] of Object.entries(importMap.imports))
            if (spec === k || (k.endsWith('/') && spec.startsWith(k))) return v + spec.slice(k.length);
        return null;
    };
    const seen = new Set();
    const walk = (url) => {
        if (!url || seen.has(url)) return;
        const file = path.join(nodeModules, url.slice(4));
        if (!url.startsWith('/nm/') || !fs.existsSync(file)) return;
        seen.add(url);
        for (const m of fs.readFileSync(file, 'utf8').matchAll(IMPORT_RE)) walk(toUrl(m[1], url));
    };
    for (const e of entries) walk(toUrl(e, '/'));
    return [...seen];
}
const engines = new Set(jobs.map((j) => (j.engine === 'three' ? 'three' : 'babylon')));
const preload = moduleClosure([...(engines.has('babylon') ? BABYLON_MODULES : []), ...(engines.has('three') ? THREE_MODULES : [])]);
const pageHtml = `<!doctype html><html><head><meta charset="utf-8">
<style>body{margin:0;background:#000}</style>
<script type="importmap">${JSON.stringify(importMap)}</script>
${preload.map((u) => `<link rel="modulepreload" href="${u}">`).join('\n')}
<script type="module" src="/engine_page.mjs"></script></head><body></body></html>`;

// Serves /page.html, /engine_page.mjs, /nm/* (node_modules) and /files/* (the jobs' folder),
// nothing outside those two folders.
let served = 0;
const cache = new Map(); // file -> bytes (each file is read once per run)
function serve(req, res) {
    served++;
    if (served === 1) tlog('first request');
    const url = new URL(req.url, 'http://127.0.0.1');
    const rel = decodeURIComponent(url.pathname);
    if (rel === '/favicon.ico') {
        res.writeHead(204);
        return res.end();
    }
    if (rel === '/page.html') {
        res.writeHead(200, { 'content-type': 'text/html' });
        return res.end(pageHtml);
    }
    let file = null, root = null;
    if (rel === '/engine_page.mjs' || rel === '/engine_modules.mjs') [root, file] = [here, path.join(here, rel.slice(1))];
    else if (rel.startsWith('/nm/')) root = path.resolve(nodeModules), file = path.resolve(root, rel.slice(4));
    else if (rel.startsWith('/files/')) root = jobsDir, file = path.resolve(root, rel.slice(7));
    if (!file || !file.startsWith(root + path.sep) || !fs.existsSync(file) || !fs.statSync(file).isFile()) {
        missing.push(rel);
        res.writeHead(404);
        return res.end();
    }
    let body = cache.get(file);
    if (!body) cache.set(file, (body = fs.readFileSync(file)));
    res.writeHead(200, { 'content-type': TYPES[path.extname(file)] || 'application/octet-stream',
                         'content-length': body.length });
    res.end(body);
}

const missing = []; // requests the server could not answer, for the report
const server = http.createServer(serve);
await new Promise((r) => server.listen(0, '127.0.0.1', r));
const origin = `http://127.0.0.1:${server.address().port}`;

const browser = await launching;
tlog('launched');
const report = [];
let failed = 0;
// One page for all jobs (the engines' modules load once, every module preloaded); one engine
// instance per kind for all its jobs, a fresh scene per job (engine_page.mjs).
const page = await firstPage;
const blocked = [], logs = [];
// Requests anywhere but our server fail (see the proxy flags above); record them.
page.on('requestfailed', (r) => {
    if (!r.url().startsWith(origin + '/')) blocked.push(r.url());
});
page.on('console', (m) => logs.push(`${m.type()}: ${m.text()}`));
page.on('pageerror', (e) => logs.push(`pageerror: ${e.message}`));
try {
    await page.setViewport({ width: 1024, height: 768, deviceScaleFactor: 1 });
    await page.goto(`${origin}/page.html`, { waitUntil: 'load' });
    await page.waitForFunction('window.pageReady === true', { timeout: 60000 }); // ~15 s at load 12 on 2 cores
    tlog('page ready');
    for (const job of jobs) {
        const entry = { engine: job.engine, file: job.file, ok: false };
        logs.length = 0;
        try {
            const cameraJson = JSON.parse(fs.readFileSync(path.join(jobsDir, job.camera), 'utf8'));
            const result = await page.evaluate((j) => window.runJob(j), {
                ...job, cameraJson, url: `${origin}/files/${job.file}`,
                spzLibraryUrl: `${origin}/nm/@adobe/spz/dist/spz.js`,
                meshoptScriptUrl: `${origin}/nm/meshoptimizer/meshopt_decoder.cjs`,
                dracoPath: `${origin}/nm/three/examples/jsm/libs/draco/`,
            });
            tlog(`${job.engine} ${job.file} done (${served} files served)`);
            const png = Buffer.from(result.png.split(',')[1], 'base64');
            fs.writeFileSync(path.join(jobsDir, job.png), png);
            Object.assign(entry, { ok: true, count: result.count, probe_err_px: result.probeErrPx,
                                   load_ms: Math.round(result.loadMs), renderer: result.renderer });
            if (result.paddedCount !== undefined) entry.padded_count = result.paddedCount;
        } catch (e) {
            entry.error = String(e && e.message ? e.message : e).split('\n')[0];
            failed++;
        }
        if (blocked.length) entry.blocked_requests = blocked.splice(0);
        if (missing.length) entry.not_found = missing.splice(0);
        if (!entry.ok || process.env.E3G_ENGINE_DEBUG) entry.console = logs.slice(-12);
        report.push(entry);
    }
} finally {
    if (process.env.E3G_ENGINE_DEBUG) { // CPU seconds of the browser's processes (a load-independent figure)
        const pids = new Map();
        for (const d of fs.readdirSync('/proc')) {
            if (!/^\d+$/.test(d)) continue;
            try { const st = fs.readFileSync(`/proc/${d}/stat`, 'utf8').split(') ')[1].split(' ');
                  pids.set(Number(d), { ppid: Number(st[1]), cpu: (Number(st[11]) + Number(st[12])) / 100 }); } catch { /* gone */ }
        }
        const root = browser.process().pid;
        const inTree = (p) => { for (let q = p, k = 0; q > 1 && k < 20; q = pids.get(q)?.ppid, k++) if (q === root) return true; return false; };
        let cpu = 0;
        const byType = {};
        for (const [p, v] of pids) if (inTree(p)) {
            cpu += v.cpu;
            const t = (fs.readFileSync(`/proc/${p}/cmdline`, 'utf8').match(/--type=([a-z-]+)/) || [0, 'browser'])[1];
            byType[t] = (byType[t] || 0) + v.cpu;
        }
        console.error(`# browser CPU by process type: ${JSON.stringify(byType)}`);
        console.error(`# browser CPU: ${cpu.toFixed(2)} s, this process: ${(process.cpuUsage().user / 1e6 + process.cpuUsage().system / 1e6).toFixed(2)} s`);
    }
    tlog('closing');
    await browser.close();
    tlog('closed');
    server.close();
}
fs.writeFileSync(reportPath, JSON.stringify(report, null, 2) + '\n');
process.exit(failed ? 1 : 0);

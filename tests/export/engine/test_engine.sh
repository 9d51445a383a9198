#!/bin/sh
# test_engine.sh — a real engine loads what we write: engine_scene writes a small Gaussian scene
# (1,060 Gaussians: a rainbow ring around a sphere, a white bar) as our SPZ and Inria PLY, a camera
# (core/camera JSON, off-centre principal point) and our rasterizer's renders; engine_harness.mjs
# loads each file in Babylon.js 9.33 and three.js r187 (headless Chromium, SwiftShader WebGL 2,
# loopback only) with that camera. Checked per load: the splat count the engine reports equals
# ours, the engine's camera projects probe points where ours does (< 0.01 px), and its image
# matches our render of the same values within the tolerance below. Skips (exit 77, one line)
# where node, Chromium or the npm test tools are absent.
#
# Tolerances (measured on this scene: Babylon 40.5 dB, mean 0.0024; three 30.1 dB, mean 0.0077):
# Babylon draws the reference's EWA splat (0.3 px^2 dilation, per-splat depth sort) but from
# 8-bit colour and opacity and half-float covariance textures: PSNR >= 35 dB, mean |diff| <=
# 0.006. three.js scales each splat's opacity by its dilation (mip-splatting's compensation,
# which the reference does not) and sorts into 4,096 depth bins: PSNR >= 26 dB, mean <= 0.015.
# Colour space: all three take splat colours as display values (three.js with a linear output,
# see engine_page.mjs). A render that shows nothing scores ~15 dB, a wrong camera less.
# Env: E3G_BUILD_ROOT, E3G_SOURCE_ROOT (set by meson test). Prints ok / not ok lines.

. "${E3G_SOURCE_ROOT:?}/tests/lib.sh"
NM="$E3G_BUILD_ROOT/npm/node_modules"
CHROMIUM="${E3G_CHROMIUM:-/usr/bin/chromium}"
if ! command -v node >/dev/null 2>&1; then
    echo "SKIP: node is not installed (Debian: apt-get install nodejs)"; exit 77
fi
if [ ! -x "$CHROMIUM" ]; then
    echo "SKIP: $CHROMIUM not found (Debian: apt-get install chromium; or set E3G_CHROMIUM)"; exit 77
fi
for m in puppeteer-core @babylonjs/core @babylonjs/loaders three; do
    if [ ! -d "$NM/$m" ]; then
        echo "SKIP: npm test tool $m absent in $NM (./e3gen test installs tests/npm into build/npm)"
        exit 77
    fi
done
t_begin engine
SCENE="$E3G_BUILD_ROOT/tests/engine_scene"
"$SCENE" make . >scene.log 2>&1 || { show scene.log; exit 1; }
N=$(sed -n 's/^engine_scene: \([0-9]*\) Gaussians$/\1/p' scene.log)

BG='[0.15, 0.15, 0.2]'
cat >jobs.json <<JOBS
[{"engine": "babylon", "file": "scene.spz", "camera": "camera.json", "background": $BG, "png": "babylon_spz.png"},
 {"engine": "babylon", "file": "scene.ply", "camera": "camera.json", "background": $BG, "png": "babylon_ply.png"},
 {"engine": "three", "file": "scene.spz", "camera": "camera.json", "background": $BG, "png": "three_spz.png"},
 {"engine": "three", "file": "scene.ply", "camera": "camera.json", "background": $BG, "png": "three_ply.png"}]
JOBS
node "$SRC/tests/export/engine/engine_harness.mjs" "$NM" jobs.json report.json >harness.log 2>&1
rc=$?
if [ $rc -eq 77 ]; then cat harness.log; exit 77; fi
[ $rc -eq 0 ] || { echo "# engine_harness.mjs exited $rc"; show harness.log; }
[ -f report.json ] || { fail "engine_harness.mjs wrote its report"; exit 1; }
# One line per job: engine file ok count probe_err_px load_ms error
node -e '
for (const e of JSON.parse(require("fs").readFileSync("report.json", "utf8")))
    console.log([e.engine, e.file, e.ok, e.count, e.probe_err_px, e.load_ms, JSON.stringify(e.error || "")].join(" "));
' >jobs.txt
show jobs.txt
loads=0
while read -r engine file ok splats probe ms error; do
    loads=$((loads + 1))
    what="$engine loads our $file"
    if [ "$ok" = true ] && [ "$splats" = "$N" ]; then pass "$what and reports $splats splats"
    else fail "$what and reports $N splats (ok=$ok count=$splats error=$error)"; continue; fi
    check "$engine's camera projects like ours (probe error $probe px)" \
        node -e "process.exit($probe < 0.01 ? 0 : 1)"
    case "$engine" in babylon) tol="35 0.006" ;; *) tol="26 0.015" ;; esac
    ref=ref_ply.png; [ "$file" = scene.spz ] && ref=ref_spz.png
    # shellcheck disable=SC2086
    if "$SCENE" compare "$ref" "${engine}_${file#scene.}.png" $tol >cmp.log 2>&1; then
        pass "$engine's image of $file matches our render (PSNR, mean within $tol)"
    else fail "$engine's image of $file matches our render (PSNR, mean within $tol)"; fi
    show cmp.log
done <jobs.txt
[ "$loads" -eq 4 ] || fail "the harness reported all four loads"
[ "$fails" -eq 0 ]

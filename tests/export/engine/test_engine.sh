#!/bin/sh
# test_engine.sh — real engines load what we write: engine_scene writes a small Gaussian scene
# (1,060 Gaussians: a rainbow ring around a sphere, a white bar) as our SPZ, Inria PLY and (when
# built with the .glb writer) .glb with meshopt (the default), quantized and draco compression, a
# camera (core/camera JSON, off-centre principal point) and our rasterizer's renders;
# engine_harness.mjs loads every file in Babylon.js 9.33 and three.js r187 (headless Chromium,
# SwiftShader WebGL 2, loopback only, one browser and one page for all loads, decoders from
# node_modules) with that camera. Checked per load: the splat count the engine reports equals
# ours, the engine's camera projects probe points where ours does (< 0.01 px), and its image
# matches our render of the same values within the tolerance below. Skips (exit 77, one line)
# where node, Chromium or the npm test tools are absent.
#
# Tolerances (measured on this scene: Babylon 39.9-40.5 dB, mean 0.0024-0.0025; three 30.0-30.1
# dB, mean 0.0077-0.0078, for every format): Babylon draws the reference's EWA splat (0.3 px^2
# dilation, per-splat depth sort) but from 8-bit colour, opacity and quaternion and half-float
# covariance textures: PSNR >= 35 dB, mean |diff| <= 0.006. three.js scales each splat's opacity
# by its dilation (mip-splatting's compensation, which the reference does not) and sorts into
# 4,096 depth bins: PSNR >= 26 dB, mean <= 0.015. The .glb files are compared with the render of
# the values as written (ref_ply.png): their quantisation (position <= S/131070 = 1.6e-5, scale
# 0.8 %, rotation 3.5e-4 at the defaults) is far below the engines' own storage, and their PSNR is
# that of the PLY within 0.2 dB. The quantized and meshopt files dequantise through the node's
# uniform scale S (~2.1 here), which must scale the covariances too: an engine that did not would
# draw every splat at half size and miss these tolerances by far (a render that shows nothing
# scores ~15 dB). Colour space: all take splat colours as display values (three.js with a linear
# output, see engine_page.mjs).
#
# Draco (KHR_draco_mesh_compression on the splat primitive): three.js decodes it (with the full
# Draco decoder; the glTF-only build it ships in libs/draco/gltf/ refuses point clouds) and is held
# to its tolerances. Babylon.js 9.33 reads the splat attributes straight from the accessors,
# which under Draco have no data: it reports the 1,060 splats but draws nothing. That is checked
# as what Babylon does (its image equals the background, >= 40 dB): when this check fails,
# Babylon has started decoding Draco splats and the check should become a normal one.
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
for m in puppeteer-core @babylonjs/core @babylonjs/loaders three meshoptimizer @adobe/spz; do
    if [ ! -d "$NM/$m" ]; then
        echo "SKIP: npm test tool $m absent in $NM (./e3gen test installs tests/npm into build/npm)"
        exit 77
    fi
done
t_begin engine
SCENE="$E3G_BUILD_ROOT/tests/engine_scene"
"$SCENE" make . >scene.log 2>&1 || { show scene.log; exit 1; }
N=$(sed -n 's/^engine_scene: \([0-9]*\) Gaussians$/\1/p' scene.log)

# The loads: engine, file, reference image, min PSNR, max mean |diff|.
{
    for e in babylon three; do
        case $e in babylon) tol="35 0.006" ;; *) tol="26 0.015" ;; esac
        echo "$e scene.spz ref_spz.png $tol"
        echo "$e scene.ply ref_ply.png $tol"
        for c in meshopt quantized; do
            [ -f "scene_$c.glb" ] && echo "$e scene_$c.glb ref_ply.png $tol"
        done
        if [ -f scene_draco.glb ]; then
            case $e in babylon) echo "$e scene_draco.glb ref_bg.png 40 0.002" ;;
                        *) echo "$e scene_draco.glb ref_ply.png $tol" ;; esac
        fi
    done
} >loads.txt
[ -f scene_meshopt.glb ] || echo "# engine_scene was built without the .glb writer: no .glb loads"
BG='[0.15, 0.15, 0.2]'
sep='['
while read -r engine file ref psnr mean; do
    printf '%s{"engine": "%s", "file": "%s", "camera": "camera.json", "background": %s, "png": "%s_%s.png"}\n' \
        "$sep" "$engine" "$file" "$BG" "$engine" "$file" >>jobs.json
    sep=','
done <loads.txt
echo ']' >>jobs.json

node "$SRC/tests/export/engine/engine_harness.mjs" "$NM" jobs.json report.json >harness.log 2>&1
rc=$?
if [ $rc -eq 77 ]; then cat harness.log; exit 77; fi
[ $rc -eq 0 ] || { echo "# engine_harness.mjs exited $rc"; show harness.log; }
[ -f report.json ] || { fail "engine_harness.mjs wrote its report"; exit 1; }
# One line per load, in the order of loads.txt: ok count probe_err_px load_ms error
node -e '
for (const e of JSON.parse(require("fs").readFileSync("report.json", "utf8")))
    console.log([e.ok, e.count, e.probe_err_px, e.load_ms, JSON.stringify(e.error || "")].join(" "));
' >results.txt
paste -d ' ' loads.txt results.txt >jobs.txt
show jobs.txt
# All images compared in one run (engine_scene's start costs ~1 s); one line per pair.
set --
while read -r engine file ref psnr mean; do set -- "$@" "$ref" "${engine}_$file.png" "$psnr" "$mean"; done <loads.txt
"$SCENE" compare "$@" >cmp.log 2>&1
compared() { grep -F " $1: PSNR" cmp.log | grep -q "(within "; }
loads=0
while read -r engine file ref psnr mean ok splats probe ms error; do
    loads=$((loads + 1))
    what="$engine loads our $file"
    if [ "$ok" = true ] && [ "$splats" = "$N" ]; then pass "$what and reports $splats splats"
    else fail "$what and reports $N splats (ok=$ok count=$splats error=$error)"; continue; fi
    check "$engine's camera projects like ours for $file (probe error $probe px)" \
        awk -v p="$probe" 'BEGIN { exit !(p < 0.01) }'
    what="$engine's image of $file matches $ref (PSNR >= $psnr dB, mean <= $mean)"
    [ "$ref" = ref_bg.png ] && what="$engine draws nothing for $file: its image is the background (PSNR >= $psnr dB)"
    check "$what" compared "${engine}_$file.png"
    grep -F " ${engine}_$file.png: " cmp.log | sed 's/^/#   /'
    grep -F " ${engine}_$file.png" cmp.log >/dev/null || grep -v '^compare ' cmp.log | sed 's/^/#   /' 
done <jobs.txt
[ "$loads" -eq "$(wc -l <loads.txt)" ] || fail "the harness reported every load"
[ "$fails" -eq 0 ]

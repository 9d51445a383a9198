#!/bin/sh
# test_glb.sh — the .glb writer (export/glb.h) against third-party code: glb_fixture writes random
# Gaussians for every compression (none, quantized, meshopt, draco, spz), plain, skinned (+ Draco
# body mesh) and with SH degree 1; glb_check.mjs runs the Khronos validator on each file and decodes
# it with three.js's meshopt decoder / npm draco3d / npm spz-js and Niantic's SPZ library (npm
# @adobe/spz, where installed), comparing values with the inputs within the stated quantisation
# error. Skips (77) with one line when node or the npm test tools are missing.
# Env: E3G_BUILD_ROOT, E3G_SOURCE_ROOT (set by meson test). Prints ok / not ok lines.

. "${E3G_SOURCE_ROOT:?}/tests/lib.sh"
NM="$E3G_BUILD_ROOT/npm/node_modules"
if ! command -v node >/dev/null 2>&1; then
    echo "SKIP: node not found (Debian: apt-get install nodejs)"; exit 77
fi
for m in gltf-validator draco3d spz-js three/examples/jsm/libs/meshopt_decoder.module.js; do
    if [ ! -e "$NM/$m" ]; then
        echo "SKIP: $NM/$m missing (./e3gen test installs the pinned npm tools of tests/npm)"; exit 77
    fi
done
t_begin glb
FIXTURE="$E3G_BUILD_ROOT/tests/glb_fixture"

mkdir a b
check "glb_fixture writes the files" "$FIXTURE" a 2000
if node "$SRC/tests/export/glb_check.mjs" a "$NM" >check.log 2>&1; then
    pass "validator and third-party decoders accept every file"
else
    fail "validator and third-party decoders accept every file"
fi
grep -v '^ok - ' check.log | sed 's/^/# /'
grep -c '^ok - ' check.log | sed 's/^/# checks passed: /'

# Same input, same bytes (the writer has no threads, clocks or addresses in its output).
"$FIXTURE" b 2000
check "deterministic: a second run writes identical files" same_tree a b
t_end

#!/bin/sh
# test_spz_interop.sh — our SPZ against other implementations: 2,000 random Gaussians with SH
# degree 1 written by us (version 2 and 3) are decoded by npm spz-js and by Niantic's reference
# library (WebAssembly, npm @adobe/spz) to the same count and values within the quantisation
# bounds; SPZ files the reference library (versions 2, 3) and PlayCanvas splat-transform 3.7
# (version 3, from our PLY) wrote are decoded by ours to the PLY's values within the bounds.
# Skips (exit 77) where node or the npm test tools are absent.
# Env: E3G_BUILD_ROOT, E3G_SOURCE_ROOT (set by meson test). Prints ok / not ok lines.

. "${E3G_SOURCE_ROOT:?}/tests/lib.sh"
NM="$E3G_BUILD_ROOT/npm/node_modules"
if ! command -v node >/dev/null 2>&1; then
    echo "SKIP: node is not installed (Debian: apt-get install nodejs)"; exit 77
fi
if [ ! -f "$NM/spz-js/dist/index.js" ]; then
    echo "SKIP: npm test tools absent in $NM (./e3gen test installs tests/npm into build/npm)"
    exit 77
fi
t_begin spz-interop
TOOL="$E3G_BUILD_ROOT/tests/spz_tool"

"$TOOL" random 2000 7 1 . || exit 1
node "$SRC/tests/export/spz_interop.mjs" "$NM" random.f32 niantic random.spz 2 random_v3.spz 3 \
    >interop.log 2>&1
rc=$?
grep -v '^\[SPZ\]' interop.log  # the reference library's own log lines left out
if [ $rc -ne 0 ] || ! grep -q '^ok' interop.log; then fail "spz_interop.mjs: every check passes"; fi

for v in 2 3; do
    if [ -f niantic_v$v.spz ]; then
        if "$TOOL" check random.ply niantic_v$v.spz $v >check.log 2>&1; then
            pass "our decoder reads the reference encoder's version-$v SPZ within the bounds"
        else fail "our decoder reads the reference encoder's version-$v SPZ within the bounds"; fi
        show check.log
    fi
done

ST="$NM/@playcanvas/splat-transform/bin/cli.mjs"
if [ -f "$ST" ]; then
    if node "$ST" -q -w random.ply st.spz --spz-version 3 >st.log 2>&1 &&
        "$TOOL" check random.ply st.spz 3 >check.log 2>&1; then
        pass "our decoder reads splat-transform 3.7's version-3 SPZ of our PLY within the bounds"
    else fail "our decoder reads splat-transform 3.7's version-3 SPZ of our PLY within the bounds"
        show st.log; fi
    show check.log
else
    echo "# splat-transform absent in $NM: its check skipped"
fi
[ "$fails" -eq 0 ]

#!/bin/sh
# test_export_stage.sh — e3g-export end to end, first as the driver's export stage: the real
# body, subdiv, bake and e3g-export on a tiny config, stand-ins for the data set (fake_stage.sh),
# and for training and sampling two scripts that write avatar files made from the anchors
# (export_make_avatar: no training). Checks: the stage runs after train and sample and writes
# exactly out/<avatar>_<pose>.<ext> for every avatar, pose and picked motion frame (.ply, and
# .glb with the skinned canonical exports where the glTF writer is built, .spz), the turntables, the
# motion-frame previews, the contact sheet (its size) and export.json (listing them); the PLY
# files load in e3g-render; a changed pose file in [export] pose_dir reruns export alone, and
# with 1 thread the unchanged poses' files are the same bytes as with every CPU. Then the
# program by hand on bad inputs (an unknown format, a bad pose JSON, a pose not found, a motion
# that is no npz, frames past the end, an avatar of another template, an unknown avatar name):
# exit non-zero, a message naming the file and key, nothing written.
. "${E3G_SOURCE_ROOT:?}/tests/lib.sh"
t_begin export_stage
t_no_perturb
B="${E3G_BUILD_ROOT:?}"
export E3G_MAKE_AVATAR="$B/tests/export_make_avatar"

mkdir bin
for p in body/e3g-body subdiv/e3g-subdiv bake/e3g-bake export/e3g-export; do
    ln -s "$B/$p" bin/
done
for p in e3g-scans e3g-views; do ln -s "$SRC/tests/pipeline/fake_stage.sh" bin/$p; done
# Stand-ins for e3g-train (train/fit/s0000.npz, s0001.npz) and e3g-sample (sample/0000.npz):
# avatar files on the template they are handed, seeds 1, 2 and 3.
for prog in e3g-train e3g-sample; do
    cat >bin/$prog <<'EOF'
#!/bin/sh
prog=$(basename "$0")
if [ "${1:-}" = "--version" ]; then echo "$prog (export test stand-in) 1"; exit 0; fi
while [ $# -gt 0 ]; do
    case "$1" in
        --dense) dense=$2; shift ;;
        --anchors) anchors=$2; shift ;;
        --out) out=$2; shift ;;
    esac
    shift
done
mk() { "$E3G_MAKE_AVATAR" --dense "$dense" --anchors "$anchors" --seed "$1" --out "$2"; }
if [ "$prog" = e3g-train ]; then
    mkdir -p "$out/fit" && mk 1 "$out/fit/s0000.npz" && mk 2 "$out/fit/s0001.npz"
else
    mkdir -p "$out" && mk 3 "$out/0000.npz"
fi
EOF
    chmod +x bin/$prog
done
export E3G_BIN_DIR="$T/bin"
cp -r "$SRC/configs/poses" poses
# .glb too where this build has the glTF writer (meson found tinygltf, Draco, meshoptimizer),
# and .spz.
FORMATS=ply SKINNED=false
BUILT=$("$B/export/e3g-export" --help | sed -n 's/^Formats of this build: \(.*\)\.$/\1/p')
case " $BUILT " in
    *" glb "*) FORMATS="ply glb" SKINNED=true ;;
    *) echo "# e3g-export has no glTF writer in this build: the .glb checks are skipped (not counted)" ;;
esac
case " $BUILT " in *" spz "*) FORMATS="$FORMATS spz" ;; esac
cat >cfg.ini <<INI
[pipeline]
work_dir = w
[body]
preview = false
[subdiv]
level = 0
posedirs = false
[bake]
uv_size = 32
[export]
avatars = all
pose_dir = poses
poses = tpose wave
motions = walk_cycle
motion_start = 0
motion_end = 12
motion_step = 6
formats = $FORMATS
compression = meshopt
skinned = $SKINNED
previews = sheet turntable frames
preview_size = 64
turntable_views = 3
INI
W=w

run cfg.ini
check "the driver run succeeds" test $? -eq 0 || show_log run.log
after_upstream() {
    awk '/^e3gen: (train|sample): done/ { d = NR } /^e3gen: export: running/ { r = NR }
         END { exit !(d && r && r > d) }' run.log
}
check "export ran after train and sample" after_upstream || show_log run.log
expected() {
    for a in s0000 s0001 sample0000; do
        for p in tpose wave walk_cycle_0000 walk_cycle_0006; do
            for f in $FORMATS; do echo "${a}_$p.$f"; done
        done
        for p in tpose wave; do echo "${a}_${p}_turntable.png"; done
        for p in walk_cycle_0000 walk_cycle_0006; do echo "${a}_$p.png"; done
        [ $SKINNED = true ] && echo "${a}_skinned.glb"
    done
    echo contact_sheet.png
    echo export.json
}
expected | sort >want.txt
(cd $W/out 2>/dev/null && ls) | sort >got.txt
check "out/ holds exactly <avatar>_<pose>.ply for 3 avatars x (2 poses + frames 0 and 6), the previews and export.json" \
    cmp -s want.txt got.txt || { diff want.txt got.txt | show /dev/stdin; }
check "each PLY holds one Gaussian per template triangle (21888)" sh -c "
    for f in $W/out/*.ply; do head -c 400 \"\$f\" | grep -aq '^element vertex 21888\$' || exit 1; done"
case " $FORMATS " in *" spz "*)
    # SPZ: a gzip stream whose header is magic NGSP, version 2, 21888 points, SH degree 0 and
    # the 9 fractional position bits of [export] spz_fractional_bits' default.
    spz_ok() {
        for f in $W/out/*.spz; do
            [ "$(gzip -dc "$f" | od -An -tx1 -N14 | tr -d ' \n')" = 4e47535002000000805500000009 ] ||
                { echo "# $f"; return 1; }
        done
    }
    check "each .spz: gzip, magic NGSP, version 2, 21888 points, SH 0, 9 fractional bits" spz_ok ;;
esac
if [ "$SKINNED" = true ]; then
    # glTF magic, the splat extension and one point per Gaussian in the JSON chunk.
    glb_ok() {
        for f in $W/out/*.glb; do
            case $f in *_skinned.glb) head -c 65536 "$f" | grep -aq '"skins"' || return 1 ;; esac
            [ "$(head -c 4 "$f")" = glTF ] && head -c 4000 "$f" | grep -aq KHR_gaussian_splatting &&
                head -c 4000 "$f" | grep -aq '"count": *21888' || { echo "# $f"; return 1; }
        done
    }
    check "each .glb: glTF with KHR_gaussian_splatting, 21888 points (meshopt); the skinned ones with a skin" glb_ok
fi
# PNG header: width and height, big-endian, at bytes 16..23 (below 65536 here).
png_wh() { od -An -tu1 -j16 -N8 "$1" | awk '{ print ($3 * 256 + $4) "x" ($7 * 256 + $8) }'; }
check "contact_sheet.png: 2 poses x 64 px wide, 3 avatars x 64 px high" \
    test "$(png_wh $W/out/contact_sheet.png)" = "128x192"
check "a turntable strip: 3 views of 64 px" test "$(png_wh $W/out/s0001_wave_turntable.png)" = "192x64"
if command -v "$PY" >/dev/null 2>&1; then
    check "export.json lists the files written, the avatars, poses (frames with fps 30 / 6) and formats" "$PY" -c "
import json, os
m = json.load(open('$W/out/export.json'))
files = sorted(os.listdir('$W/out'))
assert sorted(m['files'] + ['export.json']) == files, (m['files'], files)
assert [a['name'] for a in m['avatars']] == ['s0000', 's0001', 'sample0000']
assert [p['name'] for p in m['poses']] == ['tpose', 'wave', 'walk_cycle_0000', 'walk_cycle_0006']
assert m['poses'][2]['frame'] == 0 and m['poses'][3]['frame'] == 6 and m['poses'][3]['fps'] == 5
assert m['formats'] == '$FORMATS'.split() and m['gaussians'] == 21888
"
else
    echo "# $PY not found: the export.json content check is skipped (not counted)"
fi
printf '{"width": 64, "height": 64, "fx": 120, "fy": 120, "cx": 32, "cy": 32, "camera_to_world": [1, 0, 0, 0, 0, -1, 0, 0, 0, 0, -1, 4, 0, 0, 0, 1]}\n' >cam.json
"$B/tools/e3g-render" --gaussians $W/out/sample0000_wave.ply --camera cam.json --out r.png \
    >render.log 2>&1
check "e3g-render loads and draws an exported PLY" sh -c "test -s r.png" || show render.log
# A changed pose file in pose_dir reruns export alone, here with 1 thread: the files of the
# unchanged poses are the same bytes as the first run's with every CPU, the wave files differ.
cp -r $W/out first
sed 's/-1.35/-1.0/' poses/wave.json >poses/wave.new && mv poses/wave.new poses/wave.json
E3G_THREADS=1 run cfg.ini
export_alone() { ran export && ! ran bake && ! ran train && ! ran sample; }
check "a changed pose file in pose_dir reruns export alone" export_alone || show_log run.log
check "the rerun prints the previews' measured frames/s" \
    grep -q '^preview: 30 renders in .* frames/s' run.log
same_files() {
    for f in $(cd first && ls | grep -v -e wave -e contact_sheet); do
        cmp -s first/$f $W/out/$f || { echo "# differs: $f"; return 1; }
    done
}
check "1 thread and every CPU: the unchanged poses' files are byte-identical" same_files
check "the changed pose's files differ" sh -c "! cmp -s first/s0000_wave.ply $W/out/s0000_wave.ply &&
    ! cmp -s first/contact_sheet.png $W/out/contact_sheet.png"

EXPORT="$B/export/e3g-export"
INPUTS="--config cfg.ini --model $W/body/model.npz --dense $W/subdiv/dense.npz \
--volume $W/bake/skin_volume.npz --anchors $W/bake/anchors.npz --train $W/train \
--sample $W/sample"
# Bad inputs: exit status, a message naming the file and key, nothing written.
bad() { # NAME STATUS PATTERN ARGS...: runs e3g-export $INPUTS ARGS --out bad
    name=$1 st=$2 pat=$3; shift 3
    # shellcheck disable=SC2086
    "$EXPORT" $INPUTS "$@" --out bad >bad.log 2>&1
    got=$?
    check "$name: exit $st" test $got -eq "$st" || show bad.log
    check "$name: the message names it" grep -q -- "$pat" bad.log || show bad.log
    check "$name: nothing written" test ! -e bad
}
bad "--formats obj" 2 "--formats: unknown format 'obj' (expected ply, glb or spz)" \
    --formats "ply obj"
printf '{"body_pse": [0]}\n' >typo.json
bad "a pose JSON with an unknown key" 1 "typo.json: unknown key 'body_pse' (did you mean 'body_pose'?)" \
    --poses typo.json
bad "a pose name not in pose_dir" 1 "pose 'tposee': poses/tposee.json: not found" --poses tposee
printf 'not a zip\n' >junk.npz
bad "a motion that is no npz" 1 "junk.npz" --motions junk.npz
bad "frames past the end of the motion" 1 "poses/walk_cycle.npz: frames 30:40: the motion has 36 frames" \
    --frames 30:40
"$E3G_MAKE_AVATAR" --dense $W/subdiv/dense.npz --anchors $W/subdiv/dense.npz --seed 4 \
    --out other.npz >mk.log 2>&1
bad "an avatar of another template" 1 "other.npz.*template_hash" --avatar other.npz
bad "an unknown avatar name" 1 "no avatar 's0009' (did you mean 's0000'?)" --avatars s0009
t_end

#!/bin/sh
# test_edit_stage.sh — e3g-edit end to end on a tiny data set (2 synthetic subjects, 6 views of
# 64^2) and the fitted avatars of a 1-iteration e3g-train run (far from trained: this checks the
# mechanics): the part masks as PNGs; transfer copies exactly the masked code channels of the
# chosen half (the rest bit-identical) and picks the trained decoder for fitted avatars; a
# direct colour edit changes exactly the region's Gaussians; the texture optimisation to a
# view's image lowers the loss and keeps the geometry half bit-identical; outputs are the same
# bytes for 1 and 2 threads; bad inputs (an unknown part, a mask PNG of the wrong size, an avatar
# of another template, a code of another shape) exit non-zero naming the file and field and
# write nothing; the stage mode runs the [edit] edits list; the driver runs the edit stage after
# train and sample with the right flags, and only when [edit] edits is non-empty.
# Checks that read npz files need numpy (/usr/bin/python3); without it they are skipped (and
# not counted).
. "${E3G_SOURCE_ROOT:?}/tests/lib.sh"
t_begin edit
t_no_perturb
B="${E3G_BUILD_ROOT:?}"
EDIT="$B/edit/e3g-edit"
t_tiny_config tiny.ini 2 0 16 <<'INI'
eval_every = 0
checkpoint_every = 0
[edit]
iterations = 5
visibility_radius = 0.03
visibility_stride = 1
edits = top: transfer from=fit/s0000 to=fit/s0001 part=upper_clothes what=appearance; red: local in=edit/top part=shoes color=1,0,0
INI
W=w
t_dataset tiny.ini $W
# shellcheck disable=SC2086
"$B/train/e3g-train" --config tiny.ini --model $W/body/model.npz --dense $W/subdiv/dense.npz \
    --volume $W/bake/skin_volume.npz --anchors $W/bake/anchors.npz --views $W/views \
    --out $W/train --iterations 1 >>prep.log 2>&1
check "a tiny data set and a 1-iteration training with fitted avatars" \
    test -s $W/train/fit/s0001.npz -a -s $W/train/model.npz || show prep.log
COMMON="--config tiny.ini --model $W/body/model.npz --dense $W/subdiv/dense.npz \
--volume $W/bake/skin_volume.npz --anchors $W/bake/anchors.npz --uvmap $W/bake/uvmap.npz \
--train $W/train"
A=$W/train/fit/s0000.npz
Bv=$W/train/fit/s0001.npz
have_np() { "$PY" -c "import numpy" 2>/dev/null; }
# py DESCRIPTION SCRIPT: a numpy check, skipped (not counted) without numpy.
py() { if have_np; then check "$1" "$PY" -c "$2"; else echo "# skip - $1 (no numpy)"; fi; }

# --- masks
"$EDIT" masks --dense $W/subdiv/dense.npz --uvmap $W/bake/uvmap.npz --avatar $A --out masks \
    >masks.log 2>&1
check "masks: exit 0" test $? -eq 0 || show masks.log
for p in face hair upper_clothes lower_clothes shoes hands parts; do
    check "masks: writes $p.png" test -s masks/$p.png
done

# --- transfer; the stage mode ([edit] edits: an appearance transfer, a colour edit on it)
# shellcheck disable=SC2086
"$EDIT" transfer $COMMON --from $A --to $Bv --part upper_clothes --out both.npz >t1.log 2>&1
check "transfer --what both: exit 0" test $? -eq 0 || show t1.log
check "transfer of fitted avatars picks the trained decoder, which reproduces them exactly" \
    grep -q "trained decoder (.*checkpoint.npz) reproduces .* within 0$" t1.log || show t1.log
# shellcheck disable=SC2086
"$EDIT" transfer $COMMON --from $A --to $Bv --part upper_clothes --what geometry \
    --out geometry.npz >geometry.log 2>&1
check "transfer --what geometry: exit 0" test $? -eq 0 || show geometry.log
# shellcheck disable=SC2086
"$EDIT" $COMMON --samples $W/sample --out edit >stage.log 2>&1
check "stage mode: exit 0" test $? -eq 0 || show stage.log
check "stage mode: edit/top.npz, edit/red.npz and the masks" \
    test -s edit/top.npz -a -s edit/red.npz -a -s edit/masks/parts.png
py "transfer copies exactly the masked channels of each half; the rest is bit-identical" "
import numpy as np
a = np.load('$A'); b = np.load('$Bv')
C = a['code'].shape[0]
m = np.load('both.npz')['code']
inside = np.any(m != b['code'], axis=0)
assert inside.sum() > 0, 'nothing copied'
for name, lo, hi in (('both', 0, C), ('geometry', 0, C // 2), ('edit/top', C // 2, C)):
    z = np.load(name + '.npz'); c = z['code']
    exp = b['code'].copy()
    exp[lo:hi][:, inside] = a['code'][lo:hi][:, inside]
    assert np.array_equal(c.view(np.uint32), exp.view(np.uint32)), name
    if name == 'edit/top':
        for k in ('position', 'opacity'):
            assert np.array_equal(z[k], b[k]), k
        assert not np.array_equal(z['rgb'], b['rgb'])
    if name == 'geometry':
        for k in ('rgb', 'scale_factor', 'rotation'):
            assert np.array_equal(z[k], b[k]), k
    same = np.all(z['rgb'] == b['rgb'], axis=1) & (z['opacity'] == b['opacity'])
    assert 0 < (~same).sum() < same.size, (name, (~same).sum())
"
py "the copied texels are those of masks/upper_clothes.png" "
import numpy as np, zlib, struct
def png_grey(path):   # 8-bit PNG, no interlace: a minimal reader
    data = open(path, 'rb').read(); pos = 8; idat = b''; w = h = 0
    while pos < len(data):
        n, t = struct.unpack('>I4s', data[pos:pos + 8]); body = data[pos + 8:pos + 8 + n]
        if t == b'IHDR': w, h, depth, ctype = struct.unpack('>IIBB', body[:10])
        if t == b'IDAT': idat += body
        pos += 12 + n
    raw = zlib.decompress(idat); ch = {0: 1, 2: 3, 4: 2, 6: 4}[ctype]; stride = w * ch
    rows = []; prev = bytearray(stride)
    for y in range(h):
        f = raw[y * (stride + 1)]; line = bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        for i in range(stride):
            left = line[i - ch] if i >= ch else 0; up = prev[i]; ul = prev[i - ch] if i >= ch else 0
            if f == 1: line[i] = (line[i] + left) & 255
            elif f == 2: line[i] = (line[i] + up) & 255
            elif f == 3: line[i] = (line[i] + (left + up) // 2) & 255
            elif f == 4:
                p = left + up - ul; pa, pb, pc = abs(p - left), abs(p - up), abs(p - ul)
                line[i] = (line[i] + (left if pa <= pb and pa <= pc else up if pb <= pc else ul)) & 255
        rows.append(list(line[::ch])); prev = line
    return np.array(rows)
mask = png_grey('masks/upper_clothes.png') >= 128
a = np.load('$A')['code']; b = np.load('$Bv')['code']; c = np.load('both.npz')['code']
differ = np.any(a != b, axis=0)
assert np.array_equal(np.any(c != b, axis=0), mask & differ)
"
py "stage 'red' (local color on edit/top): some Gaussians red, every other value bit-identical" "
import numpy as np
a = np.load('edit/top.npz'); z = np.load('edit/red.npz')
red = np.all(z['rgb'] == np.float32([1, 0, 0]), axis=1)
changed = np.any(z['rgb'] != a['rgb'], axis=1)
assert 0 < red.sum() < red.size and not np.any(changed & ~red)
for k in ('code', 'position', 'opacity', 'scale_factor', 'rotation'):
    assert np.array_equal(z[k], a[k]), k
"

# --- local: the texture optimisation, with 1 and 2 threads
CAM=$W/views/s0000/cameras.json
for t in 1 2; do
    # shellcheck disable=SC2086
    E3G_THREADS=$t "$EDIT" local $COMMON --in $A --target $W/views/s0001/00_0.png --camera $CAM \
        --view 00_0.png --out tex$t.npz >tex$t.log 2>&1
done
check "local --target: exit 0" test -s tex1.npz || show tex1.log
check "local --target: the loss to the target goes down" awk '
    /texture optimisation/ { for (i = 1; i <= NF; i++) if ($i == "->") { a = $(i - 1); b = $(i + 1); sub(",", "", b); if (!n++) { l0 = a; l1 = b } } }
    END { exit !(n > 0 && l1 + 0 < l0 + 0) }' tex1.log || show tex1.log
check "local --target: the same bytes for 1 and 2 threads" cmp -s tex1.npz tex2.npz
py "local --target: the geometry half of the code and the geometry are bit-identical" "
import numpy as np
a = np.load('$A'); z = np.load('tex1.npz'); C = a['code'].shape[0]
assert np.array_equal(z['code'][:C // 2], a['code'][:C // 2])
assert not np.array_equal(z['code'][C // 2:], a['code'][C // 2:])
for k in ('position', 'opacity'):
    assert np.array_equal(z[k], a[k]), k
"

# --- bad inputs: a message naming the file / field, exit 1, nothing written
bad() { # bad DESCRIPTION PATTERN COMMAND...: exit 1, message matches, no out.npz
    d=$1 pat=$2; shift 2
    rm -f out.npz
    "$@" >bad.log 2>&1; rc=$?
    if [ $rc -eq 1 ] && grep -q "$pat" bad.log && [ ! -e out.npz ]; then pass "$d"; else
        fail "$d (exit $rc)"; show bad.log; fi
}
# shellcheck disable=SC2086
bad "an unknown part is named with the known ones" "e3g-edit: --part: unknown part 'upper_clothing' (did you mean 'upper_clothes'?)" \
    "$EDIT" transfer $COMMON --from $A --to $Bv --part upper_clothing --out out.npz
"$EDIT" masks --dense $W/subdiv/dense.npz --uvmap $W/bake/uvmap.npz --size 8 --out small >/dev/null 2>&1
# shellcheck disable=SC2086
bad "a mask PNG of the wrong size names the file and the size expected" \
    "small/face.png: mask of 8 x 8 pixels, expected 16 x 16" \
    "$EDIT" transfer $COMMON --from $A --to $Bv --mask small/face.png --out out.npz
if have_np; then
    "$PY" -c "
import numpy as np
z = dict(np.load('$A')); z['template_hash'] = np.zeros(16, np.uint8); np.savez('other.npz', **z)
z = dict(np.load('$A')); z['code'] = np.zeros((2, 16, 16), np.float32); np.savez('narrow.npz', **z)"
    # shellcheck disable=SC2086
    bad "an avatar of another template names the file and key" "other.npz.*template_hash" \
        "$EDIT" transfer $COMMON --from other.npz --to $Bv --part face --out out.npz
    # shellcheck disable=SC2086
    bad "avatars whose codes differ in shape are refused, naming both" \
        "narrow.npz: array 'code' is 2 x 16 x 16, but .*s0001.npz's is 32 x 16 x 16" \
        "$EDIT" transfer $COMMON --from narrow.npz --to $Bv --part face --out out.npz
else
    echo "# skip - avatars of another template / code shape (no numpy)"
fi

# --- a bad [edit] edits entry
sed 's/part=shoes/part=shoe/' tiny.ini >typo.ini
# shellcheck disable=SC2086
"$EDIT" $(echo $COMMON | sed 's/tiny.ini/typo.ini/') --samples $W/sample --out edit2 >typo.log 2>&1
check "stage mode: a bad entry names it and writes nothing" sh -c \
    "test $? -eq 1 && grep -q \"\\[edit\\] edits: red: unknown part 'shoe'\" typo.log && test ! -e edit2" \
    || show typo.log

# --- the driver: stand-in programs (tests/pipeline/fake_stage.sh, and e3g-sample / e3g-edit
# that record their arguments and write their --out folder)
mkdir bin logs
for p in e3g-body e3g-subdiv e3g-bake e3g-scans e3g-views e3g-train; do
    ln -s "$SRC/tests/pipeline/fake_stage.sh" bin/$p
done
for p in e3g-sample e3g-edit; do
    cat >bin/$p <<EOF
#!/bin/sh
if [ "\${1:-}" = "--version" ]; then echo "$p (fake) 1"; exit 0; fi
echo "\$*" >"\$FAKE_LOG/$p.argv"
while [ \$# -gt 0 ]; do
    if [ "\$1" = --out ]; then mkdir -p "\$2" && echo $p >"\$2/out.txt"; fi
    shift
done
EOF
    chmod +x bin/$p
done
export E3G_BIN_DIR="$T/bin" FAKE_LOG="$T/logs"
sed -e 's/^work_dir = w$/work_dir = d/' -e '/^edits =/d' -e '/^\[train\]/a novel_pose =' \
    tiny.ini >drv.ini
"$E3GEN" run drv.ini >run.log 2>&1
check "driver: without [edit] edits there is no edit stage" sh -c \
    "grep -q '^e3gen: sample: running' run.log && ! grep -q '^e3gen: edit: running' run.log &&
     test ! -e logs/e3g-edit.argv" || show run.log
echo 'edits = top: transfer from=sample/0000 to=sample/0001 part=face' >>drv.ini
"$E3GEN" run drv.ini >run.log 2>&1
check "driver: with [edit] edits the edit stage runs after the rest, alone, with the standard flags" \
    sh -c "[ \"\$(cat logs/e3g-edit.argv)\" = '--config drv.ini --model d/body/model.npz --dense d/subdiv/dense.npz --volume d/bake/skin_volume.npz --anchors d/bake/anchors.npz --uvmap d/bake/uvmap.npz --train d/train --samples d/sample --out d/edit' ] &&
           grep -q '^e3gen: edit: running' run.log && ! grep -q '^e3gen: train: running' run.log" \
    || { show run.log; show logs/e3g-edit.argv; }
t_end

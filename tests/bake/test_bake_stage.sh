#!/bin/sh
# test_bake_stage.sh — the bake stage end to end: `e3gen run` on a small config (body, subdiv
# level 1, bake with a small UV map and volume) writes the three bake artifacts, whose contents
# numpy checks against the dense template; a changed [bake] key reruns bake alone; e3g-bake gives
# byte-identical files for 1 and 2 threads; bad input exits 1 leaving nothing behind, bad usage 2.
# Env: E3G_BUILD_ROOT, E3G_PYTHON (set by meson test). Prints "ok - ..." / "not ok - ...".

. "${E3G_SOURCE_ROOT:?}/tests/lib.sh"
t_begin bake-stage
BAKE="${E3G_BUILD_ROOT}/bake/e3g-bake"

W="$T/work"
cat >cfg.ini <<EOC
[pipeline]
work_dir = $W
[body]
preview = false
[subdiv]
level = 1
posedirs = false
[bake]
uv_size = 64
volume_d = 8
volume_h = 24
volume_w = 16
EOC

# The bake stage and what it reads (not the dataset and training stages after it).
STAGES="--only body --only subdiv --only bake"

# 1. First run: body, subdiv, bake; the three artifacts.
if run cfg.ini $STAGES && ran body && ran subdiv && ran bake; then pass "first run runs body, subdiv, bake"
else fail "first run runs body, subdiv, bake"; show_log run.log; fi
have_all() { [ -f $W/bake/anchors.npz ] && [ -f $W/bake/skin_volume.npz ] && [ -f $W/bake/uvmap.npz ]; }
check "bake writes anchors.npz, skin_volume.npz, uvmap.npz" have_all
check "no temporary files left in bake/" test "$(ls $W/bake | wc -l)" -eq 3

# 2. Contents against the dense template, by numpy.
cat >check.py <<'EOP'
import sys
import numpy as np
w = sys.argv[1]
d = np.load(w + "/subdiv/dense.npz")
a = np.load(w + "/bake/anchors.npz")
v = np.load(w + "/bake/skin_volume.npz")
u = np.load(w + "/bake/uvmap.npz")
M = d["faces"].shape[0]
def need(cond, what):
    if not cond:
        print("# failed:", what)
        sys.exit(1)
need(sorted(a.files) == sorted(["position", "uv", "frame", "part", "face", "weights", "scale"]), "anchors keys")
need(a["weights"].shape == (M, 55) and a["frame"].shape == (M, 3, 3) and a["scale"].shape == (M,), "anchors shapes")
need(np.array_equal(a["position"], d["anchor_position"]) and np.array_equal(a["uv"], d["anchor_uv"]), "anchor position/uv")
need(np.array_equal(a["part"], d["anchor_part"]) and np.array_equal(a["frame"], d["anchor_frame"]), "anchor part/frame")
face = a["part"] != 0
need(np.array_equal(a["weights"][face], d["anchor_weights"][face]), "face/hand Gaussians keep triangle weights")
need(np.abs(a["weights"].sum(1) - 1).max() < 1e-5 and a["weights"].min() >= 0, "anchor weights rows sum to 1")
# initial scale: RMS distance to the 3 nearest other anchors, brute force on a sample
p = a["position"]
for g in range(0, M, max(1, M // 40)):
    dd = ((p - p[g]) ** 2).sum(1)
    dd[g] = np.inf
    need(abs(np.sqrt(np.sort(dd)[:3].mean()) - a["scale"][g]) < 1e-12, "scale of anchor %d" % g)
# volume: shape, box (centred, 1.2 x half-extent), rows sum to 1
need(v["weights"].shape == (8, 24, 16, 55) and v["weights"].dtype == np.float32, "volume shape")
lo, hi = d["vertices"].min(0), d["vertices"].max(0)
need(np.allclose(v["bbox_min"], (lo + hi) / 2 - 0.6 * (hi - lo), atol=1e-12), "bbox_min")
need(np.allclose(v["bbox_max"], (lo + hi) / 2 + 0.6 * (hi - lo), atol=1e-12), "bbox_max")
need(np.abs(v["weights"].sum(-1) - 1).max() < 1e-5, "volume rows sum to 1")
# uv map: texel (j, i) centre ((i+.5)/W, (j+.5)/H) reproduced by bary over the UV triangle
H, Wd = u["face"].shape
need((H, Wd) == (64, 64) and u["covered"].dtype == np.uint8, "uvmap shape")
f, b = u["face"], u["bary"]
need(np.abs(b.sum(-1) - 1).max() < 1e-12 and b.min() >= 0, "bary on the triangle")
uvc = (d["uv"][d["uv_faces"][f]] * b[..., None]).sum(-2)
jj, ii = np.mgrid[0:H, 0:Wd]
ctr = np.stack([(ii + 0.5) / Wd, (jj + 0.5) / H], -1)
cov = u["covered"] == 1
need(np.abs(uvc - ctr)[cov].max() < 1e-6, "covered texels: bary gives the texel centre")
need(0.3 < cov.mean() < 1.0, "coverage fraction %.3f" % cov.mean())
pos = (d["vertices"][d["faces"][f]] * b[..., None]).sum(-2)
need(np.abs(pos - u["position"]).max() < 1e-12, "position = bary . triangle vertices")
EOP
if "$PY" check.py "$W" >py.log 2>&1; then pass "artifact contents agree with the dense template (numpy)"
else fail "artifact contents agree with the dense template (numpy)"; show_log py.log; fi

# 3. Nothing changed: nothing runs.
run cfg.ini $STAGES
check "second run runs nothing" sh -c '! grep -q ": running" run.log'

# 4. A [bake] key changed: bake alone reruns; anchors.npz unchanged by uv_size.
cp $W/bake/anchors.npz anchors_before.npz
sed 's/^uv_size = 64/uv_size = 32/' cfg.ini >cfg2.ini && mv cfg2.ini cfg.ini
"$E3GEN" status cfg.ini >status.log 2>&1
check "status names the changed [bake] key" grep -q '^bake  *stale: .*\[bake\] uv_size changed (64 -> 32)' status.log
run cfg.ini $STAGES
only_bake() { ran bake && ! ran body && ! ran subdiv; }
if only_bake; then pass "changed [bake] uv_size reruns bake alone"; else fail "changed [bake] uv_size reruns bake alone"; show_log run.log; fi
check "uvmap.npz now 32x32" "$PY" -c "import numpy as np,sys; sys.exit(np.load('$W/bake/uvmap.npz')['face'].shape != (32, 32))"
check "anchors.npz byte-identical after a uv_size change" cmp -s anchors_before.npz $W/bake/anchors.npz

# 5. The program alone: version, thread-count independence.
check "e3g-bake --version" test "$("$BAKE" --version)" = "e3g-bake 0.1.0 (bake-1)"
E3G_THREADS=1 "$BAKE" --config cfg.ini --dense $W/subdiv/dense.npz --out-dir t1 >/dev/null 2>&1
E3G_THREADS=2 "$BAKE" --config cfg.ini --dense $W/subdiv/dense.npz --out-dir t2 >/dev/null 2>&1
same() { for f in anchors skin_volume uvmap; do cmp -s t1/$f.npz t2/$f.npz || return 1;
         cmp -s t1/$f.npz $W/bake/$f.npz || return 1; done; }
check "byte-identical artifacts for 1 and 2 threads (and the driver's run)" same

# 6. Errors: bad input exits 1 naming the file, writing nothing; bad usage exits 2.
echo "not an npz" >bad.npz
"$BAKE" --dense bad.npz --out-dir bad >err.log 2>&1
rc=$?
bad_input() { [ $rc -eq 1 ] && grep -q 'bad.npz' err.log && [ ! -e bad ]; }
check "corrupt dense.npz: exit 1, message names it, nothing written" bad_input
"$BAKE" --dense $W/subdiv/dense.npz --out-dir bad --volume 1,2 >err.log 2>&1
rc=$?
check "--volume 1,2: usage error, exit 2" test $rc -eq 2 -a ! -e bad
"$BAKE" --dense $W/subdiv/dense.npz --anchors x.npz >err.log 2>&1
rc=$?
check "missing outputs: usage error, exit 2" test $rc -eq 2

t_end

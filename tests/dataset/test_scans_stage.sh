#!/bin/sh
# test_scans_stage.sh — the e3g-scans program end to end on the synthetic body: synthetic subjects
# are byte-identical for 1 and 2 threads, counted, different from one another, clothed (shells
# beyond the body) and carry 123 parameters that reproduce the body (e3g-body pose, compared by
# numpy); a THuman2.0-layout folder made from two of them (scaled and shifted, numpy-pickled fits,
# one with the material0.png fallback) plus a corrupt OBJ and a truncated PNG gives 2 normalised
# scans back exactly, names the broken ones and exits 1 (0 with --allow-failures); config keys and errors;
# --pose: the same subjects in configs/poses/novel.json (textures byte-identical, OBJ differing only in
# its vertex lines, smplx.json the parameters used and posing the body under the clothes, clothing
# on the posed body), the subject's own pose as P giving its files byte for byte, and the errors.
# Env: E3G_BUILD_ROOT, E3G_SOURCE_ROOT, E3G_PYTHON (set by meson test). Prints "ok - ..." lines.

. "${E3G_SOURCE_ROOT:?}/tests/lib.sh"
t_begin scans
B="$E3G_BUILD_ROOT"
SCANS="$B/dataset/e3g-scans"
BODY="$B/body/e3g-body"

"$BODY" --out model.npz >body.log 2>&1 || { echo "not ok - e3g-body"; show body.log; exit 1; }

# 1. Synthetic subjects, 1 and 2 threads.
E3G_THREADS=1 "$SCANS" --model model.npz --out-dir A --subjects 3 --texture-size 128 --seed 3 \
    >a.log 2>&1
check "synthetic run exits 0" [ $? -eq 0 ]
E3G_THREADS=2 "$SCANS" --model model.npz --out-dir B --subjects 3 --texture-size 128 --seed 3 \
    >b.log 2>&1
check "1 and 2 threads give byte-identical subjects" diff -r A B
check "three subjects, four files each" \
    [ "$(ls A | tr '\n' ' ')" = "s0000 s0001 s0002 " -a "$(ls A/* | grep -c -e obj -e mtl -e png -e json)" -eq 12 ]
check "progress line over subjects" grep -q "subjects: 3/3" a.log
"$SCANS" --model model.npz --out-dir C --subjects 2 --texture-size 128 --seed 4 >c.log 2>&1
check "another seed gives other subjects" sh -c "! cmp -s A/s0000/smplx.json C/s0000/smplx.json"

# 2. Parameters, clothing and the body under the clothes, checked by numpy.
"$PY" - A model.npz >py1.log 2>&1 <<'EOF'
import json, sys, numpy as np
d, model = sys.argv[1], np.load(sys.argv[2])
names = [("scale", 1), ("transl", 3), ("global_orient", 3), ("body_pose", 63), ("betas", 10),
         ("left_hand_pose", 12), ("right_hand_pose", 12), ("jaw_pose", 3), ("leye_pose", 3),
         ("reye_pose", 3), ("expression", 10)]
subs = ["s0000", "s0001", "s0002"]
js = [json.load(open(f"{d}/{s}/smplx.json")) for s in subs]
for j in js:
    flat = sum((j[k] for k, n in names), [])
    assert all(len(j[k]) == n for k, n in names), "named arrays have the wrong lengths"
    assert len(j["params_123"]) == 123 and flat == j["params_123"], "params_123 is not the named arrays"
    assert j["scale"] == [1.0] and j["transl"] == [0.0, 0.0, 0.0]
    assert max(abs(b) for b in j["betas"]) <= 2.0
for a in range(3):
    for b in range(a + 1, 3):
        assert js[a]["betas"] != js[b]["betas"] and js[a]["body_pose"] != js[b]["body_pose"]
        ta = open(f"{d}/{subs[a]}/texture.png", "rb").read()
        tb = open(f"{d}/{subs[b]}/texture.png", "rb").read()
        assert ta != tb, "textures do not differ"
def obj_verts(path):
    return np.array([[float(x) for x in l.split()[1:4]] for l in open(path) if l.startswith("v ")])
nv_body = model["v_template"].shape[0]
for s, j in zip(subs, js):
    v = obj_verts(f"{d}/{s}/mesh.obj")
    assert len(v) > nv_body, f"{s}: {len(v)} vertices, not more than the body's {nv_body}"
    pose = {k: j[k] for k, n in names if k not in ("scale",)}
    pose["hand_pca"] = 12
    json.dump(pose, open(f"{s}_pose.json", "w"))
    np.save(f"{s}_verts.npy", v)
print("ok")
EOF
check "smplx.json: 123 numbers, named arrays in order, subjects differ, clothing shells" grep -q '^ok$' py1.log || show py1.log

# The body under the clothes is the body model posed with the subject's parameters: every face and
# hand vertex (never covered) of e3g-body pose is a vertex of mesh.obj (float precision).
for s in s0000 s0002; do "$BODY" pose --model model.npz --params ${s}_pose.json --out ${s}_posed.npz >>pose.log 2>&1; done
"$PY" - model.npz >py2.log 2>&1 <<'EOF'
import sys, numpy as np
model = np.load(sys.argv[1])
keep = np.flatnonzero(model["part_labels"] != 0)[::2]  # every other face/hand vertex
for s in ["s0000", "s0002"]:
    allbody = np.load(f"{s}_posed.npz")["vertices"]
    body, mesh = allbody[keep], np.load(f"{s}_verts.npy")
    def nearest(p, q):  # distance from each p to the nearest q, in memory-sized chunks
        return np.concatenate([np.sqrt(((c[:, None, :] - q[None, :, :]) ** 2).sum(-1)).min(1)
                               for c in np.array_split(p, max(1, len(p) // 100))])
    d = nearest(body, mesh)
    assert d.max() < 2e-6, f"{s}: a face/hand vertex is {d.max()} from the mesh"
    # and the clothing: many mesh vertices are not on the body (shells lifted off it)
    off = int((nearest(mesh[::3], allbody) > 0.004).sum())
    assert off > 500, f"{s}: only {off} of every third mesh vertex off the body"
print("ok")
EOF
check "smplx.json poses the body under the clothes (e3g-body pose vs mesh.obj)" grep -q '^ok$' py2.log || show py2.log

# 3. A THuman2.0-layout folder: two scans made from s0000 (mtl) and s0001 (material0.png),
# scaled by 1.2 and shifted, fits pickled by numpy; a scan with a corrupt OBJ, one with a
# truncated texture.
"$PY" - A T >py3.log 2>&1 <<'EOF'
import json, os, pickle, shutil, sys, numpy as np
src, out = sys.argv[1], sys.argv[2]
scale, transl = 1.2, np.array([0.3, -0.1, 0.5])
for k, (s, sid) in enumerate([("s0000", "0000"), ("s0001", "0001")]):
    os.makedirs(f"{out}/{sid}")
    lines = []
    for l in open(f"{src}/{s}/mesh.obj"):
        if l.startswith("v "):
            v = np.array([float(x) for x in l.split()[1:4]]) * scale + transl
            l = "v %.9g %.9g %.9g\n" % tuple(v)
        elif l.startswith("mtllib"):
            if k == 1:
                continue
            l = f"mtllib {sid}.mtl\n"
        lines.append(l)
    open(f"{out}/{sid}/{sid}.obj", "w").writelines(lines)
    if k == 0:
        shutil.copy(f"{src}/{s}/mesh.mtl", f"{out}/{sid}/{sid}.mtl")
        shutil.copy(f"{src}/{s}/texture.png", f"{out}/{sid}/texture.png")
    else:
        shutil.copy(f"{src}/{s}/texture.png", f"{out}/{sid}/material0.png")
    j = json.load(open(f"{src}/{s}/smplx.json"))
    fit = {key: np.array([j[key]], dtype=np.float32) for key in
           ["betas", "global_orient", "body_pose", "left_hand_pose", "right_hand_pose",
            "jaw_pose", "leye_pose", "reye_pose", "expression"]}
    fit["transl"] = transl[None].astype(np.float32)
    fit["scale"] = np.array([scale], dtype=np.float32)
    with open(f"{out}/{sid}/smplx_param.pkl", "wb") as f:
        pickle.dump(fit, f, protocol=2 if k == 0 else 4)
os.makedirs(f"{out}/0002")
open(f"{out}/0002/0002.obj", "w").write("v 0 0 0\nv 1 0 0\nv 1 1 0\nvt 0 0\nf 1/1 2/1 9/1\n")
shutil.copy(f"{out}/0000/smplx_param.pkl", f"{out}/0002/smplx_param.pkl")
shutil.copytree(f"{out}/0001", f"{out}/0003")  # a truncated texture
os.rename(f"{out}/0003/0001.obj", f"{out}/0003/0003.obj")
png = open(f"{out}/0003/material0.png", "rb").read()
open(f"{out}/0003/material0.png", "wb").write(png[: len(png) // 2])
print("ok")
EOF
check "THuman2.0-layout folder made" grep -q '^ok$' py3.log || show py3.log
E3G_THREADS=2 "$SCANS" --source thuman2 --thuman-dir T --out-dir H >h.log 2>&1
rc=$?
check "a broken scan: exit 1" [ $rc -eq 1 ]
check "the broken scan is named with its file and line" grep -q "scan 0002 failed: T/0002/0002.obj:5: face: vertex index 9" h.log
check "a truncated PNG is named" grep -q "scan 0003 failed: .*T/0003/material0.png" h.log
check "the two good scans are written, the broken ones are not" \
    [ -f H/0000/mesh.obj -a -f H/0001/mesh.obj -a -f H/0001/texture.png -a ! -e H/0002 -a ! -e H/0003 ]
check "the failures are listed at the end" sh -c "tail -3 h.log | grep -q 'fix or remove the failed scans'"
"$PY" - A H >py4.log 2>&1 <<'EOF'
import json, sys, numpy as np
a, h = sys.argv[1], sys.argv[2]
def verts(p):
    return np.array([[float(x) for x in l.split()[1:4]] for l in open(p) if l.startswith("v ")])
scale, transl = np.float32(1.2), np.array([0.3, -0.1, 0.5], dtype=np.float32).astype(np.float64)
for s, sid in [("s0000", "0000"), ("s0001", "0001")]:
    va, vh = verts(f"{a}/{s}/mesh.obj"), verts(f"{h}/{sid}/mesh.obj")
    assert va.shape == vh.shape
    # the scan file holds float32 of v * 1.2 + t; normalised (x - t) / s + (0, 0.35, 0)
    x = (va * 1.2 + np.array([0.3, -0.1, 0.5])).astype(np.float32).astype(np.float64)
    want = ((x - transl) / np.float64(scale) + [0, 0.35, 0]).astype(np.float32)
    assert np.abs(vh - want).max() <= 1e-7 * np.abs(want).max() * 4, np.abs(vh - want).max()
    assert np.abs(vh - (va + [0, 0.35, 0])).max() < 2e-6
    ja, jh = json.load(open(f"{a}/{s}/smplx.json")), json.load(open(f"{h}/{sid}/smplx.json"))
    assert jh["transl"] == [0.0, 0.35, 0.0] and jh["scale"] == [1.0]
    assert jh["source_scale"] == float(scale)
    assert jh["betas"] == [float(np.float32(b)) for b in ja["betas"]]
    assert len(jh["params_123"]) == 123
    assert open(f"{h}/{sid}/texture.png", "rb").read()[:8] == b"\x89PNG\r\n\x1a\n"
print("ok")
EOF
check "normalisation (v - transl) / scale + (0, 0.35, 0) exact; fits and textures carried" grep -q '^ok$' py4.log || show py4.log
"$SCANS" --source thuman2 --thuman-dir T --out-dir H2 --allow-failures >h2.log 2>&1
check "--allow-failures: exit 0 with a warning" sh -c "[ $? -eq 0 ] && grep -q 'allow_failures is set' h2.log"

# 4. Config, version, usage errors.
printf '[pipeline]\nseed = 3\n[scans]\nsubjects = 2\ntexture_size = 128\n' >cfg.ini
"$SCANS" --config cfg.ini --model model.npz --out-dir D >d.log 2>&1
check "config keys: 2 subjects, seed from [pipeline], same as the command line" \
    sh -c "[ \"\$(ls D | tr '\n' ' ')\" = 's0000 s0001 ' ] && diff -r D/s0001 A/s0001"
printf '[scans]\nsubject = 2\n' >bad.ini
"$SCANS" --config bad.ini --model model.npz --out-dir E >e.log 2>&1
check "unknown config key: error naming file, line and key" sh -c "[ $? -ne 0 ] && grep -q 'bad.ini:2' e.log && grep -q subjects e.log"
check "--version" [ "$("$SCANS" --version)" = "e3g-scans 0.1.0 (scans-1)" ]
"$SCANS" --out-dir F >f.log 2>&1
check "synthetic without --model: usage error" sh -c "[ $? -eq 2 ] && grep -q 'need --model' f.log"
"$SCANS" --model nothere.npz --out-dir F >f.log 2>&1
check "missing model: exit 1 naming it" sh -c "[ $? -eq 1 ] && grep -q nothere.npz f.log"

# 5. --pose: the same subjects in a novel pose.
NOVEL="$SRC/configs/poses/novel.json"
SUBS="s0000 s0001 s0002 s0003 s0004"
E3G_THREADS=2 "$SCANS" --model model.npz --out-dir W --subjects 5 --texture-size 128 --seed 3 \
    >w.log 2>&1
E3G_THREADS=2 "$SCANS" --model model.npz --out-dir P --subjects 5 --texture-size 128 --seed 3 \
    --pose "$NOVEL" >p.log 2>&1
check "--pose run exits 0" [ $? -eq 0 ]
E3G_THREADS=1 "$SCANS" --model model.npz --out-dir P1 --subjects 5 --texture-size 128 --seed 3 \
    --pose "$NOVEL" >p1.log 2>&1
check "--pose: 1 and 2 threads give byte-identical subjects" diff -r P P1
ok=1
for s in $SUBS; do cmp -s W/$s/texture.png P/$s/texture.png || ok=0; done
check "--pose: every texture.png byte-identical to the one without --pose (s0004 wears a skirt)" \
    [ $ok -eq 1 ]
ok=1
for s in $SUBS; do
    cmp -s W/$s/mesh.mtl P/$s/mesh.mtl || ok=0
    cmp -s W/$s/mesh.obj P/$s/mesh.obj && ok=0
    [ "$(grep -c '^v ' W/$s/mesh.obj)" = "$(grep -c '^v ' P/$s/mesh.obj)" ] || ok=0
    grep -v '^v ' W/$s/mesh.obj >W_$s.rest
    grep -v '^v ' P/$s/mesh.obj >P_$s.rest
    cmp -s W_$s.rest P_$s.rest || ok=0
done
check "--pose: mesh.obj differs from the one without --pose only in its vertex lines" [ $ok -eq 1 ]
"$PY" - W P "$NOVEL" >py5.log 2>&1 <<'EOF'
import json, sys, numpy as np
w, p, novel = sys.argv[1], sys.argv[2], json.load(open(sys.argv[3]))
names = ["scale", "transl", "global_orient", "body_pose", "betas", "left_hand_pose",
         "right_hand_pose", "jaw_pose", "leye_pose", "reye_pose", "expression"]
for s in ["s0000", "s0001", "s0002", "s0003", "s0004"]:
    jw, jp = json.load(open(f"{w}/{s}/smplx.json")), json.load(open(f"{p}/{s}/smplx.json"))
    for k in ["global_orient", "body_pose", "jaw_pose", "leye_pose", "reye_pose", "transl"]:
        assert jp[k] == novel[k], f"{s}: {k} is not the pose file's"
    for k in ["scale", "betas", "left_hand_pose", "right_hand_pose", "expression", "source_scale",
              "source_transl", "hand_pca", "flat_hand_mean", "id", "source"]:
        assert jp[k] == jw[k], f"{s}: {k} changed with --pose"
    assert jp["body_pose"] != jw["body_pose"]
    assert sum((jp[k] for k in names), []) == jp["params_123"]
    pose = {k: jp[k] for k in names if k != "scale"}
    pose["hand_pca"] = 12
    json.dump(pose, open(f"{s}_novel_pose.json", "w"))
    for d in (w, p):
        v = [[float(x) for x in l.split()[1:4]] for l in open(f"{d}/{s}/mesh.obj")
             if l.startswith("v ")]
        np.save(f"{s}_{d}_verts.npy", np.array(v))
# The subject's own pose as P (hands as 12 PCA, expression too).
j = json.load(open(f"{w}/s0003/smplx.json"))
own = {k: j[k] for k in ["global_orient", "body_pose", "jaw_pose", "leye_pose", "reye_pose",
                         "transl", "left_hand_pose", "right_hand_pose", "expression"]}
own["hand_pca"] = 12
json.dump(own, open("own_pose.json", "w"))
print("ok")
EOF
check "--pose: smplx.json holds P's pose and the subject's betas, hands and expression" \
    grep -q '^ok$' py5.log || show py5.log
for s in s0001 s0004; do
    "$BODY" pose --model model.npz --params ${s}_novel_pose.json --out ${s}_novel.npz >>pose.log 2>&1
done
"$PY" - model.npz >py6.log 2>&1 <<'EOF'
import sys, numpy as np
model = np.load(sys.argv[1])
keep = np.flatnonzero(model["part_labels"] != 0)[::2]  # every other face/hand vertex
def nearest(a, b):
    return np.concatenate([np.sqrt(((c[:, None, :] - b[None, :, :]) ** 2).sum(-1)).min(1)
                           for c in np.array_split(a, max(1, len(a) // 100))])
for s in ["s0001", "s0004"]:
    body = np.load(f"{s}_novel.npz")["vertices"]
    mw, mp = np.load(f"{s}_W_verts.npy"), np.load(f"{s}_P_verts.npy")
    d = nearest(body[keep], mp).max()
    assert d < 2e-6, f"{s}: a face/hand vertex of the posed body is {d} from the mesh"
    # the clothing went with the body: every vertex of s0001 (no skirt) within 10 cm of the posed
    # body (6 cm in its own pose; the old pose's mesh is 30 cm off), and many vertices moved
    dp = nearest(mp[::2], body).max()
    assert s == "s0004" or dp < 0.1, f"{s}: a vertex of the posed mesh is {dp} m from the posed body"
    moved = np.abs(mp - mw).max(1)
    assert (moved > 0.05).sum() > len(mp) // 10, f"{s}: too few vertices moved with the pose"
print("ok")
EOF
check "--pose: smplx.json poses the body under the clothes; the clothing follows the body" \
    grep -q '^ok$' py6.log || show py6.log
"$SCANS" --model model.npz --out-dir O --subjects 4 --texture-size 128 --seed 3 \
    --pose own_pose.json >o.log 2>&1
check "--pose with the subject's own pose: s0003 byte-identical to the run without --pose" \
    sh -c "[ $? -eq 0 ] && diff -r O/s0003 W/s0003"
"$PY" - >py7.log 2>&1 <<'EOF'
import json
for s in ["s0000", "s0001", "s0002"]:
    o, w = json.load(open(f"O/{s}/smplx.json")), json.load(open(f"W/{s}/smplx.json"))
    own = json.load(open("own_pose.json"))
    for k in ["expression", "left_hand_pose", "right_hand_pose", "body_pose"]:
        assert o[k] == own[k], f"{s}: {k} is not the pose file's"
    assert o["betas"] == w["betas"]
    assert open(f"O/{s}/texture.png", "rb").read() == open(f"W/{s}/texture.png", "rb").read()
print("ok")
EOF
check "--pose with hands and expression: both taken from P, textures still the subjects' own" \
    grep -q '^ok$' py7.log
"$SCANS" --source thuman2 --thuman-dir T --out-dir H3 --pose "$NOVEL" >h3.log 2>&1
check "--pose with thuman2: usage error naming --pose" \
    sh -c "[ $? -eq 2 ] && grep -q \"option '--pose': only synthetic\" h3.log && [ ! -e H3 ]"
zeros63=$("$PY" -c 'print([0.0] * 63)')
printf '{"betas": [1, 2], "body_pose": %s}\n' "$zeros63" >betas.json
"$SCANS" --model model.npz --out-dir E --subjects 1 --pose betas.json >pe1.log 2>&1
check "--pose with betas: error naming the file and key" \
    sh -c "[ $? -eq 1 ] && grep -q \"betas.json: key 'betas'\" pe1.log && [ ! -e E ]"
printf '{"left_hand_pose": %s}\n' "$("$PY" -c 'print([0.1] * 45)')" >hands45.json
"$SCANS" --model model.npz --out-dir E --subjects 1 --pose hands45.json >pe2.log 2>&1
check "--pose with 45-d hands: error asking for 12 PCA" \
    sh -c "[ $? -eq 1 ] && grep -q \"hands45.json: key 'hand_pca'.*12 PCA\" pe2.log"
printf '{"body_pose": [0, 1]}\n' >short.json
"$SCANS" --model model.npz --out-dir E --subjects 1 --pose short.json >pe3.log 2>&1
check "--pose with a short body_pose: error naming the key" \
    sh -c "[ $? -eq 1 ] && grep -q \"short.json: key 'body_pose': expected 63 numbers, got 2\" pe3.log"
"$SCANS" --model model.npz --out-dir E --subjects 1 --pose nothere.json >pe4.log 2>&1
check "--pose with a missing file: error naming it" \
    sh -c "[ $? -eq 1 ] && grep -q nothere.json pe4.log"

t_end

#!/bin/sh
# test_render_cli.sh — checks of the e3g-render program on PLY files written by the independent
# numpy script tests/fixtures/gen_gaussians_ply.py: PNG/EXR/NPZ outputs (shapes, channels, PNG
# decoded by a small zlib decoder here), one Gaussian on the optical axis against the closed-form
# EWA splat (centre lit, corners at the background), the 'render: X ms' line, identical output
# for 1 and 2 threads, and bad inputs (non-zero exit, message naming the file, no file left).
# Env: E3G_BUILD_ROOT, E3G_SOURCE_ROOT, E3G_PYTHON (set by meson test). Prints ok / not ok lines.

. "${E3G_SOURCE_ROOT:?}/tests/lib.sh"
t_begin render-cli
RENDER="${E3G_BUILD_ROOT:?}/tools/e3g-render"
GEN="$SRC/tests/fixtures/gen_gaussians_ply.py"

# A 64x48 camera at the origin looking down +z, principal point at the image centre.
cat >cam.json <<'EOF'
{"width": 64, "height": 48, "fx": 60, "fy": 60, "cx": 32, "cy": 24,
 "world_to_camera": [1, 0, 0, 0,  0, 1, 0, 0,  0, 0, 1, 0,  0, 0, 0, 1]}
EOF
# One isotropic Gaussian on the optical axis at depth 4: scale 0.1, opacity 0.9, colour (1, .2, .12).
"$PY" "$GEN" one.ply --single 0,0,4,0.1,0.9,1,0.2,0.12 || exit 1
"$PY" "$GEN" many.ply --n 400 --rest 9 --shuffle --extras --faces --seed 7 || exit 1

# 1. Version and help.
check "--version" test "$("$RENDER" --version)" = "e3g-render 0.1.0 (render-1)"
check "--help exits 0 and shows the options" sh -c "'$RENDER' --help | grep -q -- '--background R,G,B'"

# 2. NPZ over a background: shapes, dtypes, the closed-form splat, corners, timing line.
if "$RENDER" --gaussians one.ply --camera cam.json --out one.npz --background 0.2,0.4,0.6 \
    >out.log 2>err.log; then pass "renders one Gaussian to .npz"
else fail "renders one Gaussian to .npz"; show err.log; fi
check "prints 'render: X ms'" grep -Eq '^render: [0-9]+(\.[0-9]+)? ms$' out.log
check "stdout has only the render line" test "$(wc -l <out.log)" -eq 1
cat >check_one.py <<'EOF'
import sys
import numpy as np
z = np.load("one.npz")
rgb, alpha = z["rgb"], z["alpha"]
assert rgb.shape == (48, 64, 3) and rgb.dtype == np.float32, (rgb.shape, rgb.dtype)
assert alpha.shape == (48, 64) and alpha.dtype == np.float32, (alpha.shape, alpha.dtype)
bg = np.array([0.2, 0.4, 0.6], np.float32)
c = np.array([1.0, 0.2, 0.12])
# On the axis the EWA Jacobian is diag(fx/z, fy/z): variance (60 * 0.1 / 4)^2 + 0.3 (low-pass).
var = (60 * 0.1 / 4) ** 2 + 0.3
for j, i in ((23, 31), (23, 32), (24, 31), (24, 32), (25, 33), (21, 30)):
    d2 = (i + 0.5 - 32) ** 2 + (j + 0.5 - 24) ** 2
    a = 0.9 * np.exp(-0.5 * d2 / var)
    assert abs(alpha[j, i] - a) < 1e-5, ("alpha", j, i, alpha[j, i], a)
    want = c * a + (1 - a) * bg
    assert np.abs(rgb[j, i] - want).max() < 1e-5, ("rgb", j, i, rgb[j, i], want)
for j, i in ((0, 0), (0, 63), (47, 0), (47, 63)):
    assert alpha[j, i] == 0 and (rgb[j, i] == bg).all(), ("corner", j, i, rgb[j, i])
assert alpha[24, 32] > 0.8 and rgb[24, 32, 0] > bg[0] + 0.6
EOF
if "$PY" check_one.py >py.log 2>&1; then pass "npz: shapes, closed-form centre, corners at background"
else fail "npz: shapes, closed-form centre, corners at background"; show py.log; fi

# 3. PNG: RGBA with straight alpha (no background), RGB with one. Decoded here.
cat >png.py <<'EOF'
import struct, sys, zlib
import numpy as np
def read_png(path):
    data = open(path, "rb").read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "PNG signature"
    pos, idat, hdr = 8, b"", None
    while pos < len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        pos += 12 + n
        if kind == b"IHDR":
            hdr = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
    w, h, depth, ctype, _, _, interlace = hdr
    assert depth == 8 and interlace == 0, hdr
    ch = {2: 3, 6: 4}[ctype]
    raw = zlib.decompress(idat)
    stride = w * ch
    out = np.zeros((h, stride), np.int32)
    prev = np.zeros(stride, np.int32)
    for y in range(h):
        f, row = raw[y * (stride + 1)], np.frombuffer(raw, np.uint8, stride, y * (stride + 1) + 1).astype(np.int32)
        cur = np.zeros(stride, np.int32)
        for x in range(stride):
            a = cur[x - ch] if x >= ch else 0
            b, cc = prev[x], (prev[x - ch] if x >= ch else 0)
            p = a + b - cc
            pred = [0, a, b, (a + b) // 2,
                    a if abs(p - a) <= abs(p - b) and abs(p - a) <= abs(p - cc) else (b if abs(p - b) <= abs(p - cc) else cc)][f]
            cur[x] = (row[x] + pred) & 255
        out[y], prev = cur, cur
    return out.reshape(h, w, ch)
img = read_png(sys.argv[1])
print(img.shape[2], *img[24, 32], *img[0, 0])
EOF
"$RENDER" --gaussians one.ply --camera cam.json --out one.png >/dev/null 2>err.log
set -- $("$PY" png.py one.png 2>&1)
# Straight alpha: the colour is the Gaussian's own, round(255 (1, .2, .12)) = (255, 51, 31),
# wherever it covers; alpha round(255 * 0.81595) = 208 (section 2's value); corners transparent.
check "png: RGBA, centre colour straight, alpha, corner transparent" \
    test "$*" = "4 255 51 31 208 0 0 0 0"
"$RENDER" --gaussians one.ply --camera cam.json --out bg.png --background 0,0,1 >/dev/null 2>err.log
set -- $("$PY" png.py bg.png 2>&1)
# Over blue: 255 (a c + (1 - a) (0, 0, 1)) with a = 0.81595: (208, 42, 72); corner (0, 0, 255).
check "png with --background: RGB, composited, corner = background" \
    test "$*" = "3 208 42 72 0 0 255"

# 4. EXR: float RGBA (channel list read from the header).
cat >exr.py <<'EOF'
import struct, sys
d = open(sys.argv[1], "rb").read()
assert d[:4] == b"\x76\x2f\x31\x01", "EXR magic"
pos = 8
while d[pos] != 0:
    name_end = d.index(b"\0", pos); name = d[pos:name_end].decode()
    type_end = d.index(b"\0", name_end + 1); typ = d[name_end + 1:type_end].decode()
    size, = struct.unpack("<i", d[type_end + 1:type_end + 5])
    val = d[type_end + 5:type_end + 5 + size]
    pos = type_end + 5 + size
    if name == "channels":
        chans, p = [], 0
        while val[p] != 0:
            e = val.index(b"\0", p)
            chans.append((val[p:e].decode(), struct.unpack("<i", val[e + 1:e + 5])[0]))
            p = e + 17
        print(" ".join("%s:%d" % c for c in chans))
EOF
"$RENDER" --gaussians one.ply --camera cam.json --out one.exr >/dev/null 2>err.log
check "exr: float RGBA (pixel type 2 = FLOAT)" test "$("$PY" exr.py one.exr 2>&1)" = "A:2 B:2 G:2 R:2"

# 5. Many Gaussians (shuffled properties, extras, a face element): thread count does not matter.
"$RENDER" --gaussians many.ply --camera cam.json --out t1.npz --threads 1 >/dev/null 2>err.log &&
"$RENDER" --gaussians many.ply --camera cam.json --out t2.npz --threads 2 >/dev/null 2>>err.log
check "400 Gaussians: identical npz for 1 and 2 threads" cmp -s t1.npz t2.npz
check "400 Gaussians: the image is not empty" "$PY" -c "
import numpy as np; a = np.load('t1.npz')['alpha']; assert 0.05 < a.mean() < 1, a.mean()"

# 6. A view picked from a views-stage cameras.json (extra keys, camera_to_world) renders the
# same image as the single-camera file.
cat >views.json <<'EOF'
{"identity": "0001", "views": [
 {"file": "00_1.png", "azimuth": 0.0, "width": 64, "height": 48, "fx": 30, "fy": 30, "cx": 32,
  "cy": 24, "camera_to_world": [1, 0, 0, 0,  0, 1, 0, 0,  0, 0, 1, 0,  0, 0, 0, 1]},
 {"file": "01_1.png", "azimuth": 0.3, "width": 64, "height": 48, "fx": 60, "fy": 60, "cx": 32,
  "cy": 24, "camera_to_world": [1, 0, 0, 0,  0, 1, 0, 0,  0, 0, 1, 0,  0, 0, 0, 1]}]}
EOF
"$RENDER" --gaussians one.ply --camera cam.json --out ref.npz --threads 1 >/dev/null 2>err.log
"$RENDER" --gaussians one.ply --camera views.json --view 01_1.png --out v1.npz --threads 1 \
    >/dev/null 2>>err.log
"$RENDER" --gaussians one.ply --camera views.json --view 0 --out v0.npz --threads 1 \
    >/dev/null 2>>err.log
check "--view NAME from a cameras.json gives the same image as the same camera alone" \
    cmp -s ref.npz v1.npz
check "--view 0 picks the other camera" sh -c '! cmp -s ref.npz v0.npz'

"$RENDER" --gaussians one.ply --camera cam.json --out sub/dir/one.png >/dev/null 2>err.log
check "--out in a folder that does not exist yet" test -s sub/dir/one.png

# 7. Bad inputs: exit status, message naming the file and problem, nothing written.
# expect_error NAME STATUS PATTERN OUT ARGS...: runs e3g-render, wants STATUS, PATTERN in stderr,
# and no OUT (nor temporary file) afterwards.
expect_error() {
    name=$1 want=$2 pat=$3 out=$4
    shift 4
    "$RENDER" "$@" --out "$out" >out.log 2>err.log
    st=$?
    if [ "$st" -eq "$want" ] && grep -q -- "$pat" err.log && ! ls "${out%.*}"* >/dev/null 2>&1 &&
        [ ! -s out.log ]
    then pass "$name"; else fail "$name (exit $st)"; show err.log; fi
}
expect_error "missing PLY: exit 1, names the file" 1 "nope.ply" e1.png \
    --gaussians nope.ply --camera cam.json
sed 's/"fx": 60/"fx": -60/' cam.json >badcam.json
expect_error "bad camera: exit 1, names the file and key" 1 "badcam.json: key 'fx'" e2.png \
    --gaussians one.ply --camera badcam.json
sed 's/"world_to_camera": \[1,/"world_to_camera": [2,/' cam.json >skew.json
expect_error "non-rigid camera: exit 1, says so" 1 "skew.json: key 'world_to_camera'.*not a rotation" \
    e3.npz --gaussians one.ply --camera skew.json
expect_error "unknown extension: exit 2, names it" 2 "e4.jpg': unknown extension" e4.jpg \
    --gaussians one.ply --camera cam.json
"$PY" "$GEN" nan.ply --n 3 --ascii --seed 2 && sed -i '$ s/^[^ ]*/nan/' nan.ply
expect_error "NaN in the PLY: exit 1, names file and vertex" 1 "nan.ply: vertex 2 property 'x' is NaN" \
    e5.exr --gaussians nan.ply --camera cam.json
head -c 200 one.ply >trunc.ply
expect_error "truncated PLY header: exit 1" 1 "trunc.ply" e6.png --gaussians trunc.ply --camera cam.json
expect_error "--view out of range: exit 1, names the file" 1 "views.json: no view '2'" e10.png \
    --gaussians one.ply --camera views.json --view 2
expect_error "a name that is only an extension: exit 2" 2 "unknown extension" hid/.png \
    --gaussians one.ply --camera cam.json
expect_error "missing --camera: usage, exit 2" 2 "missing --camera" e7.png --gaussians one.ply
expect_error "bad --background: exit 2" 2 "background '1,2'" e8.png --gaussians one.ply \
    --camera cam.json --background 1,2
expect_error "bad --threads: exit 2" 2 "threads '0'" e9.png --gaussians one.ply \
    --camera cam.json --threads 0

t_end

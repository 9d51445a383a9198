# lib.sh — what every shell test shares: a temporary working folder removed on exit, the
# "ok - " / "not ok - " check lines that tools/test_summary.py counts, and small helpers for
# driver runs and folder comparisons. Sourced by tests/test_*.sh as
#   . "${E3G_SOURCE_ROOT:?}/tests/lib.sh"; t_begin NAME
# Env: E3G_BUILD_ROOT, E3G_SOURCE_ROOT, E3G_PYTHON (set by meson test).

set -u
E3GEN="${E3G_BUILD_ROOT:?}/pipeline/e3gen"
SRC="${E3G_SOURCE_ROOT:?}"
PY="${E3G_PYTHON:-/usr/bin/python3}"

# t_begin NAME: makes and enters $T (removed at exit).
t_begin() {
    T=$(mktemp -d "/tmp/e3g-$1.XXXXXX") || exit 1
    trap 'rm -rf "$T"' EXIT
    cd "$T" || exit 1
}

fails=0
count=0
pass() { count=$((count + 1)); echo "ok - $1"; }
fail() { count=$((count + 1)); fails=$((fails + 1)); echo "not ok - $1"; return 1; }
# check DESCRIPTION COMMAND...: passes when the command succeeds.
check() { d=$1; shift; if "$@"; then pass "$d"; else fail "$d"; fi; }
# A file's lines, indented as a comment, to show why a check failed.
show() { sed 's/^/#   /' "$1"; }
show_log() { show "$1"; }

# e3gen run with the log kept in run.log (stdout and stderr); ran STAGE: did that run run it.
run() { "$E3GEN" run "$@" >run.log 2>&1; }
ran() { grep -q "^e3gen: $1: running" run.log; }

# Every file below a folder, relative, sorted; same_tree A B: same files, same bytes.
files() { (cd "$1" && find . -type f | sort); }
same_tree() {
    [ "$(files "$1")" = "$(files "$2")" ] || { echo "# file lists differ: $1 $2"; return 1; }
    for f in $(files "$1"); do cmp -s "$1/$f" "$2/$f" || { echo "# differs: $f"; return 1; }; done
}

# t_tiny_config FILE SUBJECTS LEVEL CODE_SIZE: writes FILE, the tiny configuration of the train
# and sample stage tests, then what stdin holds. Work folder w, seed 0, no body preview, subdiv
# level LEVEL without pose correctives, 32^2 UV, SUBJECTS synthetic subjects (128^2 textures)
# in 6 views of 64^2, and a [train] section that stdin goes on: codes of CODE_SIZE^2, one view
# per subject held out, a small UNet (base 16, mult 1 2, attention at the second level's
# CODE_SIZE/2, 2 heads, 8 groups). Stdin: the rest of [train], then any later section.
t_tiny_config() {
    cat > "$1" <<INI || return 1
[pipeline]
work_dir = w
seed = 0
[body]
preview = false
[subdiv]
level = $3
posedirs = false
[bake]
uv_size = 32
[scans]
subjects = $2
texture_size = 128
[views]
azimuths = 6
elevations = 1
resolution = 64
sheet_identities = 0
[train]
code_size = $4
holdout_views = 1
unet_base = 16
unet_mult = 1 2
unet_attention = $(($4 / 2))
unet_heads = 2
unet_groups = 8
INI
    cat >> "$1"
}

# t_dataset CFG W: the stage programs body, subdiv, bake, scans and views run on CFG into the
# work folder W, as the driver would (log in prep.log). TRAIN_INPUTS then holds e3g-train's
# input options for that data set.
t_dataset() {
    b="$E3G_BUILD_ROOT"
    TRAIN_INPUTS="--config $1 --model $2/body/model.npz --dense $2/subdiv/dense.npz \
--volume $2/bake/skin_volume.npz --anchors $2/bake/anchors.npz --views $2/views"
    "$b/body/e3g-body" --config "$1" --out "$2/body/model.npz" >prep.log 2>&1 &&
    "$b/subdiv/e3g-subdiv" --config "$1" --model "$2/body/model.npz" \
        --out "$2/subdiv/dense.npz" >>prep.log 2>&1 &&
    "$b/bake/e3g-bake" --config "$1" --dense "$2/subdiv/dense.npz" --out-dir "$2/bake" \
        >>prep.log 2>&1 &&
    "$b/dataset/e3g-scans" --config "$1" --model "$2/body/model.npz" --out-dir "$2/scans" \
        >>prep.log 2>&1 &&
    "$b/dataset/e3g-views" --config "$1" --scans "$2/scans" --out "$2/views" >>prep.log 2>&1
}

# The last lines: a count and the exit status.
t_end() {
    echo "# $((count - fails))/$count checks passed"
    [ "$fails" -eq 0 ]
}

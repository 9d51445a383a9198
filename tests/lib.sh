# lib.sh — what every shell test shares: a temporary working folder removed on exit, the
# "ok - " / "not ok - " check lines that tools/test_summary.py counts, and small helpers for
# driver runs and folder comparisons. Sourced by tests/test_*.sh as
#   . "${E3G_SOURCE_ROOT:?}/tests/lib.sh"; t_begin NAME
# Env: E3G_BUILD_ROOT, E3G_SOURCE_ROOT, E3G_PYTHON (set by meson test).

set -u
E3GEN="${E3G_BUILD_ROOT:?}/pipeline/e3gen"
SRC="${E3G_SOURCE_ROOT:?}"
PY="${E3G_PYTHON:-/usr/bin/python3}"

# t_no_perturb: the stage programs this test runs get no MALLOC_PERTURB_ (meson test sets one:
# glibc then fills every block on malloc and on free). Their big per-iteration buffers made
# that most of the CPU time of the train, sample, edit and MPI tests (measured: sample_stage 86 s
# with it, 30 s without). The unit tests (and their ASan + UBSan pass) keep it.
t_no_perturb() { unset MALLOC_PERTURB_; }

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

# The tiny data sets are kept between tests in a cache under the build dir (tests run one at a
# time; each still makes its data where the cache is absent): an entry is found by a content hash
# of the config the stage programs ran on, their binaries, this file and the work folder's name,
# so it cannot serve data that those would not make again. E3G_TEST_CACHE=0: no cache.
T_CACHE="$E3G_BUILD_ROOT/tests/cache"

# t_upstream CFG OUT: OUT is CFG cut to the sections that the data set's stage programs read
# ([pipeline] and body to views: pipeline/graph.c; the programs read no other), so that the
# data set (and its cache key) depends on nothing else.
t_upstream() {
    awk '/^[ \t]*\[/ { keep = $0 ~ /^[ \t]*\[(pipeline|body|subdiv|bake|scans|views)\]/ }
         keep' "$1" >"$2"
}

# t_cached KEY W PATH... -- COMMAND...: W's PATHs (relative to W) copied from the cache entry
# KEY when it is there; else COMMAND makes them and a complete copy becomes the entry (written
# to a temporary folder, then renamed; the 8 entries used last are kept). KEY must hash every
# input of COMMAND (t_key).
t_cached() {
    _tc_entry="$T_CACHE/$1" _tc_w=$2
    shift 2
    _tc_paths=
    while [ "$1" != -- ]; do _tc_paths="$_tc_paths $1"; shift; done
    shift
    if [ "${E3G_TEST_CACHE:-1}" != 0 ] && [ -f "$_tc_entry/.complete" ]; then
        mkdir -p "$_tc_w" && _tc_dest=$(cd "$_tc_w" && pwd) &&
            (cd "$_tc_entry" && cp -R $_tc_paths "$_tc_dest/") &&
            touch "$_tc_entry/.complete" &&
            echo "# from the test cache: $_tc_entry" >>prep.log && return 0
    fi
    "$@" || return 1
    [ "${E3G_TEST_CACHE:-1}" != 0 ] || return 0
    mkdir -p "$T_CACHE" && _tc_new=$(mktemp -d "$T_CACHE/.new.XXXXXX") || return 0
    if (cd "$_tc_w" && cp -R $_tc_paths "$_tc_new/") && touch "$_tc_new/.complete" &&
        mv -T "$_tc_new" "$_tc_entry" 2>/dev/null; then :; else rm -rf "$_tc_new"; fi
    for _tc_old in $(ls -1t "$T_CACHE"/*/.complete 2>/dev/null | tail -n +9); do
        rm -rf "${_tc_old%/.complete}"
    done
    return 0
}

# t_key TEXT FILE...: a content hash of TEXT, the files and this file (tests/lib.sh).
t_key() { _tk=$1; shift; { echo "$_tk"; cat "$SRC/tests/lib.sh" "$@"; } | sha256sum | cut -c1-40; }

# t_dataset CFG W: the stage programs body, subdiv, bake, scans and views run on CFG into the
# work folder W, as the driver would (log in prep.log), or W's data set comes from the cache.
# They run on W.ini, CFG cut by t_upstream. TRAIN_INPUTS then holds e3g-train's input options
# for that data set (with CFG).
t_dataset() {
    b="$E3G_BUILD_ROOT"
    TRAIN_INPUTS="--config $1 --model $2/body/model.npz --dense $2/subdiv/dense.npz \
--volume $2/bake/skin_volume.npz --anchors $2/bake/anchors.npz --views $2/views"
    t_upstream "$1" "$2.ini" || return 1
    : >prep.log
    _td_key=dataset-$(t_key "work folder $2" "$2.ini" "$b/body/e3g-body" "$b/subdiv/e3g-subdiv" \
        "$b/bake/e3g-bake" "$b/dataset/e3g-scans" "$b/dataset/e3g-views") || return 1
    t_cached "$_td_key" "$2" body subdiv bake scans views -- t_dataset_make "$2.ini" "$2"
}
t_dataset_make() {
    "$b/body/e3g-body" --config "$1" --out "$2/body/model.npz" >>prep.log 2>&1 &&
    "$b/subdiv/e3g-subdiv" --config "$1" --model "$2/body/model.npz" \
        --out "$2/subdiv/dense.npz" >>prep.log 2>&1 &&
    "$b/bake/e3g-bake" --config "$1" --dense "$2/subdiv/dense.npz" --out-dir "$2/bake" \
        >>prep.log 2>&1 &&
    "$b/dataset/e3g-scans" --config "$1" --model "$2/body/model.npz" --out-dir "$2/scans" \
        >>prep.log 2>&1 &&
    "$b/dataset/e3g-views" --config "$1" --scans "$2/scans" --out "$2/views" >>prep.log 2>&1
}

# t_heldout W SEED: after t_dataset CFG W, held-out subjects: e3g-scans with --seed SEED into
# W/scans_heldout and e3g-views into W/views_heldout, run on W.ini (log in prep.log), or from
# the cache.
t_heldout() {
    b="$E3G_BUILD_ROOT"
    _td_key=heldout-$(t_key "work folder $1, seed $2" "$1.ini" "$1/body/model.npz" \
        "$b/dataset/e3g-scans" "$b/dataset/e3g-views") || return 1
    t_cached "$_td_key" "$1" scans_heldout views_heldout -- t_heldout_make "$1.ini" "$1" "$2"
}
t_heldout_make() {
    "$b/dataset/e3g-scans" --config "$1" --model "$2/body/model.npz" --out-dir "$2/scans_heldout" \
        --seed "$3" >>prep.log 2>&1 &&
    "$b/dataset/e3g-views" --config "$1" --scans "$2/scans_heldout" --out "$2/views_heldout" \
        >>prep.log 2>&1
}

# The last lines: a count and the exit status.
t_end() {
    echo "# $((count - fails))/$count checks passed"
    [ "$fails" -eq 0 ]
}

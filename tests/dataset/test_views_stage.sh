#!/bin/sh
# test_views_stage.sh — the views stage end to end: `e3gen run -j 2` on a tiny config (2
# synthetic subjects, 3 azimuths x 1 elevation at 64^2) runs body, scans, then views as two
# shards and the contact sheet; the artifacts are byte-identical to a -j 1 run and to an
# MPI-style split by environment; a changed [views] key reruns views alone; a bad scan is named,
# skipped and fails the run while the others render; bad usage exits 2.
# Env: E3G_BUILD_ROOT (set by meson test). Prints "ok - ..." / "not ok - ...".

. "${E3G_SOURCE_ROOT:?}/tests/lib.sh"
t_begin views-stage
VIEWS="${E3G_BUILD_ROOT}/dataset/e3g-views"

config() { # config WORK_DIR RESOLUTION
    cat <<EOC
[pipeline]
work_dir = $1
[body]
preview = false
[scans]
subjects = 2
texture_size = 128
[views]
azimuths = 3
elevations = 1
resolution = $2
EOC
}
W="$T/w2"
config "$W" 64 >cfg.ini
STAGES="--only body --only scans --only views"

# 1. -j 2: body, scans, then views as two shards and the final contact-sheet step.
if run cfg.ini $STAGES -j 2 && ran body && ran scans && ran views; then
    pass "first run (-j 2) runs body, scans, views"
else fail "first run (-j 2) runs body, scans, views"; show_log run.log; fi
check "views ran as shards 0/2 and 1/2" sh -c \
    "grep -q 'views: running e3g-views .*--shard 0/2' run.log && grep -q 'views: running e3g-views .*--shard 1/2' run.log"
check "then the contact sheet step" grep -q 'views: running e3g-views .*--contact-sheet-only' run.log
ids=$(cd "$W/scans" 2>/dev/null && ls -d */ 2>/dev/null | tr -d / | sort)
check "scans made 2 identities" test "$(echo $ids | wc -w)" -eq 2
all_views() {
    for id in $ids; do
        [ "$(cd "$W/views/$id" && ls | sort | tr '\n' ' ')" = "00_0.png 01_0.png 02_0.png cameras.json " ] || return 1
    done
}
check "every identity has 3 views and cameras.json, nothing else" all_views
check "contact sheet written" test -s "$W/views/contact_sheet.png"
check "no temporary folders left in views/" sh -c "! ls -a '$W/views' | grep -q tmp"
cams_ok() {
    for id in $ids; do
        j="$W/views/$id/cameras.json"
        [ "$(grep -c '"camera_to_world"' "$j")" -eq 3 ] && grep -q '"params_123"' "$j" || return 1
    done
}
check "cameras.json lists 3 views with the SMPL-X parameters" cams_ok

# 2. Rerun: fresh.
run cfg.ini $STAGES -j 2
check "second run runs nothing" sh -c "! grep -q ': running' run.log"

# 3. -j 1 in another work dir: byte-identical views (shards or not).
W1="$T/w1"
config "$W1" 64 >cfg1.ini
if run cfg1.ini $STAGES -j 1; then pass "-j 1 run succeeds"; else fail "-j 1 run succeeds"; show_log run.log; fi
check "-j 1 ran views once, without shards" sh -c "! grep -q -- '--shard' run.log"
check "views byte-identical for -j 1 and -j 2" same_tree "$W/views" "$W1/views"

# 4. An MPI-style split by environment, two ranks into one folder, then the sheet.
M="$T/mpi"
for r in 0 1; do
    OMPI_COMM_WORLD_RANK=$r OMPI_COMM_WORLD_SIZE=2 "$VIEWS" --config cfg.ini --scans "$W/scans" \
        --out "$M" >mpi$r.log 2>&1 || fail "rank $r exits 0"
done
"$VIEWS" --config cfg.ini --out "$M" --contact-sheet-only >mpi.log 2>&1
check "rank 0 logs its shard from the environment" grep -q 'shard 0/2 from OMPI_COMM_WORLD_RANK' mpi0.log
check "MPI-style split gives the same files" same_tree "$W/views" "$M"

# 5. A changed [views] key reruns views alone.
config "$W" 48 >cfg.ini
run cfg.ini $STAGES -j 2
check "changed resolution reruns views" ran views
check "... and not scans" sh -c "! grep -q '^e3gen: scans: running' run.log"

# 6. A bad scan: named, skipped, the others rendered, exit 1.
B="$T/badscans"
cp -r "$W/scans" "$B"
bad=$(echo $ids | cut -d' ' -f1)
good=$(echo $ids | cut -d' ' -f2)
echo "v 1 2" >"$B/$bad/mesh.obj"
"$VIEWS" --config cfg.ini --scans "$B" --out "$T/badviews" >bad.log 2>&1
rc=$?
check "bad scan: exit 1" test $rc -eq 1
check "bad scan: the message names the identity and the file" grep -q "identity $bad: .*$bad/mesh.obj" bad.log
check "bad scan: the failure list names it" grep -q "1 of 2 identities failed: $bad" bad.log
check "bad scan: the other identity rendered" test -f "$T/badviews/$good/cameras.json"
check "bad scan: nothing written for it" test ! -e "$T/badviews/$bad"

# 7. Usage errors exit 2.
"$VIEWS" --scans "$B" --out "$T/x" --shard 2/2 >usage.log 2>&1
check "--shard 2/2 exits 2" test $? -eq 2
"$VIEWS" --scans "$B" --out "$T/x" --shading phong >usage.log 2>&1
check "--shading phong exits 2" test $? -eq 2

t_end

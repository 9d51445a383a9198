#!/bin/sh
# test_driver.sh — end-to-end checks of the e3gen driver on configs/tiny.ini with the real stage
# programs: reruns only what changed (per key, per input content, early cutoff), survives a
# stage killed mid-write, gives byte-identical artifacts across work dirs, thread counts and -j,
# and reports bad configs, bad --only runs and cleans only its own files. e3g-train and
# e3g-sample are stand-ins (fake_stage.sh).
# Env: E3G_BUILD_ROOT, E3G_SOURCE_ROOT (set by meson test). Prints "ok - ..." / "not ok - ...".

. "${E3G_SOURCE_ROOT:?}/tests/lib.sh"
t_begin driver
t_no_perturb

# The real stage programs, and a stand-in e3g-train (fake_stage.sh: writes train/, no real
# work): this tests the driver, not training (test_driver_stages.sh covers the train stage).
# Each real program sits behind a wrapper that answers --version with the line the program gave
# once here: e3gen asks every stage's program on every call (scans and views twice), and a start
# of a program linking OpenImageIO costs about 0.5 s of CPU.
mkdir bin
for p in body/e3g-body subdiv/e3g-subdiv bake/e3g-bake dataset/e3g-scans dataset/e3g-views; do
    v=$("$E3G_BUILD_ROOT/$p" --version) || { fail "$p --version"; exit 1; }
    printf '#!/bin/sh\n[ "$*" = --version ] && { echo '"'%s'"'; exit 0; }\nexec '"'%s'"' "$@"\n' \
        "$v" "$E3G_BUILD_ROOT/$p" >bin/"${p#*/}"
    chmod +x bin/"${p#*/}"
done
ln -s "$SRC/tests/pipeline/fake_stage.sh" bin/e3g-train
ln -s "$SRC/tests/pipeline/fake_stage.sh" bin/e3g-sample
export E3G_BIN_DIR="$T/bin"

ran_nothing() { ! grep -q ': running' run.log; }
# Modification time of a file, to nanoseconds.
mtime() { stat -c %y "$1" 2>/dev/null || echo none; }
# Sets KEY in [SECTION] of FILE to VALUE (the key must be present).
set_key() {
    awk -v s="[$2]" -v k="$3" -v v="$4" '
        /^\[/ { sec = $0 }
        sec == s && $0 ~ "^" k "[ \t]*=" { print k " = " v; next }
        { print }' "$1" >"$1.new" && mv "$1.new" "$1"
}
# Every file of a work dir's stage outputs and stamps, relative, sorted.
artifacts() { (cd "$1" && find body subdiv .e3gen -type f ! -name lock ! -name '*.ini' | sort); }
same_artifacts() {
    [ "$(artifacts "$1")" = "$(artifacts "$2")" ] || return 1
    for f in $(artifacts "$1"); do cmp -s "$1/$f" "$2/$f" || { echo "# differs: $f"; return 1; }; done
}

cp "$SRC/configs/tiny.ini" cfg.ini
W=work-tiny

# 1. First run: both stages run.
if run cfg.ini && ran body && ran subdiv && [ -f $W/body/model.npz ] && [ -f $W/subdiv/dense.npz ]
then pass "first run runs body and subdiv"; else fail "first run runs body and subdiv"; show_log run.log; fi
check "stamps written for both stages" test -f $W/.e3gen/body.stamp -a -f $W/.e3gen/subdiv.stamp
"$E3GEN" status cfg.ini >status.log 2>&1
all_fresh() { grep -q '^body  *fresh$' status.log && grep -q '^subdiv  *fresh$' status.log; }
check "status: all fresh after a run" all_fresh
cp $W/subdiv/dense.npz ref_dense.npz

# 2. Second run: nothing to do.
run cfg.ini
check "second run runs nothing" ran_nothing
check "second run logs fresh, skipped" grep -q '^e3gen: subdiv: fresh, skipped' run.log

# 3. One [subdiv] key changed: status names it, run reruns subdiv alone.
body_stamp=$(mtime $W/.e3gen/body.stamp)
set_key cfg.ini subdiv num_betas 8
"$E3GEN" status cfg.ini >status.log 2>&1
check "status names the changed key" grep -q '^subdiv  *stale: .*\[subdiv\] num_betas changed (10 -> 8)' status.log
check "status: body still fresh" grep -q '^body  *fresh$' status.log
run cfg.ini
check "changed [subdiv] key reruns subdiv" ran subdiv
check "changed [subdiv] key does not rerun body" sh -c "! grep -q '^e3gen: body: running' run.log"
check "body stamp untouched" [ "$(mtime $W/.e3gen/body.stamp)" = "$body_stamp" ]

# 4. Comments, blank lines and key order do not matter.
awk 'BEGIN { print "; a comment the stamps must not see" }
     /^\[/ { while (n > 0) print buf[--n]; print; print ""; sec = $0; next }
     sec == "[subdiv]" && /=/ { buf[n++] = $0; next }
     { print }
     END { while (n > 0) print buf[--n] }' cfg.ini >cfg.new && mv cfg.new cfg.ini
run cfg.ini
check "comment and reordered keys rerun nothing" ran_nothing

# 5. Touching inputs and outputs without changing content reruns nothing.
sleep 0.01
touch $W/body/model.npz $W/subdiv/dense.npz cfg.ini
run cfg.ini
check "touch on body/model.npz reruns nothing" ran_nothing

# 6. A [body] key: body reruns, then subdiv.
set_key cfg.ini body height 1.80
"$E3GEN" status cfg.ini >status.log 2>&1
check "status: body stale naming height" grep -q '^body  *stale: .*\[body\] height changed' status.log
check "status: subdiv stale because of body" grep -q '^subdiv  *stale: upstream body is stale' status.log
run cfg.ini
both_ran() { ran body && ran subdiv; }
check "changed [body] height reruns body then subdiv" both_ran
set_key cfg.ini body height 1.70
set_key cfg.ini subdiv num_betas 10
run cfg.ini
check "back to the original config reproduces dense.npz" cmp -s $W/subdiv/dense.npz ref_dense.npz

# 7. Early cutoff: body forced, same model.npz, subdiv stays fresh.
run cfg.ini --force body
check "forced body with identical output: output unchanged" grep -q '^e3gen: body: done .*output unchanged' run.log
check "early cutoff: subdiv not rerun" sh -c "! grep -q '^e3gen: subdiv: running' run.log"

# 8. A stage killed with SIGKILL mid-write is redone; its partial file is never the artifact.
killed=0
for attempt in 1 2 3 4 5 6; do
    setsid "$E3GEN" run cfg.ini --force subdiv >kill.log 2>&1 &
    pid=$!
    i=0
    while [ $i -lt 3000 ] && kill -0 $pid 2>/dev/null; do
        if ls $W/subdiv/dense.npz.tmp.* >/dev/null 2>&1; then
            kill -9 -$pid 2>/dev/null && killed=1
            break
        fi
        i=$((i + 1))
    done
    wait $pid 2>/dev/null
    [ $killed = 1 ] && break
done
if [ $killed = 1 ]; then
    pass "killed e3gen run (process group) while dense.npz.tmp.* was being written"
    check "killed stage left no stamp" test ! -f $W/.e3gen/subdiv.stamp
    check "killed stage left its partial dense.npz.tmp.*" sh -c "ls $W/subdiv/dense.npz.tmp.* >/dev/null 2>&1"
    "$E3GEN" status cfg.ini >status.log 2>&1
    check "status after kill: subdiv stale" grep -q '^subdiv  *stale' status.log
    check "status after kill: body fresh" grep -q '^body  *fresh$' status.log
    run cfg.ini
    check "next run redoes subdiv only" sh -c "grep -q '^e3gen: subdiv: running' run.log && ! grep -q '^e3gen: body: running' run.log"
    check "partial dense.npz.tmp.* removed" sh -c "! ls $W/subdiv/*.tmp.* >/dev/null 2>&1"
    check "redone dense.npz is the reference artifact" cmp -s $W/subdiv/dense.npz ref_dense.npz
    "$E3GEN" status cfg.ini >status.log 2>&1
    check "status fresh after the redo" grep -q '^subdiv  *fresh$' status.log
else
    fail "could not catch e3g-subdiv mid-write in 6 attempts"
fi

# 9. Same config, other work dirs, threads and -j: byte-identical artifacts and stamps.
sed 's/^work_dir *=.*/work_dir = wa/' cfg.ini >a.ini
sed 's/^work_dir *=.*/work_dir = wb/' cfg.ini >b.ini
E3G_THREADS=1 "$E3GEN" run a.ini -j 1 >a.log 2>&1
ra=$?
E3G_THREADS=2 "$E3GEN" run b.ini -j 2 >b.log 2>&1
rb=$?
check "runs with E3G_THREADS=1 -j 1 and E3G_THREADS=2 -j 2 succeed" [ $ra = 0 -a $rb = 0 ]
check "byte-identical artifacts and stamps across work dirs, threads and -j" same_artifacts wa wb
check "and identical to the first work dir's" same_artifacts wa $W

# 10. A bad config fails before anything runs, naming file:line.
sed 's/^level *=/levle =/' cfg.ini >bad.ini
sed -i 's/^work_dir *=.*/work_dir = wbad/' bad.ini
line=$(grep -n '^levle' bad.ini | cut -d: -f1)
"$E3GEN" run bad.ini >bad.log 2>&1
check "unknown key exits non-zero" [ $? != 0 ]
check "unknown key error names bad.ini:$line" grep -q "bad.ini:$line" bad.log
check "nothing written for a bad config" test ! -e wbad

# 11. --only subdiv before body ever ran: a clear error naming body.
sed 's/^work_dir *=.*/work_dir = wonly/' cfg.ini >only.ini
"$E3GEN" run only.ini --only subdiv >only.log 2>&1
check "--only subdiv without body exits non-zero" [ $? != 0 ]
check "--only error says to run body first" grep -q 'stage body.*--only body' only.log
check "--only did not run anything" test ! -e wonly/subdiv/dense.npz
"$E3GEN" run only.ini --only sbdiv >only.log 2>&1
check "misspelt stage suggests the right one" grep -q "did you mean 'subdiv'" only.log

# 12. clean removes e3gen's outputs only.
echo keep >$W/notes.txt
"$E3GEN" clean cfg.ini >clean.log 2>&1
check "clean exits 0" [ $? = 0 ]
check "clean removed stage outputs and stamps" test ! -e $W/body -a ! -e $W/subdiv -a ! -e $W/.e3gen
check "clean kept other files" test -f $W/notes.txt -a -f cfg.ini -a -f ref_dense.npz -a -d wa
check "clean printed what it removed" grep -q "removed $W/subdiv" clean.log

t_end

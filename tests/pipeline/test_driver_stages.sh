#!/bin/sh
# test_driver_stages.sh — the driver's training and novel-pose stages with stand-in programs
# (fake_stage.sh linked as every e3g-* program; no real work): train runs after bake and views
# with the right flags; a train run that did not finish leaves train/ for the next run to
# resume (unless an input changed since it started), while a completed one whose [train]
# changed starts over in an emptied train/; the novel-pose stages are off without [train]
# novel_pose (status says so, train gets no --novel-views) and on with a pose file, whose
# content is stamped; [train] ranks > 1 runs
# train under mpirun; the held-out stages (e3g-scans with another seed, e3g-views) and sample run
# with the right flags after train and heldout_views, and a [sample] change reruns only what
# reads it. Env: E3G_BUILD_ROOT, E3G_SOURCE_ROOT (set by meson test).

. "${E3G_SOURCE_ROOT:?}/tests/lib.sh"
t_begin driver_stages

mkdir bin logs mpi
for p in e3g-body e3g-subdiv e3g-bake e3g-scans e3g-views e3g-train; do
    ln -s "$SRC/tests/pipeline/fake_stage.sh" bin/$p
done
# A stand-in e3g-sample: records its arguments as fake_stage.sh does and writes its --out folder.
cat >bin/e3g-sample <<'EOF'
#!/bin/sh
if [ "${1:-}" = "--version" ]; then echo "e3g-sample (fake) 1"; exit 0; fi
echo "$*" >"$FAKE_LOG/e3g-sample.argv"
echo "e3g-sample $*" >>"$FAKE_LOG/calls.log"
while [ $# -gt 0 ]; do
    if [ "$1" = --out ]; then mkdir -p "$2" && echo e3g-sample >"$2/out.txt"; fi
    shift
done
EOF
chmod +x bin/e3g-sample
export E3G_BIN_DIR="$T/bin" FAKE_LOG="$T/logs"
W=work-tiny
set_key() {
    awk -v s="[$2]" -v k="$3" -v v="$4" '
        /^\[/ { sec = $0 }
        sec == s && $0 ~ "^" k "[ \t]*=" { print k " = " v; next }
        { print }' "$1" >"$1.new" && mv "$1.new" "$1"
}
# configs/tiny.ini without its [sample] section (the last): the checks below set their own
{ sed -e '/^eval_every =/d' -e '/^\[sample\]/,$d' "$SRC/configs/tiny.ini"; printf '\n[train]\nnovel_pose =\nranks = 1\neval_every = 40\n'; } >cfg.ini
# Line number in run.log of the first line matching a pattern (0 if none).
at() { n=$(grep -n "$1" run.log | head -1 | cut -d: -f1); echo "${n:-0}"; }
after() { [ "$(at "$1")" -gt 0 ] && [ "$(at "$1")" -gt "$(at "$2")" ] && [ "$(at "$2")" -gt 0 ]; }
# The stage's logged command line is exactly this (program name, not path).
argv_is_line() { grep -q "^e3gen: $1: running $2\$" run.log || { echo "# $1: $(grep "^e3gen: $1: running" run.log)"; return 1; }; }
argv_is() { [ "$(cat logs/$1.argv)" = "$2" ] || { echo "# $1 got: $(cat logs/$1.argv)"; return 1; }; }

# (a) First run, -j 4: train after bake and views, with the standard flags.
if run cfg.ini -j 4; then pass "first run succeeds"; else fail "first run succeeds"; show_log run.log; fi
check "train started after bake finished" after '^e3gen: train: running' '^e3gen: bake: done'
check "train started after views finished" after '^e3gen: train: running' '^e3gen: views: done'
check "train argv: inputs, --out, --restart-stale, no --novel-views" argv_is e3g-train \
    "--config cfg.ini --model $W/body/model.npz --dense $W/subdiv/dense.npz --volume $W/bake/skin_volume.npz --anchors $W/bake/anchors.npz --views $W/views --out $W/train --restart-stale"
check "train wrote its output and stamp" test -f $W/train/avatar.txt -a -f $W/.e3gen/train.stamp
check "heldout_scans argv: synthetic subjects of seed [pipeline] seed + heldout_seed" argv_is_line \
    heldout_scans "e3g-scans --config cfg.ini --model $W/body/model.npz --out-dir $W/scans_heldout --source synthetic --seed 1000 --subjects 6"
check "heldout_views renders scans_heldout" grep -q "^e3gen: heldout_views: running e3g-views --config cfg.ini --scans $W/scans_heldout --out $W/views_heldout" run.log
check "sample started after train finished" after '^e3gen: sample: running' '^e3gen: train: done'
check "sample started after heldout_views finished" after '^e3gen: sample: running' '^e3gen: heldout_views: done'
check "sample argv: inputs and --out" argv_is e3g-sample \
    "--config cfg.ini --model $W/body/model.npz --dense $W/subdiv/dense.npz --volume $W/bake/skin_volume.npz --anchors $W/bake/anchors.npz --train $W/train --views $W/views --heldout-views $W/views_heldout --out $W/sample"
check "sample wrote its output and stamp" test -f $W/sample/out.txt -a -f $W/.e3gen/sample.stamp

# (c) Novel stages off with an empty novel_pose.
check "novel stages did not run" sh -c "! grep -q '^e3gen: novel_' run.log"
"$E3GEN" status cfg.ini >status.log 2>&1
check "status: novel_scans off" grep -q '^novel_scans  *off (\[train\] novel_pose is empty)$' status.log
check "status: novel_views off" grep -q '^novel_views  *off (\[train\] novel_pose is empty)$' status.log
check "status: train fresh" grep -q '^train  *fresh$' status.log
run cfg.ini
check "second run runs nothing" sh -c "! grep -q ': running' run.log"
check "status: heldout and sample stages fresh" sh -c "grep -q '^heldout_scans  *fresh$' status.log &&
    grep -q '^heldout_views  *fresh$' status.log && grep -q '^sample  *fresh$' status.log"
printf '[sample]\ncount = 3\nheldout_subjects = 6\n' >>cfg.ini
run cfg.ini
check "a [sample] change reruns sample alone" sh -c "grep -q '^e3gen: sample: running' run.log &&
    test \$(grep -c ': running' run.log) -eq 1"
set_key cfg.ini sample heldout_subjects 2
run cfg.ini
# (The stand-in e3g-scans writes the same for any --subjects: heldout_views is cut off early.)
check "[sample] heldout_subjects reruns heldout_scans with --subjects 2, and sample" sh -c "
    grep -q -- '^e3gen: heldout_scans: running .* --subjects 2$' run.log &&
    grep -q '^e3gen: sample: running' run.log && ! grep -q '^e3gen: train: running' run.log" ||
    show run.log
run cfg.ini --only novel_scans
check "--only on an off stage fails" [ $? != 0 ]
check "--only error names the empty key" grep -q 'novel_scans is off because \[train\] novel_pose is empty' run.log
run cfg.ini --force novel_views
check "--force on an off stage fails" grep -q '^e3gen: --force novel_views: stage novel_views is off' run.log

# (b) Resume. A completed train, then a [train] change: train/ emptied before the rerun.
echo old >$W/train/marker
: >logs/train.starts
set_key cfg.ini train eval_every 41
FAKE_TRAIN_FAIL=1 "$E3GEN" run cfg.ini >run.log 2>&1
check "failing train fails the run" [ $? != 0 ]
check "completed train with changed [train]: train/ emptied first" test ! -e $W/train/marker
check "that run started train fresh" [ "$(cat logs/train.starts)" = fresh ]
check "failed train left train/partial" test -f $W/train/partial
check "failed train left no stamp" test ! -f $W/.e3gen/train.stamp
"$E3GEN" status cfg.ini >status.log 2>&1
check "status: train stale, last run did not finish" grep -q '^train  *stale: no stamp: the last run did not finish' status.log
run cfg.ini
check "next run reruns train only" sh -c "grep -q '^e3gen: train: running' run.log && ! grep -q '^e3gen: views: running' run.log"
check "next run says it resumes" grep -q '^e3gen: train: resuming in' run.log
check "train found train/partial: resumed" [ "$(tail -1 logs/train.starts)" = resumed ]
check "resumed train completed: stamp" test -f $W/.e3gen/train.stamp
# An unfinished train whose input changed since it started ([train] vgg's file here) starts over
# in an emptied train/; one whose [train] alone changed is kept for e3g-train, which starts over
# itself when its checkpoint's fingerprint differs (--restart-stale).
echo 1 >vgg.bin
printf '[train]\nvgg = vgg.bin\n' >>cfg.ini
FAKE_TRAIN_FAIL=1 "$E3GEN" run cfg.ini >run.log 2>&1
check "[train] vgg set, train fails: train/partial left" test -f $W/train/partial
echo 2 >vgg.bin
FAKE_TRAIN_FAIL=1 "$E3GEN" run cfg.ini >run.log 2>&1
check "unfinished train, input changed: the driver says it starts over and why" \
    grep -q "^e3gen: train: starting over in $W/train (.*input vgg.bin changed" run.log || show run.log
check "unfinished train, input changed: train/ emptied, train started fresh" \
    [ "$(tail -1 logs/train.starts)" = fresh ]
set_key cfg.ini train eval_every 43
run cfg.ini
check "unfinished train, [train] alone changed: kept for e3g-train to resume or restart" \
    sh -c "grep -q '^e3gen: train: resuming in' run.log && [ \"\$(tail -1 logs/train.starts)\" = resumed ]" ||
    show run.log
run cfg.ini --force train
check "--force after a completed run starts over" [ "$(tail -1 logs/train.starts)" = fresh ]

# (c) Novel stages on with a pose file.
echo '{"pose": 1}' >pose.json
set_key cfg.ini train novel_pose pose.json
"$E3GEN" status cfg.ini >status.log 2>&1
check "status: novel_scans stale (never run)" grep -q '^novel_scans  *stale: never run' status.log
check "status: train stale once novel_pose is set" grep -q '^train  *stale' status.log
if run cfg.ini -j 2; then pass "run with novel_pose succeeds"; else fail "run with novel_pose succeeds"; show_log run.log; fi
check "novel_scans argv: model, --out-dir, --pose" argv_is e3g-scans \
    "--config cfg.ini --model $W/body/model.npz --out-dir $W/scans_novel --pose pose.json"
check "novel_views ran on scans_novel" grep -q "^e3gen: novel_views: running e3g-views --config cfg.ini --scans $W/scans_novel --out $W/views_novel" run.log
check "plain scans not rerun" sh -c "! grep -q '^e3gen: scans: running' run.log"
check "train gets --novel-views" argv_is e3g-train \
    "--config cfg.ini --model $W/body/model.npz --dense $W/subdiv/dense.npz --volume $W/bake/skin_volume.npz --anchors $W/bake/anchors.npz --views $W/views --novel-views $W/views_novel --out $W/train --restart-stale"
check "train started after novel_views finished" after '^e3gen: train: running' '^e3gen: novel_views: done'
run cfg.ini
check "then nothing to do" sh -c "! grep -q ': running' run.log"
echo '{"pose": 2}' >pose.json
"$E3GEN" status cfg.ini >status.log 2>&1
check "status: pose content change named" grep -q '^novel_scans  *stale: input pose.json changed' status.log
run cfg.ini
check "pose content change reruns novel_scans" ran novel_scans
check "and novel_views and train after it" sh -c "grep -q '^e3gen: novel_views: running' run.log && grep -q '^e3gen: train: running' run.log"
check "but not scans or views" sh -c "! grep -q '^e3gen: scans: running' run.log && ! grep -q '^e3gen: views: running' run.log"
set_key cfg.ini train novel_pose ""
run cfg.ini
check "novel_pose emptied again: train reruns without --novel-views" sh -c "grep -q '^e3gen: train: running' run.log && ! grep -q -- '--novel-views' logs/e3g-train.argv"

# (d) [train] ranks > 1: train under mpirun from PATH.
printf '#!/bin/sh\necho "$*" >"%s/mpirun.argv"\nshift 2\nexec "$@"\n' "$T/logs" >mpi/mpirun
chmod +x mpi/mpirun
set_key cfg.ini train ranks 2
PATH="$T/mpi:$PATH" "$E3GEN" run cfg.ini >run.log 2>&1
check "ranks = 2: run succeeds" [ $? = 0 ]
check "ranks = 2: logged as mpirun -n 2 e3g-train" grep -q "^e3gen: train: running $T/mpi/mpirun -n 2 $T/bin/e3g-train --config cfg.ini" run.log
check "ranks = 2: mpirun got -n 2 and the program path" grep -q "^-n 2 $T/bin/e3g-train --config cfg.ini .*--restart-stale$" logs/mpirun.argv
# A PATH with the tools the stand-ins use, and no mpirun.
mkdir tools
for t in sh basename dirname cksum find sort xargs cat mkdir; do ln -s "$(command -v $t)" tools/$t; done
set_key cfg.ini train eval_every 42
PATH="$T/tools" "$E3GEN" run cfg.ini >run.log 2>&1
check "ranks = 2 without mpirun fails" [ $? != 0 ]
check "and says mpirun is not on PATH" grep -q 'ranks = 2 needs mpirun, which is not on PATH' run.log
check "and nothing else ran" sh -c "! grep -q ': running' run.log"
check "and the completed train/ and its stamp were kept" test -f $W/train/avatar.txt -a -f $W/.e3gen/train.stamp

t_end

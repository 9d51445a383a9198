#!/bin/sh
# test_train_mpi.sh — data-parallel e3g-train under Open MPI: on a tiny data set (3 subjects, so
# batch 2 leaves an epoch's last batch with one item and rank 1 with none), `mpirun -n 2` and one
# process give byte-identical checkpoint.npz, codes.npz and fit/*.npz (and metrics.csv but for the
# timing column); a run of 2 ranks resumed by 1 rank ends the same too. Skipped ("ok - skipped")
# where mpirun is missing or e3g-train was built without MPI.
. "${E3G_SOURCE_ROOT:?}/tests/lib.sh"
t_begin train-mpi
t_no_perturb
B="${E3G_BUILD_ROOT:?}"
TRAIN="$B/train/e3g-train"
if ! command -v mpirun >/dev/null 2>&1; then
    echo "ok - skipped: no mpirun"; exit 0
fi
if ! ldd "$TRAIN" 2>/dev/null | grep -q libmpi; then
    echo "ok - skipped: e3g-train built without MPI"; exit 0
fi
# Open MPI refuses root unless told (containers, CI).
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
export E3G_THREADS=1
t_tiny_config tiny.ini 3 0 32 <<'INI'
batch = 2
iterations = 6
eval_every = 3
checkpoint_every = 3
fit_image_views = 1
; the centred prior reads every subject's code on every rank
prior_center = true
INI
W=w
t_dataset tiny.ini $W
check "the tiny data set is made" test -f $W/views/s0002/cameras.json || show prep.log

# shellcheck disable=SC2086
one() { out=$1; shift; "$TRAIN" $TRAIN_INPUTS --out "$out" "$@"; }
# shellcheck disable=SC2086
two() { out=$1; shift; mpirun -n 2 --oversubscribe "$TRAIN" $TRAIN_INPUTS --out "$out" "$@"; }

one a >a.log 2>&1
check "1 process: 6 iterations succeed" test $? -eq 0 || show a.log
two b >b.log 2>&1
check "mpirun -n 2: 6 iterations succeed" test $? -eq 0 || show b.log
check "mpirun -n 2: it says it runs 2 processes" grep -q "2 processes" b.log
check "mpirun -n 2: rank 1 does not log the run" test "$(grep -c 'done in .*held-out' b.log)" -eq 1
for f in checkpoint.npz codes.npz fit/s0000.npz fit/s0001.npz fit/s0002.npz; do
    check "1 process and 2 ranks: $f byte-identical" cmp -s a/$f b/$f
done
check "1 process and 2 ranks: metrics.csv identical but for the timing column" \
    sh -c "cut -d, -f1-9 a/metrics.csv > a.m; cut -d, -f1-9 b/metrics.csv > b.m; cmp -s a.m b.m"
if ! cmp -s a/checkpoint.npz b/checkpoint.npz; then
    "$PY" -c "
import numpy as np
a, b = np.load('a/checkpoint.npz'), np.load('b/checkpoint.npz')
print('# max |1 process - 2 ranks| per key:')
for k in a.keys():
    if a[k].dtype.kind == 'f':
        print('#  ', k, float(np.max(np.abs(a[k].astype(float) - b[k].astype(float)))))
"
fi

# 2 ranks for 3 iterations, resumed by 1 process to 6: the same bytes as one process throughout.
two c --iterations 3 >c1.log 2>&1 && one c >c2.log 2>&1
check "2 ranks then 1 process (resumed) succeed" test $? -eq 0 || show c2.log
for f in checkpoint.npz codes.npz fit/s0001.npz; do
    check "2 ranks resumed by 1 process: $f byte-identical to 1 process" cmp -s a/$f c/$f
done
t_end

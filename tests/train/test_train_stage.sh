#!/bin/sh
# test_train_stage.sh — e3g-train end to end on the tiny config: the upstream stage programs make
# a tiny data set (2 subjects, 6 views of 64^2), then: a fit reaches a stated held-out PSNR and
# writes every output; an interrupted-and-resumed run ends byte-identical to an uninterrupted one;
# 1 and 2 threads give the same bytes; SIGTERM writes a checkpoint and exits 130; a corrupt or
# mismatched checkpoint or code cache is an error naming it and is left untouched, and with
# --restart-stale (the driver's) a mismatched checkpoint is replaced and a matching one resumed;
# --restart replaces any.
. "${E3G_SOURCE_ROOT:?}/tests/lib.sh"
t_begin train
t_no_perturb
B="${E3G_BUILD_ROOT:?}"
t_tiny_config tiny.ini 2 0 32 <<'INI'
batch = 2
iterations = 20
eval_every = 10
checkpoint_every = 10
fit_image_views = 1
INI
W=w
MIN_PSNR=16  # measured 18.8 (2 subjects) and 17.4 (one) on this machine
t_dataset tiny.ini $W
check "the tiny data set is made" test -f $W/views/s0001/cameras.json || show prep.log

TRAIN="$B/train/e3g-train"
# shellcheck disable=SC2086
train() { out=$1; shift; "$TRAIN" $TRAIN_INPUTS --out "$out" "$@"; }

train a >a.log 2>&1
check "a 20-iteration fit succeeds" test $? -eq 0 || show a.log
for f in checkpoint.npz codes.npz model.npz metrics.csv loss.png fit/s0000.npz fit/s0001.npz \
         fit/s0000.png fit/s0001.png; do
    check "it writes $f" test -s a/$f
done
psnr=$(sed -n 's/.*done in .*held-out PSNR \([0-9.]*\) dB.*/\1/p' a.log)
echo "# held-out PSNR after 20 iterations: $psnr dB"
check "held-out PSNR after 20 iterations is at least $MIN_PSNR dB (got $psnr)" \
    "$PY" -c "import sys; sys.exit(0 if float('$psnr') >= $MIN_PSNR else 1)"
check "metrics.csv has a header and 20 rows" test "$(wc -l < a/metrics.csv)" -eq 21
check "the avatar file reads in numpy with the layout of avatar.h" "$PY" -c "
import numpy as np
z = np.load('a/fit/s0000.npz')
assert list(z.keys()) == ['code', 'position', 'opacity', 'rgb', 'scale_factor', 'rotation', 'template_hash'], list(z.keys())
assert z['code'].shape == (32, 32, 32) and z['position'].shape[1] == 3
assert np.all(np.abs(z['code']) <= 2)
"
check "the prior: a finite, positive diffusion loss every iteration" \
    "$PY" -c "
import csv
r = list(csv.DictReader(open('a/metrics.csv')))
d = [float(x['diffusion_loss']) for x in r]
import math
assert len(d) == 20 and all(math.isfinite(x) and x > 0 for x in d), d
"
check "model.npz holds the EMA decoders and UNet, and the checkpoint the UNet's Adam and EMA" \
    "$PY" -c "
import numpy as np
m = np.load('a/model.npz'); c = np.load('a/checkpoint.npz')
u = [k for k in m.keys() if k.startswith('unet.')]
assert len(u) > 20 and 'code.running' in m and int(m['model.iteration']) == 20, list(m.keys())[:5]
assert all('prior.' + k in c and 'prior.ema.' + k in c and 'prior.adam.m.' + k in c for k in u)
assert int(c['prior.adam.step']) == 20 and int(c['adam.step']) == 20
# the EMA copies: model.npz holds them, the checkpoint the live weights
k = u[-1]
assert np.array_equal(m[k], c['prior.ema.' + k]) and not np.array_equal(m[k], c['prior.' + k])
"

# Prior-only iterations after the fitting: a finished run resumes into them (prior_iterations
# is not part of the configuration's fingerprint); codes and avatars stay as they were.
cp -r a p && cp tiny.ini pi.ini && echo "prior_iterations = 4" >> pi.ini
train p --config pi.ini >p.log 2>&1
check "prior_iterations: the finished run resumes and runs 4 prior-only iterations" \
    sh -c "grep -q 'resuming from p/checkpoint.npz at iteration 20' p.log && \
           test \$(wc -l < p/metrics.csv) -eq 25" || show p.log
check "prior_iterations: codes and avatar files unchanged, the UNet changed" "$PY" -c "
import numpy as np, csv
for f in ['codes.npz', 'fit/s0000.npz']:
    a, b = np.load('a/' + f), np.load('p/' + f)
    assert all(np.array_equal(a[k], b[k]) for k in a.keys()), f
r = list(csv.DictReader(open('p/metrics.csv')))[-4:]
assert all(x['loss'] == '' and float(x['diffusion_loss']) > 0 for x in r), r
ma, mp = np.load('a/model.npz'), np.load('p/model.npz')
assert int(mp['model.iteration']) == 24
k = [k for k in ma.keys() if k.startswith('unet.')][-1]
assert not np.array_equal(ma[k], mp[k]), k
"

# [train] prior_center (a departure, README): 2 fitting and 2 prior-only iterations. After the
# prior-only iterations (codes and statistics frozen) the UNet's unet.code_mean is the mean over
# subjects of the activated codes.
sed 's/^iterations = 20/iterations = 2/' tiny.ini > pc.ini
printf 'prior_iterations = 2\nprior_center = true\n' >> pc.ini
train pc --config pc.ini >pc.log 2>&1
check "prior_center: a 2 + 2 iteration run succeeds" test $? -eq 0 || show pc.log
check "prior_center: model.npz's unet.code_mean is the subjects' mean activated code" \
    "$PY" -c "
import numpy as np
m = np.load('pc/model.npz')
raw = np.load('pc/codes.npz')['code'].astype(np.float64)
rm, rv = m['code.running'].astype(np.float64)
s = 0.5 / (np.sqrt(rv) + 1e-5)
want = (2 * np.tanh((s * raw - rm * s) / 2)).mean(axis=0)
got = m['unet.code_mean']
assert got.shape == (1,) + want.shape and np.abs(got[0] - want).max() < 1e-5, np.abs(got[0] - want).max()
assert np.abs(want).max() > 1e-3
"

# One subject alone (BatchNorm over a batch of one), 20 iterations.
sed 's/^batch = 2/batch = 2\nmax_subjects = 1/' tiny.ini > one.ini
train one --config one.ini >one.log 2>&1
psnr1=$(sed -n 's/.*done in .*held-out PSNR \([0-9.]*\) dB.*/\1/p' one.log)
echo "# one subject, 20 iterations: held-out PSNR $psnr1 dB"
check "one subject: held-out PSNR after 20 iterations is at least $MIN_PSNR dB (got $psnr1)" \
    "$PY" -c "import sys; sys.exit(0 if float('$psnr1') >= $MIN_PSNR else 1)"
check "one subject: only fit/s0000.npz is written" sh -c "test -f one/fit/s0000.npz && ! test -e one/fit/s0001.npz"

# Stopped at 7 and 14 (runs with --iterations, then resumes), against the run in one go.
train b --iterations 7 >b1.log 2>&1 && train b --iterations 14 >b2.log 2>&1 && train b >b3.log 2>&1
check "the resumed runs succeed" test $? -eq 0 || show b3.log
check "the resumed run says it resumed" grep -q "resuming from b/checkpoint.npz at iteration 14" b3.log
for f in checkpoint.npz codes.npz model.npz fit/s0000.npz fit/s0001.npz; do
    check "resumed and uninterrupted runs: $f byte-identical" cmp -s a/$f b/$f
done
check "metrics.csv identical but for the timing column" \
    sh -c "cut -d, -f1-10 a/metrics.csv > a.m; cut -d, -f1-10 b/metrics.csv > b.m; cmp -s a.m b.m"

E3G_THREADS=1 train c --iterations 2 >c.log 2>&1
E3G_THREADS=2 train d --iterations 2 >d.log 2>&1
for f in checkpoint.npz codes.npz model.npz fit/s0000.npz; do
    check "1 and 2 threads: $f byte-identical" cmp -s c/$f d/$f
done

# SIGTERM: a checkpoint, exit 130, and a resume from it. The run evaluates every iteration: the
# first evaluation's log line says it is in its loop (the handler in place), long before its
# first checkpoint, so the only checkpoint to resume from is the one SIGTERM made it write.
sed 's/^eval_every = 10/eval_every = 1/' tiny.ini > term.ini
# shellcheck disable=SC2086
"$TRAIN" $TRAIN_INPUTS --config term.ini --out e --iterations 1000 >e.log 2>&1 &   # $! is it
pid=$!
i=0; while ! grep -q '^e3g-train: iteration 1: loss' e.log && [ $i -lt 3000 ]; do
    sleep 0.1; i=$((i + 1)); done
kill -TERM $pid; wait $pid; rc=$?
check "SIGTERM: exit 130" test $rc -eq 130 || show e.log
check "SIGTERM: it says it wrote the checkpoint" grep -q "writing the checkpoint" e.log
train e --config term.ini --iterations 4 >e2.log 2>&1
check "after SIGTERM: the rerun resumes and finishes" \
    sh -c "test $? -eq 0 && grep -q 'resuming from e/checkpoint.npz' e2.log" || show e2.log

# A mismatched configuration, a corrupt checkpoint, a corrupt code cache: errors, files untouched.
cp a/checkpoint.npz saved.npz
sed 's/^batch = 2/batch = 1/' tiny.ini > other.ini
train a --config other.ini --iterations 40 >m.log 2>&1
check "another configuration: exit 1" test $? -eq 1
check "another configuration: the message names the checkpoint and the key" \
    grep -q "a/checkpoint.npz: key 'train.fingerprint'" m.log
check "another configuration: the checkpoint is untouched" cmp -s a/checkpoint.npz saved.npz
# What the driver passes for a train/ it kept: --restart-stale starts over on a checkpoint of
# another configuration and resumes one of this configuration; --restart always starts over.
train c --config other.ini --iterations 1 --restart-stale >rs.log 2>&1
check "--restart-stale, another configuration: it warns, starts over and runs 1 iteration" \
    sh -c "test $? -eq 0 && grep -q 'starting over (--restart-stale)' rs.log &&
           test \$(wc -l < c/metrics.csv) -eq 2" || show rs.log
train d --iterations 3 --restart-stale >rd.log 2>&1
check "--restart-stale, the same configuration: it resumes at iteration 2" \
    sh -c "test $? -eq 0 && grep -q 'resuming from d/checkpoint.npz at iteration 2' rd.log" ||
    show rd.log
train d --iterations 1 --restart >rr.log 2>&1
check "--restart: it starts over on a checkpoint of this configuration" \
    sh -c "test $? -eq 0 && ! grep -q resuming rr.log && test \$(wc -l < d/metrics.csv) -eq 2" ||
    show rr.log
head -c 1000 saved.npz > a/checkpoint.npz
train a --iterations 40 >k.log 2>&1
check "corrupt checkpoint: exit 1 with a message naming it" \
    sh -c "test $? -eq 1 && grep -q 'a/checkpoint.npz' k.log" || show k.log
check "corrupt checkpoint: left as it was" test "$(wc -c < a/checkpoint.npz)" -eq 1000
cp saved.npz a/checkpoint.npz
printf 'garbage' > a/codes.npz
train a --iterations 40 >g.log 2>&1
check "corrupt code cache: exit 1 naming it" sh -c "test $? -eq 1 && grep -q 'codes.npz' g.log" || show g.log
check "corrupt code cache: left as it was" test "$(cat a/codes.npz)" = garbage
t_end

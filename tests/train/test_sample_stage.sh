#!/bin/sh
# test_sample_stage.sh — e3g-sample end to end on a tiny data set (2 training and 2 held-out
# synthetic subjects, 6 views of 64^2) and the model.npz of a 4-iteration e3g-train run (far
# from trained: this checks the mechanics, not the quality): every output is written and reads
# back in the avatar layout; metrics.json holds its fields with sane values; sample k is the
# same bits for any --count and for 1 or 2 threads; --seed changes the samples; FID / KID with
# the test Inception network; bad inputs (no model.npz, a model of another [train]
# configuration, of the same shapes included, a model without a prior, a missing [sample]
# inception file) exit non-zero with a message naming the file and key, and write nothing.
. "${E3G_SOURCE_ROOT:?}/tests/lib.sh"
t_begin sample
t_no_perturb
B="${E3G_BUILD_ROOT:?}"
t_tiny_config tiny.ini 2 0 16 <<'INI'
eval_every = 0
checkpoint_every = 0
[sample]
count = 3
steps = 10
heldout_subjects = 2
sheet_views = 3
measure_views = 3
INI
W=w
t_dataset tiny.ini $W && t_heldout $W 1000
check "the tiny data set and its held-out subjects are made" \
    test -f $W/views/s0001/cameras.json -a -f $W/views_heldout/s0001/cameras.json || show prep.log
MODEL_INPUTS="--model $W/body/model.npz --dense $W/subdiv/dense.npz \
--volume $W/bake/skin_volume.npz --anchors $W/bake/anchors.npz"
mkdir -p $W/train
# shellcheck disable=SC2086
"$B/train/e3g-train" --config tiny.ini $MODEL_INPUTS --views $W/views --out $W/train \
    --iterations 4 >mk.log 2>&1
check "a 4-iteration training writes train/model.npz" test -s $W/train/model.npz || show mk.log

SAMPLE="$B/train/e3g-sample"
# shellcheck disable=SC2086
sample() { out=$1; shift; "$SAMPLE" --config tiny.ini $MODEL_INPUTS --train $W/train \
    --views $W/views --heldout-views $W/views_heldout --out "$out" "$@"; }

sample a >a.log 2>&1
check "3 samples: exit 0" test $? -eq 0 || show a.log
for f in 0000.npz 0001.npz 0002.npz contact_sheet.png metrics.json; do
    check "it writes $f" test -s a/$f
done
check "no fourth sample" test ! -e a/0003.npz
check "the log has a line per figure" sh -c "grep -q 'nearest training subject: mean PSNR' a.log &&
    grep -q 'nearest held-out subject: mean PSNR' a.log && grep -q 'mean pairwise PSNR' a.log &&
    grep -q 'cover the body with IoU' a.log"

if "$PY" -c "import numpy" 2>/dev/null; then
    check "the avatar files read in numpy with the layout of avatar.h and the template's hash" "$PY" -c "
import numpy as np
z = np.load('a/0000.npz'); f = np.load('$W/bake/anchors.npz')
assert list(z.keys()) == ['code', 'position', 'opacity', 'rgb', 'scale_factor', 'rotation', 'template_hash'], list(z.keys())
assert z['code'].shape == (32, 16, 16), z['code'].shape
assert np.all(np.abs(z['code']) <= 2) and np.all(np.isfinite(z['position']))
assert z['position'].shape[0] == z['opacity'].shape[0] > 0
assert np.all((z['opacity'] >= 0) & (z['opacity'] <= 1))
assert z['template_hash'].dtype == np.uint8 and z['template_hash'].shape == (16,)
assert not np.array_equal(z['code'], np.load('a/0001.npz')['code'])
"
    check "metrics.json: its fields, with sane values" "$PY" -c "
import json, math
m = json.load(open('a/metrics.json'))
assert m['count'] == 3 and len(m['samples']) == 3 and m['training_subjects'] == 2
assert m['heldout_subjects'] == 2 and m['measure_views'] == 3 and m['sheet_views'] == 3
assert m['model_iteration'] == 4 and m['ddim_steps'] == 10
for key in ('nearest_training', 'nearest_heldout'):
    assert 5 < m[key]['psnr_mean'] < 60 and 0 < m[key]['ssim_mean'] <= 1, m[key]
gap = m['nearest_training']['psnr_mean'] - m['nearest_heldout']['psnr_mean']
assert abs(m['copy_gap_psnr'] - gap) < 1e-6
assert 5 < m['pairwise_psnr_mean'] <= 100
assert 0 <= m['silhouette_iou_mean'] <= 1 and m['person_iou_threshold'] == 0.8
assert m['person_fraction'] == sum(s['silhouette_iou'] >= 0.8 for s in m['samples']) / 3
assert m['fid'] is None and m['kid'] is None
ps = [s['nearest_training']['psnr'] for s in m['samples']]
assert abs(sum(ps) / 3 - m['nearest_training']['psnr_mean']) < 1e-6
for i, s in enumerate(m['samples']):
    assert s['file'] == '%04d.npz' % i and len(s['seed']) == 16
    assert s['nearest_training']['id'] in ('s0000', 's0001')
    assert s['nearest_heldout']['id'] in ('s0000', 's0001')
assert len({s['seed'] for s in m['samples']}) == 3
"
    check "contact_sheet.png: a row per sample, sheet_views columns of 64 px" "$PY" -c "
from PIL import Image
im = Image.open('a/contact_sheet.png')
assert im.size == (3 * 64, 3 * 64), im.size
"
else
    echo "# numpy not importable by $PY: the file-content checks are skipped (not counted)"
fi

# Sample k is the same whatever the count, and whatever the thread count.
E3G_THREADS=1 sample b --count 2 >b.log 2>&1
E3G_THREADS=2 sample c --count 2 >c.log 2>&1
check "--count 2: exit 0 twice" sh -c "test -f b/metrics.json -a -f c/metrics.json" || show b.log
for f in 0000.npz 0001.npz; do
    check "--count 2 and --count 3: $f byte-identical" cmp -s a/$f b/$f
done
for f in 0000.npz 0001.npz contact_sheet.png metrics.json; do
    check "1 and 2 threads: $f byte-identical" cmp -s b/$f c/$f
done
sample d --count 1 --seed 5 >d.log 2>&1
check "--seed 5: another sample 0000" sh -c "test -f d/0000.npz && ! cmp -s a/0000.npz d/0000.npz"
"$SAMPLE" --config tiny.ini $MODEL_INPUTS --train $W/train --views $W/views --out e --count 2 \
    >e.log 2>&1
check "without --heldout-views: exit 0, held-out measure null" sh -c "test $? -eq 0 &&
    grep -q '\"nearest_heldout\": null' e/metrics.json && cmp -s a/0000.npz e/0000.npz" || show e.log

# Bad inputs: exit non-zero, a message naming the file and key, nothing written.
mkdir empty
"$SAMPLE" --config tiny.ini $MODEL_INPUTS --train empty --views $W/views --out f >f.log 2>&1
check "no model.npz: exit 1" test $? -eq 1
check "no model.npz: the message names empty/model.npz" grep -q "empty/model.npz: not found" f.log
check "no model.npz: nothing written" test ! -e f
# A model of another [train] configuration is refused by its model.fingerprint: with other
# shapes (code_channels) and with the same shapes (diffusion betas, which only the fingerprint
# tells apart); a change of [train] iterations alone (not in the fingerprint) is accepted.
refused="$W/train/model.npz: key 'model.fingerprint': made with another \[train\] configuration.*retrain"
sed 's/^code_size = 16/code_size = 16\ncode_channels = 8/' tiny.ini > other.ini
"$SAMPLE" --config other.ini $MODEL_INPUTS --train $W/train --views $W/views --out g >g.log 2>&1
check "a model of another [train] configuration: exit 1" test $? -eq 1
check "another configuration: the message names the file, 'model.fingerprint' and what to do" \
    grep -q "$refused" g.log || show g.log
check "another configuration: nothing written" test ! -e g
sed 's/^code_size = 16/code_size = 16\nbeta_end = 0.03/' tiny.ini > betas.ini
"$SAMPLE" --config betas.ini $MODEL_INPUTS --train $W/train --views $W/views --out g >g.log 2>&1
check "a model of other diffusion betas (same shapes): exit 1 naming 'model.fingerprint'" \
    sh -c "test $? -eq 1 && grep -q \"$refused\" g.log" || show g.log
check "other diffusion betas: nothing written" test ! -e g
sed 's/^code_size = 16/code_size = 16\niterations = 9/' tiny.ini > longer.ini
"$SAMPLE" --config longer.ini $MODEL_INPUTS --train $W/train --views $W/views --out k --count 1 \
    >k.log 2>&1
check "[train] iterations changed alone: the model is accepted, the same sample 0000" \
    sh -c "test $? -eq 0 && cmp -s e/0000.npz k/0000.npz" || show k.log
sed 's/^code_size = 16/code_size = 16\nprior = false/' tiny.ini > noprior.ini
mkdir -p $W/train_noprior
# shellcheck disable=SC2086
"$B/train/e3g-train" --config noprior.ini $MODEL_INPUTS --views $W/views --out $W/train_noprior \
    --iterations 1 >mk2.log 2>&1
check "a 1-iteration training without a prior writes its model.npz" \
    test -s $W/train_noprior/model.npz || show mk2.log
"$SAMPLE" --config noprior.ini $MODEL_INPUTS --train $W/train_noprior --views $W/views --out h \
    >h.log 2>&1
check "[train] prior = false: exit 1, no UNet to sample with" \
    sh -c "test $? -eq 1 && grep -q 'no diffusion UNet' h.log" || show h.log
check "[train] prior = false: nothing written" test ! -e h
{ cat tiny.ini; printf 'inception = inception.npz\n'; } > inception.ini
sample i --config inception.ini >i.log 2>&1
check "[sample] inception names a missing file: exit 1 naming it" \
    sh -c "test $? -eq 1 && grep -q 'inception.npz' i.log" || show i.log
check "[sample] inception names a missing file: nothing written" test ! -e i
# FID / KID with the test network (the width/16 random Inception of tests/fixtures/inception)
{ cat tiny.ini; printf 'inception = %s\n' "$SRC/tests/fixtures/inception/inception_tiny.npz"; } \
    > fid.ini
sample f --config fid.ini >f.log 2>&1
check "[sample] inception: FID and KID computed and logged" \
    sh -c "test $? -eq 0 && grep -q 'FID [0-9.]*, KID' f.log" || show f.log
check "[sample] inception: metrics.json holds finite FID >= 0 and KID over 3 x 3 vs 2 x 3 images" "$PY" -c "
import json, math
m = json.load(open('f/metrics.json'))
assert math.isfinite(m['fid']) and m['fid'] >= 0 and math.isfinite(m['kid']), m
assert m['fid_generated_images'] == 9 and m['fid_real_images'] == 6, m
assert json.load(open('a/metrics.json'))['fid'] is None
"
"$SAMPLE" --config tiny.ini $MODEL_INPUTS --views $W/views --out j >j.log 2>&1
check "no --train: usage error, exit 2" test $? -eq 2
"$SAMPLE" --config tiny.ini $MODEL_INPUTS --train $W/train --views $W/views --out j --count 0 \
    >j.log 2>&1
check "--count 0: exit 2 naming the range" sh -c "test $? -eq 2 && grep -q 'expected an integer 1..4096' j.log"
t_end

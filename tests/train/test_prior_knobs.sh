#!/bin/sh
# test_prior_knobs.sh — the two [train] departures for short budgets, on a tiny data set (2
# subjects, 3 iterations with the prior):
#   prior_code_weight = 0   the diffusion gradient never reaches the codes, so the codes (and
#                           their Adam moments) do not depend on the UNet at all: runs with
#                           different unet_lr write byte-identical codes.npz, while with the
#                           reference's weight 1 the UNet's learning rate changes the codes;
#   code_stats_momentum = 0 the normalised tanh's running statistics never move from their
#                           initial (mean 0, variance 0.25) — exactly; the reference's 0.001
#                           moves them.
. "${E3G_SOURCE_ROOT:?}/tests/lib.sh"
t_begin prior_knobs
t_no_perturb
B="${E3G_BUILD_ROOT:?}"
t_tiny_config tiny.ini 2 0 8 <<'INI'
eval_every = 0
checkpoint_every = 0
iterations = 3
INI
W=w
t_dataset tiny.ini $W
check "the tiny data set is made" test -f $W/views/s0001/cameras.json || show prep.log
# train NAME KEY=VALUE...: e3g-train on the tiny set with these [train] keys into NAME/
train() {
    name=$1
    shift
    cp tiny.ini "$name.ini"
    for kv in "$@"; do
        printf '%s = %s\n' "${kv%%=*}" "${kv#*=}" >>"$name.ini"
    done
    mkdir -p "$name"
    # shellcheck disable=SC2086
    "$B/train/e3g-train" $(echo "$TRAIN_INPUTS" | sed "s|--config tiny.ini|--config $name.ini|") \
        --out "$name" >"$name.log" 2>&1
}
train a prior_code_weight=0 unet_lr=1e-3 code_stats_momentum=0
check "prior_code_weight 0, unet_lr 1e-3: exit 0" test $? -eq 0 || show a.log
train b prior_code_weight=0 unet_lr=1e-2 code_stats_momentum=0
check "prior_code_weight 0, unet_lr 1e-2: exit 0" test $? -eq 0 || show b.log
train c prior_code_weight=1 unet_lr=1e-3 code_stats_momentum=0
check "prior_code_weight 1, unet_lr 1e-3: exit 0" test $? -eq 0 || show c.log
train d prior_code_weight=1 unet_lr=1e-2 code_stats_momentum=0
check "prior_code_weight 1, unet_lr 1e-2: exit 0" test $? -eq 0 || show d.log
check "weight 0: the codes do not depend on the UNet's learning rate (codes.npz identical)" \
    cmp -s a/codes.npz b/codes.npz
check "weight 0: the UNet did learn differently (model.npz differs)" \
    sh -c '! cmp -s a/model.npz b/model.npz'
check "weight 1: the UNet's learning rate reaches the codes (codes.npz differ)" \
    sh -c '! cmp -s c/codes.npz d/codes.npz'
check "weight 0 and weight 1 give different codes" sh -c '! cmp -s a/codes.npz c/codes.npz'
if "$PY" -c "import numpy" 2>/dev/null; then
    train e prior_code_weight=0 unet_lr=1e-3
    check "code_stats_momentum at the reference's 0.001: exit 0" test $? -eq 0 || show e.log
    check "momentum 0: the running statistics stay (0, 0.25) exactly; 0.001 moves them" "$PY" -c "
import numpy as np
r = np.load('a/model.npz')['code.running'].ravel()
assert r.dtype == np.float32 and r[0] == 0.0 and r[1] == np.float32(0.25), r
e = np.load('e/model.npz')['code.running'].ravel()
assert e[1] != np.float32(0.25) and abs(e[1] - 0.25) < 0.01, e
"
else
    echo "# numpy not importable by $PY: the running-statistics check is skipped (not counted)"
fi
t_end

#!/usr/bin/env bash
# CPU A/B of the reward's error and contact forms on Move, every arm starting as the Open-Loop controller
# (--residual-to-reference), the same 284 PPO iterations of the cpu preset (64 worlds), then each arm's last
# checkpoint evaluated against Open-Loop on the same 60 test clips x 2 seeds (docs/experiments/reward.md; ~15 min of training and
# ~5 min of evaluation per arm on 2 cores).
# Usage: bash bench/diag/reward_form_ab.sh [OUT]   (arms: squared/tips = the old defaults, hand/tips = the current ones, hand/hand)
set -eu
OUT=${1:-/tmp/reward_form_ab}
mkdir -p "$OUT/data"
cp -n bench/gpu/rest_poses_bottle_*.npz "$OUT/data/" 2>/dev/null || true
[ -f "$OUT/data/test/manifest.json" ] || python -m hot_warp.hop synth --hand mano --object bottle --skills move --clips 600 \
  --grasps hop/data/grasps_mano_bottle --out "$OUT/data" --workers 2 --device cpu
for arm in squared:tips hand:tips hand:hand; do
  e=${arm%%:*}; c=${arm##*:}; name=res_${e}_${c}
  [ -f "$OUT/runs/$name/model_283.pt" ] || python -m hot_warp.train --data "$OUT/data" --skills move --device cpu --preset cpu \
    --residual-to-reference --reward-errors "$e" --reward-contact "$c" --max-iterations 284 --runs "$OUT/runs" \
    --run-name "$name" --no-eval --save-interval 50 | grep "^\[hot_warp"
  python -m hot_warp.eval --checkpoint "$OUT/runs/$name/model_283.pt" --data "$OUT/data/test" --skills move --seeds 2 \
    --device cpu --num-envs 120 --json "$OUT/eval_$name.json" | grep "^| "
done

#!/usr/bin/env bash
# CPU teachers with and without the wrist velocity target (ActionConfig.wrist_velocity_target, session 16): the same
# HOP clips, seed and recipe as the session-14 CPU teachers (284 iterations from the Open-Loop start), each run
# evaluated with its own Open-Loop baseline on the held-out clips (60 test clips x 2 seeds).
# Usage: [SEED=N] bash bench/diag/velocity_target_ab.sh [SKILL] [OUT_DIR] [GRASPS]   (SEED: the training seed, default 0;
# runs and evals of another seed get the suffix _sN, on the same clips)
set -eu
SKILL=${1:-place}
OUT=${2:-/tmp/velocity_target_ab}
GRASPS=${3:-hop/data/grasps_mano_bottle}
mkdir -p "$OUT"
SEED=${SEED:-0}; SUF=""; [ "$SEED" != 0 ] && SUF=_s$SEED
[ -f "$OUT/data/test/clips.npz" ] || python -m hot_warp.hop synth --skills "$SKILL" --clips 600 --grasps "$GRASPS" \
    --out "$OUT/data" --device cpu > "$OUT/synth.log" 2>&1
for a in off on; do
  arm=$a$SUF
  flag=(); [ "$a" = on ] && flag=(--wrist-velocity-target)
  t0=$(date +%s)
  [ -f "$OUT/runs/$arm/model_283.pt" ] || python -m hot_warp.train --data "$OUT/data" --skills "$SKILL" --device cpu --preset cpu \
      --residual-to-reference --max-iterations 284 --no-eval --runs "$OUT/runs" --run-name "$arm" --seed "$SEED" "${flag[@]}" > "$OUT/train_$arm.log" 2>&1
  t1=$(date +%s)
  python -m hot_warp.eval --checkpoint "$OUT/runs/$arm/model_283.pt" --data "$OUT/data/test" --skills "$SKILL" --seeds 2 \
      --device cpu --num-envs 120 --json "$OUT/eval_$arm.json" > /dev/null 2>&1
  echo "$arm: train $(( t1 - t0 )) s"; grep -E '^\| (hot|open_loop)' "$OUT/eval_$arm.md"
done

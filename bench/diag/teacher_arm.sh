#!/usr/bin/env bash
# One arm of a CPU teacher A/B: train on OUT/data with extra train flags (the CPU teacher recipe: 284 iterations, or ITERS, from the
# Open-Loop start), then evaluate it with its own Open-Loop baseline on OUT/data/test (60 test clips x 2 seeds).
# OUT/data (600 HOP clips of SKILL from GRASPS) is made if missing; the arm without TRAIN_FLAGS is the baseline.
# Usage: [SEED=N] [ITERS=284] bash bench/diag/teacher_arm.sh SKILL OUT NAME [TRAIN_FLAGS...]
#   e.g. bash bench/diag/teacher_arm.sh place /tmp/ab hand40 --reward-weight lam_p=40 --reward-weight lam_wp=40
set -eu
SKILL=$1; OUT=$2; NAME=$3; shift 3
GRASPS=${GRASPS:-hop/data/grasps_mano_bottle}
SEED=${SEED:-0}
ITERS=${ITERS:-284}; LAST=$(( ITERS - 1 ))
mkdir -p "$OUT"
[ -f "$OUT/data/test/clips.npz" ] || python -m hot_warp.hop synth --skills "$SKILL" --clips 600 --grasps "$GRASPS" \
    --out "$OUT/data" --device cpu > "$OUT/synth.log" 2>&1
t0=$(date +%s)
[ -f "$OUT/runs/$NAME/model_$LAST.pt" ] || python -m hot_warp.train --data "$OUT/data" --skills "$SKILL" --device cpu --preset cpu \
    --residual-to-reference --max-iterations $ITERS --no-eval --runs "$OUT/runs" --run-name "$NAME" --seed "$SEED" "$@" \
    > "$OUT/train_$NAME.log" 2>&1
t1=$(date +%s)
python -m hot_warp.eval --checkpoint "$OUT/runs/$NAME/model_$LAST.pt" --data "$OUT/data/test" --skills "$SKILL" --seeds 2 \
    --device cpu --num-envs 120 --json "$OUT/eval_$NAME.json" > /dev/null 2>&1
echo "$NAME: train $(( t1 - t0 )) s"; grep -E '^\| (hot|open_loop)' "$OUT/eval_$NAME.md"

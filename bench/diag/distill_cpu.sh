#!/usr/bin/env bash
# CPU distillation study (docs/experiments/distillation.md), the paper's multi-task table at CPU scale: a Grasp and a Place teacher, one
# student distilled from both (python -m hot_warp.distill), and a naive multi-task policy trained on both skills with
# the teachers' recipe, all on one HOP dataset (grasp + place) and evaluated on its held-out clips with Open-Loop
# beside them. Teachers and the multi-task policy: 284 iterations from the Open-Loop start (the CPU teacher recipe);
# the student: ITERS iterations (stage I to STAGE1, teacher probability decaying to 0 by STAGE2).
# TRAIN_FLAGS adds flags to every teacher's and the multi-task policy's training (the student takes the teachers' action
# map from their config), e.g. TRAIN_FLAGS=--wrist-around-reference.
# Usage: [TRAIN_FLAGS=...] bash bench/diag/distill_cpu.sh [OUT_DIR] [ITERS] [STAGE1] [STAGE2] [GRASPS]
set -eu
OUT=${1:-/tmp/distill_cpu}
ITERS=${2:-300}; STAGE1=${3:-30}; STAGE2=${4:-150}
GRASPS=${5:-hop/data/grasps_mano_bottle}
mkdir -p "$OUT"
[ -f "$OUT/data/test/clips.npz" ] || python -m hot_warp.hop synth --skills grasp,place --clips 1200 --grasps "$GRASPS" \
    --out "$OUT/data" --device cpu > "$OUT/synth.log" 2>&1
train() {  # NAME SKILLS
  local t0=$(date +%s)
  [ -f "$OUT/runs/$1/model_283.pt" ] || python -m hot_warp.train --data "$OUT/data" --skills "$2" --device cpu --preset cpu \
      --residual-to-reference ${TRAIN_FLAGS:-} --max-iterations 284 --no-eval --runs "$OUT/runs" --run-name "$1" > "$OUT/train_$1.log" 2>&1
  echo "$1 ($2): train $(( $(date +%s) - t0 )) s"
}
train grasp grasp
train place place
train multitask grasp,place
python -m hot_warp.eval --checkpoint "$OUT/runs/multitask/model_283.pt" --data "$OUT/data/test" --skills grasp,place --seeds 2 \
    --device cpu --num-envs 120 --json "$OUT/eval_multitask.json" > /dev/null 2>&1
t0=$(date +%s)
if ! ls -d "$OUT"/runs/distill-* > /dev/null 2>&1; then
  python -m hot_warp.distill --teachers "$OUT/runs/grasp" "$OUT/runs/place" --data "$OUT/data" --device cpu \
      --max-iterations "$ITERS" --stage1-iters "$STAGE1" --stage2-iters "$STAGE2" --runs "$OUT/runs" > "$OUT/distill.log" 2>&1
fi
echo "distill: $(( $(date +%s) - t0 )) s"
echo "multi-task:"; grep -E '^\| (hot|open_loop)' "$OUT/eval_multitask.md"
echo "student / teachers / open-loop:"; grep -E '^\| ' "$(ls -d "$OUT"/runs/distill-* | tail -1)/eval.md"

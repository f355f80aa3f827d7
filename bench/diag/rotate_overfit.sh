#!/usr/bin/env bash
# Can a CPU teacher fit a handful of clips at all? Synthesise CLIPS clips of SKILL (12: 11 train + 1 test), train on
# the train split for ITERS iterations (CPU preset, 64 envs, from the Open-Loop start), then evaluate on the *training*
# clips beside Open-Loop (2 seeds). If HOT does not pull ahead of Open-Loop even on the clips it trained on, more
# clips will not help at CPU scale: the gap is exploration, reward shape or physics, not data diversity.
# Extra arguments are SkillConfig overrides for hop synth, e.g. rotate_angle=0.1745,0.4363 (10-25 degree turns).
# TRAIN_FLAGS are extra hot_warp.train flags, e.g. TRAIN_FLAGS="--exploration-frames 10".
# Usage: [SKILL=rotate] [CLIPS=12] [ITERS=400] [SEED=0] [TRAIN_FLAGS=...] bash bench/diag/rotate_overfit.sh OUT [KEY=VALUE ...]
set -eu
OUT=$1; shift
SKILL=${SKILL:-rotate}; CLIPS=${CLIPS:-12}; ITERS=${ITERS:-400}; SEED=${SEED:-0}; LAST=$(( ITERS - 1 ))
GRASPS=${GRASPS:-hop/data/grasps_mano_bottle}
SC=(); for kv in "$@"; do SC+=(--skill-config "$kv"); done
mkdir -p "$OUT"
[ -f "$OUT/data/train/clips.npz" ] || python -m hot_warp.hop synth --skills "$SKILL" --clips "$CLIPS" --grasps "$GRASPS" \
    --out "$OUT/data" --device cpu "${SC[@]}" > "$OUT/synth.log" 2>&1
t0=$(date +%s)
[ -f "$OUT/runs/fit/model_$LAST.pt" ] || python -m hot_warp.train --data "$OUT/data" --skills "$SKILL" --device cpu \
    --preset cpu --residual-to-reference --max-iterations "$ITERS" --no-eval --runs "$OUT/runs" --run-name fit \
    --seed "$SEED" ${TRAIN_FLAGS:-} > "$OUT/train.log" 2>&1
t1=$(date +%s)
N=$(python -c "import json,sys; print(len(json.load(open(sys.argv[1]))['clips']))" "$OUT/data/train/manifest.json" 2>/dev/null || echo 16)
python -m hot_warp.eval --checkpoint "$OUT/runs/fit/model_$LAST.pt" --data "$OUT/data/train" --skills "$SKILL" --seeds 2 \
    --device cpu --num-envs $(( 2 * N )) --json "$OUT/eval_train.json" > /dev/null 2>&1
echo "train $(( t1 - t0 )) s; training frame success per 50 iterations (mean):"
grep -E "iteration_frame_success" "$OUT/train.log" | awk '{s += $2; n++; if (n % 50 == 0) {printf " %.3f", s / 50; s = 0}} END {print ""}'
grep -E '^\| (hot|open_loop)' "$OUT/eval_train.md"

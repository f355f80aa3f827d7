#!/usr/bin/env bash
# Open-Loop SR of Place and Grasp clips against the finger timing of hot_warp.hop.skills.SkillConfig
# (place_squeeze_ramp_frames: the Grasp that a Place reverses; squeeze_ramp_frames: a Grasp's own; finger_delay):
# the same 100 clips a variant (same seed and grasps; the 90 train clips evaluated, 2 seeds, CPU, the default SR).
# Session 14: a Place must release the squeeze before its fingers open, a Grasp closes best with the squeeze growing.
# Usage: bash bench/diag/place_release_ab.sh [OUT_DIR] [GRASPS]
set -eu
OUT=${1:-/tmp/place_release_ab}
GRASPS=${2:-hop/data/grasps_mano_bottle}
mkdir -p "$OUT"
for v in "place_ramp6:place:" "place_ramp0:place:place_squeeze_ramp_frames=0" "place_ramp6_delay0.5:place:finger_delay=0.5" \
         "grasp_ramp0:grasp:" "grasp_ramp6:grasp:squeeze_ramp_frames=6" "grasp_ramp0_delay0.5:grasp:finger_delay=0.5"; do
  IFS=: read -r name skill kv <<< "$v"
  args=(); for p in $kv; do args+=(--skill-config "$p"); done
  python -m hot_warp.hop synth --skills "$skill" --clips 100 --test-fraction 0.1 --grasps "$GRASPS" --out "$OUT/$name" \
      --workers 1 "${args[@]}" > /dev/null 2>&1
  echo "$name (${kv:-defaults}): $(python -m hot_warp.eval --open-loop-only --data "$OUT/$name/train" --skills "$skill" --seeds 2 \
      --device cpu --num-envs 90 --json "$OUT/$name.json" 2>&1 | grep -E '^\| open_loop')"
done

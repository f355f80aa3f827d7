#!/usr/bin/env bash
# Open-Loop SR of Place (and Grasp) clips against the Grasp finger timing (hot_warp.hop.skills.SkillConfig
# squeeze_ramp_frames / finger_settle_frames): the same 100 clips a variant (same seed and grasps; 90 train clips
# evaluated, 2 seeds, CPU). Session 14: the squeeze ramp, not the settle, is what keeps a placed bottle still.
# Usage: bash bench/diag/place_release_ab.sh [OUT_DIR] [GRASPS]
set -eu
OUT=${1:-/tmp/place_release_ab}
GRASPS=${2:-hop/data/grasps_mano_bottle}
mkdir -p "$OUT"
for v in "place_r0:place:squeeze_ramp_frames=0" "place_r6:place:squeeze_ramp_frames=6" \
         "place_r0_s8:place:squeeze_ramp_frames=0 finger_settle_frames=8" "place_r3:place:squeeze_ramp_frames=3" \
         "place_r10:place:squeeze_ramp_frames=10" "grasp_r0:grasp:squeeze_ramp_frames=0" "grasp_r6:grasp:squeeze_ramp_frames=6"; do
  IFS=: read -r name skill kv <<< "$v"
  args=(); for p in $kv; do args+=(--skill-config "$p"); done
  python -m hot_warp.hop synth --skills "$skill" --clips 100 --test-fraction 0.1 --grasps "$GRASPS" --out "$OUT/$name" \
      --workers 1 "${args[@]}" > /dev/null 2>&1
  echo "$name ($kv): $(python -m hot_warp.eval --open-loop-only --data "$OUT/$name/train" --skills "$skill" --seeds 2 \
      --device cpu --num-envs 90 --json "$OUT/$name.json" 2>&1 | grep -E '^\| open_loop')"
done

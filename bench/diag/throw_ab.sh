#!/usr/bin/env bash
# Open-Loop SR of Throw clips against the release model of hot_warp.hop.skills.throw (docs/experiments/throw.md): the paper's Throw
# (the Catch reversed: a still hand, the object starting at flight speed) against a wind-up from rest
# (throw_windup_frames) and a hand that follows the object until the fingers are open (throw_follow), then stops
# (throw_stop_frames). The same 100 clips a variant (same seed and grasps; the 90 train clips evaluated, 2 seeds,
# CPU, the default SR).
# Usage: bash bench/diag/throw_ab.sh [OUT_DIR] [GRASPS] [VARIANT ...]   (VARIANT: name:KEY=VALUE+KEY=VALUE; tuple values comma-separated)
set -eu
OUT=${1:-/tmp/throw_ab}
GRASPS=${2:-hop/data/grasps_mano_bottle}
shift $(( $# > 2 ? 2 : $# ))
mkdir -p "$OUT"
VARIANTS=("$@")
[ ${#VARIANTS[@]} -eq 0 ] && VARIANTS=("paper:throw_windup_frames=0+throw_follow=0" "default:" "windup10:throw_windup_frames=10" \
  "windup15:throw_windup_frames=15" "no_follow:throw_follow=0")
for v in "${VARIANTS[@]}"; do
  IFS=: read -r name kv <<< "$v"
  args=(); for p in ${kv//+/ }; do args+=(--skill-config "$p"); done
  python -m hot_warp.hop synth --skills throw --clips 100 --test-fraction 0.1 --grasps "$GRASPS" --out "$OUT/$name" \
      --workers 1 "${args[@]}" > /dev/null 2>&1
  echo "$name (${kv:-defaults}): $(python -m hot_warp.eval --open-loop-only --data "$OUT/$name/train" --skills throw --seeds 2 \
      --device cpu --num-envs 90 --json "$OUT/$name.json" 2>&1 | grep -E '^\| open_loop')"
done

#!/usr/bin/env bash
# A/B of the grasp format on Open-Loop Move tracking (CPU, ~6 min on 2 cores): the same 66 held grasps of
# hop/data/grasps_mano_bottle in the current form (finger_q = where the fingers settled, finger_target = the squeezed
# PD targets) and in the pre-session-7 form (finger_q = finger_target = the squeezed targets, keypoints from them).
# Each arm: 600 Move clips (540 train / 60 test, seed 0), then Open-Loop on the 60 test clips x 2 seeds.
# Usage: bash bench/diag/reference_format_ab.sh [OUT_DIR]   (default /tmp/reference_format_ab)
set -eu
OUT=${1:-/tmp/reference_format_ab}
mkdir -p "$OUT"
python - "$OUT" <<'PY'
import sys
from hot_warp.assets.hand_spec import keypoint_positions
from hot_warp.assets.library import load_hand_spec
from hot_warp.hop.grasp_set import GraspSet
g = GraspSet.load("hop/data/grasps_mano_bottle")
g.finger_q[g.held] = g.finger_target[g.held]
g.hand_keypoints[:] = keypoint_positions(load_hand_spec(g.hand), g.wrist_pos, g.wrist_quat, g.finger_q)
g.save(sys.argv[1] + "/grasps_old_form")
PY
for arm in new:hop/data/grasps_mano_bottle old:$OUT/grasps_old_form; do
  name=${arm%%:*}; gs=${arm#*:}
  python -m hot_warp.hop synth --hand mano --object bottle --skills move --clips 600 --grasps "$gs" \
    --out "$OUT/data_$name" --workers 2 2>&1 | tail -1
  echo "== $name form"
  python -m hot_warp.eval --open-loop-only --data "$OUT/data_$name/test" --skills move --seeds 2 --device cpu \
    --num-envs 120 --json "$OUT/eval_$name.json" 2>&1 | grep "^| "
done

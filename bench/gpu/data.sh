#!/usr/bin/env bash
# The Move/Grasp/Place training data of the GPU sessions: 1,001 train + 111 test clips per skill in data/bottle,
# synthesised from the held grasps of GRASPS (default: the embedded grasps hop/data/grasps_mano_bottle, 66 verified 5-contact;
# about 2 minutes, most of it compiling the rest-pose drop; kept if present).
set -u
t0=$(date +%s)
if [ ! -f data/bottle/test/manifest.json ]; then
  python -m hot_warp.hop synth --hand mano --object bottle --skills grasp,move,place --clips ${CLIPS:-3336} \
    --grasps ${GRASPS:-hop/data/grasps_mano_bottle} --out data/bottle --workers 14 --device cuda 2>&1 | tail -2
fi
echo "== data ($(( $(date +%s) - t0 ))s)"

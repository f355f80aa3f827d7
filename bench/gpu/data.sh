#!/usr/bin/env bash
# The Move/Grasp/Place training data of the GPU sessions: 1,001 train + 111 test clips per skill in data/bottle,
# synthesised from the held grasps of GRASPS (default: the embedded grasps hop/data/grasps_mano_bottle, 66 verified 5-contact;
# about 2 minutes, most of it compiling the rest-pose drop; kept if present).
set -u
t0=$(date +%s)
# the bottle's rest poses from the session-6 GPU run (hop synth's cache; its key hashes geometry and drop settings,
# so a changed setting just misses it): skips the drop and its ~80 s compile on a fresh machine
mkdir -p data/bottle && cp -n bench/gpu/rest_poses_bottle_*.npz data/bottle/ 2>/dev/null
if [ ! -f data/bottle/test/manifest.json ]; then
  python -m hot_warp.hop synth --hand mano --object bottle --skills grasp,move,place --clips ${CLIPS:-3336} \
    --grasps ${GRASPS:-hop/data/grasps_mano_bottle} --out data/bottle --workers 14 --device cuda 2>&1 | tail -2
fi
echo "== data ($(( $(date +%s) - t0 ))s)"

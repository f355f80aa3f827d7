#!/usr/bin/env bash
# GPU session: grasps on CUDA (+ hold test) → grasp_synthesis.json record → HOP dataset from the held grasps.
# Usage (after `source /tmp/hot-gpu/env`): bash bench/gpu/data.sh [COUNT] [STEPS] [CLIPS]
set -u
export PYTHONUNBUFFERED=1
COUNT=${1:-4096}; STEPS=${2:-1000}; CLIPS=${3:-2200}
mkdir -p "$OUT/results" data
t0=$(date +%s)
timeout 330 python bench/grasp_bench.py --hand mano --object bottle --device cuda --count "$COUNT" --steps "$STEPS" \
    --out data/grasps_gpu --json "$OUT/results/grasp_synthesis.json" 2>&1 | grep -v "^Module" | tail -25
G=data/grasps_gpu
python -c "import sys; from hot_warp.hop.grasp_set import GraspSet; g=GraspSet.load('$G'); print('held', int(g.held.sum()), 'of', len(g)); sys.exit(0 if g.held.sum() >= 8 else 1)" \
    || G=hop/data/grasps_mano_bottle
echo "== synth from $G ($(( $(date +%s) - t0 ))s)"
timeout 200 python -m hot_warp.hop synth --hand mano --object bottle --skills grasp,move,place --clips "$CLIPS" --grasps "$G" \
    --out data/bottle --workers 14 --device cuda 2>&1 | tail -3
python -m hot_warp.hop stats data/bottle/train 2>&1 | tail -7
cp -r data/grasps_gpu "$OUT/" 2>/dev/null
echo "== done ($(( $(date +%s) - t0 ))s)"

#!/usr/bin/env bash
# GPU session part B: CUDA kernel tests, grasp synthesis throughput (+ hold test), HOP dataset, env throughput.
# Run on the GPU machine after `source /tmp/hot-gpu/env`; results go to $OUT/results (and bench/results there).
set -u
export PYTHONUNBUFFERED=1
mkdir -p "$OUT/results" data
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
t0=$(date +%s)
echo "== kernel tests on CUDA"; timeout 170 python -m pytest -q tests/test_kernels.py -k cuda -p no:cacheprovider 2>&1 | tail -3
echo "== grasp synthesis on CUDA ($(( $(date +%s) - t0 ))s)"
timeout 200 python bench/grasp_bench.py --hand mano --object bottle --device cuda --count ${GRASPS:-1024} --steps ${GSTEPS:-1500} \
    --out data/grasps_gpu --json "$OUT/results/grasp_synthesis.json" 2>&1 | tail -6
G=data/grasps_gpu
python -c "import sys; from hot_warp.hop.grasp_set import GraspSet; g=GraspSet.load('$G'); print('gpu grasps', len(g), 'held', int(g.held.sum())); sys.exit(0 if g.held.sum() >= 4 else 1)" || G=data/grasps_carried
echo "== synth from $G ($(( $(date +%s) - t0 ))s)"
timeout 150 python -m hot_warp.hop synth --hand mano --object bottle --skills grasp,move,place --clips ${CLIPS:-1200} --grasps $G \
    --out data/bottle --workers 14 --device cuda 2>&1 | tail -4
python -m hot_warp.hop stats data/bottle/train 2>&1 | tail -8
cp -r data/grasps_gpu "$OUT/" 2>/dev/null
echo "== env throughput ($(( $(date +%s) - t0 ))s)"
timeout $(( 560 - ($(date +%s) - t0) )) python bench/env_throughput.py --data data/bottle --skill grasp --worlds ${WORLDS:-4096,8192,16384,1024} \
    --steps 50 --json "$OUT/results/env_throughput.json" 2>&1 | grep -v "^Module" | tail -8
echo "== done ($(( $(date +%s) - t0 ))s)"

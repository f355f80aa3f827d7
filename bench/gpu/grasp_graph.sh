#!/usr/bin/env bash
# GPU: the grasp synthesis CUDA-graph check and its throughput A/B. Run after `source /tmp/hot-gpu/env`.
#   1. the CUDA tests of tests/test_grasp_synthesis.py (torch FK on CUDA; graph replay = eager chain)
#   2. bench/grasp_bench.py at GRASPS (default 4096) candidates x GSTEPS (1000) steps, 5 contacts, no hold test
#      (no Warp compile): first with the step replayed as a CUDA graph, then eagerly (--no-cuda-graph) in the same
#      call (EAGER_STEPS steps, default GSTEPS: fewer keep a short call short; compare candidates/s per step then),
#      records appended to $OUT/results/grasp_synthesis.json (+ .md)
set -u
export PYTHONUNBUFFERED=1
mkdir -p "$OUT/results"
[ -f "$OUT/results/grasp_synthesis.json" ] || cp bench/results/grasp_synthesis.json "$OUT/results/"
t0=$(date +%s)
timeout ${TLIMIT:-120} python -m pytest -q tests/test_grasp_synthesis.py -k cuda -p no:cacheprovider -rf 2>&1 | tail -4
for g in "" --no-cuda-graph; do
  steps=${GSTEPS:-1000}; [ -n "$g" ] && steps=${EAGER_STEPS:-$steps}
  echo "== grasp_bench ${g:-(CUDA graph)} ($(( $(date +%s) - t0 ))s)"
  timeout ${BLIMIT:-150} python bench/grasp_bench.py --hand mano --object bottle --device cuda --warmup --contacts 5 --skip-filter \
    --count ${GRASPS:-4096} --steps $steps $g --json "$OUT/results/grasp_synthesis.json" 2>&1 | grep -v "^Module" \
    | grep -E "warn|Warn|Error|error|\"(device|candidates_per_s|synthesis_s|warmup_s|valid_thresholds|cuda_graph)\"" | cut -c1-400 | tail -9
done
echo "== done ($(( $(date +%s) - t0 ))s)"

#!/usr/bin/env bash
# GPU session part A: the CUDA variants of the kernel and env tests, then the kernel microbenchmarks, a grasp
# synthesis throughput record and env throughput for every hand. Run after `source /tmp/hot-gpu/env`; results go
# to $OUT/results.
# Usage: bash bench/gpu/session_a.sh tests|data|grasp|kernels|env [...]  (modes run in the order given)
#   data: the training clips of bench/gpu/train.sh (bench/gpu/data.sh)
#   grasp: bench/grasp_bench.py --verify with GRASPS candidates (1024), GSTEPS steps (1000) and GFLAGS (e.g.
#        "--seed 1 --gate-threshold contact_distance=0.003 --gate-threshold fc_residual=3", docs/experiments/grasp-synthesis-rate.md);
#        GVARIANTS: one run per '|'-separated item of extra flags (see the grasp mode below)
#   env: Grasp clips for mano, allegro, shadow from their embedded grasp sets (data/env_HAND, kept if present),
#        then bench/env_throughput.py per hand at 1024..16384 worlds -> $OUT/results/env_throughput.json (+ .md)
set -u
export PYTHONUNBUFFERED=1
mkdir -p "$OUT/results"
# start from the committed records so that new ones are appended/merged and the copied-back files replace them whole
for f in grasp_synthesis kernels env_throughput; do
  [ -f "$OUT/results/$f.json" ] || cp "bench/results/$f.json" "$OUT/results/" 2>/dev/null
done
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
t0=$(date +%s)
for mode in "${@:-tests}"; do
case "$mode" in
data)
  bash bench/gpu/data.sh ;;
tests)
  echo "== kernel, env and grasp-synthesis tests on CUDA"
  timeout 330 python -m pytest -q tests/test_kernels.py tests/test_env.py tests/test_grasp_synthesis.py tests/test_train_throughput.py tests/test_multi_object.py tests/test_observation_modes.py -k cuda -p no:cacheprovider -rf 2>&1 \
    | tee "$OUT/results/cuda_tests.txt" | tail -8 ;;
kernels)
  # one world count per call (records merge into the JSON), so a timeout keeps what finished; only the first
  # compiles in a cold Warp cache (compile_s is measured there)
  cold=--cold-cache
  for w in ${KWORLDS:-16384 65536 4096 1024}; do
    echo "== kernel microbenchmarks, $w worlds ($(( $(date +%s) - t0 ))s)"
    timeout $(( 570 - ($(date +%s) - t0) )) python bench/run.py --device cuda --worlds $w $cold \
      --json "$OUT/results/kernels.json" 2>&1 | grep -v "^Module" | tail -9
    cold=--no-cold-cache
  done
  ;;  # kernels.md and kernels.png are written beside the JSON
grasp)
  # GVARIANTS: '|'-separated extra flags, one run each after GFLAGS, in one call (the first run's warm-up compiles,
  # the others find the cache warm), e.g. GVARIANTS="|--energy-backend torch" for the A/B of the energy's Warp kernels
  IFS='|' read -r -a variants <<< "${GVARIANTS:-}"
  [ ${#variants[@]} -eq 0 ] && variants=("")
  for v in "${variants[@]}"; do
    echo "== grasp synthesis throughput ${GFLAGS:-} $v ($(( $(date +%s) - t0 ))s)"
    timeout $(( 570 - ($(date +%s) - t0) )) python bench/grasp_bench.py --hand mano --object bottle --device cuda --warmup --contacts ${GCONTACTS:-5} --verify \
      --count ${GRASPS:-1024} --steps ${GSTEPS:-1000} ${GFLAGS:-} $v --out /tmp/grasps_gpu --json "$OUT/results/grasp_synthesis.json" 2>&1 \
      | grep -v "^Module" | tail -30
  done
  cp -r /tmp/grasps_gpu "$OUT/" 2>/dev/null ;;  # the last run's set
env)
  # EHANDS, EWORLDS, ELIMIT (seconds of the call to use) shorten it for a call with little device time left; the
  # committed bench/gpu/rest_poses_bottle_*.npz skips the rest-pose drop (the cache key ignores the hand)
  for hand in ${EHANDS:-mano allegro shadow}; do
    [ -f "data/env_$hand/train/manifest.json" ] && continue
    mkdir -p "data/env_$hand" && cp -n bench/gpu/rest_poses_bottle_*.npz "data/env_$hand/" 2>/dev/null
    echo "== Grasp clips for $hand ($(( $(date +%s) - t0 ))s)"
    timeout $(( ${ELIMIT:-560} - ($(date +%s) - t0) )) python -m hot_warp.hop synth --hand $hand --object bottle --skills grasp \
      --clips 200 --grasps hop/data/grasps_${hand}_bottle --out data/env_$hand --workers 14 --device cuda 2>&1 | tail -2
  done
  for hand in ${EHANDS:-mano allegro shadow}; do
    left=$(( ${ELIMIT:-560} - ($(date +%s) - t0) ))
    [ $left -lt 20 ] && { echo "== env throughput, $hand: skipped (${left}s left)"; continue; }
    echo "== env throughput, $hand ($(( $(date +%s) - t0 ))s)"
    timeout $(( ${ELIMIT:-560} - ($(date +%s) - t0) )) python bench/env_throughput.py --data data/env_$hand --skill grasp \
      --worlds ${EWORLDS:-1024,4096,8192,16384} --steps 50 --device cuda --json "$OUT/results/env_throughput.json" 2>&1 \
      | grep -v "^Module" | cut -c1-400 | tail -5
  done
  cat "$OUT/results/env_throughput.md" 2>/dev/null ;;
esac
done
echo "== done ($(( $(date +%s) - t0 ))s)"

#!/usr/bin/env bash
# GPU session: the training-throughput record (bench/train_throughput.py) on data.sh's clips, written to $OUT as it goes.
# Usage: [WORLDS=8192,4096,16384] [VARIANTS=hot,hot_graph,rsl_rl] [CONCURRENT=1,2,3,4] [CWORLDS=8192] bash bench/gpu/throughput.sh
set -u
export PYTHONUNBUFFERED=1
t0=$(date +%s)
bash bench/gpu/data.sh
OUTF=${OUT:-/tmp}/train_throughput
[ -f bench/results/train_throughput.json ] && cp bench/results/train_throughput.json "$OUTF.json"
if [ -n "${WORLDS-8192,4096,16384}" ]; then
  python bench/train_throughput.py --data data/bottle --skill grasp --device cuda --worlds "${WORLDS:-8192,4096,16384}" \
    --variants "${VARIANTS:-hot,hot_graph,rsl_rl}" --iterations ${ITERS:-5} --out "$OUTF" ${PROFILE:+--profile $OUT/prof} 2>&1 | grep -E "^\[train_throughput|rror|Traceback" 
fi
if [ -n "${CONCURRENT:-}" ]; then
  python bench/train_throughput.py --data data/bottle --skill grasp --device cuda --worlds "${CWORLDS:-8192}" \
    --concurrent "$CONCURRENT" --iterations ${CITERS:-8} --out "$OUTF" 2>&1 | grep -E "^\[train_throughput|rror|Traceback"
fi
cat "$OUTF.md" 2>/dev/null | tail -30
echo "== done ($(( $(date +%s) - t0 ))s)"

#!/usr/bin/env bash
# GPU session: train (or resume) one teacher for MINUTES, evaluate, and copy back what fits through the device
# tool (eval tables, train summary, TensorBoard events as one tarball, the newest checkpoint compressed).
# Usage: bash bench/gpu/train.sh SKILL MINUTES [extra hot_warp.train flags]
set -u
export PYTHONUNBUFFERED=1
SKILL=$1; MIN=$2; shift 2
RUN=runs/${SKILL}_teacher
t0=$(date +%s)
bash bench/gpu/data.sh
if [ -f "$RUN/config.json" ]; then
  ARGS=(--resume "$RUN")
else
  ARGS=(--data data/bottle --skills "$SKILL" --device cuda --preset gpu --runs runs --run-name "${SKILL}_teacher" "$@")
fi
# stop in time to copy the results back inside the device tool's 600 s per call
timeout $(( ${CALL_LIMIT:-575} - ($(date +%s) - t0) )) python -m hot_warp.train "${ARGS[@]}" --max-minutes "$MIN" --max-iterations 100000 \
    --save-interval 50 --eval-seeds 2 2>&1 | grep -E "^\[hot_warp|^\| " | grep -v "warmstart\] [2-7]/" | tail -14
mkdir -p "$OUT/$SKILL"
if [ -n "${EVAL_WARM:-}" ] && [ -f "$RUN/model_0.pt" ] && [ ! -f "$RUN/eval_warmstart.json" ]; then
  # the warm-started actor alone (model_0: the first iterations train only the critic), same test clips and seeds
  timeout $(( ${CALL_LIMIT:-575} + 15 - ($(date +%s) - t0) )) python -m hot_warp.eval --checkpoint "$RUN/model_0.pt" \
    --data data/bottle/test --skills "$SKILL" --seeds 2 --json "$RUN/eval_warmstart.json" 2>&1 | grep -E "^\| "
  cp "$RUN"/eval_warmstart.* "$OUT/$SKILL/" 2>/dev/null
fi
cp "$RUN"/eval.json "$RUN"/eval.md "$RUN"/config.json "$RUN"/train_summary.json "$RUN"/warm_start.json "$OUT/$SKILL/" 2>/dev/null
tar czf "$OUT/$SKILL/events.tgz" "$RUN"/events.* 2>/dev/null
CK=$(ls -t "$RUN"/model_*.pt 2>/dev/null | head -1)
[ -n "$CK" ] && python -c "
import sys, torch; s = torch.load('$CK', weights_only=False)
torch.save({k: v for k, v in s.items() if k != 'optimizer_state_dict'}, '$OUT/$SKILL/' + '$CK'.rsplit('/', 1)[-1])"
ls -la "$OUT/$SKILL"; echo "== done ($(( $(date +%s) - t0 ))s)"

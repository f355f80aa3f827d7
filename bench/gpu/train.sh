#!/usr/bin/env bash
# GPU session: train (or resume) one teacher for MINUTES, evaluate, and copy back what fits through the device
# tool (eval tables, train summary, TensorBoard events as one tarball, the newest checkpoint compressed).
# The run itself comes back as run.tar.part* (bench/gpu/run_parts.sh: config, newest checkpoint with the optimizer
# state, events) so that a fresh machine can resume it: unpack it into .gpu/resume/NAME here and carry
# [".gpu/resume"] with the next train call; runs/NAME is restored from there when missing. PARTS=0: the old set
# (config, events.tgz, the checkpoint without optimizer state) instead.
# Usage: [TAG=name] [PARTS=0] bash bench/gpu/train.sh SKILL MINUTES [extra hot_warp.train flags]
# TAG names a variant: its run folder is runs/SKILL_teacher_TAG and its files come back under $OUT/SKILL_TAG
# (e.g. TAG=res bash bench/gpu/train.sh move 6 --residual-to-reference)
# Rotate trains on its own set (data.sh with DATA=data/bottle_rotate SKILLS=rotate CLIPS=1112: 1,001 train + 111 test);
# REFINE=1 trains and evaluates on its refined copy (REFINED, default data/bottle_rotate_refined: python -m
# hot_warp.refine on the GPU with REFINE_FLAGS; e.g. REFINE=1 REFINED=data/bottle_rotate_rsi
# REFINE_FLAGS="--restart-weight 1" TAG=rsi bash bench/gpu/train.sh rotate 7).
# Several objects: DATA names one dataset per object, space-separated, and one policy trains over them all
# (hot_warp.train --data A B; each eval record per object), e.g. DATA="data/objects/bottle data/objects/box"
# TAG=bb bash bench/gpu/train.sh grasp 7; each must exist (bench/gpu/objects.sh makes DATA/<obj>; data.sh only data/bottle).
set -u
export PYTHONUNBUFFERED=1
SKILL=$1; MIN=$2; shift 2
NAME=${SKILL}_teacher${TAG:+_$TAG}
# EVAL_WARM returns four more files: with the parts (2-3 of them for the gpu preset's ~30 MB checkpoint) that is more
# than the device tool's 8, so it keeps the old set unless PARTS is given
[ -n "${EVAL_WARM:-}" ] && PARTS=${PARTS:-0}
RUN=runs/$NAME
t0=$(date +%s)
if [ "$SKILL" = rotate ]; then
  export DATA=${DATA:-data/bottle_rotate} SKILLS=${SKILLS:-rotate} CLIPS=${CLIPS:-1112}
fi
export DATA=${DATA:-data/bottle}
read -ra DATAS <<< "$DATA"
if [ ${#DATAS[@]} -gt 1 ]; then
  for d in "${DATAS[@]}"; do
    [ "$d" = data/bottle ] && DATA=$d bash bench/gpu/data.sh
    [ -f "$d/test/manifest.json" ] || { echo "== $d: no dataset (bench/gpu/objects.sh makes data/objects/<obj>)"; exit 1; }
  done
  EVAL_DATA=("${DATAS[@]}")  # hot_warp.eval reads each one's test/
else
  bash bench/gpu/data.sh
  [ -n "${REFINE:-}" ] && DATA=${REFINED:-${DATA}_refined} && DATAS=("$DATA")
  EVAL_DATA=("$DATA/test")
fi
if [ ! -f "$RUN/config.json" ] && [ -f ".gpu/resume/$NAME/config.json" ]; then
  mkdir -p "$RUN" && cp .gpu/resume/"$NAME"/* "$RUN/" && echo "== restored $RUN from .gpu/resume/$NAME: $(ls "$RUN" | tr '\n' ' ')"
fi
if [ -f "$RUN/config.json" ]; then
  ARGS=(--resume "$RUN" --data "${DATAS[@]}")  # the same clips (data.sh is deterministic), wherever the run was made
else
  ARGS=(--data "${DATAS[@]}" --skills "$SKILL" --device cuda --preset gpu --runs runs --run-name "$NAME" "$@")
fi
# stop in time to evaluate and copy the results back inside the device tool's 600 s per call: SIGTERM (timeout)
# makes hot_warp.train save the last finished iteration and skip its own evaluation, which then runs here
# NO_EVAL=1: no evaluation here (the stripped checkpoints come back, model_0 included, for a CPU eval), all the
# call's time but the copy-back goes to PPO
if [ -n "${NO_EVAL:-}" ]; then EVAL_S=${EVAL_S:-25}; else EVAL_S=${EVAL_S:-90}; fi
timeout $(( ${CALL_LIMIT:-575} - EVAL_S - ($(date +%s) - t0) )) python -m hot_warp.train "${ARGS[@]}" --max-minutes "$MIN" --max-iterations 100000 \
    --save-interval 50 --eval-seeds 2 2>&1 | grep -E "^\[hot_warp|^\| " | grep -v "warmstart\] [2-7]/" | tail -14
DEST=$OUT/$SKILL${TAG:+_$TAG}
mkdir -p "$DEST"
CK=$(ls -t "$RUN"/model_*.pt 2>/dev/null | head -1)
if [ -z "${NO_EVAL:-}" ] && [ -n "$CK" ] && { [ ! -f "$RUN/eval.json" ] || [ "$RUN/eval.json" -ot "$CK" ]; }; then
  echo "== eval of $CK ($(( $(date +%s) - t0 ))s)"
  timeout $(( ${CALL_LIMIT:-575} + 10 - ($(date +%s) - t0) )) python -m hot_warp.eval --checkpoint "$CK" \
    --data "${EVAL_DATA[@]}" --skills "$SKILL" --seeds 2 --json "$RUN/eval.json" 2>&1 | grep -E "^\| "
fi
if [ -z "${NO_EVAL:-}" ] && [ -n "${EVAL_WARM:-}" ] && [ -f "$RUN/model_0.pt" ] && [ ! -f "$RUN/eval_warmstart.json" ]; then
  # the warm-started actor alone (model_0: the first iterations train only the critic), same test clips and seeds
  timeout $(( ${CALL_LIMIT:-575} + 15 - ($(date +%s) - t0) )) python -m hot_warp.eval --checkpoint "$RUN/model_0.pt" \
    --data "${EVAL_DATA[@]}" --skills "$SKILL" --seeds 2 --json "$RUN/eval_warmstart.json" 2>&1 | grep -E "^\| "
  cp "$RUN"/eval_warmstart.* "$DEST/" 2>/dev/null
fi
cp "$RUN"/eval.json "$RUN"/eval.md "$RUN"/train_summary.json "$RUN"/warm_start.json "$DEST/" 2>/dev/null
if [ "${PARTS:-1}" != 0 ]; then
  bash bench/gpu/run_parts.sh pack "$RUN" "$DEST"
else
  cp "$RUN"/config.json "$DEST/" 2>/dev/null
  tar czf "$DEST/events.tgz" "$RUN"/events.* 2>/dev/null
fi
# NO_EVAL: the test clips too (~3 MB), so that the CPU eval runs on exactly these
[ -n "${NO_EVAL:-}" ] && [ ! -f "$OUT/test.tgz" ] && tar czf "$OUT/test.tgz" "${DATAS[@]/%//test}" "$DATA"/*.npz 2>/dev/null
# the newest checkpoint (with PARTS=0; the parts hold it otherwise) and, with EVAL_WARM or NO_EVAL, the warm-started
# model_0, without optimizer state, for CPU evals here
CK=$(ls -t "$RUN"/model_*.pt 2>/dev/null | head -1)
[ "${PARTS:-1}" != 0 ] && CK=
for c in $CK ${EVAL_WARM:+$RUN/model_0.pt} ${NO_EVAL:+$RUN/model_0.pt}; do
  [ -f "$c" ] && python -c "
import sys, torch; s = torch.load('$c', weights_only=False)
torch.save({k: v for k, v in s.items() if k != 'optimizer_state_dict'}, '$DEST/' + '$c'.rsplit('/', 1)[-1])"
done
ls -la "$DEST"; echo "== done ($(( $(date +%s) - t0 ))s)"

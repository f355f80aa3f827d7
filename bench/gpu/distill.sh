#!/usr/bin/env bash
# GPU session: distil one student from teacher runs inside one call (python -m hot_warp.distill), evaluate it beside
# its teachers and Open-Loop, and return the tables, the run record, its TensorBoard events and the student's actor.
# The teachers travel as small folders (config + actor weights, ~5 MB each): here `python bench/gpu/pack_teachers.py
# runs/grasp_teacher_s23 runs/move_teacher_s23 runs/place_teacher_s24 --out .gpu/teachers`, then (after the p1 and p2
# stage calls) a call with carry [".gpu/teachers"]: `source /tmp/hot-gpu/env && bash bench/gpu/distill.sh`.
# Usage: [TEACHERS="dir ..."] [RUNS=runs/distill] [DEVICE=cuda] [STAGE1=50] [STAGE2=250] [CALL_LIMIT=575] [BUILD_S=60] [EVAL_S=120] [DISTILL_FLAGS=...]
#        bash bench/gpu/distill.sh
# A second call resumes (hot_warp.distill --resume): the run left in RUNS on a warm machine, or on a fresh one
# the run carried as .gpu/resume/<run name>/ (here: `bash bench/gpu/run_parts.sh unpack FILES_AT/distill/run.tar
# .gpu/resume/<run name>`, then carry [".gpu/teachers", ".gpu/resume"]). STAGE1/STAGE2 then come from the run.
# DISTILL_FLAGS=--ev-threshold=0.6 on a resume turns RL on in a run that ran DAgger only (--ev-threshold=2).
# The training budget is what the call has left after data.sh, minus BUILD_S for the env build and EVAL_S for the
# evaluation; `timeout` backs it up (SIGTERM stops at an iteration boundary and saves it, 30 s later it kills).
set -u
export PYTHONUNBUFFERED=1
t0=$(date +%s)
export DATA=${DATA:-data/bottle}
bash bench/gpu/data.sh
TEACHERS=${TEACHERS:-$(ls -d .gpu/teachers/*/ 2>/dev/null | tr '\n' ' ')}
[ -n "$TEACHERS" ] || { echo "error: no teacher folders (carry .gpu/teachers or set TEACHERS)"; exit 2; }
# resume: the run left on this (warm) machine, else one carried in .gpu/resume/distill-*/ (bench/gpu/run_parts.sh
# unpack of an earlier call's distill/run.tar), else a new run
RUNS=${RUNS:-runs/distill}  # another RUNS starts (or resumes) another run, e.g. the other arm of an A/B
mkdir -p "$RUNS"
CARRIED=$(ls -d .gpu/resume/distill-*/ 2>/dev/null | tail -1)
if [ -n "$CARRIED" ] && [ -z "$(ls -d "$RUNS"/distill-* 2>/dev/null)" ]; then
  cp -r "${CARRIED%/}" "$RUNS"/ && echo "== restored $RUNS/$(basename "$CARRIED") from $CARRIED"
fi
PREV=$(ls -d "$RUNS"/distill-* 2>/dev/null | tail -1)
if [ -n "$PREV" ]; then
  RESUME=(--resume "$PREV")
  echo "== resuming $PREV"
else
  RESUME=(--stage1-iters ${STAGE1:-50} --stage2-iters ${STAGE2:-250})
fi
LIMIT=${CALL_LIMIT:-575}
left=$(( LIMIT - ($(date +%s) - t0) - ${BUILD_S:-60} - ${EVAL_S:-120} ))
[ "$left" -gt 30 ] || { echo "error: $left s left for training"; exit 2; }
MIN=$(python -c "print(round($left / 60, 2))")
echo "== distill from $TEACHERS for $MIN min ($(( $(date +%s) - t0 ))s)"
timeout -k 30 $(( LIMIT - 20 - ($(date +%s) - t0) )) python -m hot_warp.distill --teachers $TEACHERS --data "$DATA" --device ${DEVICE:-cuda} \
  --max-iterations 100000 "${RESUME[@]}" --max-minutes "$MIN" --runs "$RUNS" \
  ${DISTILL_FLAGS:-} 2>&1 | grep -E "^\[hot_warp|^\| |^error" | tail -20
RUN=$(ls -d "$RUNS"/distill-* 2>/dev/null | tail -1)
[ -n "$RUN" ] || { echo "error: no distillation run"; exit 1; }
DEST=$OUT/distill
mkdir -p "$DEST"
cp "$RUN"/eval.json "$RUN"/eval.md "$RUN"/train_summary.json "$RUN"/config.json "$DEST/" 2>/dev/null
tar czf "$DEST/events.tgz" "$RUN"/events.* 2>/dev/null
python bench/gpu/pack_teachers.py "$RUN" --out "$DEST/student" 2>&1 | tail -1
# one file: the device tool does not return folders this deep
(cd "$DEST" && tar cf student.tar student && rm -r student)
# the run for a resume on a fresh machine (config, newest checkpoint with optimizer state, events)
bash bench/gpu/run_parts.sh pack "$RUN" "$DEST"
ls -la "$DEST"; echo "== done ($(( $(date +%s) - t0 ))s)"

#!/usr/bin/env bash
# GPU session: several teachers trained side by side on one GPU in one call (one process each, one skill each, all on
# the same datasets), then each evaluated against Open-Loop, and each returned as one gzipped tarball
# $PACK/teacher_NAME.tgz (PACK defaults to $OUT; NAME = SKILL[_TAG][_ARM]; eval tables, train summary, config, events,
# log, the newest checkpoint without optimizer state: ~9.7 MB, so six fit the device tool's 64 MiB: with more runs,
# PACK=/tmp/packs and copy six to $OUT, the rest in the next call). A validating run (the gpu preset holds 12 clips of
# each skill out and checks the policy on them every 50 iterations: hot_warp.train RunValidation) is evaluated at its
# best.pt, the run's result so far, and also returns $PACK/teacher_NAME_val.tgz (start.pt and best.pt as actors, ~5 MB
# each, best.pt left out while it is the start; best.json, validation_curve.jsonl): the device tool brings back 8
# files, 64 MiB in all, so at most four runs a call (four whose best.pt is a check may overrun the total).
# A second call on the warm machine resumes every run left in runs/ (optimizer state included), or one carried in
# .gpu/resume/<SKILL>_teacher[...]/ (both tarballs unpacked there).
# Usage: [DATA="D1 [D2 ...]"] [TAG=name] [CALL_LIMIT=575] [EVAL_S=130 (0: no eval, the runs go on training)] [DEVICE=cuda]
#        [PRESET=gpu] [CLIPS=1112·n] [PACK=$OUT] [ARM_<arm>="flags"] bash bench/gpu/teachers.sh MINUTES RUN [RUN ...] [-- FLAGS]
# RUN is SKILL or SKILL/ARM: an arm is a second run of a skill with the flags of the environment variable ARM_<arm>
# added to FLAGS (an ablation beside its full run), e.g.
#   bash bench/gpu/teachers.sh 6 rotate throw catch regrasp -- --cuda-graph-update
#   ARM_nocontact="--reward-off contact" ARM_noaug=--no-augmentation bash bench/gpu/teachers.sh 8 grasp grasp/nocontact grasp/noaug
# DATA: one dataset (default data/bottle_hard: made by data.sh from the embedded bottle grasps if missing, 1,001 train +
# 111 test clips per skill), or several, space-separated, one per object: one policy per run over all of them (the
# multi-object env: hot_warp.train --data D1 D2 ...; the eval per object). Several must exist already
# (bench/gpu/objects.sh makes data/objects/<obj>, e.g. OBJECTS=bottle,box,hammer,sword
# GFLAGS="--skills grasp,place,move,rotate,throw,catch,regrasp").
# Concurrent runs share the GPU: four at 8,192 worlds gave 319k env-steps/s together against 302k for one alone
# (H200, bench/results/train_throughput.md), so four teachers in one call cost what four sequential ones would,
# minus three env builds, evals and copy-backs.
set -u
export PYTHONUNBUFFERED=1
MIN=$1; shift
RUNS=()
while [ $# -gt 0 ] && [ "$1" != -- ]; do RUNS+=("$1"); shift; done
[ "${1:-}" = -- ] && shift
[ ${#RUNS[@]} -gt 0 ] || { echo "usage: teachers.sh MINUTES SKILL[/ARM] [SKILL[/ARM] ...] [-- FLAGS]"; exit 2; }
t0=$(date +%s)
DATA=${DATA:-data/bottle_hard}
read -ra DATAS <<< "$DATA"
SKILLS=()
for r in "${RUNS[@]}"; do
  s=${r%%/*}; arm=${r#*/}
  if [ "$arm" != "$r" ]; then
    v=ARM_$arm
    [ -n "${!v+x}" ] || { echo "teachers.sh: run $r names arm '$arm' but ARM_$arm is not set"; exit 2; }
  fi
  [[ " ${SKILLS[*]} " == *" $s "* ]] || SKILLS+=("$s")
done
if [ ${#DATAS[@]} -eq 1 ]; then
  LIST=$(IFS=,; echo "${SKILLS[*]}")
  # env, not prefix assignments: a prefix SKILLS=... would shadow the SKILLS array, which bash's set -u then reports unbound
  env DATA="${DATAS[0]}" SKILLS="$LIST" CLIPS="${CLIPS:-$(( 1112 * ${#SKILLS[@]} ))}" bash bench/gpu/data.sh
else
  for d in "${DATAS[@]}"; do
    [ -f "$d/train/manifest.json" ] && [ -f "$d/test/manifest.json" ] || {
      echo "teachers.sh: dataset $d is missing (several datasets are not made here: bench/gpu/objects.sh makes them)"; exit 2; }
  done
fi
EVAL_S=${EVAL_S:-130}
LIMIT=$(( ${CALL_LIMIT:-575} - EVAL_S - 25 - ($(date +%s) - t0) ))
PACK=${PACK:-$OUT}
mkdir -p runs "$OUT" "$PACK"
run_name() {  # SKILL[/ARM] -> SKILL_teacher[_TAG][_ARM]
  local s=${1%%/*} arm=${1#*/}
  [ "$arm" = "$1" ] && arm=
  echo "${s}_teacher${TAG:+_$TAG}${arm:+_$arm}"
}
newest() { ls "$1"/model_*.pt 2>/dev/null | sed 's/.*model_\([0-9]*\)\.pt$/\1 &/' | sort -n | tail -1 | cut -d' ' -f2; }
RUNTIME=()  # the flags of "$@" that a resume takes (hot_warp.train.RUNTIME_FLAGS); the rest are in the run's config.json
for a in "$@"; do case "$a" in --cuda-graph-update|--no-cuda-graph-update|--cuda-graph-act|--no-cuda-graph-act|--loop=*) RUNTIME+=("$a") ;; esac; done
for r in "${RUNS[@]}"; do
  s=${r%%/*}; arm=${r#*/}; NAME=$(run_name "$r"); RUN=runs/$NAME
  ARMFLAGS=()
  if [ "$arm" != "$r" ]; then v=ARM_$arm; read -ra ARMFLAGS <<< "${!v}"; fi
  if [ ! -f "$RUN/config.json" ] && [ -f ".gpu/resume/$NAME/config.json" ]; then
    mkdir -p "$RUN" && cp .gpu/resume/"$NAME"/* "$RUN/"
  fi
  if [ -f "$RUN/config.json" ]; then
    ARGS=(--resume "$RUN" --data "${DATAS[@]}" "${RUNTIME[@]}")  # the arm's flags are in the run's config.json
  else
    ARGS=(--data "${DATAS[@]}" --skills "$s" --device "${DEVICE:-cuda}" --preset "${PRESET:-gpu}" --runs runs --run-name "$NAME"
          "$@" "${ARMFLAGS[@]}")
  fi
  echo "== $NAME: ${ARGS[*]} (${LIMIT}s)"
  timeout "$LIMIT" python -m hot_warp.train "${ARGS[@]}" --max-minutes "$MIN" --max-iterations 100000 \
    --save-interval 50 --no-eval > "$RUN.log" 2>&1 &
  sleep 2
done
wait
echo "== trained ($(( $(date +%s) - t0 ))s)"
for r in "${RUNS[@]}"; do
  s=${r%%/*}; NAME=$(run_name "$r"); RUN=runs/$NAME
  grep -E "^\[hot_warp|^error" "$RUN.log" | grep -v "warmstart\] [2-7]/" | tail -4
  [ "$EVAL_S" = 0 ] && continue
  CK=$(newest "$RUN")
  [ -n "$CK" ] || { echo "== $NAME: no checkpoint"; grep -E "rror|Traceback" "$RUN.log" | tail -3; continue; }
  if [ -f "$RUN/best.pt" ]; then  # a validating run's result so far (hot_warp.train RunValidation)
    CK=$RUN/best.pt; echo "== $NAME: evaluating best.pt (its eval.md names the check it is)"
  fi
  timeout $(( ${CALL_LIMIT:-575} - 20 - ($(date +%s) - t0) )) python -m hot_warp.eval --checkpoint "$CK" \
    --data "${DATAS[@]/%//test}" --skills "$s" --seeds 2 --json "$RUN/eval.json" > "$RUN.eval.log" 2>&1 &
done
wait
echo "== evaluated ($(( $(date +%s) - t0 ))s)"
for r in "${RUNS[@]}"; do grep -E "^\| " "runs/$(run_name "$r").eval.log" 2>/dev/null; done
pack() {  # one run's tarballs (the runs pack side by side: ~12 s for four, not ~50 s one after the other)
  local r=$1 NAME RUN D CK V
  NAME=$(run_name "$r"); RUN=runs/$NAME; D=/tmp/teacher_pack/$NAME
  CK=$(newest "$RUN")
  [ -n "$CK" ] || return 0
  rm -rf "$D" && mkdir -p "$D"
  cp "$RUN"/eval.json "$RUN"/eval.md "$RUN"/train_summary.json "$RUN"/config.json "$RUN"/events.* "$RUN.log" "$D/" 2>/dev/null
  python -c "
import torch; s = torch.load('$CK', weights_only=False, map_location='cpu')
torch.save({k: v for k, v in s.items() if k != 'optimizer_state_dict'}, '$D/' + '$CK'.rsplit('/', 1)[-1])"
  tar czf "$PACK/teacher_${NAME%%_teacher*}${NAME#*_teacher}.tgz" -C /tmp/teacher_pack "$NAME"
  if [ -f "$RUN/start.pt" ]; then  # a validating run: its start and result (actors only, ~5 MB each) and its checks
    V=/tmp/teacher_pack_val/$NAME; rm -rf "$V" && mkdir -p "$V"
    cp "$RUN"/best.json "$RUN"/validation_curve.jsonl "$V/" 2>/dev/null
    python -c "
import json, os, torch
best = json.load(open('$RUN/best.json')) if os.path.exists('$RUN/best.json') else {}
for name in ('start.pt', 'best.pt'):
    if name == 'best.pt' and best.get('iteration') == 'start':
        continue  # the start itself (best.json says so): four runs' files then fit the call's return
    if os.path.exists('$RUN/' + name):
        s = torch.load('$RUN/' + name, weights_only=False, map_location='cpu')
        torch.save({k: s[k] for k in ('actor_state_dict', 'iter')}, '$V/' + name)"
    tar czf "$PACK/teacher_${NAME%%_teacher*}${NAME#*_teacher}_val.tgz" -C /tmp/teacher_pack_val "$NAME"
  fi
}
for r in "${RUNS[@]}"; do pack "$r" & done
wait
ls -la "$PACK"; echo "== done ($(( $(date +%s) - t0 ))s)"

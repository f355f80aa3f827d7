#!/usr/bin/env bash
# GPU session: several teachers trained side by side on one GPU in one call (one process each, one skill each, all on
# one dataset), then each evaluated against Open-Loop, and each returned as one tarball $OUT/teacher_SKILL.tar (eval
# tables, train summary, config, events, the newest checkpoint without optimizer state: ~10 MB, so four fit the device
# tool's 64 MiB). A second call on the warm machine resumes every run left in runs/ (optimizer state included).
# Usage: [DATA=data/bottle_hard] [TAG=name] [CALL_LIMIT=575] [EVAL_S=130 (0: no eval, the runs go on training)] [DEVICE=cuda] [PRESET=gpu] [CLIPS=1112·n] bash bench/gpu/teachers.sh MINUTES SKILL [SKILL ...] [-- FLAGS]
# e.g. bash bench/gpu/teachers.sh 6 rotate throw catch regrasp -- --cuda-graph-update
# The dataset (1,001 train + 111 test clips per skill from the embedded held grasps) is made by data.sh if missing.
# Concurrent runs share the GPU: four at 8,192 worlds gave 319k env-steps/s together against 302k for one alone
# (H200, bench/results/train_throughput.md), so four teachers in one call cost what four sequential ones would,
# minus three env builds, evals and copy-backs.
set -u
export PYTHONUNBUFFERED=1
MIN=$1; shift
SKILLS=()
while [ $# -gt 0 ] && [ "$1" != -- ]; do SKILLS+=("$1"); shift; done
[ "${1:-}" = -- ] && shift
[ ${#SKILLS[@]} -gt 0 ] || { echo "usage: teachers.sh MINUTES SKILL [SKILL ...] [-- FLAGS]"; exit 2; }
t0=$(date +%s)
DATA=${DATA:-data/bottle_hard}
LIST=$(IFS=,; echo "${SKILLS[*]}")
N=${#SKILLS[@]}
# env, not prefix assignments: a prefix SKILLS=... shadows the SKILLS array, which bash's set -u then reports unbound
env DATA="$DATA" SKILLS="$LIST" CLIPS="${CLIPS:-$(( 1112 * N ))}" bash bench/gpu/data.sh
EVAL_S=${EVAL_S:-130}
LIMIT=$(( ${CALL_LIMIT:-575} - EVAL_S - 25 - ($(date +%s) - t0) ))
mkdir -p runs "$OUT"
for s in "${SKILLS[@]}"; do
  NAME=${s}_teacher${TAG:+_$TAG}; RUN=runs/$NAME
  if [ ! -f "$RUN/config.json" ] && [ -f ".gpu/resume/$NAME/config.json" ]; then
    mkdir -p "$RUN" && cp .gpu/resume/"$NAME"/* "$RUN/"
  fi
  if [ -f "$RUN/config.json" ]; then
    ARGS=(--resume "$RUN" --data "$DATA")
  else
    ARGS=(--data "$DATA" --skills "$s" --device "${DEVICE:-cuda}" --preset "${PRESET:-gpu}" --runs runs --run-name "$NAME" "$@")
  fi
  echo "== $s: ${ARGS[*]} (${LIMIT}s)"
  timeout "$LIMIT" python -m hot_warp.train "${ARGS[@]}" --max-minutes "$MIN" --max-iterations 100000 \
    --save-interval 50 --no-eval > "$RUN.log" 2>&1 &
  sleep 2
done
wait
echo "== trained ($(( $(date +%s) - t0 ))s)"
for s in "${SKILLS[@]}"; do
  NAME=${s}_teacher${TAG:+_$TAG}; RUN=runs/$NAME
  grep -E "^\[hot_warp" "$RUN.log" | grep -v "warmstart\] [2-7]/" | tail -4
  [ "$EVAL_S" = 0 ] && continue
  CK=$(ls "$RUN"/model_*.pt 2>/dev/null | sed 's/.*model_\([0-9]*\)\.pt$/\1 &/' | sort -n | tail -1 | cut -d' ' -f2)
  [ -n "$CK" ] || { echo "== $s: no checkpoint"; grep -E "rror|Traceback" "$RUN.log" | tail -3; continue; }
  timeout $(( ${CALL_LIMIT:-575} - 20 - ($(date +%s) - t0) )) python -m hot_warp.eval --checkpoint "$CK" \
    --data "$DATA/test" --skills "$s" --seeds 2 --json "$RUN/eval.json" > "$RUN.eval.log" 2>&1 &
done
wait
echo "== evaluated ($(( $(date +%s) - t0 ))s)"
for s in "${SKILLS[@]}"; do
  NAME=${s}_teacher${TAG:+_$TAG}; RUN=runs/$NAME; D=/tmp/teacher_pack/$NAME
  grep -E "^\| " "$RUN.eval.log" 2>/dev/null
  CK=$(ls "$RUN"/model_*.pt 2>/dev/null | sed 's/.*model_\([0-9]*\)\.pt$/\1 &/' | sort -n | tail -1 | cut -d' ' -f2)
  [ -n "$CK" ] || continue
  rm -rf "$D" && mkdir -p "$D"
  cp "$RUN"/eval.json "$RUN"/eval.md "$RUN"/train_summary.json "$RUN"/config.json "$RUN"/events.* "$RUN.log" "$D/" 2>/dev/null
  python -c "
import torch; s = torch.load('$CK', weights_only=False, map_location='cpu')
torch.save({k: v for k, v in s.items() if k != 'optimizer_state_dict'}, '$D/' + '$CK'.rsplit('/', 1)[-1])"
  tar cf "$OUT/teacher_$s${TAG:+_$TAG}.tar" -C /tmp/teacher_pack "$NAME"
done
ls -la "$OUT"; echo "== done ($(( $(date +%s) - t0 ))s)"

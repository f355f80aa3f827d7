#!/usr/bin/env bash
# GPU session part C: the most a single call can do when starts are scarce. Modes run in the order given, all within
# CALL_LIMIT seconds from this script's start (default 560); run after `source /tmp/hot-gpu/env` and
# `export PYTHONPATH=$PWD:$PYTHONPATH`.
# Usage: bash bench/gpu/session_c.sh graph|throughput|objects4|refine4|rebase4|teachers4|gmp|recovery|kcache [...]
#   (first, on a machine that has not had it: .gpu/kcache/warp_kcache.tgz, if carried, into Warp's kernel cache)
#   kcache:     this machine's compiled CUDA kernels as $OUT/warp_kcache.tgz (bench/gpu/kcache.sh), for later machines
#   graph:      the graphed PPO update's CUDA tests (tests/test_train_throughput.py -k "cuda_graphed or cuda_failed");
#               the gpu preset replays its update as a graph; if they fail, later teachers4 runs get
#               --no-cuda-graph-update. Log: $OUT/cuda_graph_tests.txt; at most GRAPH_S seconds (400: on a cold kernel
#               cache 200 s was not enough for the first test). GRAPH_BG=1 runs them beside the modes that follow
#   throughput: data/bottle Grasp clips (data.sh), then bench/train_throughput.py at TWORLDS (8192) for TVARIANTS
#               (hot,hot_graph), merged with the committed records into $OUT/train_throughput.{json,md}
#   objects4:   data/objects/<OBJECTS4> with all seven table skills (objects.sh, CLIPS4 clips each, 1,946;
#               TEST4 of each skill's in the test split, 0.1: 28 test clips a skill and object), from
#               the embedded grasp sets (box, hammer, sword: every held grasp, dense enough for Regrasp's 2 cm chains)
#   teachers4:  teachers.sh over the four objects for RUNS4 (default: grasp rotate/expl catch regrasp; ARM_expl,
#               ARM_abs and ARM_around preset below) at WORLDS4 worlds each (4096) and, with GMP=1, a Grasp-Move-Place composite teacher
#               on data/gmp beside them (the recovery measurement's tracker); EVAL_S seconds of evaluation at the end
#               (125; 0: train to the limit and pack). Runs already in runs/ resume (optimizer state included), so the
#               same mode in the next call on the warm machine goes on training them; six teachers in one call reach
#               ~50 iterations each (session 32), a teacher needs ~700 (session 30): train four over three calls
#   refine4:    the four objects' clips with their finger commands refined in simulation (python -m hot_warp.refine;
#               the other skills' clips copied): data/objects_refined/OBJ, an object already there kept. REFINE4:
#               '|'-separated stages "SKILLS [FLAGS]" run one after the other on each object (default "rotate --passes
#               2|rotate --passes 2 --seed 1|regrasp,catch": two runs of two passes, the second searching on top of the
#               first's commands, brought the Rotate Open-Loop through the paper's rule and beat one run of four passes,
#               docs/experiments/rotate.md, sessions 34-35), a finished stage kept; REFINE4_FLAGS go to every stage. REFINED4=1 makes
#               teachers4 train on them (set TAG=ref for runs of their own). Each finished object's refined skills
#               come back as $OUT/refined4_OBJ.tgz (bench/gpu/pack_clips.py); unpacked into .gpu/refined4 and carried,
#               a later machine takes them instead of refining again. DEVICE=cpu PRESET=tiny WORLDS4=8: a CPU dry run
#   gmp:        a Grasp-Move-Place teacher alone (teachers.sh on data/gmp: GMP_CLIPS clips, 600, made if missing; WORLDS4
#               worlds, 8192) until RECOVERY_S seconds (0) before the limit, EVAL_S (60) of them its eval
#   recovery:   bench/recovery.py with that teacher (best.pt, else its newest checkpoint) on data/gmp's test clips: push
#               scales RSCALES (0,20,30), RSEEDS seeds (2); $OUT/recovery.{json,md}, rewritten after each scale (issue 40)
#   rebase4:    the refined clips' reference hand rebased on the simulated Open-Loop hand (python -m hot_warp.rebase, skills
#               REBASE4, default catch,regrasp; seconds an object): data/objects_rebased/OBJ, an object already there kept.
#               REBASED4=1 makes teachers4 train on them (TAG=rb for runs of their own)
# OBJECTS4: the objects of objects4, refine4 and teachers4 (default "bottle box hammer sword")
# Returned: whatever each mode writes under $OUT (at most 8 files come back: teachers4 writes one .tgz a run and a
# second, _val.tgz, for a validating one: the gpu preset's runs).
set -u
export PYTHONUNBUFFERED=1
t0=$(date +%s)
LIMIT=${CALL_LIMIT:-560}
left() { echo $(( LIMIT - ($(date +%s) - t0) )); }
O4=data/objects; [ "${REFINED4:-0}" != 0 ] && O4=data/objects_refined; [ "${REBASED4:-0}" != 0 ] && O4=data/objects_rebased
read -ra OBJS4 <<< "${OBJECTS4:-bottle box hammer sword}"
OBJ4=$(printf "$O4/%s " "${OBJS4[@]}")
for o in "${OBJS4[@]}"; do  # refined clips carried from an earlier call's refined4_OBJ.tgz (bench/gpu/README.md)
  if [ -f ".gpu/refined4/$o/test/manifest.json" ] && [ ! -f "data/objects_refined/$o/test/manifest.json" ]; then
    mkdir -p data/objects_refined && cp -r ".gpu/refined4/$o" data/objects_refined/
  fi
done
if [ -f .gpu/kcache/warp_kcache.tgz ] && [ ! -f /tmp/hot-gpu/kcache_unpacked ]; then  # compiled kernels (kcache.sh)
  bash bench/gpu/kcache.sh unpack .gpu/kcache/warp_kcache.tgz && mkdir -p /tmp/hot-gpu && touch /tmp/hot-gpu/kcache_unpacked
fi
for mode in "$@"; do
case "$mode" in
kcache)
  bash bench/gpu/kcache.sh pack "$OUT/warp_kcache.tgz" ;;
graph)
  graph_tests() {
    G_S=${GRAPH_S:-400}; timeout $(( $(left) < G_S ? $(left) : G_S )) python -m pytest -q -p no:cacheprovider \
      tests/test_train_throughput.py -k "cuda_graphed or cuda_failed" > "$OUT/cuda_graph_tests.txt" 2>&1
    rc=$?
    [ $rc = 0 ] || touch /tmp/hot-gpu/graph_failed
    echo "== graph tests: exit $rc ($(( $(date +%s) - t0 ))s)"; tail -3 "$OUT/cuda_graph_tests.txt"
  }
  if [ "${GRAPH_BG:-0}" = 1 ]; then graph_tests & GRAPH_PID=$!; else graph_tests; fi ;;
throughput)
  [ -f "$OUT/train_throughput.json" ] || cp bench/results/train_throughput.json "$OUT/"
  DATA=data/bottle SKILLS=grasp CLIPS=1112 bash bench/gpu/data.sh
  timeout "$(left)" python bench/train_throughput.py --data data/bottle --worlds "${TWORLDS:-8192}" \
    --variants "${TVARIANTS:-hot,hot_graph}" --iterations 5 --out "$OUT/train_throughput" --quiet 2>&1 | grep -v "^Module" | tail -12 ;;
objects4)
  OUT=/tmp/objects4 OBJECTS=$(IFS=,; echo "${OBJS4[*]}") CLIPS=${CLIPS4:-1946} CALL_LIMIT=$(( $(left) < 150 ? $(left) : 150 )) \
    GFLAGS="--skills grasp,place,move,rotate,throw,catch,regrasp --test-fraction ${TEST4:-0.1}" bash bench/gpu/objects.sh | tail -9
  cp /tmp/objects4/objects/summary.md "$OUT/objects4_summary.md" ;;
refine4)
  IFS='|' read -r -a stages <<< "${REFINE4:-rotate --passes 2|rotate --passes 2 --seed 1|regrasp,catch}"
  last=$(( ${#stages[@]} - 1 ))
  for o in "${OBJS4[@]}"; do
    src=data/objects/$o
    for i in "${!stages[@]}"; do
      read -r skills flags <<< "${stages[$i]}"
      dst=data/objects_refined/$o; [ "$i" -lt "$last" ] && dst=data/objects_refine$i/$o  # a stage's output is written whole
      if [ ! -f "$dst/test/manifest.json" ]; then
        [ "$(left)" -gt 10 ] || { echo "== refine4: no time left"; break 2; }
        # shellcheck disable=SC2086  # flags are words
        timeout "$(left)" python -m hot_warp.refine "$src" --out "$dst" --skills "$skills" --device "${DEVICE:-cuda}" \
          --max-worlds 16384 --quiet $flags ${REFINE4_FLAGS:-} 2>&1 | grep -E "^refined|clips refined|rror"
      fi
      echo "== refine4 $o $skills ($(( $(date +%s) - t0 ))s)"
      [ -f "$dst/test/manifest.json" ] || break  # stopped by the limit: the next call resumes it (its searched batches kept)
      src=$dst
    done
  done
  rskills=$(for st in "${stages[@]}"; do read -r sk _ <<< "$st"; echo "${sk//,/$'\n'}"; done | awk '!seen[$0]++' | paste -sd,)
  for o in "${OBJS4[@]}"; do  # the refined skills' clips come back (MBs an object), to travel later as .gpu/refined4/OBJ
    [ -f "data/objects_refined/$o/test/manifest.json" ] && [ ! -f "$OUT/refined4_$o.tgz" ] && \
      python bench/gpu/pack_clips.py "data/objects_refined/$o" "$OUT/refined4_$o.tgz" --skills "$rskills"
  done ;;
rebase4)
  for o in "${OBJS4[@]}"; do
    if [ ! -f "data/objects_rebased/$o/test/manifest.json" ]; then
      timeout "$(left)" python -m hot_warp.rebase "data/objects_refined/$o" --out "data/objects_rebased/$o" \
        --skills "${REBASE4:-catch,regrasp}" --device "${DEVICE:-cuda}" --quiet 2>&1 | grep -E "^rebased|clips rebased|rror"
    fi
    echo "== rebase4 $o ($(( $(date +%s) - t0 ))s)"
  done ;;
teachers4)
  G=--cuda-graph-update; [ -f /tmp/hot-gpu/graph_failed ] && G=--no-cuda-graph-update  # the gpu preset's default, off if the graph tests failed
  L=$(left)
  if [ "${GMP:-0}" != 0 ]; then
    DATA=data/gmp EVAL_S=${EVAL_S:-125} CALL_LIMIT=$L bash bench/gpu/teachers.sh 30 grasp-move-place -- --num-envs ${WORLDS4:-4096} $G \
      > /tmp/gmp.log 2>&1 &
    sleep 5
  fi
  read -ra R <<< "${RUNS4:-grasp rotate/expl catch regrasp}"
  ARM_expl=${ARM_expl:---exploration-frames 10 --finger-residual-scale 1.5} ARM_abs=${ARM_abs:---no-residual-to-reference} \
    ARM_around=${ARM_around:---wrist-around-reference} \
    DATA="$OBJ4" EVAL_S=${EVAL_S:-125} CALL_LIMIT=$L bash bench/gpu/teachers.sh 30 "${R[@]}" -- --num-envs ${WORLDS4:-4096} $G
  wait
  grep -E "^==|^\| |^\[hot_warp" /tmp/gmp.log 2>/dev/null | tail -12 ;;
gmp)
  G=--cuda-graph-update; [ -f /tmp/hot-gpu/graph_failed ] && G=--no-cuda-graph-update
  DATA=data/gmp CLIPS=${GMP_CLIPS:-600} EVAL_S=${EVAL_S:-60} CALL_LIMIT=$(( $(left) - ${RECOVERY_S:-0} )) \
    bash bench/gpu/teachers.sh 30 grasp-move-place -- --num-envs ${WORLDS4:-8192} $G ;;
recovery)
  RUN=runs/grasp-move-place_teacher${TAG:+_$TAG}; CK=$RUN/best.pt
  [ -f "$CK" ] || CK=$(ls "$RUN"/model_*.pt 2>/dev/null | sed 's/.*model_\([0-9]*\)\.pt$/\1 &/' | sort -n | tail -1 | cut -d' ' -f2)
  if [ -z "$CK" ]; then echo "== recovery: no checkpoint in $RUN"; else
    echo "== recovery: $CK ($(( $(date +%s) - t0 ))s)"
    timeout "$(left)" python bench/recovery.py --data data/gmp --skills grasp-move-place --grasps hop/data/grasps_mano_bottle \
      --checkpoint "$CK" --push-scales "${RSCALES:-0,20,30}" --seeds "${RSEEDS:-2}" --num-envs 256 --json "$OUT/recovery.json" 2>&1 \
      | grep -E "^\||rror|^device" | tail -12
  fi ;;
*)
  echo "session_c.sh: unknown mode $mode (graph, throughput, objects4, refine4, rebase4, teachers4, gmp, recovery, kcache)"; exit 2 ;;
esac
done
wait  # a background mode (GRAPH_BG=1) ends within the call's limit
command -v nvidia-smi > /dev/null && nvidia-smi --query-gpu=memory.used --format=csv,noheader
echo "== session_c done ($(( $(date +%s) - t0 ))s)"

#!/usr/bin/env bash
# Held grasps and Grasp/Move/Place clips for the 20 objects of the split (hot_warp/assets/split.py, docs/objects.md) in
# one call: bench/gpu/objects.py synthesises COUNTS candidates per object (STEPS steps, 5 contacts), gates them
# (geometry), hold-tests them with verification and force closure, keeps the held ones as DATA/grasps/grasps_mano_<obj>,
# then makes CLIPS Grasp/Move/Place clips per object into DATA/<obj> (rest poses found on the way). An object with an
# embedded set hop/data/grasps_mano_<obj> (all 20 since session 30: 32 held grasps each, spread over the set) uses it
# (EMBEDDED=0: synthesise every object). What exists in DATA is kept (a second call on the same machine resumes); no step
# starts once CALL_LIMIT seconds are nearly spent.
# Results, written after every object: $OUT/objects/{summary.json,summary.md,grasps.tar,log.txt}; grasps.tar holds
# grasps/grasps_mano_<obj>/ and rest_poses/*.npz (unpack into hop/data and bench/gpu: bench/gpu/README.md).
# Run after `source /tmp/hot-gpu/env`. Env: DEVICE (cuda), COUNTS ("2048", or "2048 flower=4096 ..." for per-object
# counts), STEPS (1000), CLIPS (1112 per object), OBJECTS (all | train | unseen | a,b,c), DATA (data/objects),
# CALL_LIMIT (500 s), WORKERS (14), SEED (0), EMBEDDED (1), GFLAGS (more objects.py flags).
# A tiny CPU run of the same path: OUT=/tmp/ocpu DEVICE=cpu OBJECTS=cube,pb_blob COUNTS=16 STEPS=20 CLIPS=12 WORKERS=2 \
#   DATA=/tmp/ocpu_data bash bench/gpu/objects.sh
set -u
export PYTHONUNBUFFERED=1
mkdir -p "$OUT/objects"
[ "${DEVICE:-cuda}" = cpu ] || nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
read -r -a counts <<< "${COUNTS:-2048}"
args=(--count "${counts[0]}")
for c in "${counts[@]:1}"; do args+=(--count-for "$c"); done
[ "${EMBEDDED:-1}" = 0 ] && args+=(--no-embedded)
t0=$(date +%s)
python bench/gpu/objects.py --device "${DEVICE:-cuda}" --objects "${OBJECTS:-all}" --steps "${STEPS:-1000}" \
  --clips "${CLIPS:-1112}" --workers "${WORKERS:-14}" --seed "${SEED:-0}" --data "${DATA:-data/objects}" \
  --time-limit "${CALL_LIMIT:-500}" --out "$OUT/objects" --quiet "${args[@]}" ${GFLAGS:-} 2>&1 \
  | tee "$OUT/objects/log.txt" | grep -E "^==|^error|Error|Traceback" | cut -c1-300
rc=${PIPESTATUS[0]}
cat "$OUT/objects/summary.md" 2>/dev/null
echo "== objects.sh: exit $rc, $(( $(date +%s) - t0 ))s"
exit $rc

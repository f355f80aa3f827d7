#!/usr/bin/env bash
# The Move/Grasp/Place training data of the GPU sessions: 1,001 train + 111 test clips per skill in data/bottle,
# synthesised from the held grasps of GRASPS (default: the embedded grasps hop/data/grasps_mano_bottle, 66 verified 5-contact;
# about 2 minutes, most of it compiling the rest-pose drop; kept if present).
# HAND (default mano): another hand's bottle set from its embedded grasps hop/data/grasps_<hand>_bottle (allegro 21 held,
# shadow 8), e.g. HAND=allegro DATA=data/allegro_bottle bash bench/gpu/teachers.sh 9 grasp move place.
# DATA, SKILLS (skills and compositions, e.g. grasp-move-place) and CLIPS choose another set (bench/gpu/train.sh sets them for Rotate: data/bottle_rotate, 1,112 clips);
# REFINE=1 then writes REFINED (default ${DATA}_refined): its clips' finger commands refined in simulation
# (python -m hot_warp.refine with REFINE_FLAGS, e.g. "--restart-weight 1" to score RSI starts too).
set -u
DATA=${DATA:-data/bottle}
t0=$(date +%s)
# the bottle's rest poses from the session-6 GPU run (hop synth's cache; its key hashes geometry and drop settings,
# so a changed setting just misses it): skips the drop and its ~80 s compile on a fresh machine
mkdir -p "$DATA" && cp -n bench/gpu/rest_poses_bottle_*.npz "$DATA"/ 2>/dev/null
# SKILLS may name compositions too (a name with '-', e.g. grasp-move-place): they go to hop synth --compositions
IFS=, read -ra ITEMS <<< "${SKILLS:-grasp,move,place}"
SK=(); CO=()
for i in "${ITEMS[@]}"; do if [[ $i == *-* ]]; then CO+=("$i"); else SK+=("$i"); fi; done
SYNTH=(--skills "$(IFS=,; echo "${SK[*]}")")
[ ${#CO[@]} -gt 0 ] && SYNTH+=(--compositions "$(IFS=,; echo "${CO[*]}")")
if [ ! -f "$DATA/test/manifest.json" ]; then
  python -m hot_warp.hop synth --hand ${HAND:-mano} --object bottle "${SYNTH[@]}" --clips ${CLIPS:-3336} \
    --grasps ${GRASPS:-hop/data/grasps_${HAND:-mano}_bottle} --out "$DATA" --workers ${WORKERS:-14} --device ${DEVICE:-cuda} 2>&1 | tail -2
fi
REFINED=${REFINED:-${DATA}_refined}
if [ -n "${REFINE:-}" ] && [ ! -f "$REFINED/test/manifest.json" ]; then
  python -m hot_warp.refine "$DATA" --out "$REFINED" --skills ${REFINE_SKILLS:-rotate} --device ${DEVICE:-cuda} \
    --max-worlds ${REFINE_WORLDS:-16384} ${REFINE_FLAGS:-} 2>&1 | grep -E "^refined|clips refined|error"
fi
echo "== data ($(( $(date +%s) - t0 ))s)"

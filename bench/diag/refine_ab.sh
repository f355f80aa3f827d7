#!/usr/bin/env bash
# Does refining Rotate clips' finger commands in simulation (python -m hot_warp.refine) give PPO something to learn?
# 1. synthesise CLIPS Rotate clips (as rotate_overfit.sh: 11 train + 1 test by default) into OUT/orig/data;
# 2. refine both splits into OUT/refined/data (REFINE_FLAGS, e.g. "--samples 32 --block 10");
# 3. Open-Loop on the original training clips (2 seeds);
# 4. rotate_overfit.sh on the refined clips: a CPU teacher for ITERS iterations from the (refined) Open-Loop start,
#    evaluated on its training clips beside Open-Loop on the same refined clips.
# Usage: [CLIPS=12] [ITERS=300] [REFINE_FLAGS=...] [TRAIN_FLAGS=...] bash bench/diag/refine_ab.sh OUT [KEY=VALUE ...]
set -eu
OUT=$1; shift
CLIPS=${CLIPS:-12}
GRASPS=${GRASPS:-hop/data/grasps_mano_bottle}
SC=(); for kv in "$@"; do SC+=(--skill-config "$kv"); done
mkdir -p "$OUT/orig" "$OUT/refined"
[ -f "$OUT/orig/data/train/clips.npz" ] || python -m hot_warp.hop synth --skills rotate --clips "$CLIPS" --grasps "$GRASPS" \
    --out "$OUT/orig/data" --device cpu "${SC[@]}" > "$OUT/orig/synth.log" 2>&1
t0=$(date +%s)
[ -f "$OUT/refined/data/test/clips.npz" ] || python -m hot_warp.refine "$OUT/orig/data" --out "$OUT/refined/data" \
    ${REFINE_FLAGS:-} > "$OUT/refined/refine.log" 2>&1
echo "refine $(( $(date +%s) - t0 )) s: $(grep -c '"accepted": true' "$OUT/refined/data/train/manifest.json") training clips accepted"
N=$(python -c "import json,sys; print(len(json.load(open(sys.argv[1]))['clips']))" "$OUT/orig/data/train/manifest.json")
echo "Open-Loop on the original training clips:"
python -m hot_warp.eval --open-loop-only --hand mano --object bottle --data "$OUT/orig/data/train" --skills rotate \
    --seeds 2 --device cpu --num-envs $(( 2 * N )) 2>/dev/null | grep -E '^\| open_loop'
echo "on the refined clips (rotate_overfit.sh):"
bash bench/diag/rotate_overfit.sh "$OUT/refined"

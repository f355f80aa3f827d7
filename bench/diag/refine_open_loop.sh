#!/usr/bin/env bash
# Open-Loop on a skill's HOP test clips before and after python -m hot_warp.refine (docs/experiments/clip-refinement.md): synthesises CLIPS
# clips of SKILL from the embedded grasps (10% test), evaluates Open-Loop on the test split (2 seeds, the eval's
# perturbation), refines the test clips' finger commands (SAMPLES candidates, REFINE_FLAGS) and evaluates again.
# The reference (hand, object, contact labels) is unchanged by refinement; only the PD command Open-Loop replays is.
# Usage: [CLIPS=600] [SAMPLES=16] [REFINE_FLAGS=...] PATH=.venv/bin:$PATH bash bench/diag/refine_open_loop.sh SKILL [OUT]
set -eu
SKILL=$1
OUT=${2:-/tmp/refine_open_loop/$SKILL}
mkdir -p "$OUT"
[ -f "$OUT/data/test/clips.npz" ] || python -m hot_warp.hop synth --skills "$SKILL" --clips "${CLIPS:-600}" \
    --grasps hop/data/grasps_mano_bottle --out "$OUT/data" --device cpu > "$OUT/synth.log" 2>&1
[ -f "$OUT/eval_ol.json" ] || python -m hot_warp.eval --open-loop-only --data "$OUT/data/test" --seeds 2 --device cpu \
    --num-envs 120 --json "$OUT/eval_ol.json" > "$OUT/eval_ol.log" 2>&1
t0=$(date +%s)
[ -f "$OUT/refined_test/manifest.json" ] || python -m hot_warp.refine "$OUT/data/test" --out "$OUT/refined_test" \
    --skills "$SKILL" --samples "${SAMPLES:-16}" --device cpu ${REFINE_FLAGS:-} > "$OUT/refine.log" 2>&1
echo "refine: $(( $(date +%s) - t0 )) s; $(tail -1 "$OUT/refine.log")"
[ -f "$OUT/eval_ol_refined.json" ] || python -m hot_warp.eval --open-loop-only --data "$OUT/refined_test" --seeds 2 \
    --device cpu --num-envs 120 --json "$OUT/eval_ol_refined.json" > "$OUT/eval_ol_refined.log" 2>&1
echo "HOP clips:"; grep -E '^\| open_loop' "$OUT/eval_ol.md"
echo "refined:";   grep -E '^\| open_loop' "$OUT/eval_ol_refined.md"

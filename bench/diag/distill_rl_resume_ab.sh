#!/usr/bin/env bash
# CPU A/B of distillation's RL stage on a converged student (docs/experiments/distillation.md): two copies of a DAgger-only distillation run
# (distill --ev-threshold=2, e.g. the H200 run of bench/gpu/distill.sh) resumed for ITERS more iterations at ENVS CPU
# worlds, one with RL turned on (--ev-threshold 0.6: the critic's explained variance is already above it, so PPO joins
# the update at once) and one going on with DAgger only; each evaluated beside its teachers and Open-Loop on PER_SKILL
# test clips a skill x 2 seeds.
# DATA: the dataset the run trained on (default data/bottle, as data.sh makes it); TEACHERS: the run's teachers
# (default: .gpu/teachers, bench/gpu/pack_teachers.py).
# ARMS: the arms to run (default "rl dagger"); an arm's folder is replaced.
# Usage: [DATA=data/bottle] [TEACHERS="..."] [PER_SKILL=10] [ARMS="rl dagger"] bash bench/diag/distill_rl_resume_ab.sh RUN OUT [ITERS=40] [ENVS=128]
set -eu
RUN=${1%/}; OUT=$2; ITERS=${3:-40}; ENVS=${4:-128}
DATA=${DATA:-data/bottle}
TEACHERS=${TEACHERS:-$(ls -d .gpu/teachers/*/ | tr '\n' ' ')}
[ -f "$RUN/config.json" ] || { echo "error: $RUN is not a run folder (no config.json)"; exit 2; }
mkdir -p "$OUT/data"
ln -sfn "$(cd "$DATA/train" && pwd)" "$OUT/data/train"
[ -f "$OUT/data/test/clips.npz" ] || python bench/diag/test_subset.py "$DATA/test" "$OUT/data/test" "${PER_SKILL:-10}"
for arm in ${ARMS:-rl dagger}; do
  thr=0.6; [ $arm = dagger ] && thr=2
  rm -rf "$OUT/$arm" && mkdir -p "$OUT/$arm" && cp -r "$RUN" "$OUT/$arm/"
  python -m hot_warp.distill --resume "$OUT/$arm/$(basename "$RUN")" --teachers $TEACHERS --data "$OUT/data" --device cpu \
    --num-envs "$ENVS" --max-iterations "$ITERS" --ev-threshold "$thr" > "$OUT/$arm.log" 2>&1
  echo "== $arm"; grep -aE '^\| (student|teachers|open_loop)' "$OUT/$arm.log"
done

#!/usr/bin/env bash
# CPU A/B of distillation's RL stage (session 25): the same teachers and schedule, one student with RL turned on after
# stage II (explained variance > 0.6, the default) and one without (--ev-threshold=2: explained variance never exceeds 1,
# so DAgger only), each evaluated beside its teachers and Open-Loop on PER_SKILL test clips a skill.
# DATA: a dataset with train/ and test/ covering the teachers' skills (default data/bottle, as data.sh makes it);
# TEACHERS: teacher runs or packed teachers (default: the three GPU teachers packed into .gpu/teachers by
# bench/gpu/pack_teachers.py).
# Usage: [DATA=data/bottle] [TEACHERS="..."] [PER_SKILL=10] bash bench/diag/distill_rl_ab.sh OUT [ITERS=70] [STAGE1=10] [STAGE2=40] [ENVS=64]
set -eu
OUT=$1; ITERS=${2:-70}; STAGE1=${3:-10}; STAGE2=${4:-40}; ENVS=${5:-64}
DATA=${DATA:-data/bottle}
TEACHERS=${TEACHERS:-$(ls -d .gpu/teachers/*/ | tr '\n' ' ')}
mkdir -p "$OUT/data"
ln -sfn "$(cd "$DATA/train" && pwd)" "$OUT/data/train"
[ -f "$OUT/data/test/clips.npz" ] || python bench/diag/test_subset.py "$DATA/test" "$OUT/data/test" "${PER_SKILL:-10}"
for arm in rl dagger; do
  flags=(); [ $arm = dagger ] && flags=(--ev-threshold=2)
  python -m hot_warp.distill --teachers $TEACHERS --data "$OUT/data" --device cpu --num-envs "$ENVS" --max-iterations "$ITERS" \
    --stage1-iters "$STAGE1" --stage2-iters "$STAGE2" --runs "$OUT/$arm" "${flags[@]}" > "$OUT/$arm.log" 2>&1
  echo "== $arm"; grep -aE '^\| (student|teachers|open_loop)' "$OUT/$arm.log"
done

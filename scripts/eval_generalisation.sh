#!/usr/bin/env bash
# The generalisation evaluation of issue 26 for one checkpoint: ST (none) and the GE perturbations
# (position, distractor, height, paraphrase) on the same seeds, then the user's own wordings
# (WORDINGS, one per line; default the task's test_wordings, written for the test and never used
# to tune anything), each with its
# Wilson interval. Resumable: rerun the same command after an interruption.
#   bash scripts/eval_generalisation.sh CKPT OUT [SEED] [EPISODES] [WORDING_EPISODES] [--templates-only]
#   e.g. bash scripts/eval_generalisation.sh checkpoints/demo runs/gen_test 5000 40 15
# Development comparisons use seeds 1000-4999; the test range (5000-5999) once per final checkpoint.
# Compare two runs episode by episode: atomvla eval compare OUT_A/perturbations OUT_B/perturbations
# Fixed inference delay (0.05 s of sim time) so that machine load cannot change an outcome;
# 8 episodes batched per process, 2 processes (atomvla eval sim --envs/--workers).
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 2 ] || { sed -n 2,11p "$0"; exit 2; }
CKPT=$1 OUT=$2 SEED=${3:-1000} EPISODES=${4:-20} WEPISODES=${5:-10} EXTRA=${6:-}
# default wordings: the task's test_wordings (atomvla_core/sim/tasks.py: in neither paraphrase pool)
WORDINGS=${WORDINGS:-$(.venv/bin/python -c "from atomvla_core.sim.tasks import get_task; print('\n'.join(get_task('cube_to_bowl').test_wordings))")}
export MUJOCO_GL=${MUJOCO_GL:-egl}
common=(--checkpoint "$CKPT" --inference-delay 0.05 --envs 8 --workers 2 $EXTRA)
.venv/bin/atomvla eval sim "${common[@]}" --seed "$SEED" --episodes "$EPISODES" \
  --perturbation none,position,distractor,height,paraphrase --out "$OUT/perturbations"
i=0
while IFS= read -r w; do
  [ -n "$w" ] || continue
  i=$((i + 1))
  echo "wording $i: '$w'"
  .venv/bin/atomvla eval sim "${common[@]}" --seed "$SEED" --episodes "$WEPISODES" --instruction "$w" \
    --out "$OUT/wording$i"
done <<< "$WORDINGS"

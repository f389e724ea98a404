#!/bin/bash
# Compare a study variant with its row on development seeds: standard layouts 1000-1019 of every
# study task, at the study's fixed inference delay (choose GRPO settings here, never on the test range).
#   bash scripts/study_dev_eval.sh CKPT OUTDIR [EPISODES] [SEED]
set -euo pipefail
CKPT=${1:?checkpoint directory}; OUT=${2:?output directory}; N=${3:-20}; SEED=${4:-1000}
for t in cube_to_bowl stack_bowls fruit_into_basket open_drawer drawer_tidy; do
  .venv/bin/atomvla eval sim --checkpoint "$CKPT" --task "$t" --episodes "$N" --seed "$SEED" \
    --perturbation none --inference-delay 0.05 --envs 10 --workers 2 --out "$OUT/$t"
done

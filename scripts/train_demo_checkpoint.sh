#!/usr/bin/env bash
# Rebuild checkpoints/demo from scratch, the way it was made: scripted-expert demos in the
# MuJoCo sim -> LeRobot v3 dataset (ground-truth subtasks from the expert) -> SFT of the tiny
# config. About 2-6 min collect, 30 s export, 6-12 min train on 2 CPU cores. Env: EPISODES, STEPS, WORK.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/ros_env.sh
EPISODES=${EPISODES:-20}
STEPS=${STEPS:-4000}
WORK=${WORK:-runs/demo_data}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}  # tiny model: one thread is fastest on a small CPU
.venv/bin/atomvla sim collect --task cube_to_bowl --episodes "$EPISODES" --seed 0 --out "$WORK/demos" --overwrite
.venv/bin/atomvla dataset export "$WORK/demos" --out "$WORK/dataset" --overwrite
.venv/bin/atomvla train sft --config tiny --dataset "$WORK/dataset" --steps "$STEPS" --batch-size 8 \
  --out "$WORK/checkpoint" --overwrite
rm -rf checkpoints/demo && mkdir -p checkpoints
# the committed checkpoint is what inference needs: config, weights, normalisation, tokenizer
mkdir checkpoints/demo
cp -r "$WORK/checkpoint"/{config.json,model.safetensors,normalization.json,preprocessor_config.json,tokenizer,metrics.jsonl} checkpoints/demo/
echo "[train_demo_checkpoint] wrote checkpoints/demo"

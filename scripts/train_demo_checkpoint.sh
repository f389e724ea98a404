#!/usr/bin/env bash
# Rebuild checkpoints/demo from scratch, the way it was made: scripted-expert demos in the MuJoCo
# sim (training seeds 0..EPISODES-1, all < 1000: seeds >= 1000 are held out for evaluation) ->
# LeRobot v3 dataset (ground-truth subtasks from the expert) -> SFT of the "demo" config
# (head view 96x160) in two stages, on 2 CPU processes (torchrun + DDP over gloo; the global
# batch and every step's noise do not depend on the process count):
#   stage 1: no context positions, a 6000-step cosine schedule stopped after 4000 steps;
#   stage 2: warm start with the head's context positions (zero-initialised), state noise 0.2,
#            2000 steps of a fresh cosine schedule.
# (That is the path the committed checkpoint took while its failure was being diagnosed; see the
# README's "Demo checkpoint".) On 2 CPU cores: ~10 min collect, ~6 min export, ~60 min train.
# Env: EPISODES (200), NPROC (2), WORK (runs/demo_data).
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/ros_env.sh
EPISODES=${EPISODES:-200}
NPROC=${NPROC:-2}
WORK=${WORK:-runs/demo_data}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}  # small model: one thread per process is fastest on a small CPU
if [ "$EPISODES" -gt 1000 ]; then echo "EPISODES=$EPISODES would collect on held-out seeds >= 1000" >&2; exit 2; fi
half=$(( EPISODES / 2 ))
# two collectors on disjoint seed ranges into one folder (one MCAP per episode, named by seed)
.venv/bin/atomvla sim collect --task cube_to_bowl --episodes "$half" --seed 0 --out "$WORK/demos" --overwrite &
.venv/bin/atomvla sim collect --task cube_to_bowl --episodes $(( EPISODES - half )) --seed "$half" --out "$WORK/demos" --overwrite
wait
.venv/bin/atomvla dataset export "$WORK/demos" --out "$WORK/dataset" --overwrite
sft() { .venv/bin/torchrun --standalone --nproc_per_node "$NPROC" -m atomvla_core.cli train sft --config demo \
  --dataset "$WORK/dataset" --batch-size $(( 32 / NPROC )) --schedule cosine --warmup 200 --lr 5e-4 \
  --log-every 50 --save-every 500 --overwrite "$@"; }
sft --context-positions 0 --steps 6000 --stop-after 4000 --out "$WORK/stage1"
sft --init "$WORK/stage1" --state-noise 0.2 --steps 2000 --out "$WORK/checkpoint"
rm -rf checkpoints/demo && mkdir -p checkpoints/demo
# the committed checkpoint is what inference needs: config, weights, normalisation, tokenizer
cp -r "$WORK/checkpoint"/{config.json,model.safetensors,normalization.json,preprocessor_config.json,tokenizer,metrics.jsonl} checkpoints/demo/
echo "[train_demo_checkpoint] wrote checkpoints/demo; check it: atomvla eval sim --episodes 50 --seed 1000 --out runs/eval_demo"

#!/usr/bin/env bash
# Rebuild checkpoints/libero_object, the LIBERO policy of docs/results.md, the way it was made:
# scripted-expert demos on training layouts of libero_object (env seeds 0..SEEDS-1 through the env's
# own placement sampler, never the official initial states the evaluation starts from), in LIBERO's
# HDF5 layout (python -m atomvla_core.libero.record, in .venv/libero, two processes side by side)
# -> `atomvla dataset import-libero` -> SFT of the "libero" config (the Panda embodiment: both
# cameras at 128x128, 8-D state, 7-D OSC_POSE chunks of 8, conditioned on instruction + subtask)
# on 2 CPU processes, with the demo recipe's state noise and dropout against copying the
# proprioception -> `atomvla eval libero` on the official protocol, TRIALS init states per task.
# Every step resumes: the recorder skips seeds it tried, SFT saves every 500 steps (RESUME=1
# continues it), the evaluation skips finished episodes.
# Env: SUITE (libero_object), SEEDS (10 per task, as the committed checkpoint),
# STEPS (3000), LR (5e-4), NPROC (2), TRIALS (10), WORK (runs/libero_train), INSTALL (1: copy the
# checkpoint to checkpoints/libero_object), RESUME (0).
set -euo pipefail
cd "$(dirname "$0")/.."
SUITE=${SUITE:-libero_object}
SEEDS=${SEEDS:-10}
STEPS=${STEPS:-3000}
LR=${LR:-5e-4}
NPROC=${NPROC:-2}
TRIALS=${TRIALS:-10}
WORK=${WORK:-runs/libero_train}
INSTALL=${INSTALL:-1}
RESUME=${RESUME:-0}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
mkdir -p "$WORK"
[ -x .venv/libero/bin/python ] || bash scripts/setup_libero.sh
# 1. demos: the suite's tasks split over two recorder processes
n_tasks=10
half=$(( n_tasks / 2 ))
rec() {
  PYTHONPATH=atomvla_core .venv/libero/bin/python -m atomvla_core.libero.record --suite "$SUITE" \
    --tasks "$1" --seeds "0-$(( SEEDS - 1 ))" --out "$WORK/demos" --no-progress
}
rec "$(seq -s, 0 $(( half - 1 )))" > "$WORK/record_a.log" 2>&1 &
rec "$(seq -s, "$half" $(( n_tasks - 1 )))" > "$WORK/record_b.log" 2>&1
wait
# 2. the dataset (rebuilt from the HDF5 files each time: a minute or two)
.venv/bin/atomvla dataset import-libero "$WORK/demos" --out "$WORK/dataset" --overwrite --no-progress
# 3. SFT
resume=(--overwrite)
[ "$RESUME" = 1 ] && resume=(--resume)
.venv/bin/torchrun --standalone --nproc_per_node "$NPROC" -m atomvla_core.cli train sft --config libero \
  --dataset "$WORK/dataset" --steps "$STEPS" --batch-size $(( 32 / NPROC )) --schedule cosine --warmup 200 --lr "$LR" \
  --state-noise 0.2 --state-dropout 0.3 --log-every 50 --save-every 500 --out "$WORK/checkpoint" "${resume[@]}"
if [ "$INSTALL" = 1 ]; then
  rm -rf checkpoints/libero_object
  mkdir -p checkpoints/libero_object
  cp -r "$WORK"/checkpoint/{config.json,model.safetensors,normalization.json,preprocessor_config.json,tokenizer} checkpoints/libero_object/
fi
# 4. the official protocol on the suite
.venv/bin/atomvla eval libero --suite "$SUITE" --checkpoint "$WORK/checkpoint" --trials "$TRIALS" --workers 2 \
  --out "$WORK/eval_$SUITE"

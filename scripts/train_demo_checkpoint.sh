#!/usr/bin/env bash
# Rebuild checkpoints/demo from scratch, the way it was made: scripted-expert demos in the MuJoCo
# sim (training seeds all < 1000: seeds >= 1000 are held out for evaluation) -> LeRobot v3 dataset
# (head camera, ground-truth subtasks from the expert) -> SFT of the "demo" config (head view
# 96x160 without patch merge, context positions) on a cosine schedule of STEPS steps, stopped after
# STOP of them (the lr is then ~4 % of its peak; the committed run stopped there to leave time to
# evaluate it), on 2 CPU processes (torchrun + DDP
# over gloo; the global batch and every step's noise do not depend on the process count), with
# state noise 0.2 and state dropout 0.3 on the proprioception (without them the policy copied its
# own motion and ignored where the cube was: good open-loop, 0 % closed-loop).
# Demos: NONE unperturbed layouts (seeds 0..NONE-1) and POS layouts under the `position`
# perturbation (seeds 500..500+POS-1), so the policy has seen the extended regions too.
# Stage 2: warm start from stage 1 with the object-probe loss
# (--object-loss OBJ_WEIGHT: a training-only readout of where the bowl and the cube are, from the
# head's context; stage 1 alone placed the cube near where it picked it up, not in the bowl), on
# a fresh cosine schedule of OBJ_STEPS steps at OBJ_LR.
# Stage 3: twice the demos. MORE_NONE more unperturbed layouts (seeds
# NONE..NONE+MORE_NONE-1) and MORE_POS more under `position` (seeds 500+POS..), all 700 exported
# into a second dataset, then a warm start from stage 2 on it: MORE_STEPS cosine steps at MORE_LR
# with the object loss (held-out 1000-1049: none 30/50 -> 34/50, position 28/50 -> 30/50).
# On 2 CPU cores: ~17 min collect, ~3 min export, ~85 min stage 1 (7000 steps at ~1.4 steps/s),
# ~30 min stage 2, ~20 min more collecting, ~6 min export, ~30 min stage 3, ~20 min collecting the
# jittered demos, ~8 min export, ~40 min stage 5.
# Stage 6 (issue 26, the generalisation recipe; GEN=0 stops at stage 5): demos with the training
# variations (sim/perturbations.py, pools the evaluation never draws from): 2-3 training
# distractors, the bowl raised 1.5-4 or 11-13 cm, training wordings of the instruction, and the
# three at once; with a share of the earlier kinds (nominal, position, jittered grasps) so nothing
# is forgotten; warm start from stage 5, GEN_STEPS cosine steps at MORE_LR with the object loss
# (2000, the committed run: ~65 min collecting, ~10 min export, ~27 min training on 2 cores).
# SKIP_TO_STAGE6=1 STAGE5=DIR: start there from an existing stage-5 checkpoint (checkpoints/demo
# before issue 26). INSTALL=0: leave checkpoints/demo as it is (an experiment). Every collection resumes where it stopped (collect_log.jsonl), SFT stages run
# with --save-every (rerun a stage with --resume after an interruption).
# Env: NONE (275), POS (75), STEPS (8000), STOP (7000), OBJ_STEPS (3500), OBJ_LR (3e-4),
# OBJ_WEIGHT (0.2), MORE_NONE (225), MORE_POS (125), MORE_STEPS (3000), MORE_LR (3e-4), JITTER_NONE
# (225), JITTER_POS (75), JITTER_STEPS (3000), GEN_STEPS (2000), GEN_STOP (2000), GEN (1), WIDE (1),
# WIDE_STEPS (1500), WIDE_LR (2e-4), NPROC (2), WORK (runs/demo_data).
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/ros_env.sh
NONE=${NONE:-275}
POS=${POS:-75}
STEPS=${STEPS:-8000}
STOP=${STOP:-7000}
NPROC=${NPROC:-2}
OBJ_STEPS=${OBJ_STEPS:-3500}
OBJ_LR=${OBJ_LR:-3e-4}
OBJ_WEIGHT=${OBJ_WEIGHT:-0.2}
MORE_NONE=${MORE_NONE:-225}
MORE_POS=${MORE_POS:-125}
MORE_STEPS=${MORE_STEPS:-3000}
MORE_LR=${MORE_LR:-3e-4}
JITTER_NONE=${JITTER_NONE:-225}
JITTER_POS=${JITTER_POS:-75}
JITTER_STEPS=${JITTER_STEPS:-3000}
WORK=${WORK:-runs/demo_data}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}  # small model: one thread per process is fastest on a small CPU
# the training seed range (atomvla_core/seeds.py): unperturbed demos in its first half, `position` in its second
read -r TRAIN_START TRAIN_STOP < <(.venv/bin/python -m atomvla_core.seeds train)
POS_SEED=$(( (TRAIN_START + TRAIN_STOP) / 2 ))
if [ $(( TRAIN_START + NONE + MORE_NONE )) -gt "$POS_SEED" ] || [ $(( POS_SEED + POS + MORE_POS )) -gt "$TRAIN_STOP" ]; then
  echo "NONE+MORE_NONE and POS+MORE_POS must each fit in half the training seeds ($TRAIN_START..$((TRAIN_STOP - 1)))" >&2; exit 2
fi
GEN_STEPS=${GEN_STEPS:-2000}
GEN_STOP=${GEN_STOP:-2000}
STAGE5=${STAGE5:-$WORK/checkpoint_jitter}
if [ -n "${SKIP_TO_STAGE7:-}" ]; then SKIP_TO_STAGE6=1 GEN=0 WIDE=1; fi
if [ -z "${SKIP_TO_STAGE6:-}" ]; then
half=$(( NONE / 2 ))
# two collectors on disjoint seed ranges into one folder (one MCAP per episode, named by seed)
.venv/bin/atomvla sim collect --task cube_to_bowl --episodes "$half" --seed "$TRAIN_START" --out "$WORK/demos" --overwrite &
{ .venv/bin/atomvla sim collect --task cube_to_bowl --episodes $(( NONE - half )) --seed $(( TRAIN_START + half )) --out "$WORK/demos"
  if [ "$POS" -gt 0 ]; then
    .venv/bin/atomvla sim collect --task cube_to_bowl --episodes "$POS" --seed "$POS_SEED" --perturbation position --out "$WORK/demos"
  fi; }
wait
.venv/bin/atomvla dataset export "$WORK/demos" --cameras head --out "$WORK/dataset" --overwrite
.venv/bin/torchrun --standalone --nproc_per_node "$NPROC" -m atomvla_core.cli train sft --config demo \
  --dataset "$WORK/dataset" --steps "$STEPS" --stop-after "$STOP" --batch-size $(( 32 / NPROC )) --schedule cosine --warmup 200 --lr 5e-4 \
  --state-noise 0.2 --state-dropout 0.3 --log-every 50 --save-every 1000 --out "$WORK/checkpoint" --overwrite
.venv/bin/torchrun --standalone --nproc_per_node "$NPROC" -m atomvla_core.cli train sft --config demo \
  --dataset "$WORK/dataset" --steps "$OBJ_STEPS" --batch-size $(( 32 / NPROC )) --schedule cosine --warmup 100 --lr "$OBJ_LR" \
  --state-noise 0.2 --state-dropout 0.3 --object-loss "$OBJ_WEIGHT" --init "$WORK/checkpoint" \
  --log-every 50 --save-every 500 --out "$WORK/checkpoint_objects" --overwrite
# stage 3: more demos (new seeds only; the first ones stay in $WORK/demos), all of them exported again
half=$(( MORE_NONE / 2 ))
.venv/bin/atomvla sim collect --task cube_to_bowl --episodes "$half" --seed $(( TRAIN_START + NONE )) --out "$WORK/demos" &
{ .venv/bin/atomvla sim collect --task cube_to_bowl --episodes $(( MORE_NONE - half )) --seed $(( TRAIN_START + NONE + half )) --out "$WORK/demos"
  if [ "$MORE_POS" -gt 0 ]; then
    .venv/bin/atomvla sim collect --task cube_to_bowl --episodes "$MORE_POS" --seed $(( POS_SEED + POS )) --perturbation position --out "$WORK/demos"
  fi; }
wait
.venv/bin/atomvla dataset export "$WORK/demos" --cameras head --out "$WORK/dataset_all" --overwrite
.venv/bin/torchrun --standalone --nproc_per_node "$NPROC" -m atomvla_core.cli train sft --config demo \
  --dataset "$WORK/dataset_all" --steps "$MORE_STEPS" --batch-size $(( 32 / NPROC )) --schedule cosine --warmup 100 --lr "$MORE_LR" \
  --state-noise 0.2 --state-dropout 0.3 --object-loss "$OBJ_WEIGHT" --init "$WORK/checkpoint_objects" \
  --log-every 50 --save-every 500 --out "$WORK/checkpoint_more" --overwrite
# stage 5 (the committed checkpoint): JITTER_NONE + JITTER_POS demos of the same layouts (seeds
# 0.. and 500..) with the grasp aimed off the cube (up to 1.5 cm and 45 deg), so the demos show
# off-square grasps followed by the lift; stage 3's demos + these -> a third dataset; warm start
# from stage 3, JITTER_STEPS cosine steps at MORE_LR with the object loss
half=$(( JITTER_NONE / 2 ))
J="--grasp-jitter-m 0.015 --grasp-jitter-deg 45"
.venv/bin/atomvla sim collect --task cube_to_bowl --episodes "$half" --seed "$TRAIN_START" $J --out "$WORK/demos_jitter" &
{ .venv/bin/atomvla sim collect --task cube_to_bowl --episodes $(( JITTER_NONE - half )) --seed $(( TRAIN_START + half )) $J --out "$WORK/demos_jitter"
  if [ "$JITTER_POS" -gt 0 ]; then
    .venv/bin/atomvla sim collect --task cube_to_bowl --episodes "$JITTER_POS" --seed "$POS_SEED" --perturbation position $J --out "$WORK/demos_jitter"
  fi; }
wait
rm -rf "$WORK/mix" && mkdir -p "$WORK/mix"
for f in "$WORK"/demos/*.mcap "$WORK"/demos/*.subtasks.json "$WORK"/demos_jitter/*; do ln -s "$(realpath "$f")" "$WORK/mix/"; done
.venv/bin/atomvla dataset export "$WORK/mix" --cameras head --out "$WORK/dataset_jitter" --overwrite
.venv/bin/torchrun --standalone --nproc_per_node "$NPROC" -m atomvla_core.cli train sft --config demo \
  --dataset "$WORK/dataset_jitter" --steps "$JITTER_STEPS" --batch-size $(( 32 / NPROC )) --schedule cosine --warmup 100 --lr "$MORE_LR" \
  --state-noise 0.2 --state-dropout 0.3 --object-loss "$OBJ_WEIGHT" --init "$WORK/checkpoint_more" \
  --log-every 50 --save-every 500 --out "$WORK/checkpoint_jitter" --overwrite
fi  # SKIP_TO_STAGE6
FINAL=$STAGE5
if [ "${GEN:-1}" = 1 ]; then
GEN_MODE=--overwrite; [ -n "${RESUME:-}" ] && GEN_MODE=--resume  # RESUME=1: continue an interrupted stage 6
# stage 6: the generalisation recipe (seeds: none 0-299, position 500-599, jitter 0-99 as before;
# train_distractor 300-499, train_height 600-799, train_paraphrase 800-899, train_all 900-999)
G="$WORK/demos_gen"
J="--grasp-jitter-m 0.015 --grasp-jitter-deg 45"
# the head camera only (what the demo config reads): half the collection time and a third of the disk
collect() { .venv/bin/atomvla sim collect --task cube_to_bowl --cameras head --out "$G" "$@" >/dev/null; }
{ collect --episodes 300 --seed "$TRAIN_START"; collect --episodes 100 --seed "$POS_SEED" --perturbation position
  collect --episodes 100 --seed "$TRAIN_START" $J; collect --episodes 100 --seed $(( TRAIN_START + 800 )) --perturbation train_paraphrase; } &
{ collect --episodes 200 --seed $(( TRAIN_START + 300 )) --perturbation train_distractor
  collect --episodes 200 --seed $(( TRAIN_START + 600 )) --perturbation train_height
  collect --episodes 100 --seed $(( TRAIN_START + 900 )) --perturbation train_all; } &
wait
.venv/bin/atomvla dataset export "$G" --cameras head --out "$WORK/dataset_gen" --overwrite
.venv/bin/torchrun --standalone --nproc_per_node "$NPROC" -m atomvla_core.cli train sft --config demo \
  --dataset "$WORK/dataset_gen" --steps "$GEN_STEPS" --stop-after "$GEN_STOP" --batch-size $(( 32 / NPROC )) --schedule cosine --warmup 100 --lr "$MORE_LR" \
  --state-noise 0.2 --state-dropout 0.3 --object-loss "$OBJ_WEIGHT" --init "$STAGE5" \
  --log-every 50 --save-every 500 --out "$WORK/checkpoint_gen" "$GEN_MODE"
FINAL=$WORK/checkpoint_gen
fi  # GEN
if [ "${WIDE:-1}" = 1 ]; then
# stage 7 (issue 26, the committed checkpoint; WIDE=0 stops at stage 6; SKIP_TO_STAGE7=1 STAGE6=DIR starts here from a stage-6 checkpoint):
# distractors from the wider training pool (train_distractor_wide: large, saturated objects in the
# hues the first pool lacked), with a share of every earlier kind so nothing is forgotten; warm
# start from stage 6, WIDE_STEPS cosine steps at WIDE_LR with the object loss.
# Seeds (one episode file per seed, so disjoint ranges): train_distractor_wide 300-499 and 100-149,
# none 0-99, position 550-599, train_height 600-699, train_paraphrase 800-849, train_all 900-949.
[ -n "${STAGE6:-}" ] && FINAL=$STAGE6
W="$WORK/demos_wide"
WIDE_MODE=--overwrite; [ -n "${RESUME:-}" ] && WIDE_MODE=--resume
collect() { .venv/bin/atomvla sim collect --task cube_to_bowl --cameras head --out "$W" "$@" >/dev/null; }
{ collect --episodes 125 --seed $(( TRAIN_START + 300 )) --perturbation train_distractor_wide
  collect --episodes 100 --seed "$TRAIN_START"; collect --episodes 50 --seed $(( POS_SEED + 50 )) --perturbation position
  collect --episodes 50 --seed $(( TRAIN_START + 800 )) --perturbation train_paraphrase; } &
{ collect --episodes 75 --seed $(( TRAIN_START + 425 )) --perturbation train_distractor_wide
  collect --episodes 50 --seed $(( TRAIN_START + 100 )) --perturbation train_distractor_wide
  collect --episodes 100 --seed $(( TRAIN_START + 600 )) --perturbation train_height
  collect --episodes 50 --seed $(( TRAIN_START + 900 )) --perturbation train_all; } &
wait
.venv/bin/atomvla dataset export "$W" --cameras head --out "$WORK/dataset_wide" --overwrite
.venv/bin/torchrun --standalone --nproc_per_node "$NPROC" -m atomvla_core.cli train sft --config demo \
  --dataset "$WORK/dataset_wide" --steps "${WIDE_STEPS:-1500}" --batch-size $(( 32 / NPROC )) --schedule cosine --warmup 100 --lr "${WIDE_LR:-2e-4}" \
  --state-noise 0.2 --state-dropout 0.3 --object-loss "$OBJ_WEIGHT" --init "$FINAL" \
  --log-every 50 --save-every 500 --out "$WORK/checkpoint_wide" "$WIDE_MODE"
FINAL=$WORK/checkpoint_wide
fi  # WIDE
if [ "${INSTALL:-1}" = 1 ] && [ "$(realpath "$FINAL")" != "$(realpath checkpoints/demo)" ]; then
rm -rf checkpoints/demo && mkdir -p checkpoints/demo
# the committed checkpoint is what inference needs: config, weights, normalisation, tokenizer
cp -r "$FINAL"/{config.json,model.safetensors,normalization.json,preprocessor_config.json,tokenizer,metrics.jsonl} checkpoints/demo/
echo "[train_demo_checkpoint] wrote checkpoints/demo; check it: atomvla eval sim --episodes 50 --seed 1000 --out runs/eval_demo"
else
echo "[train_demo_checkpoint] checkpoints/demo left as it was; the run's checkpoint: $FINAL"
fi

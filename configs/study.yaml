# The study of issue 27: the paper's claims measured on the R1 Lite sim tasks.
#   atomvla study run --config configs/study.yaml --out runs/study [--rows R2,R3] [--tasks cube_to_bowl]
# Every row is one policy trained on all the tasks together, on the same demos, for the same steps.
# Each step runs once: a rerun skips what finished and resumes what did not (collect and eval resume
# episode by episode, SFT from its last --save-every checkpoint).

tasks: [cube_to_bowl, stack_bowls, fruit_into_basket, open_drawer, drawer_tidy]

demos:
  # Episodes per task and variation, on consecutive training seeds from `seed` (all < 1000). The
  # paper's 100 a task, in stage 7's mix (issue 26): the training variations' pools never meet the
  # evaluation's. The scripted expert keeps only its successes (>= 95 % on every task).
  seed: 0
  per_task:
    none: 20
    position: 10
    train_distractor_wide: 40
    train_height: 15
    train_paraphrase: 10
    train_all: 5
  image_size: 320x180
  cameras: [head]

train:
  # `atomvla train sft` options, the same for every row (the budget is written to the report).
  # 20000 steps (~5 epochs of the 123570 frames at batch 32): at 6000 (1.5 epochs) R3 reached loss 0.077
  # and 2/30 on development seeds 4000-4005 of the five tasks (docs/results.md); the single-task demo
  # checkpoint took ~23000 steps to 0.047. About 2.5 h a row on 2 CPU cores.
  config: demo
  steps: 20000
  batch_size: 32
  lr: 5.0e-4
  schedule: cosine
  warmup: 200
  state_noise: 0.2
  state_dropout: 0.3
  object_loss: 0.2
  save_every: 500
  nproc: 2 # torchrun processes (DDP over gloo on a CPU); the global batch does not depend on it

world_model:
  # `atomvla train world-model` on the same dataset, for the GRPO rows (one per chunk size they start
  # from; single process). tiny: a seeded random V-JEPA2 at 64 px (no pretrained weights here) and a
  # 2-block predictor; the predictor alone trains.
  config: tiny
  steps: 3000
  batch_size: 64
  save_every: 500

reward_check:
  # `atomvla study reward-check` of the world model, per task, on development seeds (issue 27 part 5):
  # does its reward rank candidate chunks the way the sim does? Runs after the world model trains.
  episodes: 10
  seed: 2000
  k: 8

grpo:
  # `atomvla train grpo` options, the same for every GRPO row (the rows differ in reward weights only)
  steps: 200
  states_per_step: 4 # per process: 8 states x 10 candidates an update with nproc 2
  candidates: 10
  state_stride: 10
  save_every: 25
  nproc: 2

peer:
  # R0's `lerobot-train` (study/peer.py): LeRobot's own ACT (LeRobot 0.4.4 in its own venv, .venv/lerobot:
  # `make lerobot-venv`, ~8 GB) on the same demos at the resolution our policy reads (160x96, the
  # export/160x96 step) and at the study's chunk size (10, as R1-R3), LeRobot's defaults otherwise
  # (52M parameters) except no ImageNet backbone weights (torchvision would download them; our backbone
  # starts from random weights too). The same steps and global batch as train:. Measured alone on these
  # 2 cores: 4.2 s a step (8 s with ACT's default 100-step chunk, 14 s at 320x180), so ~23 h here;
  # `device: cuda` on a GPU host (`study run --rows R0 --only train` there) takes minutes.
  image_size: 160x96
  steps: 20000
  batch_size: 32
  save_every: 500
  num_workers: 2
  device: cpu
  options:
    policy.chunk_size: 10
    policy.n_action_steps: 10

rows:
  # name: the `train sft` options that make the row differ, or for a GRPO row `grpo_from` (the SFT row
  # it starts from, also its KL reference), its reward weights (default 0.3 / 0.4 / 0.3) and `reward`
  # (world-model, or sim: R7), or for the peer row `peer` (what a user would pick instead, trained by
  # its own project's trainer and served to the same evaluation).
  R0: {peer: lerobot_act}
  R1: {input_mode: image_only}
  R2: {input_mode: instruction}
  R3: {input_mode: instruction_subtask}
  R3_chunk4: {input_mode: instruction_subtask, chunk_size: 4}
  R3_chunk16: {input_mode: instruction_subtask, chunk_size: 16}
  R3_chunk32: {input_mode: instruction_subtask, chunk_size: 32}
  R4: {grpo_from: R3} # E_sub + E_goal + D
  R5: {grpo_from: R3, lambda_goal: 0.0} # E_sub + D
  R6: {grpo_from: R3, lambda_sub: 0.0} # E_goal + D
  R7: {grpo_from: R3, reward: sim} # the sim's own outcome in place of the world model (train/sim_reward.py)

eval:
  # The same seeds in every row (paired). standard: `st_episodes` unperturbed layouts; ge: the four
  # generalisation perturbations on `ge_seeds` layouts each (equal shares). Test range: 5000-5999,
  # each final checkpoint once; compare variants on the development range (1000-4999) first.
  seed: 5000
  dev_seed: 1000
  st_episodes: 50
  ge_seeds: 13
  inference_delay: "0.05" # fixed, stated inference delay (s): the numbers do not depend on machine load
  envs: 8
  workers: 2

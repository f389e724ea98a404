#!/usr/bin/env bash
# `make demo`: one episode of the full stack in simulation — MuJoCo shim + camera + policy +
# subtask monitor + streamer + recorder — loopback-only, in this run's own ROS_DOMAIN_ID, with the
# project's demo checkpoint (trained on its own scripted sim demos: scripts/train_demo_checkpoint.sh).
# Prints task success, the subtask sequence, chunk latency, control-loop statistics, the MCAP path and
# the head camera's contact sheet PNG + mp4 written next to it. The layout is held-out seed 1000
# (run sim's default; seeds < 1000 trained the checkpoint).
# Extra arguments go to `atomvla run sim`, e.g.  bash scripts/demo.sh --seed 1003 --perturbation height
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/ros_env.sh
CKPT=checkpoints/demo
if [ ! -f "$CKPT/config.json" ]; then
  echo "[demo] $CKPT is missing; rebuild it with: bash scripts/train_demo_checkpoint.sh" >&2
  exit 1
fi
out=runs/demo/$(date +%Y%m%d_%H%M%S)
mkdir -p "$out"
echo "[demo] ROS_DOMAIN_ID=$ROS_DOMAIN_ID, loopback only; logs and recording in $out"
# --policy-cameras: the recording holds the view the policy reads (head); rendering the two wrist
# views too costs the policy's inference a third of a core on a 2-core machine
# Sim time at half speed (ATOMVLA_DEMO_RTF): every node runs on the shim's /clock, so on a 2-core CPU
# the policy's ~100-250 ms inference costs half as much simulated time (closer to a GPU on the robot)
rtf=${ATOMVLA_DEMO_RTF:-0.5}
loopback_only .venv/bin/atomvla run sim --checkpoint "$CKPT" --duration 75 --real-time-factor "$rtf" --record "$out" --log-dir "$out/logs" --policy-cameras "$@"

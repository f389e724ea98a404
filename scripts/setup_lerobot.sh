#!/usr/bin/env bash
# .venv/lerobot: LeRobot's interpreter (requirements/lerobot.txt), where the study's peer row R0 trains
# (`lerobot-train`, study/peer.py) and is served (python -m atomvla_core.peers.lerobot_server).
# Idempotent: reinstalls only when requirements/lerobot.txt changed (stamp .venv/lerobot/.stamp).
# ~8 GB on disk (~3 GB of wheels, mostly the CUDA build of torch 2.10): not part of make setup.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null || PY=python3
STAMP=.venv/lerobot/.stamp
if [ -f "$STAMP" ] && [ "$STAMP" -nt requirements/lerobot.txt ]; then exit 0; fi
if [ ! -x .venv/lerobot/bin/python ]; then
  echo "[setup] creating .venv/lerobot (LeRobot 0.4.4, torch 2.10; ~8 GB)"
  "$PY" -m venv .venv/lerobot
fi
.venv/lerobot/bin/python -m pip install -q -r requirements/lerobot.txt
# a smoke check: ACT and the policy server import (no weights, no dataset)
PYTHONPATH=atomvla_core .venv/lerobot/bin/python -c "
from lerobot.policies.act.modeling_act import ACTPolicy
import atomvla_core.peers.lerobot_server"
touch "$STAMP"

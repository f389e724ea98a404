#!/usr/bin/env bash
# .venv/libero: the LIBERO benchmark's interpreter (requirements/libero.txt), where
# `atomvla eval libero` runs its episodes (python -m atomvla_core.libero). Idempotent: reinstalls
# only when requirements/libero.txt changed (stamp .venv/libero/.stamp). ~2 GB, ~350 MiB of wheels.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null || PY=python3
STAMP=.venv/libero/.stamp
if [ -f "$STAMP" ] && [ "$STAMP" -nt requirements/libero.txt ]; then exit 0; fi
if [ ! -x .venv/libero/bin/python ]; then
  echo "[setup] creating .venv/libero (LIBERO / LIBERO-PRO, mujoco 2.3.7)"
  "$PY" -m venv .venv/libero
fi
.venv/libero/bin/python -m pip install -q -r requirements/libero.txt
# a smoke check that the suites load (no rendering, no policy)
.venv/libero/bin/python -c "from libero.libero import benchmark; assert 'libero_spatial_lan' in benchmark.get_benchmark_dict()"
touch "$STAMP"

"""Every benchmarks/*.py runs its --quick smoke run to the end and prints figures (issue 14 §5).

The benchmarks assert nothing about their figures; this only catches a benchmark that crashes or
hangs (an API it uses changed). Found by glob, so a new benchmark is covered without editing this
file; one that uses ROS (imports rclpy or atomvla_ros) is also marked `ros`.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BENCHMARKS = sorted((REPO / "benchmarks").glob("*.py"))
TIMEOUT_S = 180
USES_ROS = re.compile(r"\b(rclpy|atomvla_ros)\b")
FIGURE = re.compile(r"\d+\.\d+")  # a decimal figure: every benchmark prints medians / rates / ratios


def _param(path: Path):
    marks = [pytest.mark.slow]
    if USES_ROS.search(path.read_text()):
        marks.append(pytest.mark.ros)
    return pytest.param(path, marks=marks, id=path.stem)


def _kill_session(pgid: int) -> None:
    try:
        os.killpg(pgid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def test_benchmarks_found() -> None:
    assert BENCHMARKS, "no benchmarks/*.py"


@pytest.mark.parametrize("path", [_param(p) for p in BENCHMARKS])
def test_benchmark_quick(path: Path) -> None:
    # tests/conftest.py put this run's ROS_DOMAIN_ID (and MUJOCO_GL, offline HF) in os.environ
    env = {"MUJOCO_GL": "egl", **os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "PYTHONUNBUFFERED": "1"}
    # -P: the repo root never goes on sys.path ahead of the installed packages; own session, so a
    # hang kills the nodes a benchmark started too
    proc = subprocess.Popen(
        [sys.executable, "-P", str(path), "--quick"],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
        text=True,
        start_new_session=True,
    )
    timed_out = False
    try:
        out, _ = proc.communicate(timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        timed_out = True
        _kill_session(proc.pid)
        out, _ = proc.communicate()
    finally:
        _kill_session(proc.pid)  # whatever it started and left behind
        proc.wait()
    tail = out[-4000:]
    assert not timed_out, f"{path.name} --quick ran past {TIMEOUT_S} s; output tail:\n{tail}"
    assert proc.returncode == 0, f"{path.name} --quick exited {proc.returncode}; output tail:\n{tail}"
    assert FIGURE.search(out), f"{path.name} --quick printed no figures; output tail:\n{tail}"

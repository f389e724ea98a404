"""Every benchmarks/*.py runs its --quick smoke run to the end and prints its figures (issue 14 §5).

The benchmarks assert nothing about their values (these machines are shared); this catches a
benchmark that crashes, hangs, or stops measuring what it reports: each must print its named
figures with numbers in them (FIGURES below: the lines a closing note quotes, its baselines and
ratios included), and no NaN or '?' placeholder. Found by glob: a new benchmark fails here until
its figures are listed. One that uses ROS (imports rclpy or atomvla_ros) is also marked `ros`.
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
USES_LIBERO = re.compile(r"^\s*from libero\.libero import", flags=re.MULTILINE)  # runs in .venv/libero
LIBERO_PY = REPO / ".venv" / "libero" / "bin" / "python"
N = r"\d+(?:\.\d+)?"  # a number
# Per benchmark, the figure lines its --quick run must print (regex, searched line by line).
FIGURES: dict[str, tuple[str, ...]] = {
    "cloth_step_cost": (
        rf"^\s+rigid, implicitfast \(baseline\)\s+{N}\s+1\.00x\s+{N}\s+1\.00x",
        rf"^\s+6x6 towel, edge equality, implicitfast\s+{N}\s+{N}x\s+{N}\s+{N}x",
        rf"^cloth\s+(control-period cost of a stable towel .*: cheapest {N}x, dearest {N}x|no towel stayed stable)",
    ),
    "closed_loop": (
        r"^oracle\s+\d+/\d+\s+\d+%\s+\d+-\d+ %",
        rf"^checkpoint \(demo\)\s+\d+/\d+\s+\d+%\s+\d+-\d+ %\s+\S+\s+{N}\s+{N}\s+{N}\s+{N}$",
    ),
    "data": (
        rf"recorded {N} s: \d+ messages \({N} msg/s\)",
        rf"ratio read\s+ours/rosbags = {N}",
        rf"ratio read\+decode\s+ours/rosbags = {N}",
        rf"full extraction .*: {N} frames/s",
    ),
    "dataloader": (rf"^in RAM\s+{N}\s+{N}", rf"^stream, 0 workers\s+{N}\s+{N}"),
    "eval": (rf"rebuild / rosbags read\+deserialize = {N}; timeline / rosbags read\+deserialize = {N}",),
    "libero_throughput": (
        rf"every step \(published clients\)\s+{N} episodes/h",
        rf"consumed steps only \(harness\)\s+{N} episodes/h",
        rf"ratio: {N}x episodes per hour",
    ),
    "eval_throughput": (
        rf"^envs 1 workers 1 \(\d+ thr\)\s+{N}\s+1\.00x\s+{N}\s+{N}\s+{N} % /\s*{N} % /\s*{N} % /\s*{N} %\s+0/\d+",
        rf"^envs 2 workers 1\s+{N}\s+{N}x\s+{N}\s+{N}\s+{N} % /.*\s+\d+/\d+",
    ),
    "feedback_intake": (
        rf"^callbacks\s+{N}\s+{N}",
        rf"^LatestReader\s+{N}\s+{N}",
        rf"CPU ratio LatestReader / callbacks: {N}",
    ),
    "grasp_detection": (rf"per frame\s*: precision {N} .*recall {N}", rf"per episode: precision {N}, recall {N}"),
    "grpo": (
        rf"scoring\s+batched K=\d+:\s+{N} cand/s\s+one at a time:\s+{N} cand/s\s+ratio\s+{N}x",
        rf"^grpo\s+\d+ states x K=\d+ per step.*{N} cand/s",
    ),
    "policy": (
        rf"SFT step, batch \d+: R=1 {N} steps/s",
        rf"predict_chunk p50: K=10 {N} ms \(baseline\), K=4 {N} ms, ratio K4/K10 {N}",
    ),
    "runtime": (
        rf"-> 64x64: ours \(full decode \+ model resize\) {N} ms; full decode \+ bilinear {N} ms \(ours / it {N}x\)",
        rf"-> ours vs LeRobot-style threshold: starvations \d+ vs \d+, observation age p50 ratio {N}x",
        rf"camera stamp -> chunk published: p50 {N} ms, p90 {N} ms",
        rf"control loop with the policy running: period mean {N} ms, p99 {N} ms",
    ),
    "policy_server": (
        rf"^in process\s+{N} ms",
        rf"^served\s+{N} ms\s+added [+-]{N} ms \({N}x\)",
        rf"^transport only\s+{N} ms",
    ),
    "sim": (
        r"physics\s+raw mj_step\s+\d+ steps/s",
        rf"^\s+224x224\s+head\s+{N}\s+{N}\s+{N}",
        rf"feedback_arm_left received\s+{N} Hz\s+node\s+{N} Hz",
    ),
    "streamer": (
        rf"streamer / baseline:\s+zoh: arm RMS {N}x.*linear: arm RMS {N}x",
        rf"^consistent\s+streamer/linear arm RMS {N}x; streamer violations \d+",
    ),
    "train_throughput": (
        rf"^load \d+ demos \(\d+ frames\): decode \+ resize {N} s \(before\), frame cache {N} s \(after, {N}x\)",
        rf"^\s+before \(\d+ threads?\)\s+{N} samples/s \(1\.00x; 1\.00x\)\s+{N} /\s+{N} /\s+{N} /\s+{N}",
        rf"^\s+after, 1 thread\s+{N} samples/s \({N}x; {N}x\)",
        rf"^wm\s+tiny config, batch 64: per-tensor AdamW \(before\) {N} samples/s, fused AdamW \(after\) {N} samples/s \({N}x\)",
        rf"^grpo demo config, .*\(before\) {N} cand/s, once per state \(after\) {N} cand/s \({N}x\)",
    ),
    "tracking_guard": (rf"largest sustained error over all runs {N} rad; threshold {N} rad = {N}x",),
}
PLACEHOLDER = re.compile(r"\bnan\b|(?<=\s)\?(?=[\s,)]|$)", re.IGNORECASE | re.MULTILINE)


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


def test_benchmarks_found_and_each_lists_its_figures() -> None:
    assert BENCHMARKS, "no benchmarks/*.py"
    assert {p.stem for p in BENCHMARKS} == set(FIGURES), "list each benchmark's figure lines in FIGURES"


def _run_in_process(path: Path) -> str:
    """Run the benchmark's main() here (no new interpreter, torch and transformers already
    imported: most of a quick run's cost otherwise); what it changes of the process is put back."""
    import contextlib
    import io
    import runpy

    import torch

    threads, env, argv = torch.get_num_threads(), dict(os.environ), list(sys.argv)
    buf = io.StringIO()
    try:
        sys.argv = [str(path), "--quick"]
        with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
            runpy.run_path(str(path), run_name="__main__")
    except SystemExit as e:
        assert not e.code, f"{path.name} --quick exited {e.code}; output tail:\n{buf.getvalue()[-4000:]}"
    finally:
        torch.set_num_threads(threads)
        os.environ.clear()
        os.environ.update(env)
        sys.argv = argv
    return buf.getvalue()


def _run_in_session(path: Path, python: Path | None = None) -> str:
    """Run the benchmark in a process session of its own, so a hang kills the nodes it started too
    (`python`: another interpreter, e.g. LIBERO's, with the repo's atomvla_core on its path)."""
    # tests/conftest.py put this run's ROS_DOMAIN_ID (and MUJOCO_GL, offline HF) in os.environ
    env = {"MUJOCO_GL": "egl", **os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "PYTHONUNBUFFERED": "1"}
    if python is not None:
        env["PYTHONPATH"] = str(REPO / "atomvla_core")
    # -P: the repo root never goes on sys.path ahead of the installed packages
    proc = subprocess.Popen(
        [str(python or sys.executable), "-P", str(path), "--quick"],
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
    return out


@pytest.mark.parametrize("path", [_param(p) for p in BENCHMARKS])
def test_benchmark_quick(path: Path) -> None:
    # a benchmark that starts ROS nodes runs in its own session (a hang must not leave nodes
    # behind); the others in this process (pytest-timeout ends a hang there)
    text = path.read_text()
    if USES_LIBERO.search(text):
        if not LIBERO_PY.exists():
            pytest.skip("LIBERO's venv .venv/libero is not built (make libero)")
        out = _run_in_session(path, LIBERO_PY)
    else:
        out = _run_in_session(path) if USES_ROS.search(text) else _run_in_process(path)
    tail = out[-4000:]
    missing = [rx for rx in FIGURES[path.stem] if not re.search(rx, out, flags=re.MULTILINE)]
    assert not missing, f"{path.name} --quick did not print these figures: {missing}; output tail:\n{tail}"
    bad = PLACEHOLDER.findall(out)
    assert not bad, f"{path.name} --quick printed placeholders {bad} instead of figures; output tail:\n{tail}"

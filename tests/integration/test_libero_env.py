"""LIBERO in its own interpreter (.venv/libero, `make libero`; make setup builds it): real episodes
of the harness, rendering only what the policy consumes against rendering every step, and
`atomvla eval libero` against a policy served with openpi's protocol."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from atomvla_core.paths import demo_checkpoint
from atomvla_core.serve.server import PolicyServer

REPO = Path(__file__).resolve().parents[2]
LIBERO_PY = REPO / ".venv" / "libero" / "bin" / "python"
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not LIBERO_PY.exists(), reason="LIBERO's venv .venv/libero is not built (make libero)"),
]


def _libero_env() -> dict:
    return dict(os.environ, PYTHONPATH=str(REPO / "atomvla_core"), MUJOCO_GL="egl")


def test_rendering_only_the_consumed_steps_gives_the_policy_the_same_observations():
    out = subprocess.run(
        [str(LIBERO_PY), str(REPO / "tests" / "integration" / "libero_venv_checks.py"), "--episodes"],
        env=_libero_env(),
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    lines = [x for x in out.stdout.splitlines() if x.startswith("RESULT ")]
    assert out.returncode == 0 and lines, out.stderr[-3000:]
    r = json.loads(lines[-1][len("RESULT ") :])
    assert r["resize_matches_openpi"], "resize_with_pad differs from openpi-client's image_tools"
    c, e = r["consumed"], r["every"]
    # the case was exercised: the policy was asked 6 times (24 steps, re-planning every 4), the arm
    # moved and the images changed between requests
    assert c["requests"] == e["requests"] == 6 and c["eef_moved"] > 0.05
    assert r["distinct_agentview_images"] == 6
    assert r["same_images"] and r["same_states"]
    assert c["render_steps"] == 1 + 6 and e["render_steps"] == 10 + 24  # the last wait step + one per request
    # (what the saved renders are worth in time: benchmarks/libero_throughput.py, not a timed test)


class PandaDown:
    """A Panda policy behind the server: the EEF down, the gripper open; counts its calls."""

    def __init__(self) -> None:
        self.calls, self.prompts = 0, []

    def predict_chunk(self, images, state, instruction, subtask="", *, seed=None, num_steps=None):
        self.calls += 1
        self.prompts.append(instruction)
        assert images["agentview"].shape == (96, 96, 3) and state.shape == (8,)
        a = np.zeros((8, 7))
        a[:, 2], a[:, 6] = -0.5, -1.0
        return a


def _eval(out: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "atomvla_core.cli", "eval", "libero", "--out", str(out), *args],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )


def test_eval_libero_runs_a_served_policy_and_resumes(tmp_path):
    pol = PandaDown()
    meta = {"server": "test", "image_size": [96, 96], "action_horizon": 8}
    srv = PolicyServer(pol, ("agentview", "wrist"), 8, meta, port=0)
    srv.start()
    try:
        args = ("--suite", "libero_object_lan", "--tasks", "2", "--trials", "1", "--max-steps", "8", "--videos", "1")
        run = _eval(tmp_path / "ev", "--server", f"ws://127.0.0.1:{srv.port}", *args)
        assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-3000:]
        assert pol.calls == 2  # 8 steps, a chunk executed 4 actions at a time
        m = json.loads((tmp_path / "ev" / "metrics.json").read_text())
        s = m["suites"]["libero_object_lan"]
        assert s["overall"]["trials"] == 1 and s["tasks"]["2"]["instruction"] == pol.prompts[0]
        assert m["run"]["protocol"]["image_size"] == 96 and m["run"]["protocol"]["prompt"] == "env"
        assert [e["init_state"] for e in m["episodes"]] == [0]  # every episode is in the record
        assert (tmp_path / "ev" / "index.html").exists()
        assert len(list((tmp_path / "ev" / "videos").glob("*.mp4"))) == 1
        (ep,) = [json.loads(x) for x in (tmp_path / "ev" / "episodes.jsonl").read_text().splitlines()]
        assert ep["steps"] == 8 and ep["inferences"] == 2 and not ep["success"]
        again = _eval(tmp_path / "ev", "--server", f"ws://127.0.0.1:{srv.port}", *args)
        assert again.returncode == 0 and pol.calls == 2, "the rerun redid a finished episode"
    finally:
        srv.stop()


def test_eval_libero_refuses_a_checkpoint_of_another_embodiment(tmp_path):
    run = _eval(tmp_path / "ev", "--suite", "libero_spatial", "--checkpoint", str(demo_checkpoint()))
    assert run.returncode != 0
    assert "LIBERO's Panda needs 8-D state and 7-D OSC_POSE actions" in run.stdout + run.stderr
    bad = _eval(tmp_path / "ev", "--suite", "libero_91", "--server", "ws://127.0.0.1:9")
    assert bad.returncode != 0 and "unknown LIBERO suite 'libero_91'" in bad.stdout + bad.stderr


def test_the_scripted_expert_solves_a_spatial_and_an_object_task_through_the_cli(tmp_path):
    """The harness validated end to end: the expert (from the sim's state, OSC_POSE actions) puts the
    bowl on the plate and the soup in the basket; the env's done flag says so. Spatial task 6 (the
    bowl at the back, next to the cookie box) needs the near rim side and a re-planned grasp after
    the first one misses: it failed 3 of 3 before either."""
    for suite, tasks in (("libero_spatial", "0,6"), ("libero_object", "0")):
        out = tmp_path / suite
        run = _eval(out, "--suite", suite, "--policy", "expert", "--tasks", tasks, "--trials", "1", "--videos", "0")
        assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-3000:]
        eps = [json.loads(x) for x in (out / "episodes.jsonl").read_text().splitlines()]
        assert len(eps) == len(tasks.split(",")) and all(ep["success"] for ep in eps), eps
        assert all(ep["render_steps"] == 0 for ep in eps)  # the expert reads the sim, never the cameras
        assert json.loads((out / "run.json").read_text())["policy"] == "expert"


class GraspingPanda(PandaDown):
    """Closes the gripper from its first answer on and records the subtask each request carried."""

    def __init__(self) -> None:
        super().__init__()
        self.subtasks: list[str] = []

    def predict_chunk(self, images, state, instruction, subtask="", *, seed=None, num_steps=None):
        self.subtasks.append(subtask)
        a = super().predict_chunk(images, state, instruction, subtask, seed=seed, num_steps=num_steps)
        a[:, 6] = 1.0
        return a


def test_a_subtask_conditioned_server_is_sent_the_tracked_subtask(tmp_path):
    from atomvla_core.libero.subtasks import GRASP_STEPS

    pol = GraspingPanda()
    meta = {"server": "test", "image_size": [96, 96], "action_horizon": 8, "input_mode": "instruction_subtask"}
    srv = PolicyServer(pol, ("agentview", "wrist"), 8, meta, port=0)
    srv.start()
    try:
        run = _eval(
            tmp_path / "ev",
            *("--server", f"ws://127.0.0.1:{srv.port}", "--suite", "libero_object", "--tasks", "0"),
            *("--trials", "1", "--max-steps", "16", "--videos", "0"),
        )
        assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-3000:]
    finally:
        srv.stop()
    # 4 requests of 4 executed closing actions: the pick subtask until GRASP_STEPS closes were executed
    switch = GRASP_STEPS // 4
    assert pol.subtasks == ["pick up the alphabet soup"] * switch + ["place the alphabet soup in the basket"] * (
        4 - switch
    )


def test_recorded_expert_demos_import_as_a_panda_dataset_and_the_recorder_resumes(tmp_path):
    """One expert demo on a training layout (seed 3), in LIBERO's HDF5 layout, imported for SFT."""
    rec = [str(LIBERO_PY), "-m", "atomvla_core.libero.record", "--suite", "libero_object", "--tasks", "0"]
    args = ["--seeds", "3", "--out", str(tmp_path / "demos"), "--no-progress"]
    first = subprocess.run(rec + args, env=_libero_env(), capture_output=True, text=True, timeout=600, check=False)
    assert first.returncode == 0, first.stderr[-3000:]
    assert json.loads(first.stdout.splitlines()[-1])["recorded"] == 1
    again = subprocess.run(rec + args, env=_libero_env(), capture_output=True, text=True, timeout=600, check=False)
    assert json.loads(again.stdout.splitlines()[-1]) == {
        "task": "pick_up_the_alphabet_soup_and_place_it_in_the_basket",
        "recorded": 0,
        "failed": 0,
        "skipped": 1,
    }
    test = subprocess.run(
        [
            str(LIBERO_PY),
            "-m",
            "atomvla_core.libero.record",
            "--suite",
            "libero_object",
            "--seeds",
            "5000",
            "--out",
            "x",
        ],
        env=_libero_env(),
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert test.returncode == 2 and "training layouts use seeds 0..999" in test.stderr
    from atomvla_core.data.lerobot import read_dataset
    from atomvla_core.data.libero_import import import_libero

    import_libero(tmp_path / "demos", tmp_path / "ds", progress=False)
    (ep,) = list(read_dataset(tmp_path / "ds"))
    assert ep.embodiment == "libero_panda" and ep.instruction == "pick up the alphabet soup and place it in the basket"
    assert [s.instruction for s in ep.subtasks] == [
        "pick up the alphabet soup",
        "place the alphabet soup in the basket",
    ]
    assert 0 < ep.subtasks[1].start_frame < len(ep) - 1
    assert ep.images["image"].shape[1:] == (128, 128, 3) and ep.meta["provenance"]["seed"] == 3
    assert np.all(
        np.abs(ep.action) <= 1.0
    )  # OSC_POSE's range (the expert pre-shapes the fingers: -1..1, not only the ends)
    closed = np.flatnonzero(ep.action[:, 6] > 0)
    assert len(closed) > 0 and ep.state[closed[-1], 2] > ep.state[closed[0], 2] + 0.05  # it lifted what it grasped


def test_two_harness_workers_share_the_episodes_and_one_served_policy(tmp_path):
    pol = PandaDown()
    meta = {"server": "test", "image_size": [96, 96], "action_horizon": 8}
    srv = PolicyServer(pol, ("agentview", "wrist"), 8, meta, port=0)
    srv.start()
    try:
        args = ("--suite", "libero_object", "--tasks", "1,2", "--trials", "2", "--max-steps", "8", "--videos", "1")
        run = _eval(tmp_path / "ev", "--server", f"ws://127.0.0.1:{srv.port}", "--workers", "2", *args)
        assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-3000:]
    finally:
        srv.stop()
    eps = [json.loads(x) for x in (tmp_path / "ev" / "episodes.jsonl").read_text().splitlines()]
    # each (task, init state) exactly once across the two processes, each asked for 2 chunks
    assert sorted((e["task_id"], e["init_state"]) for e in eps) == [(1, 0), (1, 1), (2, 0), (2, 1)]
    assert pol.calls == 8 and srv.counts["connections"] == 2
    assert len(list((tmp_path / "ev" / "videos").glob("*.mp4"))) == 1


def test_the_committed_libero_checkpoint_runs_the_protocol_with_subtasks(tmp_path):
    """checkpoints/libero_object (scripts/train_libero_checkpoint.sh) served to the harness: 8 steps,
    two requests, each with the tracked subtask; the policy answers 7-D chunks within OSC_POSE's range."""
    ckpt = REPO / "checkpoints" / "libero_object"
    run = _eval(
        tmp_path / "ev",
        *("--suite", "libero_object", "--checkpoint", str(ckpt), "--tasks", "3", "--trials", "1"),
        *("--max-steps", "8", "--videos", "0"),
    )
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-3000:]
    (ep,) = [json.loads(x) for x in (tmp_path / "ev" / "episodes.jsonl").read_text().splitlines()]
    assert ep["inferences"] == 2 and ep["steps"] == 8
    meta = json.loads((tmp_path / "ev" / "run.json").read_text())["server_metadata"]
    assert meta["embodiment"] == "libero_panda" and meta["input_mode"] == "instruction_subtask"
    assert meta["image_size"] == [128, 128] and meta["action_dim"] == 7

"""`atomvla eval sim`: closed loop in MuJoCo through InferenceScheduler -> ChunkStreamer -> SimRobot.

A "policy" that replays the scripted expert's plan must succeed (the success predicate, the
streamer and the sim agree); one that holds still must time out; the inference delay passes in
sim time; the command runs end to end on an untrained tiny checkpoint (pipeline, not skill).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from atomvla_core.eval.errors import EvalInputError
from atomvla_core.eval.metrics import wilson_interval
from atomvla_core.eval.sim_eval import SimEvalConfig, SimEvaluator, evaluate_in_sim

pytestmark = pytest.mark.slow
RATE = 15.0


def _pose_matrix(p7: np.ndarray) -> np.ndarray:
    import mujoco

    T = np.eye(4)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(p7[3:7], dtype=float))
    T[:3, :3] = R.reshape(3, 3)
    T[:3, 3] = p7[:3]
    return T


class ExpertReplayPolicy:
    """Looks up the scripted expert's plan (made at the episode start from the sim's ground truth)
    at the observation time: what a perfect policy would output."""

    chunk_size = 10
    cameras = ("head",)

    def __init__(self) -> None:
        from atomvla_core.sim.expert import PickPlaceExpert

        self.expert = PickPlaceExpert()
        self.sim = None
        self.plan = None

    def predict_chunk(self, images, state, instruction, subtask="", *, seed=None):
        from atomvla_core.sim.tasks import get_task

        sim = self.sim
        if self.plan is None or sim.time < 1e-9:
            task, lay, poses = get_task(sim.layout.task), sim.layout, sim.object_poses()
            self.plan = self.expert.plan(
                state,
                lay.arm,
                _pose_matrix(poses[task.moved_object]),
                _pose_matrix(poses[task.target_object]),
                torso=sim.torso_position(),
            )
        k = int(round(sim.time * RATE))
        return self.plan.targets[np.minimum(np.arange(k, k + self.chunk_size), len(self.plan.targets) - 1)]


class HoldPolicy:
    chunk_size = 10
    cameras = ("head", "wrist_left")

    def __init__(self) -> None:
        self.seen: list[tuple] = []

    def predict_chunk(self, images, state, instruction, subtask="", *, seed=None):
        self.seen.append((sorted(images), images["head"].shape, instruction, subtask))
        return np.tile(np.asarray(state, float), (self.chunk_size, 1))


def test_expert_replay_succeeds_through_the_streamer():
    pol = ExpertReplayPolicy()
    cfg = SimEvalConfig(episodes=1, max_duration_s=20.0, camera_size=(32, 24), inference_delay_s=0.05, warmup=False)
    ev = SimEvaluator(pol, cfg)
    pol.sim = ev.sim
    try:
        ep = ev.run_episode("none", 0)
    finally:
        ev.close()
    assert ep.success and ep.end_reason == "success", ep.notes
    plan_s = len(pol.plan.targets) / RATE
    assert 0.5 * plan_s < ep.time_to_success_s < plan_s + 1.0  # succeeds while placing, not by accident at t=0
    assert ep.rejections == {} and ep.chunks_accepted == ep.inferences > 5
    assert ep.streamer["state"] == "following" and ep.streamer["tracking_faults"] == 0
    # the subtask monitor followed the pick and the place
    assert [e["from"] for e in ep.subtask_events][:1] == [0] and "gripper" in ep.subtask_events[0]["reason"]
    # the cube ended in the bowl: its centre within the bowl's inner radius, resting on its floor
    assert ep.object_to_target_m is not None and ep.object_to_target_m < 0.05
    assert -0.01 < ep.object_height_m < 0.03 and ep.to_dict()["object_to_target_m"] == ep.object_to_target_m


def test_hold_times_out_and_the_delay_passes_in_sim_time(tmp_path):
    from atomvla_core.eval.report import write_sim_report

    pol = HoldPolicy()
    cfg = SimEvalConfig(
        episodes=2,
        perturbations=("none", "paraphrase"),
        max_duration_s=0.8,
        camera_size=(40, 30),
        inference_delay_s=0.3,
        warmup=False,
    )
    res = evaluate_in_sim(pol, cfg)
    assert [(e.perturbation, e.seed) for e in res.episodes] == [
        ("none", 0),
        ("none", 1),
        ("paraphrase", 0),
        ("paraphrase", 1),
    ]
    for e in res.episodes:
        assert not e.success and e.end_reason == "timeout" and e.duration_s == pytest.approx(0.8, abs=0.011)
        # first inference at t = 0, its chunk reaches the streamer 0.3 s of sim time later
        assert e.chunk_times_s[0] == pytest.approx(0.3, abs=0.011)
        assert e.rejections == {} and e.chunks_accepted >= 1
        assert e.object_to_target_m > 0.05 and abs(e.object_height_m) < 0.005  # the cube never moved
        # holding the measured pose: the arm stays where it started
        assert (
            np.max(np.abs(e.trace_measured[-1] - e.trace_measured[0])[[0, 1, 2, 3, 4, 5, 7, 8, 9, 10, 11, 12]]) < 0.02
        )
    assert pol.seen[0][:2] == (["head", "wrist_left"], (30, 40, 3))
    assert res.episodes[2].instruction != res.episodes[0].instruction  # paraphrased
    rows = res.per_perturbation()
    assert [(r["perturbation"], r["successes"], r["episodes"]) for r in rows] == [("none", 0, 2), ("paraphrase", 0, 2)]
    assert rows[0]["ci95"] == list(wilson_interval(0, 2))
    index = write_sim_report(res, tmp_path / "rep")
    assert "timeout" in index.read_text() and (tmp_path / "rep/plots/success.png").is_file()


def test_bad_sim_options():
    with pytest.raises(EvalInputError, match="height"):  # the message lists the known perturbations
        SimEvalConfig(perturbations=("wobble",))
    with pytest.raises(EvalInputError, match="cube_to_bowl"):
        SimEvalConfig(task="juggle")
    with pytest.raises(EvalInputError, match="episodes"):
        SimEvalConfig(episodes=0)


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory) -> Path:
    import torch

    from atomvla_core.model.checkpoint import save_policy
    from atomvla_core.model.config import get_policy_config
    from atomvla_core.model.policy import AtomVLAPolicy

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt") / "tiny"
    save_policy(
        AtomVLAPolicy.build(get_policy_config("tiny")), path, metadata={"training_data": {"episodes": 0}}
    )  # untrained
    return path


def _eval_sim_args(checkpoint, out) -> list[str]:
    return [
        "eval",
        "sim",
        "--checkpoint",
        str(checkpoint),
        "--episodes",
        "1",
        "--perturbation",
        "none,position",
        "--max-duration",
        "0.6",
        "--camera-size",
        "64x48",
        "--inference-delay",
        "0.05",
        "--threads",
        "1",
        "--out",
        str(out),
    ]


def test_eval_sim_command_with_a_tiny_checkpoint(tmp_path, tiny_checkpoint):
    import torch

    from atomvla_core.cli import app

    out = tmp_path / "report"
    n = torch.get_num_threads()
    try:
        res = CliRunner().invoke(app, _eval_sim_args(tiny_checkpoint, out))
    finally:
        torch.set_num_threads(n)
    assert res.exit_code == 0, res.output
    doc = json.loads((out / "metrics.json").read_text())
    assert [r["perturbation"] for r in doc["per_perturbation"]] == ["none", "position"]
    for r in doc["per_perturbation"]:
        assert r["episodes"] == 1 and r["ci95"] == pytest.approx(list(wilson_interval(r["successes"], 1)))
    for e in doc["episodes"]:
        assert e["inferences"] >= 1 and e["duration_s"] <= 0.61
        # an untrained head's chunk is accepted or refused by the envelope, and either is counted
        # (the last one may still be in flight when the episode ends)
        assert e["inferences"] - 1 <= e["chunks_accepted"] + sum(e["rejections"].values()) <= e["inferences"]
    assert doc["overall"]["latency"]["count"] == sum(e["inferences"] for e in doc["episodes"])
    html = (out / "index.html").read_text()
    assert "Watch in Foxglove" in html and "atomvla_layout.json" in html
    assert (
        "plots/success.png" in html
        and (out / "plots/latency.png").is_file()
        and (out / "plots/episode00_tracks.png").is_file()
    )
    # the same command with one more perturbation: the stored episodes are reused, the report rewritten
    first = {(e["perturbation"], e["seed"]): e["wall_s"] for e in doc["episodes"]}
    args = [a if a != "none,position" else "none,position,height" for a in _eval_sim_args(tiny_checkpoint, out)]
    n = torch.get_num_threads()
    try:
        res = CliRunner().invoke(app, args)
    finally:
        torch.set_num_threads(n)
    assert res.exit_code == 0, res.output
    assert "2 episode(s) already evaluated" in " ".join(res.output.split())  # rich wraps long paths
    doc = json.loads((out / "metrics.json").read_text())
    assert [r["perturbation"] for r in doc["per_perturbation"]] == ["none", "position", "height"]
    again = {(e["perturbation"], e["seed"]): e["wall_s"] for e in doc["episodes"]}
    assert all(again[k] == v for k, v in first.items())  # the very records, not reruns
    bad = CliRunner().invoke(
        app,
        [
            "eval",
            "sim",
            "--checkpoint",
            str(tiny_checkpoint),
            "--out",
            str(tmp_path / "r2"),
            "--inference-delay",
            "soon",
        ],
    )
    assert bad.exit_code != 0 and "--inference-delay" in str(bad.exception)

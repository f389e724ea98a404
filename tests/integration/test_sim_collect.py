"""`atomvla sim collect` end to end: scripted expert in MuJoCo -> MCAP episodes -> extract_episode ->
subtask sidecars -> heuristic annotator. Small images (64x36) keep it to about a minute on 2 cores."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from atomvla_core.cli import app
from atomvla_core.data.extract import extract_episode
from atomvla_core.data.mcap_reader import BagReader
from atomvla_core.data.recording_topics import CAMERA_TOPICS, command_arm, feedback_arm, recording_topics
from atomvla_core.robot import gripper_index
from atomvla_core.sim.collect import CollectConfig, collect_demos
from atomvla_core.sim.expert import PickPlaceExpert, PlanningError
from atomvla_core.subtasks.annotate import load_sidecar_subtasks, sidecar_path
from atomvla_core.subtasks.heuristic import HeuristicAnnotator, boundary_errors
from atomvla_core.subtasks.validate import check_invariants, validate_subtasks

pytestmark = pytest.mark.slow

N_EPISODES = 5
SIZE = (64, 36)
FPS = 15.0
# Success of the scripted expert over the first 5 seeds: observed 5/5 (and 20/20 on seeds 0..19 in
# `atomvla sim collect --episodes 20`); a regression in the sim or the expert should show as < 4/5.
MIN_SUCCESSES = 4


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos")
    res = CliRunner().invoke(
        app,
        [
            "sim",
            "collect",
            "--task",
            "cube_to_bowl",
            "--episodes",
            str(N_EPISODES),
            "--seed",
            "0",
            "--out",
            str(out),
            "--image-size",
            f"{SIZE[0]}x{SIZE[1]}",
            "--keep-failures",
        ],
    )
    assert res.exit_code == 0, res.output
    files = sorted(out.glob("*.mcap"))
    assert [f.name for f in files] == [f"cube_to_bowl_seed{s:04d}.mcap" for s in range(N_EPISODES)]
    return out, files, res.output


def _sidecar(path) -> dict:
    return json.loads(sidecar_path(path).read_text())


def test_a_collected_episode_reads_like_a_teleop_recording(demos) -> None:
    _, files, _ = demos
    path = files[0]
    r = BagReader(path)
    topics = r.topics()
    assert {t.topic: t.type_name for t in recording_topics()} == {t: ch.type_name for t, ch in topics.items()}
    assert all(ch.qos for ch in topics.values()), "offered_qos_profiles on every channel"
    assert r.metadata("rosbag2") is not None and "serialized_metadata" in r.metadata("rosbag2")
    meta = r.metadata("atomvla")
    assert meta["instruction"] == "put the red cube into the bowl"
    assert meta["operator_notes"].startswith("scripted expert seed 0")
    assert meta["source"] == "scripted_expert" and meta["sim_seed"] == "0" and meta["outcome"] in ("success", "failure")

    side = _sidecar(path)
    T = side["num_frames"]
    counts: dict[str, int] = {}
    stamps: dict[str, list[int]] = {}
    for m in r.iter_messages():
        counts[m.topic] = counts.get(m.topic, 0) + 1
        stamps.setdefault(m.topic, []).append(m.log_time_ns)
    for cam_topic in CAMERA_TOPICS.values():
        assert counts[cam_topic] == T
    assert counts[command_arm("left")] == T
    duration = (stamps[feedback_arm("left")][-1] - stamps[feedback_arm("left")][0]) / 1e9
    assert counts[feedback_arm("left")] / duration == pytest.approx(100.0, rel=0.02)  # 100 Hz feedback
    assert np.diff(stamps[CAMERA_TOPICS["head"]]).mean() / 1e9 == pytest.approx(1 / FPS, rel=0.01)

    ep = extract_episode(path)
    assert len(ep) == T and ep.fps == FPS
    assert ep.images["head"].shape == (T, SIZE[1], SIZE[0], 3)
    assert ep.meta["extraction_report"]["counters"] == {} and ep.meta["extraction_report"]["notes"] == []
    assert ep.instruction == meta["instruction"]

    # The sidecar is valid for this extraction, as written (no repair needed) ...
    subs = load_sidecar_subtasks(path, len(ep), ep.instruction)
    assert [s.instruction for s in subs] == ["Pick up the red cube", "Place the red cube into the bowl"]
    assert check_invariants(subs, len(ep), ep.instruction) == []
    assert not validate_subtasks([s.to_json() for s in subs], len(ep), ep.instruction, repair=False).repaired
    assert side["annotator"] == "scripted_expert" and side["fps"] == FPS
    # ... and its frame indices are the extraction's: the commanded gripper of the task arm is open
    # up to the "close" phase, starts closing exactly at its first frame, and reopens at "open".
    phases = {p["name"]: p for p in side["phases"]}
    g = ep.action[:, gripper_index(meta["sim_arm"])]
    c0, o0 = phases["close"]["start_frame"], phases["open"]["start_frame"]
    assert np.all(g[:c0] == 100.0) and g[c0] < 100.0
    assert np.all(g[phases["close"]["end_frame"] - 2 : o0] == 0.0) and g[o0] > 0.0
    assert subs[0].end_frame == phases["lift"]["end_frame"]
    # The measured state follows the commands (tracking, not a copy): close by the end of the hold.
    arm = slice(0, 6) if meta["sim_arm"] == "left" else slice(7, 13)
    assert np.abs(ep.state[-1, arm] - ep.action[-1, arm]).max() < 0.02
    assert np.abs(ep.state[c0 + 5 :, arm] - ep.action[c0 + 5 :, arm]).max() > 1e-4


def test_the_expert_succeeds_on_most_seeds(demos) -> None:
    _, files, output = demos
    outcomes = [BagReader(f).metadata("atomvla")["outcome"] for f in files]
    successes = outcomes.count("success")
    print(f"scripted expert: {successes}/{len(files)} successes on seeds 0..{len(files) - 1}")
    assert successes >= MIN_SUCCESSES, outcomes
    assert f"{N_EPISODES} episodes, {successes} successes" in " ".join(output.split())
    for f, o in zip(files, outcomes, strict=True):
        assert _sidecar(f)["outcome"] == o


def test_heuristic_annotator_boundaries_against_the_expert_ground_truth(demos) -> None:
    """The heuristic ends "Pick up" where the arm starts to lift after the grasp; the expert's
    ground truth ends it after the lift (expert.py: Pick up = approach..lift). So against the
    ground truth the error is the lift's length (~29 frames = 15 cm at 8 cm/s); against the
    expert's own boundary of the heuristic's definition (the last frame before the lift) it is
    ~1 frame. Both are asserted, with the definition gap stated rather than hidden."""
    _, files, _ = demos
    err_truth, err_same_def, lift_len = [], [], []
    for f in files:
        side = _sidecar(f)
        if side["outcome"] != "success":
            continue
        ep = extract_episode(f)
        truth = load_sidecar_subtasks(f, len(ep), ep.instruction)
        pred = HeuristicAnnotator().annotate(ep).subtasks
        phases = {p["name"]: p for p in side["phases"]}
        err_truth.extend(boundary_errors(pred, truth).tolist())
        err_same_def.append(abs(pred[0].end_frame - phases["close"]["end_frame"]))
        lift_len.append(phases["lift"]["end_frame"] - phases["lift"]["start_frame"] + 1)
    assert len(err_truth) >= MIN_SUCCESSES
    med_truth, med_same = float(np.median(err_truth)), float(np.median(err_same_def))
    print(
        f"heuristic vs scripted ground truth: median boundary error {med_truth:.0f} frames "
        f"(lift phase {np.median(lift_len):.0f} frames); vs the lift start: median {med_same:.0f}, max {max(err_same_def)}"
    )
    assert med_truth <= np.median(lift_len) + 3  # the definition gap (the lift) plus 3 frames (0.2 s)
    assert med_same <= 2 and max(err_same_def) <= 4


def test_a_missed_grasp_is_recorded_as_a_failure_or_dropped(tmp_path, monkeypatch) -> None:
    plan = PickPlaceExpert.plan

    def never_close(self, q_now, side, *args, **kwargs):
        p = plan(self, q_now, side, *args, **kwargs)
        t = np.array(p.targets)
        t[:, gripper_index(side)] = 100.0  # the gripper never closes: the cube cannot be lifted
        return dataclasses.replace(p, targets=t)

    monkeypatch.setattr(PickPlaceExpert, "plan", never_close)
    cfg = CollectConfig(image_size=SIZE, only_success=False)
    s = collect_demos("cube_to_bowl", 1, tmp_path / "keep", seed=2, config=cfg, progress=False)
    (r,) = s.results
    assert r.outcome == "failure" and "not lifted" in r.reason and r.kept
    meta = BagReader(r.path).metadata("atomvla")
    assert meta["outcome"] == "failure" and "not lifted" in meta["failure_reason"]
    assert _sidecar(r.path)["outcome"] == "failure"


def test_a_planning_failure_is_reported_and_recorded_as_a_short_hold(tmp_path, monkeypatch) -> None:
    def unreachable(self, *args, **kwargs):
        raise PlanningError("the left arm cannot grasp the object at [1.5, 0.2, 0.74]")

    monkeypatch.setattr(PickPlaceExpert, "plan", unreachable)
    dropped = collect_demos(
        "cube_to_bowl", 1, tmp_path / "only", seed=0, config=CollectConfig(image_size=SIZE), progress=False
    )
    assert dropped.results[0].outcome == "failure" and not dropped.results[0].kept
    assert "planning failed" in dropped.results[0].reason
    # --only-success: nothing left behind but the log that says the episode is done (resume)
    assert [p.name for p in (tmp_path / "only").iterdir()] == ["collect_log.jsonl"]

    kept = collect_demos(
        "cube_to_bowl",
        1,
        tmp_path / "keep",
        seed=0,
        config=CollectConfig(image_size=SIZE, only_success=False),
        progress=False,
    )
    (r,) = kept.results
    assert r.kept and r.frames == 15 and not sidecar_path(r.path).exists()  # no plan, no ground truth
    ep = extract_episode(r.path)
    assert len(ep) == 15 and ep.success is False
    assert np.abs(ep.action - ep.action[0]).max() == 0.0  # the robot holds still
    assert "planning failed" in BagReader(r.path).metadata("atomvla")["operator_notes"]


def test_jittered_grasps_catch_the_cube_off_square_and_still_succeed(tmp_path) -> None:
    """--grasp-jitter-*: the expert aims off the cube (seed 11: 45.9 measured at the top of the lift
    against 39.4 for the square grasp, probed with 1.2 cm / 30 deg) and still lifts and places it;
    the episode is named apart from the square one and says what was applied."""
    runs = {}
    for jitter in (False, True):
        cfg = CollectConfig(
            image_size=SIZE, grasp_jitter_m=0.012 if jitter else 0.0, grasp_jitter_deg=30.0 if jitter else 0.0
        )
        (r,) = collect_demos("cube_to_bowl", 1, tmp_path, seed=11, config=cfg, progress=False).results
        assert r.kept and r.outcome == "success", r.reason
        ep = extract_episode(r.path)
        g = gripper_index(r.arm)
        runs[jitter] = (r, float(ep.state[r.subtasks[0].end_frame, g]))
    (square, g_square), (jittered, g_jittered) = runs[False], runs[True]
    assert square.name == "cube_to_bowl_seed0011" and jittered.name == "cube_to_bowl_seed0011_jitter"
    assert g_square < 40.5 and g_jittered > g_square + 3.0, (g_square, g_jittered)
    meta = BagReader(jittered.path).metadata("atomvla")
    applied = json.loads(meta["expert_grasp_jitter"])
    assert 0 < np.hypot(applied["dx_m"], applied["dy_m"]) <= 0.012 and abs(applied["dyaw_rad"]) <= np.radians(30)
    assert "expert_grasp_jitter" not in BagReader(square.path).metadata("atomvla")

"""`atomvla eval ros` bookkeeping (ROS-free): episode end rules, records, eval-sim-compatible metrics."""

from __future__ import annotations

import json

import numpy as np
import pytest

from atomvla_core.eval.errors import EvalInputError
from atomvla_core.eval.ros_eval import RosEpisodeLog, RosEvalConfig, make_result, write_ros_report


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _log(clock, **kw) -> RosEpisodeLog:
    return RosEpisodeLog(
        "none",
        1000,
        "put the red cube into the bowl",
        2,
        {"seed": 1000},
        kw.get("max_duration_s", 5.0),
        kw.get("stall_timeout_s", 3.0),
        wall_clock=clock,
    )


def test_end_rules_success_timeout_latch_and_stall():
    c = Clock()
    log = _log(c)
    log.on_state(1.0, False)
    assert log.end_reason() is None
    log.on_state(1.05, True)
    assert log.end_reason() == "success" and log.time_to_success == pytest.approx(1.05)
    log = _log(c)
    log.on_state(5.0, False)
    assert log.end_reason() == "timeout"
    log = _log(c)
    log.on_streamer_state("tracking_fault")
    assert log.end_reason() == "tracking_fault"
    log = _log(c)
    log.on_state(0.5, False)
    c.t += 3.5  # sim time does not advance for longer than stall_timeout_s
    log.on_state(0.5, False)
    assert log.end_reason() == "stalled"


def test_record_counts_motion_chunks_subtasks_and_rejections():
    c = Clock()
    log = _log(c)
    q = np.zeros(14)
    log.on_feedback(q)
    log.on_command(q)
    log.on_subtask("Pick up the red cube")
    log.on_state(0.1, False)
    log.on_chunk(0.2)
    q2 = q.copy()
    q2[8] = 0.3
    q2[6] = 90.0  # gripper units are not arm motion
    log.on_feedback(q2)
    log.on_state(0.2, False)
    log.on_subtask("Place the red cube into the bowl")
    c.t = 4.0
    rec = log.finish("timeout", {"state": "following", "accepted": 1, "rejected.max_jump": 2, "rejected.stale": 0})
    d = rec.to_dict()
    assert d["max_arm_motion_rad"] == pytest.approx(0.3) and d["start_position"] == [0.0] * 14
    assert d["chunks_accepted"] == 1 and d["inferences"] == 1 and d["rejections"] == {"max_jump": 2}
    assert [e["to"] for e in d["subtask_events"]] == ["Pick up the red cube", "Place the red cube into the bowl"]
    assert d["final_subtask"] == "Place the red cube into the bowl" and d["wall_s"] == pytest.approx(4.0)
    assert rec.trace_measured.shape == (2, 14) and any("rejected" in n for n in d["notes"])


def test_metrics_are_eval_sim_format_plus_runner(tmp_path):
    cfg = RosEvalConfig(episodes=2, seed=1000, max_duration_s=5.0)
    assert cfg.runs() == [("none", 1000), ("none", 1001)]
    c = Clock()
    recs = []
    for seed, ok in ((1000, True), (1001, False)):
        log = RosEpisodeLog("none", seed, "x", seed - 998, {}, 5.0, 3.0, wall_clock=c)
        log.on_state(2.0 if ok else 5.0, ok)
        recs.append(log.finish(log.end_reason(), {"accepted": 3}))
    res = make_result(cfg, recs, "ckpt", {"startup_s": 1.0})
    index = write_ros_report(res, tmp_path)
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["format"] == "atomvla-eval-sim/1" and doc["runner"] == "ros"
    assert doc["per_perturbation"][0]["successes"] == 1 and doc["overall"]["end_reasons"] == {
        "success": 1,
        "timeout": 1,
    }
    assert "ROS graph" in index.read_text()


def test_bad_config_is_refused_with_the_option_name():
    with pytest.raises(EvalInputError, match="--episodes"):
        RosEvalConfig(episodes=0)
    with pytest.raises(EvalInputError, match="--real-time-factor"):
        RosEvalConfig(real_time_factor=0)


def test_record_says_where_the_moved_object_ended_from_ground_truth():
    c = Clock()
    log = RosEpisodeLog("none", 1000, "put the red cube into the bowl", 2, {"task": "cube_to_bowl"}, 5.0, 3.0, c)
    log.on_object_poses({"red_cube": np.array([0.5, 0.0, 0.82]), "bowl": np.array([0.6, 0.2, 0.80])})
    log.on_object_poses({"red_cube": np.array([0.55, 0.16, 0.83]), "bowl": np.array([0.6, 0.2, 0.80])})
    d = log.finish("timeout", {}).to_dict()
    assert d["object_to_target_m"] == pytest.approx(np.hypot(0.05, 0.04))
    assert d["object_height_m"] == pytest.approx(0.01)
    # no ground truth seen (or a layout without the task): unknown, not zero
    assert _log(c).finish("timeout", {}).to_dict()["object_to_target_m"] is None

"""Preflight checks (ROS-free): a healthy robot passes; each fault fails its own check, by name,
with what to fix, and leaves the others passing."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from atomvla_core.data import recording_topics as vendor
from atomvla_core.robot import JOINT_NAMES, home_position, load_joint_limits
from atomvla_core.runtime.preflight import (
    PreflightConfig,
    PreflightObservation,
    TopicObservation,
    check_preflight,
    expected_topics,
    feedback_vector,
)

CAMS = ["head", "wrist_left"]
WINDOW = 2.0


def healthy() -> PreflightObservation:
    obs = PreflightObservation(window_s=WINDOW)
    for topic, typ in expected_topics(CAMS).items():
        feedback = topic.startswith("/hdas/feedback_")
        n = int((400 if feedback else 15) * WINDOW)
        obs.topics[topic] = TopicObservation((typ,), n, tuple([0.002] * n) if feedback else ())
    obs.joint_feedback = home_position()
    obs.camera_decode = {c: "1280x720" for c in CAMS}
    obs.estop_publishers = 1
    return obs


def failed(report) -> dict[str, str]:
    return {c.name: f"{c.detail} -> {c.fix}" for c in report.failures}


def test_a_healthy_robot_passes_every_check():
    report = check_preflight(healthy(), CAMS)
    assert report.ok, report.lines()
    names = {c.name for c in report.checks}
    # the case: every vendor topic, the limits, each camera, the e-stop and the clocks were checked
    assert {f"topic {t}" for t in expected_topics(CAMS)} <= names
    assert {"joint feedback", "camera head", "camera wrist_left", "e-stop", "clocks"} <= names
    assert report.lines()[-1] == "preflight passed"


def test_a_missing_feedback_topic_is_named_with_the_fix():
    obs = healthy()
    del obs.topics[vendor.feedback_arm("right")]
    f = failed(check_preflight(obs, CAMS))
    assert list(f) == [f"topic {vendor.feedback_arm('right')}"]
    assert "not advertised" in f[f"topic {vendor.feedback_arm('right')}"] and "ros2 topic list" in str(f)


def test_wrong_type_slow_rate_and_silent_topic_each_fail():
    obs = healthy()
    head = vendor.CAMERA_TOPICS["head"]
    obs.topics[head] = TopicObservation(("sensor_msgs/msg/Image",), 30)
    arm = vendor.feedback_arm("left")
    obs.topics[arm] = dataclasses.replace(obs.topics[arm], count=int(50 * WINDOW))
    grip = vendor.feedback_gripper("left")
    obs.topics[grip] = dataclasses.replace(obs.topics[grip], count=0, stamp_offsets_s=())
    f = failed(check_preflight(obs, CAMS))
    assert "expected sensor_msgs/msg/CompressedImage" in f[f"topic {head}"]
    assert "50 Hz (need >= 100)" in f[f"topic {arm}"] and "too slow" in f[f"topic {arm}"]
    assert "0 Hz" in f[f"topic {grip}"] and "no messages arrived" in f[f"topic {grip}"]
    assert len(f) == 3


@pytest.mark.parametrize("joint", ["left_arm_joint4", "right_gripper"])
def test_feedback_outside_the_joint_limits_names_the_joint(joint):
    obs = healthy()
    i = JOINT_NAMES.index(joint)
    obs.joint_feedback = obs.joint_feedback.copy()
    obs.joint_feedback[i] = load_joint_limits().upper[i] + 0.5
    f = failed(check_preflight(obs, CAMS))
    assert list(f) == ["joint feedback"] and joint in f["joint feedback"]
    # a reading within the tolerance of the limit is noise, not a fault
    obs.joint_feedback[i] = load_joint_limits().upper[i] + 0.5 * PreflightConfig().limit_tolerance
    assert check_preflight(obs, CAMS).ok


def test_missing_readings_camera_decode_estop_and_clock_faults():
    obs = healthy()
    obs.joint_feedback = feedback_vector({"left": [0.0] * 6}, {"left": [100.0]})  # right side never arrived
    obs.camera_decode["wrist_left"] = "does not decode as JPEG (bad header)"
    obs.estop_publishers = 0
    obs.topics = {  # the robot's clock runs 0.8 s behind this computer's
        k: dataclasses.replace(t, stamp_offsets_s=tuple(o + 0.8 for o in t.stamp_offsets_s))
        for k, t in obs.topics.items()
    }
    f = failed(check_preflight(obs, CAMS))
    assert set(f) == {"joint feedback", "camera wrist_left", "e-stop", "clocks"}
    assert "right_arm_joint1" in f["joint feedback"]
    assert "chrony" in f["clocks"] and "+802 ms" in f["clocks"]
    assert "/atomvla/estop" in f["e-stop"]
    # a bench set-up without an e-stop may say so explicitly
    no_estop = dataclasses.replace(PreflightConfig(), require_estop=False)
    assert "e-stop" not in failed(check_preflight(obs, CAMS, no_estop))


def test_feedback_vector_places_each_side_in_the_joint_order():
    q = feedback_vector({"left": list(range(6)), "right": [10, 11, 12, 13, 14, 15, 99]}, {"right": [40.0]})
    np.testing.assert_array_equal(q[:6], np.arange(6))
    assert np.isnan(q[6]) and q[13] == 40.0
    np.testing.assert_array_equal(q[7:13], [10, 11, 12, 13, 14, 15])
    with pytest.raises(ValueError, match="unknown camera"):
        expected_topics(["belly"])

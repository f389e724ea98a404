"""MCAP replay into the Foxglove channels (VizBridge), captured by the SDK's own MCAP sink: every
camera frame, the joints at 20 Hz of log time, the robot's links posed by FK."""

from __future__ import annotations

import json

import numpy as np
import pytest

import foxglove
from mcap.reader import make_reader

from atomvla_core.data.synthetic import write_synthetic_episode
from atomvla_core.robot.kinematics import R1LiteKinematics
from atomvla_core.viz import VizBridge, replay_mcap
from atomvla_core.viz.foxglove_bridge import LinkPoses


def test_replay_sends_every_frame_and_joints_at_20_hz(tmp_path):
    ep = tmp_path / "ep.mcap"
    write_synthetic_episode(ep, duration_s=2.0, camera_hz=15.0, joint_hz=200.0)
    out = tmp_path / "viz.mcap"
    sleeps: list[float] = []
    with foxglove.open_mcap(out):
        bridge = VizBridge()
        now = [0.0]
        n = replay_mcap(
            ep,
            bridge,
            speed=2.0,
            clock=lambda: now[0],
            sleep=lambda s: (sleeps.append(s), now.__setitem__(0, now[0] + s)),
        )
    assert n > 0 and sum(sleeps) == pytest.approx(1.0, abs=0.1)  # 2 s of log time at 2x
    counts: dict[str, int] = {}
    last_joints = None
    with open(out, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/joints":
                last_joints = json.loads(message.data)
    assert counts["/camera/head"] == bridge.counts["camera/head"] == 30
    # /tf (the robot drawn) only once every arm and gripper has reported: at most the first beat later
    assert 38 <= counts["/joints"] <= 42 and counts["/joints"] - 2 <= counts["/tf"] < counts["/joints"]
    assert len(last_joints["feedback"]) >= 12 and len(last_joints["command"]) >= 12


def test_link_poses_agree_with_the_project_kinematics():
    q = np.zeros(14)
    q[:6] = [0.3, 1.1, -1.2, 0.2, -0.4, 0.5]
    q[7:13] = [-0.2, 0.9, -1.6, -0.3, 0.2, -0.1]
    poses = LinkPoses().poses(q)
    kin = R1LiteKinematics()
    for side in ("left", "right"):
        np.testing.assert_allclose(poses[f"{side}_gripper_link"], kin.pose(f"{side}_gripper_link", q), atol=1e-9)


def test_the_committed_layout_points_at_channels_the_bridge_serves():
    import re

    from atomvla_core.viz import URDF_URI, layout_path
    from atomvla_core.viz import foxglove_bridge as fb

    doc = json.loads(layout_path().read_text())
    served = {
        fb.JOINTS,
        fb.JOINT_STATES,
        fb.TF,
        fb.CHUNK,
        fb.SUBTASK,
        fb.INSTRUCTION,
        fb.DIAGNOSTICS,
        *fb.CAMERA_CHANNELS.values(),
    }
    text = json.dumps(doc["configById"])
    used = set(re.findall(r'"(/[a-z_]+(?:/[a-z_]+)?)[.\[]?', text))
    used |= {c["imageMode"]["imageTopic"] for k, c in doc["configById"].items() if k.startswith("Image!")}
    assert used and used <= served, used - served
    assert all(k in doc["configById"] for k in _panels(doc["layout"])), "layout tree names a panel without config"
    assert URDF_URI in text
    assert {c["imageMode"]["imageTopic"] for k, c in doc["configById"].items() if k.startswith("Image!")} == set(
        fb.CAMERA_CHANNELS.values()
    )


def _panels(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    return _panels(node["first"]) + _panels(node["second"])

"""`atomvla bag info|recover`, `atomvla dataset export`, `atomvla record` without ROS; topic names."""

from __future__ import annotations


import pytest
from typer.testing import CliRunner

from atomvla_core.cli import app
from atomvla_core.data.mcap_reader import BagReader
from atomvla_core.data.recording_topics import (
    CAMERA_TOPICS,
    INSTRUCTION,
    command_arm,
    command_gripper,
    feedback_arm,
    feedback_gripper,
)
from atomvla_core.data.synthetic import write_synthetic_episode

runner = CliRunner()
SMALL = dict(duration_s=1.5, camera_hz=30.0, joint_hz=100.0, image_size=(32, 24))


def test_topic_names_match_atomvla_ros():
    from atomvla_ros import topics

    assert CAMERA_TOPICS == topics.CAMERA_TOPICS and INSTRUCTION == topics.INSTRUCTION
    for s in ("left", "right"):
        assert feedback_arm(s) == topics.feedback_arm(s) and feedback_gripper(s) == topics.feedback_gripper(s)
        assert command_arm(s) == topics.command_arm(s) and command_gripper(s) == topics.command_gripper(s)


def test_bag_info_and_recover(tmp_path):
    p = write_synthetic_episode(tmp_path / "ep.mcap", **SMALL).path
    r = runner.invoke(app, ["bag", "info", str(p)], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    assert "/hdas/feedback_arm_left" in r.output and "150" in r.output and "rosbag2 record: yes" in r.output
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(p.read_bytes()[: int(p.stat().st_size * 0.7)])
    r = runner.invoke(app, ["bag", "info", str(cut)], env={"COLUMNS": "200"})
    assert r.exit_code == 1 and "damaged" in r.output and "bag recover" in r.output
    r = runner.invoke(app, ["bag", "recover", str(cut), "--out", str(tmp_path / "fixed.mcap")])
    assert r.exit_code == 0, r.output
    assert "recovered" in r.output and "lost:" in r.output
    assert BagReader(tmp_path / "fixed.mcap").indexed
    r = runner.invoke(app, ["bag", "recover", str(cut), "--out", str(tmp_path / "fixed.mcap")])
    assert r.exit_code != 0 and "exists" in (r.output + str(r.exception))


def test_dataset_export_command(tmp_path):
    src = tmp_path / "eps"
    write_synthetic_episode(src / "a.mcap", **SMALL)
    r = runner.invoke(app, ["dataset", "export", str(src), "--out", str(tmp_path / "ds"), "--image-size", "32x24"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "ds/meta/info.json").is_file() and "1 episodes" in " ".join(r.output.split())  # rich may wrap
    r = runner.invoke(app, ["dataset", "export", str(src), "--out", str(tmp_path / "ds2"), "--image-size", "31x24"])
    assert r.exit_code != 0
    with pytest.raises(ValueError, match="even"):
        from atomvla_core.cli.parsing import parse_size

        parse_size("31x24", even=True)

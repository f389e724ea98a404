"""`atomvla teleop` against the MuJoCo shim over rclpy: keys scripted through stdin move the sim's
hand the way the help screen says (checked by FK on the shim's joint feedback), the gripper key
closes the gripper, and q quits cleanly."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

SHIM = {f"cameras.{c}.rate_hz": 0.0 for c in ("head", "wrist_left", "wrist_right")}


def test_keys_jog_the_sim_hand_and_close_the_gripper(tmp_path, start_node, ros_node, spin_until):
    from sensor_msgs.msg import JointState

    from atomvla_core.robot.kinematics import R1LiteKinematics
    from atomvla_ros import topics

    kin = R1LiteKinematics()
    fb = {}
    for part, topic in (
        ("arm", topics.feedback_arm("left")),
        ("grip", topics.feedback_gripper("left")),
        ("cmd", topics.command_arm("left")),
    ):
        ros_node.create_subscription(
            JointState, topic, lambda m, part=part: fb.__setitem__(part, np.array(m.position)), topics.VENDOR_QOS
        )
    start_node("sim_robot_node", **SHIM)
    assert spin_until(ros_node, lambda: "arm" in fb and "grip" in fb, 30.0), "no shim feedback"

    def hand() -> np.ndarray:
        q = np.zeros(14)
        q[:6] = fb["arm"][:6]
        return kin.pose("left_grasp", q)[:3, 3]

    cli = subprocess.Popen(
        [sys.executable, "-m", "atomvla_core.cli", "teleop", "--arm", "left", "--log-dir", str(tmp_path)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        # the console is up when it commands (it starts only once it has the feedback)
        assert spin_until(ros_node, lambda: "cmd" in fb, 30.0), "the console never published a command"
        start = hand()

        def hold(key: bytes, seconds: float) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                cli.stdin.write(key)
                cli.stdin.flush()
                spin_until(ros_node, lambda: False, 0.03)
            spin_until(ros_node, lambda: False, 1.5)  # stop and settle

        hold(b"o", 1.0)  # z down
        down = hand() - start
        assert down[2] < -0.02, f"'o' should move the hand down, moved {down}"
        assert np.linalg.norm(down[:2]) < 0.3 * abs(down[2])
        mid = hand()
        hold(b"j", 1.0)  # +y: to the robot's left
        left = hand() - mid
        assert left[1] > 0.02 and np.linalg.norm(left[[0, 2]]) < 0.3 * left[1], f"'j' moved {left}"
        assert fb["grip"][0] > 90.0  # open
        cli.stdin.write(b"g")
        cli.stdin.flush()
        assert spin_until(ros_node, lambda: fb["grip"][0] < 10.0, 5.0), f"gripper at {fb['grip'][0]}"
        cli.stdin.write(b"q")
        cli.stdin.flush()
        out, _ = cli.communicate(timeout=20)
        assert cli.returncode == 0, out.decode(errors="replace")[-2000:]
    finally:
        if cli.poll() is None:
            cli.kill()
            cli.wait()

"""A person at the keyboard, played by a script: `atomvla teleop --sim --record` runs in tmux and
this test types into it with `tmux send-keys`, looking at the cube and the bowl (the shim's ground
truth) and at the hand (FK of the joint feedback) as an operator looks at the scene. It picks the
cube, places it in the bowl, stops the episode as a success, and the recorded MCAP then annotates
into subtasks and exports to LeRobot v3 like a scripted demo."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np
import pinocchio as pin
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]  # tmux: one of scripts/setup.sh's apt packages
INSTRUCTION = "put the red cube into the bowl"
SEED = 3  # a training-range layout (< 1000)


class Person:
    """Keys into the tmux pane; eyes on /sim/object_poses and the joint feedback."""

    def __init__(self, node, spin_until, socket: str, target: str) -> None:
        from geometry_msgs.msg import PoseArray
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Bool, String

        from atomvla_core.robot.kinematics import R1LiteKinematics
        from atomvla_ros import topics

        self.node, self.spin_until, self.socket, self.target = node, spin_until, socket, target
        self.kin = R1LiteKinematics()
        self.q = np.full(14, np.nan)
        self.q[[6, 13]] = 0.0  # gripper entries: FK ignores them
        self.poses: list[np.ndarray] = []
        self.info: dict = {}
        self.success = False
        for s, off in (("left", 0), ("right", 7)):
            node.create_subscription(
                JointState,
                topics.feedback_arm(s),
                lambda m, off=off: self.q.__setitem__(slice(off, off + 6), m.position[:6]),
                topics.VENDOR_QOS,
            )
        node.create_subscription(PoseArray, topics.SIM_OBJECT_POSES, self._on_poses, topics.RELIABLE_QOS)
        node.create_subscription(
            String, topics.SIM_TASK_INFO, lambda m: self.info.update(json.loads(m.data)), topics.LATCHED_QOS
        )
        node.create_subscription(
            Bool, topics.SIM_TASK_SUCCESS, lambda m: setattr(self, "success", bool(m.data)), topics.RELIABLE_QOS
        )

    def _on_poses(self, msg) -> None:
        self.poses = [
            np.array(
                [
                    p.position.x,
                    p.position.y,
                    p.position.z,
                    p.orientation.w,
                    p.orientation.x,
                    p.orientation.y,
                    p.orientation.z,
                ]
            )
            for p in msg.poses
        ]

    def wait(self, seconds: float) -> None:
        self.spin_until(self.node, lambda: False, seconds)

    def type(self, key: str) -> None:
        if key in "-=":  # the jogger's speed keys; it starts at index 2 of its 4 scales
            self.speed = min(3, max(0, getattr(self, "speed", 2) + (1 if key == "=" else -1)))
        args = ["tmux", "-L", self.socket, "send-keys", "-t", self.target]
        args += ["Tab"] if key == "\t" else ["-l", key]
        subprocess.run(args, check=True)

    def screen(self) -> str:
        return subprocess.run(
            ["tmux", "-L", self.socket, "capture-pane", "-p", "-S", "-50", "-t", self.target],
            capture_output=True,
            text=True,
        ).stdout

    def obj(self, name: str) -> np.ndarray:
        return self.poses[self.info["objects"].index(name)]

    def hand(self) -> np.ndarray:
        return self.kin.pose(f"{self.info['arm']}_grasp", self.q)

    def go(self, xyz, yaw: float, tol: float = 0.004, timeout: float = 120.0) -> None:
        """Jog the hand (pointing down) to xyz with the gripper's heading `yaw`: turn first, then
        x/y, then z; one key per look, as a person taps and holds. The timeout is generous: under a
        full suite on 2 cores each key round trip slows and one approach ran out of 60 s."""
        from atomvla_core.robot.kinematics import grasp_pose

        goal = grasp_pose(xyz, np.pi / 2, yaw)
        end = time.monotonic() + timeout
        last: dict[str, str] = {}  # the last key of each axis, to see an overshoot
        reversals, slowed = 0, 0
        while time.monotonic() < end:
            H = self.hand()
            e = goal[:3, 3] - H[:3, 3]
            r = pin.log3(goal[:3, :3] @ H[:3, :3].T)
            if abs(r[2]) > 0.03:
                key = "J" if r[2] > 0 else "L"
            elif np.abs(e[:2]).max() > tol:
                a = int(np.argmax(np.abs(e[:2])))
                key = ("i", "j")[a] if e[a] > 0 else ("k", "l")[a]
            elif abs(e[2]) > tol:
                key = "u" if e[2] > 0 else "o"
            else:
                self.wait(0.5)  # let it settle, then look again
                H = self.hand()
                if np.abs(goal[:3, 3] - H[:3, 3]).max() <= 1.5 * tol:
                    for _ in range(slowed):  # back to the speed it came with
                        self.type("=")
                    return
                continue
            axis = {"J": "r", "L": "r", "i": "x", "k": "x", "j": "y", "l": "y", "u": "z", "o": "z"}[key]
            if last.get(axis, key) != key:
                reversals += 1
                # a tap that steps past the goal both ways (a tap's hold and the smoothing's lag
                # under load) never settles: slow down, as a person would
                if reversals >= 3 and getattr(self, "speed", 2) > 0:
                    self.type("-")
                    slowed, reversals = slowed + 1, 0
            last[axis] = key
            self.type(key)
            self.wait(0.06)
        raise AssertionError(
            f"the hand did not reach {np.round(xyz, 3).tolist()} (at {np.round(self.hand()[:3, 3], 3).tolist()})"
        )


@pytest.mark.realtime  # a person's key taps against a 120 s deadline per approach: ran out beside 3 workers
def test_a_person_records_a_successful_teleop_demo_that_annotates_and_exports(tmp_path, ros_node, spin_until):
    from atomvla_core.data.mcap_reader import BagReader
    from atomvla_core.subtasks.annotate import sidecar_path

    socket = f"atomvla_test_{os.getpid()}"
    out = tmp_path / "teleop"
    cmd = (
        f"{sys.executable} -m atomvla_core.cli teleop --sim --seed {SEED} --record {out} "
        f"--instruction '{INSTRUCTION}' --log-dir {tmp_path / 'logs'} ; sleep 2"
    )
    # a server of its own (-L): it inherits this process's environment (ROS_DOMAIN_ID, loopback)
    subprocess.run(
        ["tmux", "-L", socket, "new-session", "-d", "-s", "teleop", "-x", "160", "-y", "40", cmd], check=True
    )
    try:
        person = Person(ros_node, spin_until, socket, "teleop")
        ready = lambda: person.info and len(person.poses) == 2 and np.all(np.isfinite(person.q))  # noqa: E731
        assert spin_until(ros_node, ready, 60.0), "no shim (task info, object poses, feedback)"
        screen = ""
        for _ in range(60):  # the console is up when its help screen shows
            screen = person.screen()
            if "[s] start episode" in screen and "hand (" in screen:
                break
            person.wait(0.5)
        assert "[s] start episode" in screen, screen
        arm = person.info["arm"]
        if arm == "right":
            person.type("\t")
        person.type("p")  # ready: pointing down over the table
        assert spin_until(ros_node, lambda: person.hand()[2, 0] < -0.995, 30.0), person.screen()
        person.type("s")  # start the episode
        person.wait(1.0)
        cube = person.obj("red_cube")
        qw, qx, qy, qz = cube[3:]
        cube_yaw = np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
        yaw = (cube_yaw + np.pi / 4) % (np.pi / 2) - np.pi / 4  # the nearest of its four faces
        person.go(cube[:3] + [0, 0, 0.12], yaw)
        person.type("-")  # slow down (x0.25) for the last few centimetres, as a person would
        person.type("-")
        person.go(cube[:3] + [0, 0, 0.12], yaw, tol=0.0015)
        person.go(cube[:3], yaw, tol=0.002)
        at_grasp = (person.hand()[:3, 3].round(3).tolist(), person.obj("red_cube").round(3).tolist())
        person.type("g")  # close
        person.wait(2.0)
        person.type("=")
        person.type("=")
        person.go(cube[:3] + [0, 0, 0.15], yaw)
        assert person.obj("red_cube")[2] > cube[2] + 0.08, (
            f"the cube did not come up with the hand {at_grasp}, {cube.round(3)}"
        )
        bowl = person.obj("bowl")
        person.go(bowl[:3] + [0, 0, 0.17], yaw)
        person.go(bowl[:3] + [0, 0, 0.07], yaw)
        person.type("g")  # open
        person.wait(2.0)
        person.go(bowl[:3] + [0, 0, 0.17], yaw)
        assert spin_until(ros_node, lambda: person.success, 10.0), "the sim does not score the placement a success"
        person.type(" ")  # stop: success
        person.wait(3.0)
        screen = person.screen()
        person.type("q")
        for _ in range(60):
            if subprocess.run(["tmux", "-L", socket, "has-session", "-t", "teleop"], capture_output=True).returncode:
                break
            person.wait(0.5)
    finally:
        subprocess.run(["tmux", "-L", socket, "kill-server"], capture_output=True)

    bags = sorted(out.glob("*.mcap"))
    assert len(bags) == 1, f"expected one episode, found {bags}; the console showed:\n{screen}"
    meta = BagReader(bags[0]).metadata("atomvla")
    assert meta["outcome"] == "success" and meta["instruction"] == INSTRUCTION, meta
    annotate = subprocess.run(
        [sys.executable, "-m", "atomvla_core.cli", "annotate", str(out)], capture_output=True, text=True
    )
    assert annotate.returncode == 0, annotate.stdout + annotate.stderr
    side = json.loads(sidecar_path(bags[0]).read_text())
    assert [t["instruction"] for t in side["tasks"]] == ["Pick up the red cube", "Place the red cube into the bowl"], (
        side
    )
    export = subprocess.run(
        [
            sys.executable,
            "-m",
            "atomvla_core.cli",
            "dataset",
            "export",
            str(out),
            "--cameras",
            "head",
            "--out",
            str(tmp_path / "ds"),
        ],
        capture_output=True,
        text=True,
    )
    assert export.returncode == 0, export.stdout + export.stderr
    info = json.loads((tmp_path / "ds" / "meta" / "info.json").read_text())
    assert info["total_episodes"] == 1 and info["total_frames"] > 100

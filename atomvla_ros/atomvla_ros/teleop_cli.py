"""`atomvla teleop`: jog the R1 Lite's hands from a keyboard, in a plain terminal (SSH too).

    atomvla teleop --sim                                    # the MuJoCo shim, started here
    atomvla teleop                                          # the robot (or a shim already running)
    atomvla teleop --sim --record runs/teleop --instruction "put the red cube into the bowl"

Publishes what the robot's own teleop publishes, the vendor command topics
(/motion_target/target_joint_state_arm_<side>, /motion_target/target_position_gripper_<side>,
sensor_msgs/JointState), at --rate Hz, from atomvla_core.teleop.CartesianJogger: Cartesian jogging
of the active hand through the project's pinocchio IK, inside the joint limits, a workspace box
and half the joint velocity/acceleration limits. Nothing is published before feedback of both
arms and grippers has arrived (the jogger starts where the robot is); when feedback stops for
feedback_timeout_s publishing stops (the robot holds its last target); when it is back the
jogger carries on if the robot is where the command left it, else starts over from the fresh
feedback, never from a stale pose. Malformed feedback is counted, shown and ignored.

--record DIR starts (or attaches to) a recorder_node as `atomvla record` does, with its keys:
s start, space/enter stop as success, f stop as failure, d discard, q quit. Without a terminal
(stdin a pipe) the same keys are read from stdin, so a script can drive it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from functools import partial
from pathlib import Path

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState

from atomvla_core.robot import SIDES, arm_slice, gripper_index
from atomvla_core.runtime.supervisor import die_with_parent
from atomvla_core.robot.spec import Side
from atomvla_core.teleop import CartesianJogger, JogConfig, decode_key, help_lines
from atomvla_core.teleop.gamepad import GamepadReader
from atomvla_core.teleop.spacemouse import SpaceMouseReader
from atomvla_core.teleop.keymap import QUIT, RECORD_KEYS, Jog

from . import topics
from .conversions import joint_state

DEVICES = ("keyboard", "gamepad", "spacemouse")


class TeleopNode(Node):
    """Feedback in, jogger commands out at the jog rate; keys come from another thread via press()."""

    def __init__(self, config: JogConfig, active: Side = "left", feedback_timeout_s: float = 0.5) -> None:
        super().__init__(f"atomvla_teleop_{os.getpid()}")
        self.config = config
        self.active: Side = active
        self.feedback_timeout_s = feedback_timeout_s
        self.jogger: CartesianJogger | None = None
        self._paused = False
        self.device_problem: str | None = None  # shown on screen (a gamepad unplugged, ...)
        # rad: after a feedback gap the jogger carries on if every arm joint is this close to its command
        self.resync_tolerance = 0.1
        self.counts: Counter[str] = Counter()
        self.published = 0
        self._lock = threading.Lock()
        self._fb = np.full(14, np.nan)
        self._fb_time: dict[str, float] = {}
        q = topics.VENDOR_QOS
        self._pub_arm = {s: self.create_publisher(JointState, topics.command_arm(s), q) for s in SIDES}
        self._pub_grip = {s: self.create_publisher(JointState, topics.command_gripper(s), q) for s in SIDES}
        for s in SIDES:
            self.create_subscription(JointState, topics.feedback_arm(s), partial(self._on_arm, s), q)
            self.create_subscription(JointState, topics.feedback_gripper(s), partial(self._on_grip, s), q)
        self.create_timer(config.dt, self._on_cycle)

    # ---- feedback
    def _on_arm(self, side: Side, msg: JointState) -> None:
        q = np.asarray(msg.position, dtype=float)
        if q.size < 6 or not np.all(np.isfinite(q[:6])):
            self.counts["bad_feedback"] += 1
            return
        with self._lock:
            self._fb[arm_slice(side)] = q[:6]
            self._fb_time[f"arm_{side}"] = time.monotonic()

    def _on_grip(self, side: Side, msg: JointState) -> None:
        g = np.asarray(msg.position, dtype=float)
        if g.size < 1 or not np.isfinite(g[0]):
            self.counts["bad_feedback"] += 1
            return
        with self._lock:
            self._fb[gripper_index(side)] = g[0]
            self._fb_time[f"gripper_{side}"] = time.monotonic()

    def feedback_state(self) -> tuple[bool, list[str]]:
        """(all four parts fresh, the parts missing or stale)."""
        now = time.monotonic()
        parts = [f"{k}_{s}" for k in ("arm", "gripper") for s in SIDES]
        stale = [p for p in parts if now - self._fb_time.get(p, -1e9) > self.feedback_timeout_s]
        return not stale, stale

    # ---- keys (any thread)
    def set_twist(self, twist: np.ndarray, hold_s: float) -> bool:
        with self._lock:
            if self.jogger is None:
                return False
            self.jogger.set_twist(twist, time.monotonic(), hold_s)
            return True

    def press(self, action: Jog | str) -> bool:
        """Apply a jog key or event; False while there is no jogger yet (no feedback)."""
        with self._lock:
            if self.jogger is None:
                return False
            self.jogger.press(action, time.monotonic())
            return True

    # ---- the loop
    def _on_cycle(self) -> None:
        with self._lock:
            fresh, _ = self.feedback_state()
            if not fresh:
                if self.jogger is not None and not self._paused:
                    self._paused = True  # publish nothing until feedback is back
                    self.counts["feedback_lost"] += 1
                return
            if self.jogger is not None and self._paused:
                # back after a gap: carry on (goals, a home/ready move) if the robot is where the
                # command left it, else start over from where it is now
                arms = np.r_[0:6, 7:13]
                if np.abs(self._fb[arms] - self.jogger.q[arms]).max() > self.resync_tolerance:
                    self.active = self.jogger.active
                    self.jogger = None
                    self.counts["resynced"] += 1
                self._paused = False
            if self.jogger is None:
                self.jogger = CartesianJogger(self._fb.copy(), self.config, active=self.active)
            cmd = self.jogger.step(time.monotonic())
        stamp = self.get_clock().now().nanoseconds * 1e-9
        for s in SIDES:
            self._pub_arm[s].publish(joint_state(cmd[arm_slice(s)], stamp))
            self._pub_grip[s].publish(joint_state([cmd[gripper_index(s)]], stamp))
        self.published += 1

    def screen(self, recorder_line=None):
        from rich.text import Text

        t = Text()
        with self._lock:
            jog = self.jogger
            fresh, stale = self.feedback_state()
            st = jog.status() if jog is not None else None
        if st is None:
            t.append("waiting for robot feedback on " + ", ".join(stale) + " ...\n", style="yellow")
        else:
            t.append(f"arm: {st.active.upper():5s} ", style="bold cyan")
            t.append(f"speed x{st.speed_scale:g}  ")
            t.append("grippers: " + "  ".join(f"{s} {st.grippers[s]}" for s in SIDES) + "  ")
            x, y, z = st.hand_xyz
            t.append(f"hand ({x:+.3f}, {y:+.3f}, {z:+.3f}) m")
            t.append("  HOMING" if st.homing else "", style="magenta")
            t.append("\n")
            for w in st.warnings:
                t.append(f"! {w}\n", style="bold yellow")
        if self.device_problem:
            t.append(f"! {self.device_problem}\n", style="bold red")
        if self.counts:
            t.append("  ".join(f"{k} {v}" for k, v in sorted(self.counts.items())) + "\n", style="red")
        if recorder_line is not None:
            t.append_text(recorder_line)
            t.append("\n")
        t.append("\n".join(help_lines(recording=recorder_line is not None)), style="dim")
        return t


def _spawn(module: str, params: dict[str, object], log: Path) -> subprocess.Popen:
    from .launcher import _args

    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "ab") as f:
        return subprocess.Popen(
            _args(module, params),
            stdout=f,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            preexec_fn=die_with_parent,
        )


def _stop(proc: subprocess.Popen | None) -> None:
    if proc is None or proc.poll() is not None:
        return
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()


def teleop_command(
    device: str = "keyboard",
    arm: Side = "left",
    sim: bool = False,
    task: str = "cube_to_bowl",
    seed: int = 0,
    record: Path | None = None,
    instruction: str = "",
    config: JogConfig | None = None,
    feedback_timeout_s: float = 0.5,
    wait_feedback_s: float = 20.0,
    log_dir: Path | None = None,
    gamepad_path: str | None = None,
) -> int:
    """Run the teleop console; returns the exit code."""
    from rich.console import Console
    from rich.live import Live

    from .record_cli import RecorderClient, _keys, _spawn_recorder, _status_line

    if device not in DEVICES:
        raise ValueError(f"--device {device!r}: one of {', '.join(DEVICES)}")
    if arm not in SIDES:
        raise ValueError(f"--arm {arm!r}: left or right")
    if record is not None and not instruction.strip():
        raise ValueError("--record needs --instruction TEXT: every episode is labelled with its task")
    console = Console()

    def _hangup(signum, frame):  # SIGHUP (terminal gone) / SIGTERM: leave through the cleanup below
        raise KeyboardInterrupt

    for sig in (signal.SIGHUP, signal.SIGTERM):
        signal.signal(sig, _hangup)
    logs = Path(log_dir or (record or Path("runs/teleop")))
    shim = None
    if sim:
        # 320x180 renders: what `sim collect` records demos at (and `run sim` uses), so a teleop
        # demo exports like a scripted one, and a CPU keeps all three cameras at their rate
        size = {f"cameras.{c}.{k}": v for c in topics.CAMERAS for k, v in (("width", 320), ("height", 180))}
        shim = _spawn("sim_robot_node", {"task": task, "seed": seed, **size}, logs / "sim_robot_node.log")
        console.print(f"started the MuJoCo shim (task {task}, seed {seed}; log {logs / 'sim_robot_node.log'})")
    rclpy.init(args=None)
    node = TeleopNode(config or JogConfig(), active=arm, feedback_timeout_s=feedback_timeout_s)
    client = RecorderClient("recorder_node") if record is not None else None
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    if client is not None:
        executor.add_node(client)

    def _spin() -> None:
        try:
            executor.spin()
        except ExternalShutdownException:
            pass

    spin = threading.Thread(target=_spin, daemon=True)
    spin.start()
    recorder = None
    pad: GamepadReader | SpaceMouseReader | None = None
    try:
        end = time.monotonic() + wait_feedback_s
        while not node.feedback_state()[0]:
            if time.monotonic() > end or (shim is not None and shim.poll() is not None):
                _, stale = node.feedback_state()
                raise RuntimeError(
                    f"no feedback from the robot on {', '.join(stale)} within {wait_feedback_s:.0f} s: is the robot "
                    "(or a shim: `atomvla teleop --sim`) running, with the same ROS_DOMAIN_ID?"
                )
            time.sleep(0.05)
        if client is not None:
            if not client.available(3.0):
                assert record is not None
                recorder, rlog = _spawn_recorder(record, instruction, "", "", client.target)
                deadline = time.monotonic() + 20.0
                while not client.available(0.5):
                    if recorder.poll() is not None or time.monotonic() > deadline:
                        raise RuntimeError(f"the recorder did not come up (see {rlog})")
                console.print(f"started /{client.target}; episodes go to {record}")
            elif not client.set_metadata(instruction, "", ""):
                console.print("[yellow]could not set the running recorder's instruction[/]")
            time.sleep(0.5)
            from std_msgs.msg import String

            client.instruction_pub.publish(String(data=instruction))
        recording = False
        if device == "gamepad":
            pad = GamepadReader(gamepad_path).start()
        elif device == "spacemouse":
            pad = SpaceMouseReader().start()
        with _keys() as next_key, Live(node.screen(), console=console, refresh_per_second=8) as live:
            while True:
                key = next_key()  # ~0.1 s without a key
                actions: list = []
                if pad is not None:
                    twist, pressed, problem = pad.poll()
                    node.device_problem = problem
                    node.set_twist(twist, hold_s=0.3)  # renewed every loop: a lost pad stops within 0.3 s
                    actions += pressed
                live.update(node.screen(_status_line(client, recorder is not None) if client else None))
                if key is not None:
                    actions.append(decode_key(key, recording=client is not None))
                for action in actions:
                    if action is None:
                        continue
                    if action == QUIT:
                        if recording and client is not None:
                            ok, msg = client.call("stop_failure")
                            console.print(msg, highlight=False)
                        return 0
                    if isinstance(action, str) and action in RECORD_KEYS.values():
                        if client is None:
                            continue  # not recording: the recording buttons do nothing
                        ok, msg = client.call(action)
                        console.print(("[green]" if ok else "[yellow]") + msg + "[/]", highlight=False)
                        if ok:
                            recording = action == "start"
                        continue
                    if not node.press(action):
                        console.print("[yellow]no feedback from the robot: input ignored[/]")
    finally:
        if pad is not None:
            pad.close()
        _stop(recorder)
        if rclpy.ok():
            rclpy.shutdown()
        spin.join(timeout=5)
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        if client is not None:
            client.destroy_node()
        _stop(shim)


def main() -> None:  # python -m atomvla_ros.teleop_cli (the same as `atomvla teleop`)
    sys.exit(teleop_command(sim="--sim" in sys.argv))


if __name__ == "__main__":
    main()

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
from functools import partial
from pathlib import Path

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool

from atomvla_core.robot import SIDES, arm_slice, gripper_index
from atomvla_core.runtime.supervisor import die_with_parent
from atomvla_core.robot.spec import Side
from atomvla_core.teleop import JogConfig, decode_key, help_lines
from atomvla_core.teleop.gamepad import GamepadReader
from atomvla_core.teleop.session import TeleopSession
from atomvla_core.teleop.spacemouse import SpaceMouseReader
from atomvla_core.teleop.keymap import QUIT, RECORD_KEYS, Jog

from atomvla_ros import topics
from atomvla_ros.conversions import joint_state

DEVICES = ("keyboard", "gamepad", "spacemouse")


class TeleopNode(Node):
    """Thin: feedback and /atomvla/estop into a TeleopSession, its commands out at the jog rate."""

    def __init__(self, config: JogConfig, active: Side = "left", feedback_timeout_s: float = 0.5) -> None:
        super().__init__(f"atomvla_teleop_{os.getpid()}")
        self.session = TeleopSession(config, active, feedback_timeout_s)
        self.device_problem: str | None = None  # shown on screen (a gamepad unplugged, ...)
        self.published = 0
        self.armed = False  # set by the console once its checks pass: nothing is published before
        q = topics.VENDOR_QOS
        self._pub_arm = {s: self.create_publisher(JointState, topics.command_arm(s), q) for s in SIDES}
        self._pub_grip = {s: self.create_publisher(JointState, topics.command_gripper(s), q) for s in SIDES}
        for s in SIDES:
            for kind, topic in (("arm", topics.feedback_arm(s)), ("gripper", topics.feedback_gripper(s))):
                self.create_subscription(JointState, topic, partial(self._on_feedback, f"{kind}_{s}"), q)
        self.create_subscription(Bool, topics.ESTOP, self._on_estop, topics.ESTOP_QOS)
        self.create_timer(config.dt, self._on_cycle)

    def _on_feedback(self, part: str, msg: JointState) -> None:
        self.session.feedback(part, msg.position, time.monotonic())

    def _on_estop(self, msg: Bool) -> None:
        if msg.data:
            self.session.estop()

    def other_commanders(self) -> list[str]:
        """Vendor command topics someone else also publishes on (a streamer, another teleop)."""
        names = [topics.command_arm(s) for s in SIDES] + [topics.command_gripper(s) for s in SIDES]
        return [t for t in names if self.count_publishers(t) > 1]  # 1: this node's own

    def press(self, action: Jog | str) -> bool:
        return self.session.press(action, time.monotonic())

    def set_twist(self, twist: np.ndarray, hold_s: float) -> bool:
        return self.session.set_twist(twist, time.monotonic(), hold_s)

    def _on_cycle(self) -> None:
        if not self.armed:
            return
        cmd = self.session.step(time.monotonic())
        if cmd is None:
            return
        stamp = self.get_clock().now().nanoseconds * 1e-9
        for s in SIDES:
            self._pub_arm[s].publish(joint_state(cmd[arm_slice(s)], stamp))
            self._pub_grip[s].publish(joint_state([cmd[gripper_index(s)]], stamp))
        self.published += 1

    def screen(self, recorder_line=None):
        from rich.text import Text

        t = Text()
        ses = self.session
        now = time.monotonic()
        st = ses.status(now)
        if ses.estopped:
            t.append(
                "E-STOP received on /atomvla/estop: nothing is commanded; restart the console\n",
                style="bold white on red",
            )
        elif ses.last_error:
            t.append(f"! internal error, commanding stopped: {ses.last_error}\n", style="bold red")
        stale = ses.stale_parts(now)
        if stale:
            t.append("waiting for robot feedback on " + ", ".join(stale) + " ...\n", style="yellow")
        if st is not None:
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
        if ses.counts:
            t.append("  ".join(f"{k} {v}" for k, v in sorted(ses.counts.items())) + "\n", style="red")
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

    from .record import RecorderClient, _keys, _status_line, attach_or_start_recorder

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
        while node.session.stale_parts(time.monotonic()):
            if time.monotonic() > end or (shim is not None and shim.poll() is not None):
                stale = node.session.stale_parts(time.monotonic())
                raise RuntimeError(
                    f"no feedback from the robot on {', '.join(stale)} within {wait_feedback_s:.0f} s: is the robot "
                    "(or a shim: `atomvla teleop --sim`) running, with the same ROS_DOMAIN_ID?"
                )
            time.sleep(0.05)
        others = node.other_commanders()
        if others:
            raise RuntimeError(
                f"something else already commands the robot on {', '.join(others)} (a streamer_node, another "
                "teleop?): stop it first; two command sources fight"
            )
        node.armed = True
        if client is not None:
            assert record is not None
            recorder = attach_or_start_recorder(client, console, record, instruction)
            time.sleep(0.5)
            from std_msgs.msg import String

            client.instruction_pub.publish(String(data=instruction))
        recording = False
        quit_armed = -1e9
        last_twist = np.zeros(6)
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
                    # renewed every loop while deflected (a lost device stops the hand within 0.3 s);
                    # a centred device sends one stop, then leaves the keyboard's jogs alone
                    if np.any(twist) or np.any(last_twist):
                        node.set_twist(twist, hold_s=0.3)
                    last_twist = twist
                    actions += pressed
                live.update(node.screen(_status_line(client, recorder is not None) if client else None))
                if key is not None:
                    actions.append(decode_key(key, recording=client is not None))
                for action in actions:
                    if action is None:
                        continue
                    if action == QUIT:
                        if recording and client is not None:
                            if time.monotonic() - quit_armed > 3.0:  # as `atomvla record`: q twice
                                quit_armed = time.monotonic()
                                console.print(
                                    "[yellow]an episode is recording: stop it (space / f) or discard it (d) "
                                    "first; q again saves it as a failure and quits[/]"
                                )
                                continue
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


def main() -> None:  # python -m atomvla_ros.tools.teleop (the same as `atomvla teleop`)
    sys.exit(teleop_command(sim="--sim" in sys.argv))


if __name__ == "__main__":
    main()

"""The whole stack in simulation on loopback: shim + camera + policy + monitor + streamer.

Uses the project's demo checkpoint (checkpoints/demo, trained on its own scripted sim demos:
scripts/train_demo_checkpoint.sh). What is checked is the runtime, not the policy's skill.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from atomvla_core.robot import SIDES, load_joint_limits
from atomvla_ros import topics
from atomvla_ros.conversions import stamp_to_sec

REPO = Path(__file__).resolve().parents[2]
CKPT = REPO / "checkpoints" / "demo"

pytestmark = [pytest.mark.ros, pytest.mark.slow]


@pytest.fixture
def demo_checkpoint() -> Path:
    assert (CKPT / "config.json").is_file(), f"{CKPT} missing: run scripts/train_demo_checkpoint.sh"
    return CKPT


class Probe:
    """Records command messages (with receive times), subtasks and the latest diagnostics."""

    def __init__(self, node) -> None:
        self.node = node
        self.cmds: dict[str, list[tuple[float, float, list[float]]]] = {}
        self.subtasks: list[str] = []
        self.diag: dict[str, dict[str, str]] = {}
        self.cycle_log: list[tuple[int, float]] = []  # (streamer cycles, newest command stamp) per diagnostics
        for side in SIDES:
            for topic in (topics.command_arm(side), topics.command_gripper(side)):
                self.cmds[topic] = []
                node.create_subscription(
                    JointState,
                    topic,
                    lambda m, t=topic: self.cmds[t].append(
                        (time.monotonic(), stamp_to_sec(m.header.stamp), list(m.position))
                    ),
                    topics.VENDOR_QOS,
                )
        node.create_subscription(String, topics.SUBTASK, lambda m: self.subtasks.append(m.data), topics.LATCHED_QOS)
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag, topics.DIAGNOSTICS_QOS)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            name = st.name.split(":")[0]
            self.diag[name] = {"_message": st.message, **{kv.key: kv.value for kv in st.values}}
            left = self.cmds[topics.command_arm("left")]
            if name == "streamer_node" and "cycles" in self.diag[name] and left:
                self.cycle_log.append((int(self.diag[name]["cycles"]), left[-1][1]))

    def value(self, node: str, key: str, default: str = "") -> str:
        return self.diag.get(node, {}).get(key, default)


def _input_size(ckpt: Path) -> tuple[int, int]:
    from atomvla_core.model.checkpoint import read_checkpoint_config

    h, w = read_checkpoint_config(ckpt)[0].backbone.image_size
    return int(h), int(w)


def _stack(
    start_node,
    ckpt: Path,
    *,
    policy: dict | None = None,
    sim: dict | None = None,
    monitor: dict | None = None,
    camera: dict | None = None,
    sim_time_rtf: float | None = None,
):
    """The graph; sim_time_rtf: the shim publishes /clock at that real-time factor and every node
    runs on it (use_sim_time), as `make demo` runs the stack."""
    clock: dict = {}
    if sim_time_rtf is not None:
        sim = {"publish_clock": "true", "real_time_factor": sim_time_rtf, **(sim or {})}
        clock = {"use_sim_time": "true"}
    procs = {
        # the head at the demos' 320x180, resized by camera_node to the checkpoint's input size
        "sim_robot_node": start_node(
            "sim_robot_node",
            **{
                "cameras.head.width": 320,
                "cameras.head.height": 180,
                "cameras.wrist_left.width": 160,
                "cameras.wrist_left.height": 90,
                "cameras.wrist_right.width": 160,
                "cameras.wrist_right.height": 90,
                **(sim or {}),
            },
        ),
        "camera_node": start_node(
            "camera_node", width=_input_size(ckpt)[1], height=_input_size(ckpt)[0], **clock, **(camera or {})
        ),
        "policy_node": start_node("policy_node", **{"checkpoint": str(ckpt), **clock, **(policy or {})}),
        "subtask_monitor_node": start_node("subtask_monitor_node", **clock, **(monitor or {})),
        "streamer_node": start_node("streamer_node", **clock),
    }
    return procs


def _instruct(node) -> None:
    node.create_publisher(String, topics.INSTRUCTION, topics.LATCHED_QOS).publish(
        String(data="put the red cube into the bowl")
    )


@pytest.mark.realtime  # chunks must arrive before the streamer starves: two fresh-clone CIs beside other
# work (2026-12-25) saw 83 starvations, the watchdog stop and 81 stale chunks refused
def test_policy_node_in_remote_mode_gets_its_chunks_from_a_policy_server(
    ros_node, start_node, spin_until, demo_checkpoint
):
    """policy_node with -p policy_server:=ws://...: the model runs behind `atomvla serve` (here in
    this process), the node schedules, publishes the served chunks, and the streamer follows them."""
    from atomvla_core.serve.server import checkpoint_server

    server = checkpoint_server(demo_checkpoint, "127.0.0.1", 0)
    server.start()
    try:
        probe = Probe(ros_node)
        remote = {"policy_server": f"ws://127.0.0.1:{server.port}"}  # set, it takes precedence over checkpoint
        _stack(start_node, demo_checkpoint, policy=remote)
        _instruct(ros_node)

        def following() -> bool:
            pol, st = probe.diag.get("policy_node", {}), probe.diag.get("streamer_node", {})
            return int(pol.get("chunks", "0")) >= 5 and int(st.get("accepted", "0")) >= 3

        assert spin_until(ros_node, following, 90.0), (probe.diag.get("policy_node"), probe.diag.get("streamer_node"))
        # 3 warm-up calls + every published chunk went through the server, none failed
        assert server.counts["requests"] >= 3 + int(probe.value("policy_node", "chunks")), dict(server.counts)
        assert server.counts["bad_requests"] == 0 and server.counts["errors"] == 0, dict(server.counts)
        assert int(probe.value("policy_node", "model_errors", "0")) == 0
        arm = np.array([m[2] for m in probe.cmds[topics.command_arm("left")]])
        assert len(arm) > 50 and np.ptp(arm, axis=0).max() > 1e-3  # the robot moved on served chunks
    finally:
        server.stop()


@pytest.mark.parametrize("fault", ["model_error", "missing_cameras", "stale_frames"])
def test_faults_leave_the_stack_up_and_the_robot_holding(ros_node, start_node, spin_until, demo_checkpoint, fault):
    policy, sim = {}, {}
    if fault == "model_error":
        policy = {"cameras": "[wrist_left]"}  # the checkpoint reads the head view: every inference raises
    elif fault == "missing_cameras":
        sim = {"cameras.wrist_left.rate_hz": 0.0, "cameras.wrist_right.rate_hz": 0.0}
    else:
        policy = {"max_frame_age_s": 0.0005}  # every frame is older than this by the time it is used
    probe = Probe(ros_node)
    procs = _stack(start_node, demo_checkpoint, policy=policy, sim=sim)
    _instruct(ros_node)
    assert spin_until(
        ros_node,
        lambda: (
            "policy_node" in probe.diag
            and "streamer_node" in probe.diag
            and len(probe.cmds[topics.command_arm("left")]) > 100
        ),
        60,
    ), probe.diag
    spin_until(ros_node, lambda: False, 2.0)  # the faults show within a second (diagnostics at 1 Hz)
    for name, p in procs.items():
        assert p.poll() is None, f"{name} exited with {p.returncode} under {fault}"
    pol, st = probe.diag["policy_node"], probe.diag["streamer_node"]
    assert int(pol.get("chunks", 0)) == 0, pol
    if fault == "model_error":
        assert int(pol["model_errors"]) >= 1 and "last_error" in pol
    if fault == "missing_cameras":
        assert "missing cameras" in probe.value("camera_node", "_message"), probe.diag.get("camera_node")
    assert st["state"] == "holding", st
    recent = np.array([m[2] for m in probe.cmds[topics.command_arm("left")][-50:]])
    assert np.ptp(recent, axis=0).max() < 1e-9  # the command is constant: holding


# A closed loop through a live graph is not deterministic (frame ages, inference timing): alone on
# an idle machine this run failed 2 of 7 tries (once the task, once a watchdog stop after a
# rejected chunk), so a failure reruns the whole run, up to twice; three in a row fail the test.
@pytest.mark.realtime
@pytest.mark.flaky(reruns=2)
def test_atomvla_run_sim_streams_within_limits_does_the_task_and_stops_the_stack(demo_checkpoint, tmp_path, ros_node):
    """`atomvla run sim` as `make demo` runs it (held-out seed 1000, every node on the shim's sim time,
    the world at half speed: 2 cores cannot run the graph at real time), watched by a probe on the
    vendor command topics: the commands stream at the control rate inside the joint limits, chunks
    keep coming before the last one runs out, the subtask advances, the robot puts the cube in the
    bowl (the shim's success check: at rest in the bowl >= 0.5 s, gripper open, robot not touching
    it), the summary is printed, every node shuts down and an MCAP is recorded. Through the ROS
    graph at half speed the checkpoint scored 19/20 on seeds 1000-1019 (docs/results.md)."""
    import rclpy

    probe = Probe(ros_node)
    cmd = [sys.executable, "-m", "atomvla_core.cli", "run", "sim", "--checkpoint", str(demo_checkpoint)]
    cmd += ["--seed", "1000", "--real-time-factor", "0.5", "--policy-cameras"]
    cmd += ["--duration", "75"]  # wall s; the run ends 2 s after success (~30 s here)
    cmd += ["--record", str(tmp_path / "rec"), "--log-dir", str(tmp_path / "logs")]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    end = time.monotonic() + 240
    try:
        while proc.poll() is None and time.monotonic() < end:
            rclpy.spin_once(ros_node, timeout_sec=0.05)
    finally:
        if proc.poll() is None:
            proc.kill()
        out = proc.communicate(timeout=30)[0]
    assert proc.returncode == 0, out[-3000:]
    assert "task success: YES" in out, out[-3000:]
    assert "=== AtomVLA sim run ===" in out and "instruction: 'put the red cube into the bowl'" in out, out[-3000:]
    assert "policy_node: inference" in out and "streamer_node" in out
    assert "node exit codes" not in out, out[-2000:]  # every node exited cleanly
    mcaps = list((tmp_path / "rec").glob("*.mcap"))
    assert len(mcaps) == 1 and mcaps[0].stat().st_size > 10_000, out[-2000:]

    # the command stream over the run, in sim time (the commands' header stamps: the streamer's clock)
    left = probe.cmds[topics.command_arm("left")]
    window = left[-1][1] - left[0][1]
    assert window > 8.0, f"only {window:.1f} s of sim time received"
    # The probe receives best-effort, depth 1: it may miss some; the streamer's own cycle count is
    # in its diagnostics (each cycle publishes all four topics).
    for topic, msgs in probe.cmds.items():
        assert len(msgs) / window > 20, f"{topic}: only {len(msgs) / window:.1f} Hz received"
    # every command within the position limits, and its step-to-step speed within the velocity limit
    lim = load_joint_limits()
    moved = 0.0
    for side in SIDES:
        off = 0 if side == "left" else 7
        arm = np.array([m[2] for m in probe.cmds[topics.command_arm(side)]])
        stamps = np.array([m[1] for m in probe.cmds[topics.command_arm(side)]])
        lo, hi = lim.lower[off : off + 6], lim.upper[off : off + 6]
        assert np.all(arm >= lo - 1e-9) and np.all(arm <= hi + 1e-9)
        # speed over spans of >= 5 cycles: a header stamp carries the publish time's jitter (a few
        # ms), the streamer's own property tests check v/a/j per cycle on a synthetic clock
        k = 5
        dt = stamps[k:] - stamps[:-k]
        ok = dt > 0.03
        speed = np.abs(arm[k:] - arm[:-k])[ok] / dt[ok, None]
        assert np.all(speed <= lim.max_velocity[off : off + 6] * 1.05 + 1e-6), f"{side}: peak {speed.max(0)}"
        moved = max(moved, float(np.ptp(arm, axis=0).max()))
        grip = np.array([m[2][0] for m in probe.cmds[topics.command_gripper(side)]])
        assert np.all((grip >= 0) & (grip <= 100))
    assert moved > 0.2, f"the arms moved at most {moved:.3f} rad"  # the case was exercised
    # Chunks kept coming: the streamer's watchdog (which stops the robot chunk_timeout after the
    # newest chunk's last step) never fired; the policy's own, stricter count (a chunk landing after
    # the previous one's last step) is bounded at 10 % of its chunks: on 2 shared cores latency and
    # frame age together occasionally exceed the 0.67 s chunk.
    pol, st = probe.diag["policy_node"], probe.diag["streamer_node"]
    chunks, starved = int(pol["chunks"]), int(pol["starvations"])
    assert chunks >= 15, pol
    assert int(st.get("watchdog_stops", "0")) == 0, {k: v for k, v in st.items() if "reject" in k or "watchdog" in k}
    assert starved <= 0.1 * chunks, f"{starved} of {chunks} chunks late: {pol}"
    # Command topics at the control rate: the streamer's own cycle count against 100 Hz of sim
    # time (stamps of the newest command when its diagnostics came, 1 s apart: known to +-1 cycle
    # period each), with a floor of 80 Hz for a shared CI machine
    (c0, t0), (c1, t1) = probe.cycle_log[0], probe.cycle_log[-1]
    assert t1 - t0 > 5.0 and (c1 - c0) / (t1 - t0 + 0.02) > 80, probe.cycle_log
    assert int(st.get("accepted", "0")) > 0, st
    assert probe.subtasks[:1] == ["Pick up the red cube"] and "Place the red cube into the bowl" in probe.subtasks, (
        probe.subtasks
    )

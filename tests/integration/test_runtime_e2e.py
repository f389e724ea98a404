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
            self.diag[st.name.split(":")[0]] = {"_message": st.message, **{kv.key: kv.value for kv in st.values}}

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
        "policy_node": start_node("policy_node", checkpoint=str(ckpt), **clock, **(policy or {})),
        "subtask_monitor_node": start_node("subtask_monitor_node", **clock, **(monitor or {})),
        "streamer_node": start_node("streamer_node", **clock),
    }
    return procs


def _instruct(node) -> None:
    node.create_publisher(String, topics.INSTRUCTION, topics.LATCHED_QOS).publish(
        String(data="put the red cube into the bowl")
    )


def test_stack_streams_within_limits_without_starvation(ros_node, start_node, spin_until, demo_checkpoint):
    probe = Probe(ros_node)
    # as `make demo` runs it: every node on the shim's sim time, the world at half speed (2 cores
    # cannot run the graph at real time: `eval ros` at rtf 1.0 scored 10/20, inference p50 150 ms);
    # only the view the checkpoint reads is rendered and ingested (launcher.build_specs)
    procs = _stack(
        start_node,
        demo_checkpoint,
        monitor={"subtask_timeout_s": 8.0},
        sim={"cameras.wrist_left.rate_hz": 0.0, "cameras.wrist_right.rate_hz": 0.0},
        camera={"cameras": ["head"]},
        # 5 Euler steps (policy_node num_steps): the 240-token demo model at its 10 steps takes
        # ~250 ms p50 inside the graph on 2 shared cores (50 ms alone) and starves the 0.67 s chunks
        # when the suite has loaded the machine; this test is about the runtime keeping up
        policy={"cameras": ["head"], "num_steps": 5},
        sim_time_rtf=0.5,
    )
    _instruct(ros_node)
    assert spin_until(ros_node, lambda: int(probe.value("policy_node", "chunks", "0") or 0) > 0, 60), (
        f"no chunk within 60 s; diagnostics: {probe.diag.get('policy_node')}"
    )
    spin_until(ros_node, lambda: False, 2.0)  # let the start-up transient pass (first chunks, warm caches)
    for v in probe.cmds.values():
        v.clear()
    c0 = int(probe.value("streamer_node", "cycles", "0"))
    s0, n0 = int(probe.value("policy_node", "starvations", "0")), int(probe.value("policy_node", "chunks", "0"))
    w0 = int(probe.value("streamer_node", "watchdog_stops", "0"))
    spin_until(ros_node, lambda: False, 30.0)  # ~15 s of sim time
    c1 = int(probe.value("streamer_node", "cycles", "0"))
    for name, p in procs.items():
        assert p.poll() is None, f"{name} exited with {p.returncode}"
    # the window in sim time: the span of the commands' header stamps (the streamer's clock)
    left = probe.cmds[topics.command_arm("left")]
    window = left[-1][1] - left[0][1]
    assert window > 8.0, f"only {window:.1f} s of sim time in 30 s of wall time"

    # Command topics at the control rate: the streamer's own cycle count (each cycle publishes all four
    # topics) against 100 Hz of sim time, with a floor of 80 Hz for a shared CI machine; the diagnostics
    # are 1 s apart, so the window is known to +-1 s. The probe receives best-effort, depth 1: it may miss some.
    assert (c1 - c0) / (window + 1.0) > 80, f"streamer published {c1 - c0} cycles in {window:.1f} s"
    for topic, msgs in probe.cmds.items():
        assert len(msgs) / window > 20, f"{topic}: only {len(msgs) / window:.1f} Hz received"
    # every command within the position limits, and its step-to-step speed within the velocity limit
    lim = load_joint_limits()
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
        grip = np.array([m[2][0] for m in probe.cmds[topics.command_gripper(side)]])
        assert np.all((grip >= 0) & (grip <= 100))
    # chunks kept coming before the previous one ran out; the streamer followed them
    assert spin_until(ros_node, lambda: "starvations" in probe.diag.get("policy_node", {}), 3)
    # Over the window the robot never ran out of chunk: the streamer's watchdog (which stops the
    # robot chunk_timeout after the newest chunk's last step) never fired. The policy's own, stricter
    # count (a chunk landing after the previous chunk's last step time) is bounded at 10 % of chunks:
    # on 2 shared cores with the sim rendering, latency and frame age together occasionally exceed
    # the 0.6 s chunk (see the closing note of the runtime issue).
    chunks = int(probe.value("policy_node", "chunks")) - n0
    starved = int(probe.value("policy_node", "starvations")) - s0
    stops = int(probe.value("streamer_node", "watchdog_stops", "0")) - w0
    detail = f"{probe.diag['policy_node']} {probe.diag.get('camera_node')}"
    assert chunks >= 20, detail
    assert stops == 0, f"watchdog fired {stops} times: {detail}"
    assert starved <= 0.1 * chunks, f"{starved} of {chunks} chunks late: {detail}"
    print(f"window: {chunks} chunks, {starved} late (policy count), {stops} watchdog stops; {detail}")
    assert int(probe.value("streamer_node", "accepted", "0")) > 0, probe.diag.get("streamer_node")
    # the subtask advanced (grasp detected, or the per-subtask timeout of 8 s)
    assert probe.subtasks[:1] == ["Pick up the red cube"] and "Place the red cube into the bowl" in probe.subtasks, (
        probe.subtasks
    )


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
    spin_until(ros_node, lambda: False, 5.0)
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


def test_atomvla_run_sim_does_the_task_and_stops_the_stack(demo_checkpoint, tmp_path):
    """The launcher as `make demo` runs it, on held-out seed 1000: the robot puts the cube in the bowl
    (the shim's success check: at rest in the bowl >= 0.5 s, gripper open, robot not touching it),
    summary printed, every node shut down, an MCAP recorded. Through the ROS graph at half speed the
    checkpoint scored 19/20 on seeds 1000-1019 (README); seed 1000 succeeds there."""
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "atomvla_core.cli",
            "run",
            "sim",
            "--checkpoint",
            str(demo_checkpoint),
            "--seed",
            "1000",
            # as make demo: sim time at half speed (2 cores cannot run the graph at real time)
            "--real-time-factor",
            "0.5",
            "--policy-cameras",
            "--duration",
            "75",  # wall s; the run ends 2 s after success (~30 s here)
            "--record",
            str(tmp_path / "rec"),
            "--log-dir",
            str(tmp_path / "logs"),
        ],
        capture_output=True,
        text=True,
        timeout=240,
    )
    out = r.stdout + r.stderr
    assert r.returncode == 0, out[-3000:]
    assert "task success: YES" in out, out[-3000:]
    assert "=== AtomVLA sim run ===" in out and "instruction: 'put the red cube into the bowl'" in out, out[-3000:]
    assert "policy_node: inference" in out and "streamer_node" in out
    assert "node exit codes" not in out, out[-2000:]  # every node exited cleanly
    mcaps = list((tmp_path / "rec").glob("*.mcap"))
    assert len(mcaps) == 1 and mcaps[0].stat().st_size > 10_000, out[-2000:]

"""Sim time: the shim with publish_clock:=true drives /clock from its physics, stamps everything
with it, and a node on use_sim_time follows it; a slowed world (real_time_factor 0.5) slows the
clock, not the other way round. Real rclpy on loopback in this run's ROS_DOMAIN_ID."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

import rclpy  # noqa: E402 (a required package: failing to import must fail the suite)
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from atomvla_core.sim import SimConfig  # noqa: E402
from atomvla_ros import topics  # noqa: E402
from atomvla_ros.conversions import stamp_to_sec  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RTF = 0.5


# physics only (cameras off): a light shim; dotted names go through **{...}
SHIM_PARAMS = {"publish_clock": "true", "real_time_factor": RTF, "feedback_rate_hz": 100}
SHIM_PARAMS.update({f"cameras.{c}.rate_hz": 0.0 for c in topics.CAMERAS})


def test_the_shim_drives_the_clock_and_a_sim_time_node_follows_it(tmp_path: Path, start_node):
    start_node("sim_robot_node", **SHIM_PARAMS)  # stopped (SIGINT, then SIGKILL) by the fixture
    log = tmp_path / "sim_robot_node.log"
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = Node("sim_time_probe", context=ctx, parameter_overrides=[Parameter("use_sim_time", value=True)])
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ticks: list[tuple[float, float]] = []  # (clock, wall at receipt)
    fb_stamps: list[float] = []
    deep = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=200)
    node.create_subscription(Clock, "/clock", lambda m: ticks.append((stamp_to_sec(m.clock), time.time())), deep)
    node.create_subscription(
        JointState, topics.feedback_arm("left"), lambda m: fb_stamps.append(stamp_to_sec(m.header.stamp)), deep
    )
    # the shim's own accounting, (wall at receipt, sim_time_s, physics_dropped_steps) per /diagnostics
    paced: list[tuple[float, float, int]] = []

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            kv = {v.key: v.value for v in st.values}
            if "sim_time_s" in kv and "physics_dropped_steps" in kv:
                paced.append((time.time(), float(kv["sim_time_s"]), int(kv["physics_dropped_steps"])))

    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diag, topics.DIAGNOSTICS_QOS)
    reset = node.create_client(Trigger, "/sim/reset")

    def spin(seconds: float, until=None) -> bool:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
            if until is not None and until():
                return True
        return until is None

    try:
        assert spin(30.0, lambda: len(ticks) > 5 and fb_stamps), f"no /clock or feedback; log:\n{log.read_text()}"
        ticks.clear()
        paced.clear()
        spin(3.5)
        clock = np.array([c for c, _ in ticks])
        wall = np.array([w for _, w in ticks])
        assert clock.size > 50, f"only {clock.size} clock ticks in 3 s"
        steps = np.diff(clock)
        assert np.all(steps > 0), "the clock went backwards or repeated"
        # ticks every 10 ms of sim time (clock_rate_hz 100): multiples of 0.01 s (the probe may miss some)
        assert np.allclose(steps / 0.01, np.round(steps / 0.01), atol=1e-4)
        rate = (clock[-1] - clock[0]) / (wall[-1] - wall[0])
        # the world never runs faster than asked ...
        assert rate <= 1.1 * RTF, f"sim seconds per wall second {rate:.3f}, asked {RTF}"
        # ... and any slower only by what the pacer counted: every step owed at RTF x wall time was
        # either run or reported as dropped (physics_dropped_steps), within 10 %
        assert len(paced) >= 3, f"{len(paced)} shim diagnostics in 3.5 s"
        (w0, s0, d0), (w1, s1, d1) = paced[0], paced[-1]
        owed = (s1 - s0 + (d1 - d0) * SimConfig().timestep) / (w1 - w0)
        assert abs(owed - RTF) < 0.1 * RTF, (
            f"ran {(s1 - s0) / (w1 - w0):.3f} + dropped {(d1 - d0) * SimConfig().timestep / (w1 - w0):.3f} "
            f"sim s per wall s, asked {RTF}"
        )
        assert (s1 - s0) / (w1 - w0) > 0.25 * RTF, "the shim dropped most of its physics"
        # feedback is stamped with sim time (it lags the wall clock by now), and the node's own
        # clock (use_sim_time) reads the shim's clock, not the wall
        assert abs(fb_stamps[-1] - clock[-1]) < 0.1
        assert time.time() - fb_stamps[-1] > 0.5
        node_now = node.get_clock().now().nanoseconds * 1e-9
        assert abs(node_now - clock[-1]) < 0.1, (node_now, clock[-1])
        # a reset starts a new episode, but time only goes forward
        before = ticks[-1][0]
        assert reset.wait_for_service(timeout_sec=5.0)
        fut = reset.call_async(Trigger.Request())
        assert spin(10.0, fut.done) and fut.result().success, fut.result()
        assert json.loads(fut.result().message)["episode"] == 2
        n = len(ticks)
        assert spin(5.0, lambda: len(ticks) > n + 5)
        assert all(c > before for c, _ in ticks[n:])
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)

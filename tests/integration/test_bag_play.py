"""`atomvla bag play` into a real rclpy graph on loopback: every message arrives, in order, with
its recorded spacing; --clock publishes the bag time; --rate and --topics; recorded QoS is offered.

Order: per topic (what DDS guarantees, and `ros2 bag play` too); across topics via the timing.
Timing tolerance: after removing the constant start offset (median of receive - recorded time),
95 % of the messages are received (middleware receive stamp) within 15 ms of their recorded
spacing and every one within 50 ms (separate publisher process on a loaded 2-core machine:
the tail is the OS waking the player late; ~1-5 ms on an idle machine).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from atomvla_core.data import cdr
from atomvla_core.data.mcap_writer import McapEpisodeWriter
from atomvla_core.data.qos import VENDOR_QOS, QosProfile

pytestmark = [pytest.mark.ros, pytest.mark.slow]
NS = 1_000_000_000
T0 = 1_700_000_000 * NS
P95_TOLERANCE_S = 0.015
MAX_TOLERANCE_S = 0.050


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> tuple[Path, np.ndarray, list[str]]:
    rng = np.random.default_rng(7)
    t = np.cumsum(rng.uniform(0.004, 0.04, 90))
    t -= t[0]
    topics = ["/evt/text" if i % 4 == 0 else "/evt/joints" for i in range(90)]
    path = tmp_path_factory.mktemp("play") / "rec.mcap"
    with McapEpisodeWriter(path) as w:
        w.add_topic("/evt/joints", "sensor_msgs/msg/JointState", QosProfile(depth=100))
        w.add_topic("/evt/text", "std_msgs/msg/String", QosProfile(depth=100))
        w.add_topic("/evt/vendor", "sensor_msgs/msg/JointState", VENDOR_QOS)
        for i, (ti, topic) in enumerate(zip(t, topics, strict=True)):
            ns = T0 + int(ti * NS)
            w.write(
                topic,
                cdr.encode_string(f"m{i}") if topic == "/evt/text" else cdr.encode_joint_state(ns, [float(i)]),
                ns,
            )
            if i % 10 == 0:
                w.write("/evt/vendor", cdr.encode_joint_state(ns, [float(i)]), ns)
    return path, t, topics


def _check_timing(dev: np.ndarray, player_output: str = "") -> None:
    a = np.abs(dev)
    # the player's own summary says how late IT published: small there and large here is the
    # middleware delivering late (discovery), not the pacing
    assert np.quantile(a, 0.95) < P95_TOLERANCE_S and a.max() < MAX_TOLERANCE_S, (
        f"timing: p95 {np.quantile(a, 0.95) * 1e3:.1f} ms, max {a.max() * 1e3:.1f} ms; by message "
        f"{np.round(a[:12] * 1e3, 1).tolist()} ms ...; player: {player_output.strip()[-200:]}"
    )


def _rx(info: dict) -> float:
    """When the middleware received the message (s): independent of how late our executor runs."""
    return info["received_timestamp"] * 1e-9


def _play(ros_node, spin_until, path: Path, *args: str, clock: bool = False) -> tuple[list, list, dict]:
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    got: list[tuple[float, int, str]] = []
    ticks: list[tuple[float, float]] = []
    subs = [
        ros_node.create_subscription(
            JointState,
            "/evt/joints",
            lambda m, i: got.append((_rx(i), int(m.position[0]), "/evt/joints")),
            QoSProfile(depth=200),
        ),
        ros_node.create_subscription(
            String, "/evt/text", lambda m, i: got.append((_rx(i), int(m.data[1:]), "/evt/text")), QoSProfile(depth=200)
        ),
        # best effort like the vendor topic (its messages are not counted: best effort may drop)
        ros_node.create_subscription(
            JointState, "/evt/vendor", lambda m: None, QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        ),
    ]
    if clock:
        subs.append(
            ros_node.create_subscription(
                Clock,
                "/clock",
                lambda m, i: ticks.append((_rx(i), m.clock.sec + m.clock.nanosec * 1e-9)),
                QoSProfile(depth=200),
            )
        )
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "atomvla_core.cli",
            "bag",
            "play",
            str(path),
            "--wait-for-subscribers",
            "15",
            # The player sees our readers before they have matched it: a reliable message sent then
            # is delivered once they have, late. A fresh-clone CI run on 2026-12-25 saw the 2nd-8th
            # messages 140-240 ms late in a decreasing burst, then none; half a second of discovery
            # before the clock starts keeps that out of a test of the pacing.
            "--delay",
            "0.5",
            "--no-progress",
            *args,
            *(["--clock", "--clock-hz", "50"] if clock else []),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    qos: dict = {}

    def done() -> bool:
        if not qos and got:  # while playing: what the player offers on the graph
            for topic in ("/evt/joints", "/evt/vendor"):
                info = ros_node.get_publishers_info_by_topic(topic)
                if info:
                    qos[topic] = info[0].qos_profile
        return proc.poll() is not None

    try:
        assert spin_until(ros_node, done, timeout=60.0), "bag play did not finish"
        spin_until(ros_node, lambda: False, timeout=0.3)  # drain
    finally:
        if proc.poll() is None:
            proc.kill()
    out = proc.stdout.read()
    assert proc.returncode == 0, out
    for s in subs:
        ros_node.destroy_subscription(s)
    return got, ticks, {"qos": qos, "output": out}


@pytest.mark.realtime  # wall-clock pacing: beside the parallel phase it measures the neighbours
# one rerun, as the pacing test below: a host stall alone in the realtime phase fails one try; a
# player that mis-paces fails both
@pytest.mark.flaky(reruns=1)
def test_every_message_in_order_with_recorded_timing_and_clock(ros_node, spin_until, recording):
    from rclpy.qos import ReliabilityPolicy

    path, t, topics = recording
    got, ticks, info = _play(ros_node, spin_until, path, clock=True)
    # every message, each topic in its recorded order (DDS orders per topic; across topics the
    # spacing is checked by the timing below)
    assert sorted(g[1] for g in got) == list(range(90))
    for topic in ("/evt/joints", "/evt/text"):
        assert [g[1] for g in got if g[2] == topic] == [i for i in range(90) if topics[i] == topic]
    got.sort(key=lambda g: g[1])
    recv = np.array([g[0] for g in got])
    dev = (recv - t) - np.median(recv - t)
    _check_timing(dev, info["output"])
    assert "published 99 message(s) on 3 topic(s)" in info["output"]
    # /clock: bag time, monotonic, ~50 Hz, from the bag's start to its end, advancing 1 s per s
    c = np.array(ticks)
    assert len(c) >= 0.8 * 50 * t[-1]
    assert np.all(np.diff(c[:, 1]) >= 0)
    assert c[0, 1] == pytest.approx(T0 / NS, abs=0.03) and c[-1, 1] == pytest.approx(T0 / NS + t[-1], abs=0.03)
    slope = np.polyfit(c[:, 0], c[:, 1], 1)[0]
    assert slope == pytest.approx(1.0, abs=0.05)
    # the recorded offered QoS is what the player offers
    assert info["qos"]["/evt/joints"].reliability == ReliabilityPolicy.RELIABLE
    assert info["qos"]["/evt/vendor"].reliability == ReliabilityPolicy.BEST_EFFORT


@pytest.mark.realtime  # wall-clock pacing: beside the parallel phase it measures the neighbours
# one rerun: on 2026-12-25 a fresh-clone CI saw p95 167 ms here, alone in the realtime phase (a
# stall of the shared host, ten times the tolerance; the same tree passed before and the pacing
# code is untouched); a player that mis-paces fails both tries
@pytest.mark.flaky(reruns=1)
def test_rate_and_topic_selection(ros_node, spin_until, recording):
    path, t, topics = recording
    got, _, info = _play(ros_node, spin_until, path, "--rate", "2", "--topics", "/evt/text")
    want = [i for i in range(90) if topics[i] == "/evt/text"]
    assert [g[1] for g in got] == want and {g[2] for g in got} == {"/evt/text"}
    recv = np.array([g[0] for g in got])
    expected = t[want] / 2.0
    dev = (recv - expected) - np.median(recv - expected)
    _check_timing(dev, info["output"])
    assert recv[-1] - recv[0] == pytest.approx((t[want[-1]] - t[want[0]]) / 2.0, abs=MAX_TOLERANCE_S)


def test_bad_input_is_one_line(tmp_path, recording):
    path, _, _ = recording
    for args, expect in (
        ([str(tmp_path / "none.mcap")], "no such file"),
        ([str(path), "--topics", "/nope"], "/nope"),
        ([str(path), "--rate", "0"], "--rate"),
    ):
        p = subprocess.run(
            [sys.executable, "-m", "atomvla_core.cli", "bag", "play", *args, "--no-progress"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert p.returncode == 2 and "Traceback" not in p.stderr and expect in p.stderr, p.stderr

"""recorder_node with real rclpy publishers: files rosbags reads identically, and SIGKILL recovery.

One publisher process (tests/integration/data_publisher.py: 3 JPEG cameras at 30 Hz, joints at
500 Hz, commands at 30 Hz, the latched instruction) feeds every test of this module.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest
import yaml

from atomvla_core.data.bag_tools import recover_bag
from atomvla_core.data.mcap_reader import BagReader, TruncatedBagWarning

pytestmark = [pytest.mark.ros, pytest.mark.slow]
HERE = Path(__file__).parent


@pytest.fixture(scope="module")
def publisher(tmp_path_factory):
    log_dir = tmp_path_factory.mktemp("pub")
    log = open(log_dir / "publisher.log", "wb")
    p = subprocess.Popen(
        [
            sys.executable,
            str(HERE / "data_publisher.py"),
            "--duration",
            "120",
            "--width",
            "320",
            "--height",
            "240",
            "--joint-hz",
            "500",
            "--camera-hz",
            "30",
            "--wait-subscribers",
            "0",
        ],
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    yield p
    p.send_signal(signal.SIGINT)
    try:
        p.wait(timeout=10)
    except subprocess.TimeoutExpired:
        p.kill()
    log.close()


def _start_recorder(tmp_path: Path, name: str, **params) -> subprocess.Popen:
    args = [
        sys.executable,
        "-m",
        "atomvla_ros.recorder_node",
        "--ros-args",
        "-r",
        f"__node:={name}",
        "-p",
        f"out_dir:={tmp_path / 'episodes'}",
    ]
    for k, v in params.items():
        args += ["-p", f"{k}:={v}"]
    log = open(tmp_path / f"{name}.log", "wb")
    return subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()


class Console:
    """Service calls + the latest /diagnostics of one recorder, from the test process."""

    def __init__(self, node, name: str) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from std_srvs.srv import Trigger

        self.node, self.name, self.Trigger = node, name, Trigger
        self.diag: dict[str, str] = {}
        self.diag_count = 0
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on, 10)
        # Clients made once, up front: a client created just before its call can lose the
        # response while DDS is still matching the reply reader (a known ROS 2 race).
        self.clients = {
            s: node.create_client(Trigger, f"/{name}/{s}") for s in ("start", "stop_success", "stop_failure", "discard")
        }
        for s, c in self.clients.items():
            assert c.wait_for_service(timeout_sec=20.0), f"/{name}/{s} never appeared"
        self.spin_for(0.5)

    def _on(self, msg) -> None:
        for st in msg.status:
            if st.hardware_id.strip("/") == self.name:
                self.diag = {kv.key: kv.value for kv in st.values}
                self.diag_count += 1

    def call(self, service: str, timeout: float = 30.0):
        import rclpy

        fut = self.clients[service].call_async(self.Trigger.Request())
        rclpy.spin_until_future_complete(self.node, fut, timeout_sec=timeout)
        assert fut.done(), f"{service}: no answer"
        return fut.result()

    def spin_for(self, seconds: float) -> None:
        import rclpy

        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.02)


def _rosbags_counts(path: Path) -> tuple[dict[str, tuple[str, int]], dict[str, list]]:
    from rosbags.highlevel import AnyReader

    with AnyReader([path]) as reader:
        counts = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
        seen = {}
        for con, _t, raw in reader.messages():
            reader.deserialize(raw, con.msgtype)
            seen[con.topic] = seen.get(con.topic, 0) + 1
    assert {t: n for t, (_ty, n) in counts.items() if n} == seen
    return counts, qos


@pytest.mark.realtime  # asserts the recorder sees the feedback at > 100 Hz (a fresh-clone CI saw 75.8 in the crowd)
def test_recorded_episode_opens_in_rosbags(publisher, tmp_path, ros_node):
    rec = _start_recorder(tmp_path, "recorder_rosbags", diagnostics_period_s=0.3)
    try:
        con = Console(ros_node, "recorder_rosbags")
        assert con.call("start").success
        con.spin_for(2.5)
        assert con.diag.get("state") == "recording"
        assert float(con.diag["rate_hz /hdas/feedback_arm_left"]) > 100
        res = con.call("stop_success")
        assert res.success and "outcome success" in res.message, res.message
        assert not con.call("stop_failure").success  # nothing to stop any more
    finally:
        _stop(rec)
    files = sorted((tmp_path / "episodes").glob("*.mcap"))
    assert len(files) == 1
    ours = BagReader(files[0])
    assert ours.indexed and ours.damage is None
    our_counts = {ch.topic: (ch.type_name, ours.message_counts.get(cid, 0)) for cid, ch in ours.channels.items()}
    theirs, qos = _rosbags_counts(files[0])
    assert theirs == our_counts
    assert len(theirs) == 12 and all(n > 0 for _t, n in theirs.values()), theirs
    assert theirs["/atomvla/instruction"][1] == 1  # the latched instruction, replayed at start
    assert theirs["/hdas/feedback_arm_left"][1] > 600  # ~2.5 s at 500 Hz
    # offered QoS as discovered from the publishers (rosbag2 records the same: history unknown)
    cam = qos["/hdas/camera_head/left_raw/image_raw_color/compressed"][0]
    assert cam.reliability.name == "BEST_EFFORT" and cam.durability.name == "VOLATILE"
    assert qos["/atomvla/instruction"][0].durability.name == "TRANSIENT_LOCAL"
    meta = yaml.safe_load(ours.metadata("rosbag2")["serialized_metadata"])
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]} == {
        t: n for t, (_ty, n) in theirs.items()
    }
    ep = ours.metadata("atomvla")
    assert (
        ep["outcome"] == "success"
        and ep["instruction"] == "put the red cube into the bowl"
        and ep["source"] == "teleop"
    )


@pytest.mark.realtime
def test_sigkill_mid_episode_then_recover(publisher, tmp_path, ros_node):
    chunk_s = 0.5
    rec = _start_recorder(tmp_path, "recorder_kill", diagnostics_period_s=0.2, max_chunk_duration_s=chunk_s)
    try:
        con = Console(ros_node, "recorder_kill")
        assert con.call("start").success
        con.spin_for(3.0)
        # kill right after a fresh diagnostics message: its counts are what was recorded so far
        n0 = con.diag_count
        end = time.monotonic() + 2.0
        while con.diag_count == n0 and time.monotonic() < end:
            con.spin_for(0.01)
        diag = dict(con.diag)
        os.kill(rec.pid, signal.SIGKILL)
        rec.wait(timeout=5)
    finally:
        _stop(rec)
    assert diag.get("state") == "recording"
    recorded = sum(int(v) for k, v in diag.items() if k.startswith("count "))
    rate = recorded / float(diag["elapsed_s"])
    files = sorted((tmp_path / "episodes").glob("*.mcap"))
    assert len(files) == 1
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        killed = BagReader(files[0])
    assert any(issubclass(w.category, TruncatedBagWarning) for w in caught), "a killed recording has no summary"
    # "one chunk": the most messages any chunk of this recording held (<= 0.5 s of data each),
    # plus what was still waiting in the writer queue at the last status
    per_chunk = [sum(1 for _ in killed.iter_messages(start_ns=c.start_ns, end_ns=c.end_ns + 1)) for c in killed.chunks]
    assert max((c.end_ns - c.start_ns) / 1e9 for c in killed.chunks) < chunk_s + 0.05
    one_chunk = max(max(per_chunk), math.ceil(rate * chunk_s)) + int(diag["queue_depth"])
    report = recover_bag(files[0])
    assert report.damage is not None
    assert report.total_messages >= recorded - one_chunk, (report.total_messages, recorded, one_chunk)
    assert report.total_messages <= recorded + rate * 0.5  # nothing invented
    fixed = BagReader(report.output)
    assert fixed.indexed and fixed.metadata("atomvla")["recovered"] == "true"
    theirs, qos = _rosbags_counts(report.output)
    assert sum(n for _t, n in theirs.values()) == report.total_messages
    assert all(qos[t] for t in theirs)

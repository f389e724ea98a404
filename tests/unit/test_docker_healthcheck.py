"""The container health check (atomvla_ros.tools.healthcheck): verdict logic on a synthetic clock, then
against a fake /diagnostics publisher in real rclpy on loopback (no Docker needed)."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time

import pytest

from atomvla_ros.tools.healthcheck import ERROR, OK, STALE, WARN, HealthVerdict, status_belongs_to

# ---------------------------------------------------------------- verdict logic (no ROS)


@pytest.mark.parametrize(
    ("name", "hw", "belongs"),
    [
        ("camera_node", "", True),
        ("camera_node: decode", "", True),  # diagnostic_updater style "<node>: <task>"
        ("/camera_node", "", True),
        ("atomvla/camera_node: sync", "", True),
        ("decode", "camera_node", True),  # identified by hardware_id
        ("camera_node_2: decode", "", False),
        ("policy_node: camera_node stale", "", False),  # the name is only looked for before ':'
        ("my_camera_node", "", False),
    ],
)
def test_status_ownership(name, hw, belongs):
    assert status_belongs_to("camera_node", name, hw) is belongs


def test_no_status_is_unhealthy_and_says_what_to_check():
    v = HealthVerdict("camera_node", settle_s=1.0)
    assert not v.add("policy_node", OK, "", now=0.0)
    assert not v.done(now=100.0)  # never done before the node's first status
    healthy, line = v.result(waited_s=5.0)
    assert not healthy and "no /diagnostics status from 'camera_node' within 5.0 s" in line
    assert "ROS_DOMAIN_ID" in line


def test_settles_then_judges_latest_status_of_each_name():
    v = HealthVerdict("camera_node", settle_s=1.0)
    assert v.add("camera_node: sync", OK, "", now=10.0)
    assert not v.done(now=10.5)
    assert v.add("camera_node: decode", bytes([ERROR]), "3 corrupt JPEGs", now=10.6)  # rclpy gives bytes
    assert v.done(now=11.0)
    healthy, line = v.result(waited_s=1.0)
    assert not healthy and "camera_node: decode: ERROR '3 corrupt JPEGs'" in line
    # the decoder recovered: the latest status of that name counts
    v.add("camera_node: decode", OK, "", now=11.2)
    assert v.result(waited_s=1.2) == (True, "camera_node: OK (2 status(es))")


@pytest.mark.parametrize(("level", "healthy"), [(OK, True), (WARN, True), (ERROR, False), (STALE, False)])
def test_levels(level, healthy):
    v = HealthVerdict("streamer_node", settle_s=0.0)
    v.add("streamer_node", level, "msg", now=0.0)
    assert v.done(now=0.0)
    assert v.result(0.0)[0] is healthy


# ---------------------------------------------------------------- real rclpy, loopback
# Node names carry an hc_ prefix so a node left running by another test cannot answer for them.


class FakeDiagnostics:
    """Publishes a settable list of (name, level, message) on /diagnostics at 20 Hz."""

    def __init__(self, reliable: bool = True) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from atomvla_ros import topics
        from atomvla_ros.conversions import diagnostic_status

        self.statuses: list[tuple[str, int, str]] = []
        self._ctx = rclpy.Context()
        rclpy.init(args=[], context=self._ctx)
        self._node = rclpy.create_node("fake_diagnostics", context=self._ctx)
        qos = topics.DIAGNOSTICS_QOS if reliable else QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        pub = self._node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos)

        def tick() -> None:
            msg = DiagnosticArray()
            msg.header.stamp = self._node.get_clock().now().to_msg()
            msg.status = [diagnostic_status(n, lv, m, {}) for n, lv, m in list(self.statuses)]
            pub.publish(msg)

        self._node.create_timer(0.05, tick)
        self._executor = SingleThreadedExecutor(context=self._ctx)
        self._executor.add_node(self._node)
        self._thread = threading.Thread(target=self._executor.spin, daemon=True)
        self._thread.start()

    def close(self) -> None:
        import rclpy

        self._executor.shutdown()
        self._thread.join(timeout=5)
        self._node.destroy_node()
        rclpy.shutdown(context=self._ctx)


@pytest.fixture
def fake_diagnostics():
    fake = FakeDiagnostics()
    yield fake
    fake.close()


@pytest.mark.ros
def test_healthy_node_in_process(fake_diagnostics):
    from atomvla_ros.tools.healthcheck import run

    fake_diagnostics.statuses = [("hc_camera_node: sync", OK, "3 cameras"), ("hc_policy_node", ERROR, "not mine")]
    healthy, line = run("hc_camera_node", timeout_s=10.0, settle_s=0.3)
    assert healthy, line
    assert line == "hc_camera_node: OK (1 status(es))"


@pytest.mark.ros
def test_error_and_missing_node_in_process(fake_diagnostics):
    from atomvla_ros.tools.healthcheck import run

    fake_diagnostics.statuses = [
        ("hc_streamer_node: watchdog", WARN, "late chunk"),
        ("hc_streamer_node: envelope", ERROR, "limit hit"),
    ]
    healthy, line = run("hc_streamer_node", timeout_s=10.0, settle_s=0.3)
    assert not healthy and "hc_streamer_node: envelope: ERROR 'limit hit'" in line
    t0 = time.monotonic()
    healthy, line = run("hc_recorder_node", timeout_s=1.5, settle_s=0.3)
    assert not healthy and "no /diagnostics status from 'hc_recorder_node'" in line
    assert time.monotonic() - t0 < 8.0  # gives up after its timeout (plus rclpy start/stop)


@pytest.mark.ros
def test_cli_exit_codes_against_best_effort_publisher():
    """The command the Docker HEALTHCHECK runs, as a subprocess: exit 0 healthy, 1 unhealthy."""
    fake = FakeDiagnostics(reliable=False)
    try:
        cmd = [
            sys.executable,
            "-m",
            "atomvla_ros.tools.healthcheck",
            "hc_subtask_monitor_node",
            "--timeout",
            "10",
            "--settle",
            "0.3",
        ]
        fake.statuses = [("hc_subtask_monitor_node", OK, "subtask 2/3")]
        ok = subprocess.run(cmd, capture_output=True, text=True, timeout=60, env=os.environ.copy())
        assert ok.returncode == 0, ok.stderr
        # the verdict is the last line (Fast DDS may log transport notices to stdout before it)
        assert ok.stdout.strip().splitlines()[-1].startswith("healthy: hc_subtask_monitor_node: OK"), ok.stdout
        fake.statuses = [("hc_subtask_monitor_node", STALE, "no feedback")]
        time.sleep(0.2)
        bad = subprocess.run(cmd, capture_output=True, text=True, timeout=60, env=os.environ.copy())
        assert bad.returncode == 1
        assert "unhealthy: hc_subtask_monitor_node: STALE 'no feedback'" in bad.stderr, bad.stdout + bad.stderr
    finally:
        fake.close()


def test_cli_rejects_bad_arguments():
    r = subprocess.run(
        [sys.executable, "-m", "atomvla_ros.tools.healthcheck", "x", "--timeout", "0"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "--timeout must be > 0" in r.stderr


@pytest.mark.ros
@pytest.mark.slow
def test_real_camera_node_without_cameras_is_unhealthy():
    """Against the real node: camera_node with no camera input reports ERROR, the check says so."""
    from atomvla_ros.tools.healthcheck import run

    proc = subprocess.Popen(
        [sys.executable, "-m", "atomvla_ros.camera_node"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    try:
        deadline = time.monotonic() + 30
        healthy, line = False, ""
        while time.monotonic() < deadline:  # until the node is up and has declared the cameras missing
            healthy, line = run("camera_node", timeout_s=5.0, settle_s=1.5)
            if "ERROR" in line or proc.poll() is not None:
                break
        assert proc.poll() is None, proc.stderr.read()
        assert not healthy and line.startswith("camera_node") and "ERROR" in line, line
    finally:
        proc.terminate()
        proc.wait(timeout=10)

"""Container health check: is the named node reporting on /diagnostics, and is it well?

Docker's HEALTHCHECK runs `python -m atomvla_ros.tools.healthcheck <node>` (via docker/healthcheck.sh).
It listens on /diagnostics for up to --timeout seconds. Once the first status of the node
arrives it keeps listening --settle seconds more (a node may publish its statuses in several
arrays), then judges the latest status of each of the node's status names:
exit 0 if every one is OK or WARN, exit 1 if any is ERROR or STALE, or if none arrived.

A status belongs to the node when its name, before the first ':' (diagnostic_updater writes
"<node>: <task>"), has the node name as one of its '/'-separated parts, or when its hardware_id
is the node name. The verdict logic below is plain Python (no rclpy) and takes the time as an
argument, so it is tested with a synthetic clock; only run() touches ROS.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field

# diagnostic_msgs/DiagnosticStatus levels
OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}


def status_belongs_to(node: str, status_name: str, hardware_id: str = "") -> bool:
    """True if a DiagnosticStatus with this name / hardware_id was published for `node`."""
    node = node.strip("/")
    if hardware_id.strip("/") == node:
        return True
    head = status_name.split(":", 1)[0].strip().strip("/")
    return node in head.split("/")


def level_of(raw: int | bytes) -> int:
    """rclpy gives DiagnosticStatus.level as a 1-byte bytes object; accept an int too."""
    return raw[0] if isinstance(raw, (bytes, bytearray)) else int(raw)


@dataclass
class HealthVerdict:
    """Collects the node's statuses and decides when and how to answer."""

    node: str
    settle_s: float = 1.0
    first_seen: float | None = None
    latest: dict[str, tuple[int, str]] = field(default_factory=dict)  # status name -> (level, message)

    def add(self, name: str, level: int | bytes, message: str, now: float, hardware_id: str = "") -> bool:
        """Record one status; returns whether it belonged to the node."""
        if not status_belongs_to(self.node, name, hardware_id):
            return False
        if self.first_seen is None:
            self.first_seen = now
        self.latest[name] = (level_of(level), message)
        return True

    def done(self, now: float) -> bool:
        return self.first_seen is not None and now - self.first_seen >= self.settle_s

    def result(self, waited_s: float) -> tuple[bool, str]:
        """(healthy, one line for `docker inspect`)."""
        if not self.latest:
            return False, (
                f"no /diagnostics status from '{self.node}' within {waited_s:.1f} s: is the node "
                "running, with the same ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE as this check?"
            )
        bad = {n: v for n, v in self.latest.items() if v[0] not in (OK, WARN)}
        if bad:
            return False, "; ".join(
                f"{n}: {LEVEL_NAMES.get(lv, f'level {lv}')} {msg!r}" for n, (lv, msg) in sorted(bad.items())
            )
        worst = max(lv for lv, _ in self.latest.values())
        return True, f"{self.node}: {LEVEL_NAMES[worst]} ({len(self.latest)} status(es))"


def run(node: str, timeout_s: float = 5.0, settle_s: float = 1.0) -> tuple[bool, str]:
    """Subscribe /diagnostics in a private rclpy context and return the verdict."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from atomvla_ros import topics

    verdict = HealthVerdict(node=node, settle_s=settle_s)
    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx)
    try:
        ros_node = rclpy.create_node(
            "atomvla_healthcheck", context=ctx, start_parameter_services=False, enable_rosout=False
        )
        # Best effort matches both reliable and best-effort publishers.
        qos = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=50)

        def on_diagnostics(msg: DiagnosticArray) -> None:
            now = time.monotonic()
            for st in msg.status:
                verdict.add(st.name, st.level, st.message, now, st.hardware_id)

        ros_node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diagnostics, qos)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(ros_node)
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s and not verdict.done(time.monotonic()):
            executor.spin_once(timeout_sec=0.05)
        executor.shutdown()
        ros_node.destroy_node()
        return verdict.result(time.monotonic() - t0)
    finally:
        rclpy.shutdown(context=ctx)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m atomvla_ros.tools.healthcheck", description=__doc__.split("\n")[0])
    p.add_argument("node", help="node name as it appears in its /diagnostics status names, e.g. camera_node")
    p.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the node's first status")
    p.add_argument("--settle", type=float, default=1.0, help="seconds to keep listening after the first status")
    a = p.parse_args(argv)
    if a.timeout <= 0 or a.settle < 0:
        p.error(f"--timeout must be > 0 and --settle >= 0 (got {a.timeout}, {a.settle})")
    healthy, line = run(a.node, a.timeout, a.settle)
    print(("healthy: " if healthy else "unhealthy: ") + line, file=sys.stdout if healthy else sys.stderr)
    return 0 if healthy else 1


if __name__ == "__main__":
    raise SystemExit(main())

"""Preflight before the stack drives a real robot: is everything it depends on there and sane?

`atomvla run robot` listens to the robot for a few seconds (atomvla_ros/tools/preflight.py gathers a
`PreflightObservation`), then `check_preflight` says, check by check, what is wrong and what to
do about it. Nothing starts unless every check passes. The checks:
  - vendor topics present with the expected message types (joint feedback of both arms and
    grippers, the cameras the policy reads);
  - their rates: joint feedback and cameras at least the configured minimum;
  - joint feedback inside the joint limits (a reading outside is a calibration or unit problem,
    e.g. grippers not in 0..100);
  - every camera the policy reads delivers a JPEG that decodes;
  - the e-stop topic is wired: something publishes /atomvla/estop (the operator's stop);
  - the robot's clock agrees with this computer's: header stamps of the feedback against the
    arrival time (chunk stamps and the streamer's lateness checks compare the two).
Pure logic (no ROS): tests feed it observations directly.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from atomvla_core.data import recording_topics as vendor
from atomvla_core.robot import JOINT_NAMES, load_joint_limits

ESTOP_TOPIC = "/atomvla/estop"
BOOL = "std_msgs/msg/Bool"


@dataclass(frozen=True)
class PreflightConfig:
    window_s: float = 3.0  # how long atomvla run robot listens before judging
    # at most this long for the graph to show every expected topic's publisher before the window starts
    # (a loaded machine can take seconds to discover; a missing topic costs this wait once)
    discovery_s: float = 3.0
    min_feedback_hz: float = 100.0  # vendor joint feedback runs > 400 Hz (r1lite_kinematics.yaml)
    min_camera_hz: float = 5.0  # vendor cameras run ~15 Hz
    limit_tolerance: float = 0.02  # rad (arms) / units (grippers) of reading noise allowed past a limit
    max_clock_offset_s: float = 0.1  # |arrival - header stamp|, median over the feedback messages
    require_estop: bool = True


@dataclass(frozen=True)
class TopicObservation:
    types: tuple[str, ...] = ()  # what the ROS graph advertises for the topic (empty: not advertised)
    count: int = 0  # messages received in the window
    stamp_offsets_s: tuple[float, ...] = ()  # arrival time - header stamp, per message (feedback)


@dataclass
class PreflightObservation:
    window_s: float
    topics: dict[str, TopicObservation] = field(default_factory=dict)
    joint_feedback: np.ndarray | None = None  # (14,) latest readings in JOINT_NAMES order (nan: none yet)
    camera_decode: dict[str, str] = field(default_factory=dict)  # camera -> "WxH" decoded, or the error
    estop_publishers: int = 0


@dataclass(frozen=True)
class CheckResult:
    name: str
    ok: bool
    detail: str
    fix: str = ""

    def line(self) -> str:
        mark = "ok  " if self.ok else "FAIL"
        return f"[{mark}] {self.name}: {self.detail}" + ("" if self.ok or not self.fix else f" -> {self.fix}")


@dataclass(frozen=True)
class PreflightReport:
    checks: tuple[CheckResult, ...]

    @property
    def ok(self) -> bool:
        return all(c.ok for c in self.checks)

    @property
    def failures(self) -> list[CheckResult]:
        return [c for c in self.checks if not c.ok]

    def lines(self) -> list[str]:
        verdict = "preflight passed" if self.ok else f"preflight FAILED ({len(self.failures)} check(s))"
        return [c.line() for c in self.checks] + [verdict]


def expected_topics(cameras: Sequence[str]) -> dict[str, str]:
    """Vendor topic -> message type the stack needs, for a policy that reads `cameras`."""
    out: dict[str, str] = {}
    for side in vendor.SIDES:
        out[vendor.feedback_arm(side)] = vendor.JOINT_STATE
        out[vendor.feedback_gripper(side)] = vendor.JOINT_STATE
    for cam in cameras:
        if cam not in vendor.CAMERA_TOPICS:
            raise ValueError(f"unknown camera {cam!r}; the robot has {list(vendor.CAMERA_TOPICS)}")
        out[vendor.CAMERA_TOPICS[cam]] = vendor.COMPRESSED_IMAGE
    return out


def _is_feedback(topic: str) -> bool:
    return topic.startswith("/hdas/feedback_")


def check_preflight(
    obs: PreflightObservation, cameras: Sequence[str], config: PreflightConfig = PreflightConfig()
) -> PreflightReport:
    checks: list[CheckResult] = []
    window = max(obs.window_s, 1e-9)
    for topic, typ in expected_topics(cameras).items():
        t = obs.topics.get(topic, TopicObservation())
        if not t.types:
            checks.append(
                CheckResult(
                    f"topic {topic}",
                    False,
                    "not advertised",
                    "start the robot's drivers (HDAS / camera drivers) and check `ros2 topic list` on this "
                    "machine (same ROS_DOMAIN_ID, discovery range)",
                )
            )
            continue
        if typ not in t.types:
            checks.append(
                CheckResult(
                    f"topic {topic}",
                    False,
                    f"type {', '.join(t.types)}, expected {typ}",
                    "the driver publishes another message type: check its version and configuration",
                )
            )
            continue
        rate = t.count / window
        need = config.min_feedback_hz if _is_feedback(topic) else config.min_camera_hz
        checks.append(
            CheckResult(
                f"topic {topic}",
                rate >= need,
                f"{typ}, {rate:.0f} Hz (need >= {need:g})",
                ""
                if rate >= need
                else (
                    "no messages arrived: check the QoS (vendor topics are best effort) and the network"
                    if t.count == 0
                    else "too slow: check the driver's rate setting and the machine's load"
                ),
            )
        )
    checks.append(_limits_check(obs, config))
    for cam in cameras:
        res = obs.camera_decode.get(cam, "no frame received")
        ok = "x" in res and res.replace("x", "").isdigit()
        checks.append(
            CheckResult(
                f"camera {cam}",
                ok,
                f"decodes, {res}" if ok else res,
                "" if ok else "the stack needs JPEG CompressedImage frames: check the camera driver's encoding",
            )
        )
    if config.require_estop:
        checks.append(
            CheckResult(
                "e-stop",
                obs.estop_publishers > 0,
                f"{obs.estop_publishers} publisher(s) on {ESTOP_TOPIC} ({BOOL})",
                ""
                if obs.estop_publishers
                else f"start the operator's e-stop (anything that publishes {BOOL} True on {ESTOP_TOPIC}); "
                "without it only the hardware stop can halt the policy",
            )
        )
    checks.append(_clock_check(obs, config))
    return PreflightReport(tuple(checks))


def _limits_check(obs: PreflightObservation, config: PreflightConfig) -> CheckResult:
    q = obs.joint_feedback
    if q is None or not np.isfinite(q).all():
        missing = (
            list(JOINT_NAMES) if q is None else [n for n, v in zip(JOINT_NAMES, q, strict=True) if not np.isfinite(v)]
        )
        return CheckResult(
            "joint feedback",
            False,
            f"no reading for {', '.join(missing[:4])}{' ...' if len(missing) > 4 else ''}",
            "the arm/gripper feedback topics must deliver positions",
        )
    lim = load_joint_limits()
    tol = config.limit_tolerance
    bad = [
        f"{n}={v:.3f} outside [{lo:.3f}, {hi:.3f}]"
        for n, v, lo, hi in zip(JOINT_NAMES, q, lim.lower, lim.upper, strict=True)
        if v < lo - tol or v > hi + tol
    ]
    return CheckResult(
        "joint feedback",
        not bad,
        "inside the joint limits" if not bad else "; ".join(bad),
        ""
        if not bad
        else "move the joint back inside its range with the vendor tools, or check the units "
        "(arms in rad, grippers 0..100) and robot_description/config/joint_limits.yaml",
    )


def _clock_check(obs: PreflightObservation, config: PreflightConfig) -> CheckResult:
    offsets = [o for topic, t in obs.topics.items() if _is_feedback(topic) for o in t.stamp_offsets_s]
    if not offsets:
        return CheckResult(
            "clocks", False, "no stamped feedback to compare with", "the feedback must carry header stamps"
        )
    med = float(np.median(offsets))
    ok = abs(med) <= config.max_clock_offset_s
    return CheckResult(
        "clocks",
        ok,
        f"robot stamps are {med * 1e3:+.0f} ms from this computer's clock (median of {len(offsets)}; "
        f"allowed +-{config.max_clock_offset_s * 1e3:.0f} ms)",
        "" if ok else "synchronise the robot and this computer (chrony or PTP) and check the robot's time zone",
    )


def feedback_vector(arm: Mapping[str, Sequence[float]], gripper: Mapping[str, Sequence[float]]) -> np.ndarray:
    """Latest vendor readings per side -> (14,) in JOINT_NAMES order (nan where none arrived)."""
    q = np.full(len(JOINT_NAMES), np.nan)
    for k, side in enumerate(vendor.SIDES):
        a, g = arm.get(side), gripper.get(side)
        if a is not None and len(a) >= 6:
            q[7 * k : 7 * k + 6] = np.asarray(a[:6], dtype=float)
        if g is not None and len(g) >= 1:
            q[7 * k + 6] = float(g[0])
    return q

"""QoS profiles as plain data, serialised the way rosbag2 (metadata version 9, Jazzy) stores them.

rosbag2 writes each MCAP channel's `offered_qos_profiles` as a YAML string holding a list of
profiles (one per publisher it saw), with policy names as lower-case strings
(`keep_last`, `best_effort`, `transient_local`, `automatic`) and durations as {sec, nsec};
an unset duration is RMW_DURATION_INFINITE = {sec: 9223372036, nsec: 854775807}.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import yaml

INFINITE_SEC = 9223372036
INFINITE_NSEC = 854775807

# "unknown" is what rmw reports for a discovered publisher's history (depth 0), and rosbag2 stores it.
Reliability = Literal["reliable", "best_effort", "system_default", "best_available", "unknown"]
History = Literal["keep_last", "keep_all", "system_default", "unknown"]
Durability = Literal["volatile", "transient_local", "system_default", "best_available", "unknown"]
Liveliness = Literal["automatic", "manual_by_topic", "system_default", "best_available", "unknown"]


@dataclass(frozen=True)
class Duration:
    sec: int = INFINITE_SEC
    nsec: int = INFINITE_NSEC

    def to_dict(self) -> dict:
        return {"sec": int(self.sec), "nsec": int(self.nsec)}


@dataclass(frozen=True)
class QosProfile:
    """One publisher's offered QoS, ROS-free (atomvla_ros converts rclpy QoSProfile to this)."""

    reliability: Reliability = "reliable"
    history: History = "keep_last"
    depth: int = 10
    durability: Durability = "volatile"
    deadline: Duration = Duration()
    lifespan: Duration = Duration()
    liveliness: Liveliness = "automatic"
    liveliness_lease_duration: Duration = Duration()
    avoid_ros_namespace_conventions: bool = False

    def to_dict(self) -> dict:
        # Key order as rosbag2 emits it.
        return {
            "history": self.history,
            "depth": int(self.depth),
            "reliability": self.reliability,
            "durability": self.durability,
            "deadline": self.deadline.to_dict(),
            "lifespan": self.lifespan.to_dict(),
            "liveliness": self.liveliness,
            "liveliness_lease_duration": self.liveliness_lease_duration.to_dict(),
            "avoid_ros_namespace_conventions": bool(self.avoid_ros_namespace_conventions),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "QosProfile":
        def dur(v: dict | None) -> Duration:
            return Duration(int(v["sec"]), int(v["nsec"])) if v else Duration()

        return cls(
            reliability=str(d.get("reliability", "reliable")).lower(),  # type: ignore[arg-type]
            history=str(d.get("history", "keep_last")).lower(),  # type: ignore[arg-type]
            depth=int(d.get("depth", 10)),
            durability=str(d.get("durability", "volatile")).lower(),  # type: ignore[arg-type]
            deadline=dur(d.get("deadline")),
            lifespan=dur(d.get("lifespan")),
            liveliness=str(d.get("liveliness", "automatic")).lower(),  # type: ignore[arg-type]
            liveliness_lease_duration=dur(d.get("liveliness_lease_duration")),
            avoid_ros_namespace_conventions=bool(d.get("avoid_ros_namespace_conventions", False)),
        )


# The vendor interface: BEST_EFFORT, KEEP_LAST 1, VOLATILE (r1lite_kinematics.yaml ros_interface.qos).
VENDOR_QOS = QosProfile(reliability="best_effort", history="keep_last", depth=1, durability="volatile")
# /atomvla/instruction and /atomvla/subtask: latched.
LATCHED_QOS = QosProfile(reliability="reliable", history="keep_last", depth=1, durability="transient_local")
DEFAULT_QOS = QosProfile()


def dump_qos_profiles(profiles: list[QosProfile] | tuple[QosProfile, ...]) -> str:
    """The channel-metadata string rosbag2 writes: a YAML list of profiles ('' when none)."""
    if not profiles:
        return ""
    return yaml.safe_dump([p.to_dict() for p in profiles], sort_keys=False, default_flow_style=False)


def parse_qos_profiles(text: str) -> list[QosProfile]:
    """Inverse of dump_qos_profiles; accepts rosbag2's integer enums of metadata version <= 8 too."""
    if not text or not text.strip():
        return []
    items = yaml.safe_load(text)
    if not isinstance(items, list):
        raise ValueError(f"offered_qos_profiles: expected a YAML list, got {type(items).__name__}")
    v8 = {
        "history": {0: "system_default", 1: "keep_last", 2: "keep_all"},
        "reliability": {0: "system_default", 1: "reliable", 2: "best_effort"},
        "durability": {0: "system_default", 1: "transient_local", 2: "volatile"},
        "liveliness": {0: "system_default", 1: "automatic", 3: "manual_by_topic"},
    }
    out = []
    for item in items:
        item = dict(item)
        for key, table in v8.items():
            if isinstance(item.get(key), int):
                item[key] = table.get(item[key], "system_default")
        out.append(QosProfile.from_dict(item))
    return out

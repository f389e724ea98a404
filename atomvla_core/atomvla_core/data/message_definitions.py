"""ros2msg schema texts (as rosbag2 writes them) and type hashes, without rclpy.

rosbag2's MCAP plugin stores, per message type, the type's own .msg text followed by every
dependency once, depth first, each introduced by a line of 80 '=' and a line `MSG: pkg/Type`;
the dependencies of one definition are visited in sorted order of their names as written in the
.msg file. This module builds exactly that text from .msg files, either from the bundle shipped
in `msgdefs/ros2msg.json` (the types the stack records) or from the `share/<pkg>/msg/` folders of
an installed ROS (a venv with the ROS wheels, or AMENT_PREFIX_PATH). `regenerate_bundle()`
rebuilds the bundle from an installed ROS.
"""

from __future__ import annotations

import json
import os
import re
import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

BUNDLE_PATH = Path(__file__).parent / "msgdefs" / "ros2msg.json"
DELIMITER = "=" * 80 + "\n"

# Types recorded or replayed by the stack; the bundle holds these.
BUNDLED_TYPES = (
    "sensor_msgs/msg/JointState",
    "sensor_msgs/msg/CompressedImage",
    "sensor_msgs/msg/Image",
    "std_msgs/msg/String",
    "std_msgs/msg/Bool",
    "trajectory_msgs/msg/JointTrajectory",
    "diagnostic_msgs/msg/DiagnosticArray",
    "geometry_msgs/msg/PoseArray",
    "geometry_msgs/msg/PoseStamped",
)

PRIMITIVES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 string wstring".split()
)
_TYPE_NAME = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/(?:(msg|srv)/)?([A-Za-z][A-Za-z0-9_]*)$")


class MessageDefinitionError(LookupError):
    """A message type whose .msg definition cannot be found."""


@dataclass(frozen=True)
class MessageDefinition:
    type_name: str  # "sensor_msgs/msg/JointState"
    text: str  # full concatenated ros2msg text
    type_hash: str  # "RIHS01_..." or "" when unknown


def normalize_type(name: str) -> str:
    """'sensor_msgs/JointState' or 'sensor_msgs/msg/JointState' -> 'sensor_msgs/msg/JointState'."""
    m = _TYPE_NAME.match(name.strip())
    if not m:
        raise MessageDefinitionError(f"not a ROS message type name: {name!r} (expected pkg/msg/Type)")
    return f"{m.group(1)}/{m.group(2) or 'msg'}/{m.group(3)}"


def _field_types(text: str, package: str) -> set[str]:
    """Non-primitive field types of a .msg text, as rosbag2 names them (pkg/Type as written)."""
    deps: set[str] = set()
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        token = line.split()[0]
        base = re.sub(r"\[[^\]]*\]$", "", token)
        base = re.sub(r"<=\d+$", "", base)  # bounded strings: string<=10
        if base in PRIMITIVES or "=" in token:
            continue
        deps.add(base if "/" in base else f"{package}/{base}")
    return deps


def share_dirs() -> list[Path]:
    """Where installed ROS packages keep share/<pkg>/ (venv wheels first, then ament prefixes)."""
    dirs = [Path(sys.prefix) / "share"]
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / "share")
    return [d for d in dirs if d.is_dir()]


def _find_file(type_name: str, suffix: str, roots: list[Path]) -> Path | None:
    pkg, ns, name = normalize_type(type_name).split("/")
    for root in roots:
        p = root / pkg / ns / f"{name}{suffix}"
        if p.is_file():
            return p
    return None


def build_definition(type_name: str, roots: list[Path] | None = None) -> MessageDefinition:
    """Concatenated ros2msg text + RIHS01 hash of `type_name` from installed .msg/.json files."""
    roots = share_dirs() if roots is None else roots
    root_type = normalize_type(type_name)
    seen: set[str] = set()

    def text_of(name: str) -> str:
        path = _find_file(name, ".msg", roots)
        if path is None:
            raise MessageDefinitionError(
                f"no .msg file for {name} under {[str(r) for r in roots]}; install its ROS package "
                "(pip: ros-jazzy-<pkg>) or add it to the bundle"
            )
        return path.read_text()

    def append(name: str, depth: int) -> str:
        if depth > 50:
            raise MessageDefinitionError(f"recursion too deep resolving {root_type}")
        text = text_of(name)
        out = text
        for dep in sorted(_field_types(text, normalize_type(name).split("/")[0])):
            if dep not in seen:
                seen.add(dep)
                out += "\n" + DELIMITER + f"MSG: {dep}\n" + append(dep, depth + 1)
        return out

    text = append(root_type, 0)
    type_hash = ""
    jpath = _find_file(root_type, ".json", roots)
    if jpath is not None:
        for entry in json.loads(jpath.read_text()).get("type_hashes", []):
            if entry.get("type_name") == root_type:
                type_hash = entry.get("hash_string", "")
    return MessageDefinition(root_type, text, type_hash)


@lru_cache(maxsize=1)
def _bundle() -> dict[str, dict]:
    if not BUNDLE_PATH.is_file():
        return {}
    return json.loads(BUNDLE_PATH.read_text())


@lru_cache(maxsize=128)
def get_definition(type_name: str) -> MessageDefinition:
    """The schema of `type_name`: from the shipped bundle, else from an installed ROS share dir."""
    name = normalize_type(type_name)
    entry = _bundle().get(name)
    if entry is not None:
        return MessageDefinition(name, entry["definition"], entry.get("type_hash", ""))
    return build_definition(name)


def regenerate_bundle(types: tuple[str, ...] = BUNDLED_TYPES, roots: list[Path] | None = None) -> Path:
    """Rewrite msgdefs/ros2msg.json from an installed ROS (run after a ROS upgrade)."""
    data = {}
    for t in types:
        d = build_definition(t, roots)
        data[d.type_name] = {"definition": d.text, "type_hash": d.type_hash}
    BUNDLE_PATH.parent.mkdir(parents=True, exist_ok=True)
    BUNDLE_PATH.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    _bundle.cache_clear()
    get_definition.cache_clear()
    return BUNDLE_PATH


if __name__ == "__main__":  # python -m atomvla_core.data.message_definitions
    print(f"wrote {regenerate_bundle()}")

"""Node parameters: the YAML file atomvla_ros/config/<node>.yaml holds every default.

Each node declares exactly the parameters of its YAML (nested keys flattened with '.'), so the
file is the documentation and `--ros-args -p key:=value` / `--params-file` override it as usual.
The file is found in the source tree (venv, `python -m`) or in share/atomvla_ros/config after
`colcon build`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node


def config_path(node_name: str) -> Path:
    src = Path(__file__).resolve().parent.parent / "config" / f"{node_name}.yaml"
    if src.is_file():
        return src
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        p = Path(prefix) / "share" / "atomvla_ros" / "config" / f"{node_name}.yaml"
        if p.is_file():
            return p
    raise FileNotFoundError(f"{node_name}.yaml not found in atomvla_ros/config or in AMENT_PREFIX_PATH")


def _flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def load_defaults(node_name: str) -> dict[str, Any]:
    with open(config_path(node_name)) as f:
        doc = yaml.safe_load(f) or {}
    try:
        return _flatten(doc[node_name]["ros__parameters"])
    except (KeyError, TypeError):
        raise ValueError(f"{config_path(node_name)}: expected '{node_name}: ros__parameters: ...'") from None


def declare_defaults(node: Node, node_name: str) -> dict[str, Any]:
    """Declare every parameter of the node's YAML; returns the effective values (after overrides)."""
    for name, value in load_defaults(node_name).items():
        # dynamic typing: `-p rate:=500` (an int) must not fail against a 400.0 default
        node.declare_parameter(name, value, ParameterDescriptor(dynamic_typing=True))
    return {name: node.get_parameter(name).value for name in load_defaults(node_name)}

"""Paths to the R1 Lite description files.

In the source tree (and a `pip install -e`) the files sit next to this package; after
`colcon build` they are under share/robot_description, found through the ament index.
"""

from __future__ import annotations

import os
from pathlib import Path


def _root() -> Path:
    src = Path(__file__).resolve().parent.parent
    if (src / "config" / "joint_limits.yaml").is_file():
        return src
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        share = Path(prefix) / "share" / "robot_description"
        if (share / "config" / "joint_limits.yaml").is_file():
            return share
    raise FileNotFoundError(
        "robot_description files not found next to the package or in AMENT_PREFIX_PATH; "
        "install with `pip install -e robot_description` or source a colcon install"
    )


ROOT = _root()
URDF_PATH = ROOT / "urdf" / "r1lite.urdf"
MJCF_PATH = ROOT / "mjcf" / "r1lite.xml"
JOINT_LIMITS_PATH = ROOT / "config" / "joint_limits.yaml"

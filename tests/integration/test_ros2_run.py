"""`colcon build` of ros2_ws, then every node resolves the way `ros2 run` resolves it:
ament index -> <prefix>/lib/atomvla_ros/<node>, an executable that starts the node."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
NODES = sorted(p.stem for p in (REPO / "atomvla_ros" / "atomvla_ros").glob("*_node.py"))

pytestmark = [pytest.mark.slow, pytest.mark.ros]


@pytest.fixture(scope="module")
def ws(tmp_path_factory) -> Path:
    """ros2_ws/src's packages built with colcon in a temporary workspace (the repo stays clean)."""
    ws = tmp_path_factory.mktemp("ws")
    (ws / "src").mkdir()
    for link in (REPO / "ros2_ws" / "src").iterdir():
        assert link.is_symlink() and link.resolve().is_dir(), f"ros2_ws/src/{link.name} must link to a package"
        (ws / "src" / link.name).symlink_to(link.resolve())
    venv_bin = Path(sys.executable).parent
    env = {**os.environ, "PATH": f"{venv_bin}{os.pathsep}{os.environ['PATH']}"}
    r = subprocess.run(
        [str(venv_bin / "colcon"), "build", "--event-handlers", "console_direct-"],
        cwd=ws,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return ws


def test_every_node_is_an_executable_found_through_the_ament_index(ws):
    from ament_index_python.packages import get_package_prefix

    prefixes = [str(ws / "install" / p) for p in ("atomvla_ros", "atomvla_core", "robot_description")]
    os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join(prefixes + [os.environ.get("AMENT_PREFIX_PATH", "")])
    try:
        prefix = Path(get_package_prefix("atomvla_ros"))
    finally:
        os.environ["AMENT_PREFIX_PATH"] = os.environ["AMENT_PREFIX_PATH"].split(os.pathsep, 3)[-1]
    assert prefix == ws / "install" / "atomvla_ros"
    assert set(NODES) >= {
        "camera_node",
        "policy_node",
        "streamer_node",
        "subtask_monitor_node",
        "sim_robot_node",
        "recorder_node",
    }
    for node in [*NODES, "preflight"]:
        exe = prefix / "lib" / "atomvla_ros" / node
        assert exe.is_file() and os.access(exe, os.X_OK), f"{exe} missing: ros2 run atomvla_ros {node} would fail"
    for share in ("launch/atomvla_sim.launch.py", "launch/atomvla_robot.launch.py", "config/policy_node.yaml"):
        assert (prefix / "share" / "atomvla_ros" / share).is_file()
    assert (
        ws / "install" / "robot_description" / "share" / "robot_description" / "config" / "joint_limits.yaml"
    ).is_file()


def test_an_installed_executable_starts_its_node(ws):
    exe = ws / "install" / "atomvla_ros" / "lib" / "atomvla_ros" / "camera_node"
    env = {**os.environ}
    # --help-like check without a ROS graph: the entry point imports and reaches rclpy.init;
    # a bad parameter makes the node raise, which proves the executable runs our code.
    r = subprocess.run(
        [str(exe), "--ros-args", "-p", "cameras:=[nonexistent]"], env=env, capture_output=True, text=True, timeout=60
    )
    assert "unknown cameras ['nonexistent']" in (r.stdout + r.stderr)

"""docker/entrypoint.sh and docker/healthcheck.sh outside a container: how a command becomes the
process that runs (dry run), what is recorded for the HEALTHCHECK, and the errors."""

from __future__ import annotations

import os
import shlex
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
ENTRYPOINT = REPO / "docker" / "entrypoint.sh"
HEALTHCHECK = REPO / "docker" / "healthcheck.sh"


def run(script: Path, *args: str, env: dict[str, str]) -> subprocess.CompletedProcess:
    clean = {"PATH": "/usr/bin:/bin", "HOME": env.get("HOME", "/tmp"), "ATOMVLA_ENTRYPOINT_DRY_RUN": "1", **env}
    return subprocess.run(["bash", str(script), *args], capture_output=True, text=True, timeout=30, env=clean)


@pytest.fixture
def ament_prefix(tmp_path: Path) -> Path:
    """A colcon install prefix of atomvla_ros as `ros2 run` sees it: ament marker + lib/<pkg>/<exe>."""
    prefix = tmp_path / "install" / "atomvla_ros"
    (prefix / "share" / "ament_index" / "resource_index" / "packages").mkdir(parents=True)
    (prefix / "share" / "ament_index" / "resource_index" / "packages" / "atomvla_ros").touch()
    (prefix / "lib" / "atomvla_ros").mkdir(parents=True)
    for node in ("camera_node", "recorder_node"):
        exe = prefix / "lib" / "atomvla_ros" / node
        exe.write_text("#!/bin/sh\n")
        exe.chmod(0o755)
    return prefix


def final_command(r: subprocess.CompletedProcess) -> list[str]:
    assert r.returncode == 0, r.stderr
    return shlex.split(r.stdout.strip())


@pytest.mark.parametrize(
    "form",
    [
        ["camera_node", "--ros-args", "-p", "a:=1"],
        ["ros2", "run", "atomvla_ros", "camera_node", "--ros-args", "-p", "a:=1"],
        ["python", "-m", "atomvla_ros.camera_node", "--ros-args", "-p", "a:=1"],
    ],
)
def test_node_forms_exec_the_executable_ros2_run_would_find(form, ament_prefix, tmp_path):
    env = {
        "AMENT_PREFIX_PATH": f"/nonexistent:{ament_prefix}",
        "ATOMVLA_STATE_DIR": str(tmp_path / "state"),
        "ROS_HOME": str(tmp_path / "ros"),
    }
    cmd = final_command(run(ENTRYPOINT, *form, env=env))
    assert cmd == [str(ament_prefix / "lib" / "atomvla_ros" / "camera_node"), "--ros-args", "-p", "a:=1"]
    assert (tmp_path / "state" / "node").read_text() == "camera_node\n"


def test_without_an_ament_index_a_node_runs_as_python_module(tmp_path):
    """The GPU image: PyPI ROS, no colcon workspace."""
    env = {"ATOMVLA_STATE_DIR": str(tmp_path / "state"), "ROS_HOME": str(tmp_path / "ros")}
    cmd = final_command(run(ENTRYPOINT, "policy_node", "--ros-args", "-p", "device:=cuda", env=env))
    assert cmd == ["python", "-m", "atomvla_ros.policy_node", "--ros-args", "-p", "device:=cuda"]
    assert (tmp_path / "state" / "node").read_text() == "policy_node\n"


def test_unknown_node_is_an_error_that_lists_the_nodes(ament_prefix, tmp_path):
    env = {"AMENT_PREFIX_PATH": str(ament_prefix), "ATOMVLA_STATE_DIR": str(tmp_path / "s"), "ROS_HOME": str(tmp_path)}
    r = run(ENTRYPOINT, "camrea_node", env=env)
    assert r.returncode == 2
    assert "no node 'camrea_node'" in r.stderr and "camera_node" in r.stderr and "recorder_node" in r.stderr


def test_other_commands_pass_through_and_record_no_node(tmp_path):
    env = {"ATOMVLA_STATE_DIR": str(tmp_path / "state"), "ROS_HOME": str(tmp_path / "ros")}
    cmd = final_command(run(ENTRYPOINT, "atomvla", "bag", "play", "/data/bags/ep 1.mcap", env=env))
    assert cmd == ["atomvla", "bag", "play", "/data/bags/ep 1.mcap"]
    assert not (tmp_path / "state" / "node").exists()
    r = run(ENTRYPOINT, env=env)
    assert r.returncode == 0 and "Command forms" in r.stdout


def test_unwritable_ros_home_falls_back_to_a_private_one(tmp_path):
    blocker = tmp_path / "blocker"  # a file where ROS_HOME's parent should be: mkdir fails, even as root
    blocker.write_text("")
    env = {"PATH": "/usr/bin:/bin", "ROS_HOME": str(blocker / "sub"), "ATOMVLA_STATE_DIR": str(tmp_path / "s")}
    r = subprocess.run(
        ["bash", str(ENTRYPOINT), "bash", "-c", 'echo "$ROS_HOME"'], capture_output=True, text=True, timeout=30, env=env
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"/tmp/ros_home_{os.getuid()}"


def test_healthcheck_script_checks_the_recorded_node(tmp_path):
    state = tmp_path / "state"
    state.mkdir()
    (state / "node").write_text("streamer_node\n")
    env = {"ATOMVLA_STATE_DIR": str(state), "ROS_HOME": str(tmp_path / "ros")}
    cmd = final_command(run(HEALTHCHECK, env=env))
    assert cmd == ["python", "-m", "atomvla_ros.tools.healthcheck", "streamer_node", "--timeout", "10", "--settle", "1"]
    cmd = final_command(
        run(HEALTHCHECK, env={**env, "ATOMVLA_NODE": "camera_node", "ATOMVLA_HEALTHCHECK_TIMEOUT": "4"})
    )
    assert cmd[3:6] == ["camera_node", "--timeout", "4"]


def test_healthcheck_without_a_node_is_healthy(tmp_path):
    r = run(HEALTHCHECK, env={"ATOMVLA_STATE_DIR": str(tmp_path / "none"), "ROS_HOME": str(tmp_path)})
    assert r.returncode == 0 and "runs no atomvla_ros node" in r.stdout


def test_scripts_are_executable_and_pass_bash_syntax_check():
    for script in (ENTRYPOINT, HEALTHCHECK):
        assert os.access(script, os.X_OK), f"{script} must be executable (the images COPY --chmod it anyway)"
        assert subprocess.run(["bash", "-n", str(script)], timeout=10).returncode == 0

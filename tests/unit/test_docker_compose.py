"""docker/compose.yaml: `docker compose config` validates it (Docker Compose v2 from the compose-go
package; no engine needed), it has the deployment properties the README promises, and it names
only images, mounts and variables that the Dockerfiles and docker/README.md define."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[2]
DOCKER = REPO / "docker"
COMPOSE = DOCKER / "compose.yaml"
README = (DOCKER / "README.md").read_text()
ROBOT_SERVICES = {"camera_node", "streamer_node", "subtask_monitor_node", "recorder_node"}
GPU_SERVICES = {"policy_node"}
DOCKERFILE_TEXT = {p.name: p.read_text() for p in DOCKER.glob("*.Dockerfile")}


def compose_binary() -> Path:
    # The package's console script drops the exit code; call the binary it wraps.
    spec = importlib.util.find_spec("compose")
    assert spec is not None and spec.submodule_search_locations, "compose-go (requirements/dev.txt) is not installed"
    exe = Path(list(spec.submodule_search_locations)[0]) / "docker-compose"
    assert exe.is_file(), f"{exe} missing"
    return exe


def compose(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    # A clean environment, so the defaults in the file are what is checked (plus `env`).
    base = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": "/home/robot"}
    return subprocess.run(
        [str(compose_binary()), "-f", str(COMPOSE), *args],
        capture_output=True,
        text=True,
        timeout=60,
        env={**base, **(env or {})},
        cwd=str(REPO),
    )


def resolved(*profiles: str, env: dict[str, str] | None = None) -> dict:
    args = [a for p in profiles for a in ("--profile", p)]
    r = compose(*args, "config", "--format", "json", env=env)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_compose_config_validates_for_each_side():
    for profiles, services in (
        (("robot",), ROBOT_SERVICES),
        (("gpu",), GPU_SERVICES),
        (("robot", "gpu"), ROBOT_SERVICES | GPU_SERVICES),
    ):
        assert set(resolved(*profiles)["services"]) == services, profiles


def test_compose_config_rejects_a_broken_file(tmp_path):
    """The validation above can fail: an unknown service key is refused."""
    bad = tmp_path / "compose.yaml"
    bad.write_text(COMPOSE.read_text().replace("stop_signal: SIGINT", "stop_signall: SIGINT"))
    r = subprocess.run(
        [str(compose_binary()), "-f", str(bad), "config", "-q"], capture_output=True, text=True, timeout=60
    )
    assert r.returncode != 0 and "stop_signall" in r.stderr


def test_deployment_properties():
    services = resolved("robot", "gpu")["services"]
    for name, svc in services.items():
        assert svc["network_mode"] == "host" and svc["ipc"] == "host" and svc["pid"] == "host", name
        env = svc["environment"]
        assert env["ROS_DOMAIN_ID"] == "0" and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET", name
        assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == "/etc/atomvla/fastdds_shm.xml"
        profile = [v for v in svc["volumes"] if v["target"] == env["FASTRTPS_DEFAULT_PROFILES_FILE"]]
        assert profile and profile[0]["read_only"] and Path(profile[0]["source"]) == DOCKER / "fastdds_shm.xml"
        assert svc["command"][0] == name, "the service runs the node it is named after"
        assert svc["user"] == "1000:1000" and svc["stop_signal"] == "SIGINT"
    gpu = services["policy_node"]
    (device,) = gpu["deploy"]["resources"]["reservations"]["devices"]
    assert device["driver"] == "nvidia" and device["capabilities"] == ["gpu"]
    weights = [v for v in gpu["volumes"] if v["target"] == "/weights/policy"]
    assert weights and weights[0]["read_only"] is True
    assert "checkpoint:=/weights/policy" in gpu["command"] and "device:=cuda" in gpu["command"]
    assert services["recorder_node"]["image"] == "atomvla/robot:0.1.0" and gpu["image"] == "atomvla/gpu:0.1.0"


def test_domain_discovery_and_peers_are_configurable():
    env = {
        "ROS_DOMAIN_ID": "42",
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_STATIC_PEERS": "192.168.1.20",
        "ATOMVLA_CHECKPOINT_DIR": "/srv/ckpt/run7",
    }
    services = resolved("robot", "gpu", env=env)["services"]
    for svc in services.values():
        assert svc["environment"]["ROS_DOMAIN_ID"] == "42"
        assert svc["environment"]["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
        assert svc["environment"]["ROS_STATIC_PEERS"] == "192.168.1.20"
    assert any(v["source"] == "/srv/ckpt/run7" for v in services["policy_node"]["volumes"])


# ---------------------------------------------------------------- names are defined somewhere


def raw() -> dict:
    return yaml.safe_load(COMPOSE.read_text())


def interpolated_variables() -> set[str]:
    return set(re.findall(r"\$\{([A-Z_][A-Z0-9_]*)", COMPOSE.read_text()))


def readme_variables() -> set[str]:
    """Variables in the README's tables: the `NAME`s in the first cell of a row."""
    cells = re.findall(r"^\|([^|\n]*)\|", README, flags=re.M)
    return {v for c in cells for v in re.findall(r"`([A-Z_][A-Z0-9_]*)`", c)}


def test_every_variable_is_documented_in_the_readme():
    variables = interpolated_variables()
    assert {"ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS"} <= variables
    missing = variables - readme_variables()
    assert not missing, f"compose.yaml uses variables docker/README.md does not describe: {sorted(missing)}"
    for svc in resolved("robot", "gpu")["services"].values():
        for key in svc["environment"]:
            assert key in readme_variables(), f"container variable {key} is not in docker/README.md"


def test_images_are_the_ones_the_readme_builds():
    for name, svc in resolved("robot", "gpu")["services"].items():
        dockerfile = svc["build"]["dockerfile"]
        assert (REPO / dockerfile).is_file(), dockerfile
        build_line = f"docker build -f {dockerfile} -t {svc['image']} ."
        assert build_line in README, f"{name}: README must show `{build_line}`"


def test_mount_targets_exist_in_the_image_and_the_readme():
    for name, svc in resolved("robot", "gpu")["services"].items():
        text = DOCKERFILE_TEXT[Path(svc["build"]["dockerfile"]).name]
        for vol in svc["volumes"]:
            target = vol["target"]
            assert vol["type"] == "bind", f"{name}: only bind mounts (no named volumes to document)"
            # the image creates the mount point (or its parent) and the README explains it
            assert target in text or str(Path(target).parent) in text, f"{name}: {target} not made by the image"
            assert f"`{target}`" in README, f"{name}: mount point {target} not documented"
    assert "volumes" not in raw(), "named volumes would need documenting too"


def test_node_parameters_given_in_compose_are_declared_by_the_node():
    """A `-p name:=value` in a service command must be a parameter of that node's YAML defaults."""
    checked = 0
    for name, svc in raw()["services"].items():
        cmd = svc["command"]
        params = [cmd[i + 1].split(":=", 1)[0] for i, a in enumerate(cmd) if a == "-p"]
        config = REPO / "atomvla_ros" / "config" / f"{name}.yaml"
        if not params or not config.exists():
            continue
        doc = yaml.safe_load(config.read_text()) or {}
        declared = {
            k for section in doc.values() if isinstance(section, dict) for k in (section.get("ros__parameters") or {})
        }
        for p in params:
            assert p in declared, (
                f"{name}: compose passes -p {p}, not in {config.relative_to(REPO)}: {sorted(declared)}"
            )
        checked += 1
    assert checked >= 2, "compose passes parameters to nodes whose atomvla_ros/config/<node>.yaml is missing"

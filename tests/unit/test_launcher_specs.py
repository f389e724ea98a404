"""The sim launcher's node list: the shim renders only the views the checkpoint's policy reads,
unless the run records (then the MCAP has every camera)."""

from __future__ import annotations

from pathlib import Path

import pytest

from atomvla_ros.tools.launcher import SimRunConfig, build_specs

CKPT = str(Path(__file__).resolve().parents[2] / "checkpoints" / "demo")  # head camera only


def _shim_params(cfg: SimRunConfig) -> dict[str, str]:
    (shim,) = [s for s in build_specs(cfg) if s.name == "sim_robot_node"]
    argv = list(shim.argv)
    return dict(argv[i + 1].split(":=", 1) for i, a in enumerate(argv) if a == "-p")


@pytest.mark.parametrize(
    "record,render_unused,off",
    [
        (None, None, {"wrist_left", "wrist_right"}),  # not recording: unused views switched off
        ("/tmp/x", None, set()),  # recording: every view rendered
        (None, True, set()),
        ("/tmp/x", False, {"wrist_left", "wrist_right"}),
    ],
)
def test_shim_renders_only_the_policys_cameras_unless_recording(record, render_unused, off) -> None:
    p = _shim_params(SimRunConfig(checkpoint=CKPT, record=record, render_unused_cameras=render_unused))
    assert {c for c in ("head", "wrist_left", "wrist_right") if p.get(f"cameras.{c}.rate_hz") == "0.0"} == off
    assert "cameras.head.rate_hz" not in p  # the policy's own view keeps the node's default rate
    assert p["cameras.head.width"] == "320" and p["cameras.head.height"] == "180"


@pytest.mark.parametrize("shadow", [True, False])
def test_robot_run_starts_no_shim_and_passes_the_mode_to_the_streamer(shadow) -> None:
    from atomvla_ros.tools.launcher import RobotRunConfig, build_robot_specs

    specs = {
        s.name: list(s.argv) for s in build_robot_specs(RobotRunConfig(CKPT, "put the red cube into the bowl", shadow))
    }
    assert set(specs) == {"camera_node", "policy_node", "subtask_monitor_node", "streamer_node"}
    argv = specs["streamer_node"]
    params = dict(argv[i + 1].split(":=", 1) for i, a in enumerate(argv) if a == "-p")
    assert params["shadow"] == str(shadow)
    assert RobotRunConfig(CKPT, "x").shadow  # shadow unless told otherwise

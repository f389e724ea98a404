"""A picture of an episode's start: head | wrist_left | wrist_right side by side (PNG/JPEG).

Used by `atomvla sim snapshot` to look at a task layout or a perturbation before running it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

CAMERA_ORDER = ("head", "wrist_left", "wrist_right")


def save_snapshot(
    task: str, seed: int, perturbation: str, out: str | Path, width: int = 640, height: int = 360, shadows: bool = False
) -> list[str]:
    """Reset the sim, render the three cameras, write them side by side to `out`; returns
    printable lines describing the episode (instruction, arm, object positions)."""
    from PIL import Image

    from .rendering import CameraConfig, RenderConfig
    from .sim_robot import SimConfig, SimRobot

    out = Path(out)
    if out.suffix.lower() not in (".png", ".jpg", ".jpeg"):
        raise ValueError(f"{out}: use a .png or .jpg file name")
    cams = {c: CameraConfig(width, height) for c in CAMERA_ORDER}
    sim = SimRobot(SimConfig(render=RenderConfig(cameras=cams, shadows=shadows)))
    try:
        obs = sim.reset(task, seed, perturbation)
        out.parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(np.concatenate([obs.images[c] for c in CAMERA_ORDER], axis=1)).save(out)
        lay = sim.layout
        lines = [
            f"{out}: {' | '.join(CAMERA_ORDER)} at {width}x{height}",
            f'task {lay.task} seed {lay.seed} perturbation {lay.perturbation}, arm {lay.arm}: "{lay.instruction}"',
        ]
        for name, pose in obs.object_poses.items():
            lines.append(f"  {name:<28} at x={pose[0]:.3f} y={pose[1]:.3f} z={pose[2]:.3f} m")
        for p in lay.platforms:
            lines.append(f"  {p.name:<28} height {p.height:.3f} m")
        return lines
    finally:
        sim.close()

"""Headless rendering of the head and wrist cameras.

A `SceneRenderer` owns its own MjData (a kinematic copy of the physics state) and one
mujoco.Renderer per camera, so rendering never touches the physics MjData: the shim renders in
its own thread from a qpos snapshot while physics keeps stepping. Each MuJoCo renderer holds a
GL context bound to the thread that made it: create, use and close a SceneRenderer in one thread.
Set MUJOCO_GL=egl (or osmesa) before mujoco is imported for headless machines.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Mapping

import mujoco
import numpy as np

from .scene import CAMERA_NAMES


@dataclass(frozen=True)
class CameraConfig:
    width: int = 640
    height: int = 360

    def __post_init__(self) -> None:
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise ValueError(f"camera size {self.width}x{self.height} out of range (16..4096 per side)")


def _default_cameras() -> dict[str, CameraConfig]:
    return {"head": CameraConfig(640, 360), "wrist_left": CameraConfig(640, 360), "wrist_right": CameraConfig(640, 360)}


@dataclass(frozen=True)
class RenderConfig:
    """Per-camera resolution. Shadows, reflections and multi-sample anti-aliasing are off by
    default: on a CPU (Mesa) renderer they cost 4-10x (benchmarks/sim.py)."""

    cameras: Mapping[str, CameraConfig] = field(default_factory=_default_cameras)
    shadows: bool = False
    reflections: bool = False
    antialias: bool = False  # 4x MSAA of the offscreen buffer

    def __post_init__(self) -> None:
        unknown = set(self.cameras) - set(CAMERA_NAMES)
        if unknown:
            raise ValueError(f"unknown cameras {sorted(unknown)}; known: {sorted(CAMERA_NAMES)}")


class SceneRenderer:
    """Renders camera images of `model` for a given qpos (kinematics only, no physics)."""

    def __init__(self, model: mujoco.MjModel, config: RenderConfig) -> None:
        self.model = model
        self.config = config
        self._data = mujoco.MjData(model)
        # The offscreen buffer must hold the largest image (a model property, harmless to raise).
        w = max((c.width for c in config.cameras.values()), default=0)
        h = max((c.height for c in config.cameras.values()), default=0)
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), w)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), h)
        model.vis.quality.offsamples = 4 if config.antialias else 0  # read when a renderer is made
        self._cam_id = {
            k: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA_NAMES[k]) for k in config.cameras
        }
        missing = [CAMERA_NAMES[k] for k, i in self._cam_id.items() if i < 0]
        if missing:
            raise ValueError(f"robot MJCF has no cameras {missing}")
        self._renderers = {k: mujoco.Renderer(model, height=c.height, width=c.width) for k, c in config.cameras.items()}
        self._option = mujoco.MjvOption()

    @property
    def camera_keys(self) -> tuple[str, ...]:
        return tuple(self._renderers)

    def render(
        self, qpos: np.ndarray, cameras: Iterable[str] | None = None, mocap: tuple[np.ndarray, np.ndarray] | None = None
    ) -> dict[str, np.ndarray]:
        """Images (H, W, 3) uint8 RGB for `cameras` (default: all configured) at joint state `qpos`."""
        d = self._data
        d.qpos[:] = qpos
        if mocap is not None:
            d.mocap_pos[:], d.mocap_quat[:] = mocap
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_camlight(self.model, d)
        out = {}
        for k in cameras if cameras is not None else self._renderers:
            r = self._renderers.get(k)
            if r is None:
                raise KeyError(f"camera {k!r} not configured; configured: {list(self._renderers)}")
            r.update_scene(d, camera=self._cam_id[k], scene_option=self._option)
            r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.config.shadows
            r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = self.config.reflections
            r.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
            out[k] = r.render()
        return out

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()

    def __enter__(self) -> "SceneRenderer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

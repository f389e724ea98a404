"""Headless rendering of the head and wrist cameras.

A `SceneRenderer` owns its own MjData (a kinematic copy of the physics state), one GL context with
MuJoCo's render context (MjrContext) and one scene per camera, so rendering never touches the
physics MjData: the shim renders in its own thread from a qpos snapshot while physics keeps
stepping. The GL context is bound to the thread that made it: create, use and close a
SceneRenderer in one thread. Set MUJOCO_GL=egl (or osmesa) before mujoco is imported for headless
machines.

Making an MjrContext costs ~0.14 s here (every episode recompiles its scene), so `rebind(model)`
keeps it for a new model whose render assets are the same (render_assets_key: textures,
materials, meshes, height fields, planes, visual settings): the images are the ones a new
renderer would draw (tests/unit/test_sim_rendering_reuse.py).
"""

from __future__ import annotations

import hashlib
import threading
from dataclasses import dataclass, field
from typing import Iterable, Mapping

import mujoco
import numpy as np

from .scene import CAMERA_NAMES

_FONT_SCALE = mujoco.mjtFontScale.mjFONTSCALE_150
_MAX_GEOM = 10000
# What mjr_makeContext uploads or copies from the model (mjrContext in mjrender.h). A model with
# skins or flexes is never matched (their VBOs are per model).
_ASSET_ARRAYS = (
    "mesh_vert", "mesh_normal", "mesh_face", "mesh_facenormal", "mesh_texcoord", "mesh_facetexcoord",
    "mesh_vertadr", "mesh_vertnum", "mesh_faceadr", "mesh_facenum", "mesh_normaladr", "mesh_normalnum",
    "mesh_texcoordadr", "mesh_texcoordnum", "tex_data", "tex_height", "tex_width", "tex_type",
    "tex_nchannel", "tex_adr", "mat_texid", "mat_texuniform", "mat_texrepeat", "hfield_data",
    "hfield_size", "hfield_nrow", "hfield_ncol", "hfield_adr", "geom_type",
)  # fmt: skip
_VISUAL = {
    "global_": ("offwidth", "offheight", "linewidth"),
    "quality": ("shadowsize", "offsamples", "numslices", "numstacks", "numquads"),
    "map": ("fogstart", "fogend", "shadowclip", "shadowscale", "znear", "zfar"),
}


def render_assets_key(model: mujoco.MjModel) -> str | None:
    """A digest of what an MjrContext holds of `model` (None: never share one for this model)."""
    if model.nskin or model.nflex:
        return None
    h = hashlib.sha1()
    for name in _ASSET_ARRAYS:
        a = np.ascontiguousarray(getattr(model, name))
        h.update(f"{name}{a.shape}{a.dtype}".encode())
        h.update(a.tobytes())
    planes = model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE
    h.update(np.ascontiguousarray(model.geom_size[planes]).tobytes())
    h.update(np.float64(model.stat.extent).tobytes())
    h.update(np.asarray(model.vis.rgba.fog, dtype=np.float64).tobytes())
    for group, names in _VISUAL.items():
        part = getattr(model.vis, group)
        h.update(repr([float(getattr(part, n)) for n in names]).encode())
    return h.hexdigest()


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
        from mujoco import gl_context

        self.config = config
        self.thread = threading.get_ident()  # the GL context is current in this thread only
        self._option = mujoco.MjvOption()
        self._gl = None
        self._ctx: mujoco.MjrContext | None = None
        self._key: str | None = None
        self._bind(model)
        w = max((c.width for c in config.cameras.values()), default=16)
        h = max((c.height for c in config.cameras.values()), default=16)
        if gl_context.GLContext is not None:
            self._gl = gl_context.GLContext(w, h)
            self._gl.make_current()
        self._make_context(model)

    def _bind(self, model: mujoco.MjModel) -> None:
        """Point the renderer at `model`: its MjData, camera ids and scenes (not the MjrContext)."""
        # The offscreen buffer must hold the largest image (a model property, harmless to raise).
        w = max((c.width for c in self.config.cameras.values()), default=0)
        h = max((c.height for c in self.config.cameras.values()), default=0)
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), w)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), h)
        model.vis.quality.offsamples = 4 if self.config.antialias else 0  # read when a context is made
        cam_id = {k: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA_NAMES[k]) for k in self.config.cameras}
        missing = [CAMERA_NAMES[k] for k, i in cam_id.items() if i < 0]
        if missing:
            raise ValueError(f"robot MJCF has no cameras {missing}")
        self.model, self._cam_id = model, cam_id
        self._data = mujoco.MjData(model)
        self._scenes = {k: mujoco.MjvScene(model, maxgeom=_MAX_GEOM) for k in self.config.cameras}

    def _make_context(self, model: mujoco.MjModel) -> None:
        if self._ctx is not None:
            self._ctx.free()
        self._ctx = mujoco.MjrContext(model, _FONT_SCALE.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._ctx)
        self._key = render_assets_key(model)

    def rebind(self, model: mujoco.MjModel) -> bool:
        """Render `model` from now on (same thread); True when the render context was kept (same
        render assets), False when it had to be made anew."""
        self._require_open()
        self._bind(model)
        if self._gl is not None:
            self._gl.make_current()
        key = render_assets_key(model)
        if key is not None and key == self._key:
            return True
        self._make_context(model)
        return False

    @property
    def camera_keys(self) -> tuple[str, ...]:
        return tuple(self._scenes)

    def _require_open(self) -> None:
        if self._ctx is None:
            raise RuntimeError("SceneRenderer: render after close()")

    def render(
        self, qpos: np.ndarray, cameras: Iterable[str] | None = None, mocap: tuple[np.ndarray, np.ndarray] | None = None
    ) -> dict[str, np.ndarray]:
        """Images (H, W, 3) uint8 RGB for `cameras` (default: all configured) at joint state `qpos`."""
        self._require_open()
        m, d = self.model, self._data
        d.qpos[:] = qpos
        if mocap is not None:
            d.mocap_pos[:], d.mocap_quat[:] = mocap
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        if self._gl is not None:
            self._gl.make_current()
        out = {}
        for k in cameras if cameras is not None else self._scenes:
            scene = self._scenes.get(k)
            if scene is None:
                raise KeyError(f"camera {k!r} not configured; configured: {list(self._scenes)}")
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            cam.fixedcamid = self._cam_id[k]
            mujoco.mjv_updateScene(m, d, self._option, None, cam, mujoco.mjtCatBit.mjCAT_ALL.value, scene)
            scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.config.shadows
            scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = self.config.reflections
            scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
            c = self.config.cameras[k]
            rect = mujoco.MjrRect(0, 0, c.width, c.height)
            mujoco.mjr_render(rect, scene, self._ctx)
            img = np.empty((c.height, c.width, 3), dtype=np.uint8)
            mujoco.mjr_readPixels(img, None, rect, self._ctx)
            # OpenGL's rows run bottom-up (EGL, OSMesa, GLFW alike)
            out[k] = np.ascontiguousarray(img[::-1]) if self._gl is not None else img
        return out

    def close(self) -> None:
        """Free the GL resources. From a thread other than the one that made them (EGL refuses
        make_current there) they are only let go of: a leak, never a failed close()."""
        if threading.get_ident() != self.thread:
            self._ctx, self._gl = None, None
            self._scenes.clear()
            return
        if self._ctx is not None:
            if self._gl is not None:
                self._gl.make_current()
            self._ctx.free()
            self._ctx = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None
        self._scenes.clear()

    def __enter__(self) -> "SceneRenderer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""SceneRenderer keeps its GL render context across episodes whose scenes share render assets
(sim.rendering.render_assets_key): every image must be the one MuJoCo's own Renderer draws from
scratch for that model, and a model with other assets must get a new context."""

from __future__ import annotations

import mujoco
import numpy as np

from atomvla_core.sim import CameraConfig, RenderConfig, SimConfig, SimRobot
from atomvla_core.sim.rendering import CAMERA_NAMES, SceneRenderer, render_assets_key

CAMS = {"head": CameraConfig(128, 72), "wrist_left": CameraConfig(96, 64)}
CFG = RenderConfig(cameras=CAMS)


def reference_images(model: mujoco.MjModel, qpos: np.ndarray) -> dict[str, np.ndarray]:
    """What mujoco.Renderer, made anew for this model, draws (the same scene flags as SceneRenderer)."""
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)
    out = {}
    for k, c in CAMS.items():
        with mujoco.Renderer(model, height=c.height, width=c.width) as r:
            cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA_NAMES[k])
            r.update_scene(data, camera=cam, scene_option=mujoco.MjvOption())
            for flag in (
                mujoco.mjtRndFlag.mjRND_SHADOW,
                mujoco.mjtRndFlag.mjRND_REFLECTION,
                mujoco.mjtRndFlag.mjRND_SKYBOX,
            ):
                r.scene.flags[flag] = False
            out[k] = r.render()
    return out


def test_a_reused_context_draws_what_a_new_renderer_draws_episode_after_episode(monkeypatch):
    sim = SimRobot(SimConfig(render=CFG))
    kept: list[bool] = []
    rebind = SceneRenderer.rebind

    def recording_rebind(self, model):
        kept.append(rebind(self, model))
        return kept[-1]

    monkeypatch.setattr(SceneRenderer, "rebind", recording_rebind)
    # same assets (position moves the objects), then other geoms (a distractor, a raised target)
    for seed, pert in [(1000, "none"), (1001, "position"), (1002, "none"), (1000, "distractor"), (1000, "height")]:
        sim.reset("cube_to_bowl", seed, pert, render=False)
        images = sim.render()
        ref = reference_images(sim.model, sim.data.qpos)
        for k in CAMS:
            assert images[k].shape == (CAMS[k].height, CAMS[k].width, 3)
            np.testing.assert_array_equal(images[k], ref[k], err_msg=f"{pert} seed {seed}: {k}")
        assert images["head"].std() > 5  # a real image, not a blank buffer
    # the context was kept for the two same-asset resets, and remade where the geoms changed
    assert kept == [True, True, False, False], kept
    sim.close()


def test_rebind_keeps_the_context_only_for_the_same_render_assets():
    sim = SimRobot(SimConfig(render=RenderConfig(cameras={})))
    sim.reset("cube_to_bowl", 1000, "none", render=False)
    a = sim.model
    sim.reset("cube_to_bowl", 1003, "none", render=False)
    b = sim.model
    r = SceneRenderer(a, CFG)
    try:
        assert r.rebind(b) is True and r.model is b
        c = b.__copy__()
        c.vis.map.fogend += 1.0  # a value the context copies at creation
        assert render_assets_key(c) != render_assets_key(b)
        assert r.rebind(c) is False
        img = r.render(mujoco.MjData(c).qpos, ["head"])["head"]
        np.testing.assert_array_equal(img, reference_images(c, mujoco.MjData(c).qpos)["head"])
    finally:
        r.close()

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


def test_rendering_from_another_thread_gets_a_renderer_of_its_own():
    """A SimRobot first rendered in one thread and then in another (EGL contexts belong to the
    thread that made them) renders there too: the old renderer is let go, a new one is made."""
    import threading

    sim = SimRobot(SimConfig(render=CFG))
    sim.reset("cube_to_bowl", 1000, "none", render=False)
    first = sim.render(["head"])["head"]
    out: dict = {}

    def other() -> None:
        try:
            out["img"] = sim.render(["head"])["head"]
            out["thread"] = sim._renderer.thread
        except Exception as e:  # reported below
            out["error"] = e

    t = threading.Thread(target=other)
    t.start()
    t.join(60)
    assert "error" not in out, out.get("error")
    np.testing.assert_array_equal(out["img"], first)
    assert out["thread"] != threading.get_ident()
    sim.close()  # from the main thread, the renderer's own is gone: let go, no error

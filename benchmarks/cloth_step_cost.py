"""Cloth benchmark: what a MuJoCo flex towel costs per step in the R1 Lite scene (issue 27 fold_towel).

    .venv/bin/python benchmarks/cloth_step_cost.py [--quick] [--grids 8,12] [--side 0.24]

Issue 27 admits a cloth task only if a step costs <= 3x a rigid task's. This measures, in the same
run on the same cube_to_bowl layout (seed 1000):
  - the rigid scene (baseline): raw mj_step/s, and one 15 Hz control period (33 physics steps at
    2 ms, then the three cameras rendered at 224x224, which is what an evaluation step simulates);
  - the same scene plus an N x N flexcomp towel resting on the table, in the two ways MuJoCo 4
    models cloth: edge equality constraints under the scene's own implicitfast integrator, and
    shell bending elasticity, which MuJoCo 4 only integrates with Euler (or discrete), so the whole
    scene, the robot's stiff position servos included, must switch integrator. A towel that blew
    up (a vertex or robot joint faster than 1 m/s or rad/s after settling) is marked UNSTABLE.
Prints medians and the ratio of each to the rigid baseline, the contacts and constraint rows the
towel adds, and whether it stayed sane (max vertex speed after settling, robot joint speed).
The policy's inference cost is the same for both scenes and is left out. Does not assert.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from atomvla_core.sim.rendering import CameraConfig, RenderConfig, SceneRenderer  # noqa: E402
from atomvla_core.sim.scene import CAMERA_NAMES, build_scene_spec, compile_scene  # noqa: E402
from atomvla_core.sim.tasks import make_layout  # noqa: E402

CONTROL_HZ = 15.0
RENDER_WH = (224, 224)
# a towel resting on a table, or a robot holding its pose, moving faster than this (m/s or rad/s)
# after settling has blown up (MuJoCo also warns of NaN / huge QACC then)
UNSTABLE_SPEED = 1.0


def towel_mjcf(n: int, side: float, pos: tuple[float, float, float], elastic: bool) -> str:
    """An n x n vertex towel of `side` metres, 8 mm thick when elastic, 50 g, flat at `pos`."""
    h = side / (n - 1)
    elasticity = '<elasticity young="3e5" poisson="0" thickness="8e-3" elastic2d="bend"/>' if elastic else ""
    return f"""
<mujoco>
  <worldbody>
    <flexcomp name="towel" type="grid" count="{n} {n} 1" spacing="{h:.5f} {h:.5f} 0.1" radius="0.004"
              pos="{pos[0]} {pos[1]} {pos[2]}" rgba="0.2 0.5 0.8 1" dim="2" mass="0.05">
      <contact condim="3" solref="0.01 1" selfcollide="none"/>
      <edge equality="true" damping="0.001"/>
      {elasticity}
    </flexcomp>
  </worldbody>
</mujoco>"""


def build(n: int | None, side: float, integrator: mujoco.mjtIntegrator, elastic: bool) -> mujoco.MjModel:
    lay = make_layout("cube_to_bowl", 1000)
    spec = build_scene_spec(lay)
    if n is not None:
        # on the table in front of the robot, clear of the cube and bowl's own positions' heights
        pos = (0.42, -side / 2, lay.workspace.table.height + 0.01)
        towel = mujoco.MjSpec.from_string(towel_mjcf(n, side, pos, elastic))
        spec.attach(towel, frame=spec.worldbody.add_frame(name="towel_mount"), prefix="towel_")
    spec.option.integrator = integrator
    return compile_scene(spec)


def hold_pose(m: mujoco.MjModel, d: mujoco.MjData) -> None:
    """Every joint-driven position actuator holds its joint where it is (both scenes alike)."""
    for a in range(m.nu):
        if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT:
            d.ctrl[a] = d.qpos[m.jnt_qposadr[m.actuator_trnid[a, 0]]]


def measure(m: mujoco.MjModel, repeats: int, steps: int, render: bool) -> dict:
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    hold_pose(m, d)
    for _ in range(int(0.5 / m.opt.timestep)):  # settle 0.5 s: the towel lands on the table
        mujoco.mj_step(m, d)
    rates = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(m, d)
        rates.append(steps / (time.perf_counter() - t))
    out = {"steps_per_s": statistics.median(rates), "ncon": int(d.ncon), "nefc": int(d.nefc)}
    robot_dofs = [m.jnt_dofadr[j] for j in range(m.njnt) if m.jnt_type[j] in (2, 3)]  # slide / hinge
    out["robot_qvel"] = float(np.abs(d.qvel[robot_dofs]).max()) if robot_dofs else 0.0
    if m.nflex:
        v0 = m.flex_vertadr[0]
        bodies = m.flex_vertbodyid[v0 : v0 + m.flex_vertnum[0]]
        out["vert_speed"] = float(np.linalg.norm(d.cvel[bodies, 3:], axis=1).max())
    if render:
        per_period = max(1, round(1.0 / (CONTROL_HZ * m.opt.timestep)))
        config = RenderConfig(cameras={c: CameraConfig(*RENDER_WH) for c in CAMERA_NAMES})
        with SceneRenderer(m, config) as r:  # what SimRobot renders with: shadows and MSAA off
            periods = []
            for i in range(repeats + 2):  # the first two periods warm the GL context up, untimed
                t = time.perf_counter()
                for _ in range(per_period):
                    mujoco.mj_step(m, d)
                r.render(d.qpos)
                if i >= 2:
                    periods.append(time.perf_counter() - t)
        out["period_ms"] = 1e3 * statistics.median(periods)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smoke run: 2 repeats of 50 steps, one 6x6 towel")
    ap.add_argument("--grids", default="8,12", help="towel vertex counts per side, comma-separated (default 8,12)")
    ap.add_argument("--side", type=float, default=0.24, help="towel side length in metres (default 0.24)")
    ap.add_argument("--repeats", type=int, default=5, help="timed repeats per figure; the median is printed")
    ap.add_argument("--steps", type=int, default=300, help="physics steps per timed repeat")
    a = ap.parse_args()
    grids = [6] if a.quick else [int(g) for g in a.grids.split(",")]
    if any(g < 3 for g in grids):
        ap.error("--grids: each towel needs at least 3 vertices per side")
    repeats, steps = (2, 50) if a.quick else (a.repeats, a.steps)
    IF, EU = mujoco.mjtIntegrator.mjINT_IMPLICITFAST, mujoco.mjtIntegrator.mjINT_EULER

    print(
        f"cloth    {a.side * 100:.0f} cm towel on the cube_to_bowl table (seed 1000); medians of {repeats} x {steps} steps"
    )
    print(
        f"         {'scene':<44} {'steps/s':>9} {'ratio':>7} {'period ms':>10} {'ratio':>7} {'ncon':>5} {'nefc':>5}  sanity"
    )
    base = measure(build(None, a.side, IF, False), repeats, steps, render=True)
    rows = [("rigid, implicitfast (baseline)", base)]
    base_eu = measure(build(None, a.side, EU, False), repeats, steps, render=False)
    rows.append(("rigid, euler", base_eu))
    for n in grids:
        rows.append(
            (f"{n}x{n} towel, edge equality, implicitfast", measure(build(n, a.side, IF, False), repeats, steps, True))
        )
        rows.append(
            (f"{n}x{n} towel, shell elasticity, euler", measure(build(n, a.side, EU, True), repeats, steps, True))
        )
    towel_ratios = []
    for name, r in rows:
        ratio = base["steps_per_s"] / r["steps_per_s"]
        per = (
            f"{r['period_ms']:10.2f} {r['period_ms'] / base['period_ms']:6.2f}x"
            if "period_ms" in r
            else f"{'-':>10} {'-':>7}"
        )
        sane = f"robot |qvel| {r['robot_qvel']:.2g} rad/s"
        if "vert_speed" in r:
            sane += f", towel vertex speed {r['vert_speed']:.2g} m/s"
            if r["vert_speed"] > UNSTABLE_SPEED or r["robot_qvel"] > UNSTABLE_SPEED:
                sane += "  UNSTABLE (left out of the summary)"
            else:
                towel_ratios.append(r["period_ms"] / base["period_ms"])
        print(f"         {name:<44} {r['steps_per_s']:9.0f} {ratio:6.2f}x {per} {r['ncon']:5d} {r['nefc']:5d}  {sane}")
    if towel_ratios:
        print(
            f"cloth    control-period cost of a stable towel against the rigid scene: cheapest {min(towel_ratios):.2f}x,"
            f" dearest {max(towel_ratios):.2f}x (issue 27's bar: 3x)"
        )
    else:
        print("cloth    no towel stayed stable: no cost figure")


if __name__ == "__main__":
    main()

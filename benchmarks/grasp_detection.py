"""Grasp detection (SubtaskProgressTracker's "Pick up" rule) against sim ground truth.

    MUJOCO_GL=egl .venv/bin/python benchmarks/grasp_detection.py [--quick] [--episodes 10] [--seed 0] [--failed-seed 500]

Runs the scripted expert (atomvla_core/sim/grasp_truth.py, driven like `atomvla sim collect`, sampled
at the 100 Hz joint feedback) on --episodes seeds from --seed (real grasps), and on --episodes seeds
from --failed-seed with the plan aimed off the cube (failed grasps): two of every three 3-6 cm off
horizontally in a seeded random direction (the fingers close beside it, or on its edge), every third
10 cm above it (closes on air). Ground truth from the physics: "held" = both finger pads touch the
cube; a real grasp = held while the cube is > 1 cm above its rest height.

Printed:
  - the measured gripper values: held on the cube, stopped with nothing pinched (failed grasps; and
    the expert's fingers opening against the bowl wall), and the drift while held (what
    ProgressConfig's thresholds are set from);
  - per frame: GraspDetector "object" vs held (precision, recall; recall < 1 by design: the
    grasp_hold_s wait at the start and the release at the end);
  - per episode: detection fired vs a real grasp happened (precision, recall), and the first detection
    time minus the ground-truth grasp time (the contact run that lifted the cube);
  - the full tracker (plan Pick up -> Place) advance time for comparison.
--quick: a smoke run with 3 episodes of each (one failed grasp of every kind).
Seeds stay below 1000. Prints, does not assert (tests/unit/test_subtasks_progress.py asserts).
"""

from __future__ import annotations

import argparse
import math
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np


def _detector_series(trace, cfg):
    from atomvla_core.subtasks.progress import GraspDetector

    det = GraspDetector(cfg)
    out = []
    for t, g in zip(trace.time, trace.task_gripper, strict=True):
        det.update(float(t), float(g))
        out.append(det.grasp(float(t))[0] == "object")
    return np.asarray(out)


def _tracker_advance(trace, cfg):
    from atomvla_core.subtasks.plan import SubtaskPlan
    from atomvla_core.subtasks.progress import SubtaskProgressTracker

    plan = SubtaskPlan(
        "put the red cube into the bowl", ("Pick up the red cube", "Place the red cube into the bowl"), "template"
    )
    tr = SubtaskProgressTracker(plan, float(trace.time[0]), cfg)
    for t, g, v in zip(trace.time, trace.gripper, trace.joint_velocity, strict=True):
        st = tr.update(float(t), grippers=(float(g[0]), float(g[1])), joint_velocities=v)
        if st.index >= 1:
            return float(t), st.last_advance_reason
    return None, ""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="smoke run: 3 expert and 3 failed-grasp episodes")
    ap.add_argument("--episodes", type=int, default=10, help="expert episodes and failed-grasp episodes (each)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--failed-seed", type=int, default=500)
    args = ap.parse_args()
    if args.quick:
        args.episodes = 3
    if max(args.seed, args.failed_seed) + args.episodes > 1000:
        ap.error("seeds must stay below 1000")

    from atomvla_core.robot.kinematics import R1LiteKinematics
    from atomvla_core.sim import RenderConfig, SimConfig, SimRobot
    from atomvla_core.sim.expert import PlanningError
    from atomvla_core.sim.grasp_truth import expert_grasp_trace
    from atomvla_core.subtasks.progress import ProgressConfig

    cfg = ProgressConfig()
    sim, kin = SimRobot(SimConfig(render=RenderConfig(cameras={}))), R1LiteKinematics()
    wall0 = time.perf_counter()
    runs = []  # (kind, trace)
    for s in range(args.seed, args.seed + args.episodes):
        runs.append(("expert", expert_grasp_trace(s, sim=sim, kin=kin)))
    skipped = 0
    for i, s in enumerate(range(args.failed_seed, args.failed_seed + args.episodes)):
        rng = np.random.default_rng([s, 7])
        if i % 3 == 2:
            kind, off = "air +10cm", (0.0, 0.0, 0.10)
        else:
            a, r = rng.uniform(0, 2 * math.pi), rng.uniform(0.03, 0.06)
            kind, off = f"off {100 * r:.1f}cm", (r * math.cos(a), r * math.sin(a), 0.0)
        try:
            runs.append((kind, expert_grasp_trace(s, grasp_offset=off, sim=sim, kin=kin)))
        except PlanningError as e:
            skipped += 1
            print(f"seed {s} ({kind}): no plan ({e}); skipped")
    sim.close()

    held_vals = np.concatenate(
        [tr.task_gripper[tr.held & tr.lifted] for _, tr in runs if tr.grasp_time is not None] or [np.zeros(0)]
    )
    stopped_free = {"expert": [], "failed": []}  # stopped (< 1 unit/s) below the open level, nothing pinched
    drift = []
    for kind, tr in runs:
        g = tr.task_gripper
        gv = tr.joint_velocity[:, 6 if tr.side == "left" else 13]
        free = (g < cfg.gripper_closed_below) & (np.abs(gv) < 1.0) & ~tr.held
        if free.any():
            stopped_free["expert" if kind == "expert" else "failed"].append(g[free])
        if tr.grasp_time is not None:
            run = tr.held & (tr.time >= tr.grasp_time)
            k0 = int(np.argmax(run))
            k1 = k0 + int(np.argmin(run[k0:])) if not run[k0:].all() else len(run)
            w = g[k0:k1]
            drift.append((w.max() - w.min(), w[: int(0.4 * 100)].max() - w[: int(0.4 * 100)].min()))
    print(f"\n{len(runs)} episodes ({skipped} failed-grasp plans skipped), {time.perf_counter() - wall0:.0f} s wall")
    print("measured gripper (0..100):")
    if len(held_vals):
        print(
            f"  cube held and lifted : {held_vals.min():.2f} .. {held_vals.max():.2f} (median {np.median(held_vals):.2f})"
        )
    if drift:
        d = np.asarray(drift)
        print(f"  drift while held     : whole contact run <= {d[:, 0].max():.2f}, first 0.4 s <= {d[:, 1].max():.2f}")
    for k, what in (
        ("failed", "failed grasps, stopped, nothing pinched"),
        ("expert", "expert, stopped, nothing pinched"),
    ):
        if stopped_free[k]:
            e = np.concatenate(stopped_free[k])
            big = e[e >= cfg.empty_closed_below]
            print(
                f"  {what:<38}: {e.min():.2f} .. {e.max():.2f}; {len(big)} of {len(e)} samples >= {cfg.empty_closed_below:g}"
                + (
                    f" ({big.min():.1f} .. {big.max():.1f}: fingers opening against the bowl after the release)"
                    if k == "expert" and len(big)
                    else ""
                )
            )
    print(
        f"rule: closed (< {cfg.gripper_closed_below:g}), then stopped after closing (within {cfg.grasp_still_band:g}) "
        f"for {cfg.grasp_hold_s:g} s at >= {cfg.empty_closed_below:g}"
    )

    tp = fp = fn = 0
    ep_tp = ep_fp = ep_fn = ep_tn = 0
    lat, adv_lat = [], []
    print(
        f"\n{'episode':>8} {'kind':>11} {'real grasp s':>12} {'detected s':>10} {'delay s':>7} {'tracker s':>9}  success"
    )
    for kind, tr in runs:
        det = _detector_series(tr, cfg)
        tp += int((det & tr.held).sum())
        fp += int((det & ~tr.held).sum())
        fn += int((~det & tr.held).sum())
        gt = tr.grasp_time
        t_det = float(tr.time[int(np.argmax(det))]) if det.any() else None
        t_adv, _ = _tracker_advance(tr, cfg)
        if gt is not None and t_det is not None:
            ep_tp += 1
            lat.append(t_det - gt)
        elif gt is None and t_det is not None:
            ep_fp += 1
        elif gt is not None:
            ep_fn += 1
        else:
            ep_tn += 1
        if gt is not None and t_adv is not None:
            adv_lat.append(t_adv - gt)
        f = lambda x: "-" if x is None else f"{x:.2f}"  # noqa: E731
        print(
            f"{tr.seed:>8} {kind:>11} {f(gt):>12} {f(t_det):>10} {f(None if gt is None or t_det is None else t_det - gt):>7} "
            f"{f(t_adv):>9}  {tr.success}"
        )
    prec = tp / max(tp + fp, 1)
    rec = tp / max(tp + fn, 1)
    print(f"\nper frame  : precision {prec:.3f} ({tp} / {tp + fp}), recall {rec:.3f} ({tp} / {tp + fn})")
    print(
        f"per episode: precision {ep_tp / max(ep_tp + ep_fp, 1):.3f}, recall {ep_tp / max(ep_tp + ep_fn, 1):.3f} "
        f"(TP {ep_tp}, FP {ep_fp}, FN {ep_fn}, TN {ep_tn})"
    )
    if lat:
        print(
            f"first detection - real grasp: {min(lat):.2f} .. {max(lat):.2f} s (median {np.median(lat):.2f}); "
            f"tracker advance - real grasp: {min(adv_lat):.2f} .. {max(adv_lat):.2f} s"
        )


if __name__ == "__main__":
    main()

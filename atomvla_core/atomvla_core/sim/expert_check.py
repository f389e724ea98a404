"""How often each task's scripted expert succeeds: `atomvla sim expert-check`.

A policy trained on a task's demos can be no better than the demos, and a study's task is only
worth having if its expert is reliable (issue 27: >= 95 % on held-out seeds). This runs the expert
exactly as `atomvla sim collect` does (the same plan from the settled sim, one target per frame at
the expert's rate, the same settle hold and dwelled success check) but renders and records nothing,
so a hundred episodes take about a minute per task on one core.

    check = check_expert("stack_bowls", seeds=range(1000, 1100), perturbation="height")
    check.successes, check.n, check.failures  # failures: [(seed, reason), ...]
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable


@dataclass
class ExpertCheck:
    task: str
    perturbation: str
    seeds: list[int]
    outcomes: list[int] = field(default_factory=list)  # 0/1 per seed, in seed order
    failures: list[tuple[int, str]] = field(default_factory=list)

    @property
    def n(self) -> int:
        return len(self.outcomes)

    @property
    def successes(self) -> int:
        return int(sum(self.outcomes))

    def to_dict(self) -> dict:
        from atomvla_core.eval.metrics import wilson_interval

        return {
            "task": self.task,
            "perturbation": self.perturbation,
            "seeds": self.seeds,
            "outcomes": self.outcomes,
            "n": self.n,
            "successes": self.successes,
            "wilson95": list(wilson_interval(self.successes, self.n)) if self.n else None,
            "failures": [{"seed": s, "reason": r} for s, r in self.failures],
        }


def check_expert(
    task: str,
    seeds: Iterable[int],
    perturbation: str = "none",
    rate_hz: float = 15.0,
    settle_s: float = 1.0,
    progress: bool = True,
    sim=None,
    kin=None,
) -> ExpertCheck:
    """Run the task's expert on each seed without rendering (see the module docstring)."""
    from tqdm import tqdm

    from atomvla_core.robot.kinematics import R1LiteKinematics

    from .collect import _steps_at
    from .expert import PlanningError
    from .rendering import RenderConfig
    from .sim_robot import SimConfig, SimRobot
    from .tasks import get_task

    t = get_task(task)
    seeds = [int(s) for s in seeds]
    sim = sim or SimRobot(SimConfig(render=RenderConfig(cameras={})))
    kin = kin or R1LiteKinematics()
    expert = t.make_expert(kin, rate_hz=rate_hz)
    frame_step = _steps_at(rate_hz, sim.config.timestep)
    out = ExpertCheck(task, perturbation, seeds)
    for seed in tqdm(seeds, desc=f"expert {task} {perturbation}", unit="ep", disable=not progress):
        obs = sim.reset(task, seed, perturbation, render=False)
        poses = sim.object_poses()
        try:
            plan = expert.plan(obs.joint_position, sim.layout.arm, *t.expert_poses(poses), torso=sim.torso_position())
        except PlanningError as e:
            out.outcomes.append(0)
            out.failures.append((seed, f"planning failed: {e}"))
            continue
        n_frames = len(plan.targets) + int(round(settle_s * rate_hz))
        lift_end = plan.phase("lift").end_frame if "lift" in plan.phase_names else -1
        z0, lifted = float(poses[t.moved_object][2]), True
        step = 0
        for k in range(n_frames):
            nxt = frame_step(k)
            if nxt > step:
                sim.advance(nxt - step)
                step = nxt
            sim.set_targets(plan.targets[min(k, len(plan.targets) - 1)])
            if k == lift_end:
                lifted = float(sim.object_poses()[t.moved_object][2]) > z0 + 0.5 * expert.cfg.lift_height
        sim.advance(frame_step(n_frames) - step)
        ok = sim.is_success()
        out.outcomes.append(int(ok))
        if not ok:
            why = (
                "not lifted (grasp missed or slipped)"
                if not lifted
                else t.describe_failure(sim.model, sim.data, sim.index)
            )
            out.failures.append((seed, why))
    return out


def expert_table(results: list[dict]) -> str:
    """Markdown: one line per task, one column per perturbation, successes/n with the Wilson 95 %
    interval, from `expert-check --out` documents' `results` (a later document's cell wins)."""
    cells: dict[tuple[str, str], dict] = {}
    for r in results:
        cells[(r["task"], r["perturbation"])] = r
    tasks = list(dict.fromkeys(t for t, _ in cells))
    perts = list(dict.fromkeys(p for _, p in cells))
    seeds = sorted({(min(r["seeds"]), max(r["seeds"])) for r in cells.values()})
    head = f"| expert (seeds {', '.join(f'{a}-{b}' for a, b in seeds)}) | " + " | ".join(perts) + " |"
    out = [head, "|---|" + "---|" * len(perts)]
    for t in tasks:
        row = []
        for p in perts:
            c = cells.get((t, p))
            if c is None:
                row.append("-")
                continue
            lo, hi = c["wilson95"]
            row.append(f"{c['successes']}/{c['n']} ({100 * lo:.1f}-{100 * hi:.1f} %)")
        out.append(f"| {t} | " + " | ".join(row) + " |")
    return "\n".join(out)


__all__ = ["ExpertCheck", "check_expert", "expert_table"]

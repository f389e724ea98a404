"""Does the reward rank candidate chunks the way the sim does? (issue 27 part 5; `atomvla study
reward-check`)

GRPO can only help where its reward orders a state's K candidate chunks like their real outcome.
For held-out seeds this runs the task's scripted expert as a demonstration, and at states along it
(`fractions` of the plan) executes K candidate chunks from the same saved MuJoCo state: the expert's
own next chunk and K-1 perturbed copies (world_model/diagnostics.perturbed_chunks, a ramped offset
of sigma per-joint stds, sigmas spread over `sigmas`). Per candidate, from sim truth:
    progress  -(|hand - hand_b| + |object - object_b|) after the chunk (m): how close the task arm's
              grasp point and the moved object came to where the demonstration had them at the
              subgoal frame b(t) (the end of the current subtask, world_model/reward.py);
    success   the expert's remaining plan, executed after the chunk, still succeeds (0/1).
Scorers, each a number per candidate (higher = better): `random` (seeded), `-D` (the deviation
from the expert chunk alone, in the world model's joint stds, or the candidates' own spread without
one) and, with a world model, `-E_sub`, `-E_goal`, the combined reward r (world_model/reward.py,
on the demonstration's rendered frames t, b(t), T-1) and `reward_z`, r with each term standardised
within the state's candidates first. Per state the Spearman rank correlation of
each scorer with progress (and with success where both outcomes occur); the summary averages over
states with a bootstrap 95 % interval (states resampled).

    rep = reward_check("cube_to_bowl", seeds=range(1000, 1010), world_model="runs/wm")
    rep["summary"]["progress"]["reward"]  # {"mean": ..., "ci95": [...], "states": n}
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

SCORERS_BASE = ("random", "deviation")
SCORERS_WM = ("e_sub", "e_goal", "reward", "reward_z")


def zscored_reward(scores: dict, weights=(0.3, 0.4, 0.3)) -> list[float]:
    """The reward with each term standardised within the state's candidates first (the other
    normalisation part 5 names: each term on its within-group spread): from the -E_sub, -E_goal
    and -D scores of one state."""
    out = np.zeros(len(scores["deviation"]))
    for w, k in zip(weights, ("e_sub", "e_goal", "deviation"), strict=True):
        x = np.asarray(scores[k], dtype=float)
        sd = x.std()
        out += w * ((x - x.mean()) / sd if sd > 1e-12 else 0.0 * x)
    return out.tolist()


@dataclass(frozen=True)
class RewardCheckConfig:
    k: int = 8  # candidates per state, the expert's own included
    fractions: tuple[float, ...] = (0.15, 0.35, 0.6)  # states along each plan
    sigmas: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0)  # perturbation scales (per-joint stds) spread over K-1
    rate_hz: float = 15.0
    settle_s: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.k < 2:
            raise ValueError(f"k={self.k}: rank correlations need >= 2 candidates")
        if not self.fractions or not all(0.0 <= f < 1.0 for f in self.fractions):
            raise ValueError(f"fractions {self.fractions}: give values in [0, 1)")
        if not self.sigmas or min(self.sigmas) <= 0:
            raise ValueError(f"sigmas {self.sigmas}: give scales > 0")


def average_ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 1..n, ties sharing the mean of their ranks (what Spearman's rho needs)."""
    x = np.asarray(x, dtype=float)
    order = np.argsort(x, kind="stable")
    ranks = np.empty(len(x))
    ranks[order] = np.arange(1, len(x) + 1)
    for v in np.unique(x):  # n is small (K candidates)
        tie = x == v
        ranks[tie] = ranks[tie].mean()
    return ranks


def spearman(a, b) -> float | None:
    """Spearman's rho (average ranks for ties); None where either side is constant."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(a) < 2 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return None
    return float(np.corrcoef(average_ranks(a), average_ranks(b))[0, 1])


def _summary(values: list[float | None], draws: int = 5000, seed: int = 0) -> dict:
    v = np.asarray([x for x in values if x is not None], dtype=float)
    if len(v) == 0:
        return {"mean": None, "ci95": None, "states": 0}
    idx = np.random.default_rng(seed).integers(0, len(v), size=(draws, len(v)))
    lo, hi = np.quantile(v[idx].mean(1), [0.025, 0.975])
    return {"mean": round(float(v.mean()), 4), "ci95": [round(float(lo), 4), round(float(hi), 4)], "states": len(v)}


def _step_frames(sim, targets: np.ndarray, start: int, frame_step, step: int) -> int:
    for k in range(len(targets)):
        nxt = frame_step(start + k)
        if nxt > step:
            sim.advance(nxt - step)
            step = nxt
        sim.set_targets(targets[k])
    return step


def reward_check(
    task: str,
    seeds: Iterable[int],
    world_model: str | None = None,
    config: RewardCheckConfig = RewardCheckConfig(),
    progress: bool = True,
) -> dict:
    """See the module docstring. Returns a JSON-able report (states, candidates, summary)."""
    import torch
    from tqdm import tqdm

    from atomvla_core.robot.kinematics import R1LiteKinematics
    from atomvla_core.sim import CameraConfig, RenderConfig, SimConfig, SimRobot, get_task
    from atomvla_core.sim.collect import _steps_at
    from atomvla_core.sim.expert import PlanningError
    from atomvla_core.world_model.diagnostics import perturbed_chunks

    cfg = config
    t_spec = get_task(task)
    wm = scorer = None
    cams: tuple[str, ...] = ()
    if world_model is not None:
        from atomvla_core.world_model.model import LatentWorldModel
        from atomvla_core.world_model.reward import SubgoalReward

        wm = LatentWorldModel.load(world_model)
        scorer = SubgoalReward(wm)
        cams = tuple(wm.config.encoder.cameras)
    render = RenderConfig(cameras={c: CameraConfig(320, 180) for c in cams})
    sim = SimRobot(SimConfig(render=render))
    kin = R1LiteKinematics()
    expert = t_spec.make_expert(kin, rate_hz=cfg.rate_hz)
    frame_step = _steps_at(cfg.rate_hz, sim.config.timestep)
    horizon = wm.horizon if wm is not None else 10
    rng = np.random.default_rng(cfg.seed)
    states: list[dict] = []
    skipped: list[dict] = []
    for seed in tqdm(list(seeds), desc=f"reward check {task}", unit="seed", disable=not progress):
        obs = sim.reset(task, int(seed), render=False)
        assert sim.layout is not None
        side = sim.layout.arm
        try:
            plan = expert.plan(
                obs.joint_position, side, *t_spec.expert_poses(sim.object_poses()), torso=sim.torso_position()
            )
        except PlanningError as e:
            skipped.append({"seed": int(seed), "reason": str(e)})
            continue
        targets = np.array(plan.targets)  # a writable copy (the plan's is read-only)
        T = len(targets)
        picks = sorted({min(int(f * T), T - horizon - 1) for f in cfg.fractions})
        subgoal = {
            t: next((s.end_frame + 1 for s in plan.subtasks if s.start_frame <= t <= s.end_frame), T - 1) for t in picks
        }
        wanted = set(picks) | set(subgoal.values()) | {T - 1}
        # the demonstration: the plan as the expert runs it, recording what the states need
        saved, hand, obj, frames, joints = {}, {}, {}, {}, {}
        step = 0
        for k in range(T):
            if k in picks:
                saved[k] = (sim.save_state(), step)
                joints[k] = sim.joint_position()
            if k in wanted:
                hand[k] = sim.grasp_position(side)
                obj[k] = sim.object_poses()[t_spec.moved_object][:3].copy()
                if cams:
                    frames[k] = sim.render(list(cams))
            step = _step_frames(sim, targets[k : k + 1], k, frame_step, step)
        for t in picks:
            b = min(subgoal[t], T - 1)
            expert_chunk = torch.as_tensor(targets[t : t + horizon], dtype=torch.float32)
            # per-joint scale: the world model's data std, or without one the demonstration's own
            std = np.asarray(wm.norm.std) if wm is not None else np.maximum(targets.std(0), 1e-2)
            sig = np.array([cfg.sigmas[i % len(cfg.sigmas)] for i in range(cfg.k - 1)])
            cands = [expert_chunk] + [perturbed_chunks(expert_chunk, std, 1, float(s), rng)[0] for s in sig]
            chunks = torch.stack(cands)  # (K, N, 14)
            outcome_progress, outcome_success = [], []
            for c in chunks.numpy():
                state, step0 = saved[t]
                sim.restore_state(state)
                step = _step_frames(sim, c, t, frame_step, step0)  # SimRobot clips to the joint limits
                outcome_progress.append(
                    -float(np.linalg.norm(sim.grasp_position(side) - hand[b]))
                    - float(np.linalg.norm(sim.object_poses()[t_spec.moved_object][:3] - obj[b]))
                )
                rest = np.concatenate(
                    [targets[t + horizon :], np.repeat(targets[-1:], int(cfg.settle_s * cfg.rate_hz), 0)]
                )
                _step_frames(sim, rest, t + horizon, frame_step, step)
                outcome_success.append(int(sim.is_success()))
            scores: dict[str, list[float]] = {"random": rng.normal(size=len(chunks)).tolist()}
            dev = ((chunks - expert_chunk).abs() / torch.as_tensor(std, dtype=torch.float32)).mean(dim=(-2, -1))
            scores["deviation"] = (-dev).tolist()
            if scorer is not None and wm is not None:
                from atomvla_core.world_model.reward import StateTargets

                z = {k: wm.encoder.encode_views({c: frames[k][c][None] for c in cams})[0] for k in (t, b, T - 1)}
                tgt = StateTargets(
                    z_t=z[t], z_sub=z[b], z_goal=z[T - 1],
                    state=torch.as_tensor(joints[t], dtype=torch.float32),
                    expert=expert_chunk, t=t, subgoal=b,
                )  # fmt: skip
                terms = scorer.score_one(tgt, chunks)
                scores["e_sub"] = (-terms.e_sub).tolist()
                scores["e_goal"] = (-terms.e_goal).tolist()
                scores["reward"] = terms.reward.tolist()
                scores["reward_z"] = zscored_reward(scores)
            states.append(
                {
                    "seed": int(seed), "t": t, "subgoal": b, "subtask": plan.subtasks[next(
                        i for i, s in enumerate(plan.subtasks) if s.start_frame <= t <= s.end_frame)].instruction,
                    "progress": outcome_progress, "success": outcome_success, "scores": scores,
                    "sigmas": [0.0, *sig.tolist()],
                }
            )  # fmt: skip
    names = list(SCORERS_BASE) + (list(SCORERS_WM) if scorer is not None else [])
    summary: dict[str, dict] = {"progress": {}, "success": {}}
    for name in names:
        summary["progress"][name] = _summary([spearman(s["scores"][name], s["progress"]) for s in states])
        summary["success"][name] = _summary([spearman(s["scores"][name], s["success"]) for s in states])
    return {
        "task": task,
        "world_model": world_model,
        "config": {"k": cfg.k, "fractions": list(cfg.fractions), "sigmas": list(cfg.sigmas), "horizon": horizon},
        "summary": summary,
        "states": states,
        "skipped": skipped,
    }


TABLE_COLUMNS = (("random", "random"), ("deviation", "-D"), ("e_sub", "-E_sub"), ("e_goal", "-E_goal"),
                 ("reward", "r (0.3 / 0.4 / 0.3)"), ("reward_z", "r, terms standardised"))  # fmt: skip


def markdown_table(reports: Sequence[tuple[str, dict]], outcome: str = "progress") -> str:
    """One row per report (its label, e.g. the task): each scorer's mean Spearman with the sim's
    `outcome` over states and its 95 % bootstrap interval ("-" where the report has no such scorer)."""
    lines = ["| task | " + " | ".join(label for _, label in TABLE_COLUMNS) + " |"]
    lines.append("|---|" + "---|" * len(TABLE_COLUMNS))
    for name, rep in reports:
        summ = rep["summary"][outcome]
        cols = []
        for key, _ in TABLE_COLUMNS:
            v = summ.get(key) or {}
            ci = v.get("ci95") or [None, None]
            cols.append("-" if v.get("mean") is None else f"{v['mean']:+.2f} [{ci[0]:+.2f}, {ci[1]:+.2f}]")
        lines.append(f"| {name} | " + " | ".join(cols) + " |")
    return "\n".join(lines)


__all__ = ["RewardCheckConfig", "markdown_table", "reward_check", "spearman", "zscored_reward"]

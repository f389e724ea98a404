"""The sim's own outcome as GRPO's reward (the study's R7: what a perfect world model could give).

`atomvla train grpo --reward sim` scores each candidate chunk by executing it in MuJoCo instead of
asking the world model. Every demonstration is replayed once, as `sim collect` ran it: the layout
from its recorded task, seed and perturbation (data/provenance.py), the task's scripted expert
planned again (deterministic), its targets stepped at the recorded rate. At each GRPO state frame t
the MuJoCo state is saved, and at every frame the task arm's grasp point and the moved object are
recorded. A candidate is executed from the saved state at t (SimRobot clips it to the joint limits)
and measured from sim truth:
    e_sub   |hand - hand_b(t)| + |object - object_b(t)|  (m): how far from where the demonstration
            had them at the subgoal frame b(t) (world_model/reward.subgoal_frame)
    e_goal  the same against the last frame T-1
    D       mean |a~ - a*| / std_j over the chunk, std_j the demos' per-joint action std (as the
            world model's D, world_model/reward.py)
    r       -(l_sub z(e_sub) + l_goal z(e_goal) + alpha z(D)), z = the term standardised within the
            state's group of K (metres and joint stds do not share a scale; GRPO's advantages are
            group-normalised anyway, so the weights weigh the terms' rankings).
A replay whose joints leave the recorded ones (a demo the expert no longer reproduces, or one
recorded with grasp jitter) is an error naming the episode, not a silently wrong reward.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from atomvla_core.data.episode import Episode
from atomvla_core.robot import SIDES, arm_slice, gripper_index
from atomvla_core.world_model.reward import RewardWeights, subgoal_frame

REPLAY_TOLERANCE_RAD = 0.05  # replayed vs recorded arm joints at a state frame (feedback lags < 10 ms)
REPLAY_TOLERANCE_GRIPPER = 2.0  # the same for the grippers, in their 0..100 units


GRIPPERS = [gripper_index(s) for s in SIDES]
ARM = [i for s in SIDES for i in range(14)[arm_slice(s)]]


class SimRewardError(ValueError):
    """Demonstrations the sim reward cannot replay; the message names the episode and why."""


@dataclass
class _Replay:
    task: str
    seed: int
    perturbation: str
    side: str
    rate_hz: float
    targets: np.ndarray  # (T', 14) the expert's plan as replayed
    hand: np.ndarray  # (T, 3) grasp point at every frame
    obj: np.ndarray  # (T, 3) moved object at every frame
    saved: dict[int, tuple[dict, int]]  # state frame t -> (SimRobot.save_state(), physics step)
    subgoal: dict[int, int]  # t -> b(t)


def _group_z(x: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """(S, K) standardised within each row; a row without spread is all zero."""
    sd = x.std(dim=1, keepdim=True, unbiased=False)
    return (x - x.mean(dim=1, keepdim=True)) / (sd + eps) * (sd > eps)


class SimRewardFn:
    """reward_fn for train_grpo (its RewardFn): idx are StateBank indices, i.e. the episodes'
    frames range(0, T, stride) in episode order, as StateBank.add_episode enumerates them."""

    def __init__(
        self,
        episodes: Sequence[Episode],
        stride: int,
        horizon: int,
        weights: RewardWeights = RewardWeights(),
        progress: bool = False,
    ) -> None:
        from tqdm import tqdm

        from atomvla_core.robot.kinematics import R1LiteKinematics
        from atomvla_core.sim import SimConfig, SimRobot

        episodes = list(episodes)  # images are not needed: read_dataset(..., load_images=False) will do
        self.horizon, self.weights = horizon, weights
        self.sim = SimRobot(SimConfig())
        self.kin = R1LiteKinematics()
        acts = np.concatenate([ep.action for ep in episodes])
        self.std = np.maximum(acts.std(0), 1e-3)
        self.index: list[tuple[int, int]] = []  # bank index -> (episode, frame)
        self.replays: list[_Replay] = []
        self.current: int | None = None  # the episode whose scene the sim holds
        it = tqdm(episodes, desc="sim reward: replay the demos", unit="ep", disable=not progress)
        for e, ep in enumerate(it):
            frames = list(range(0, len(ep), stride))
            self.replays.append(self._replay(e, ep, frames))
            self.index += [(e, t) for t in frames]
        self.expert = [np.asarray(ep.action, dtype=np.float64) for ep in episodes]

    def _reset(self, e: int) -> None:
        r = self.replays[e]
        self.sim.reset(r.task, r.seed, r.perturbation, render=False)
        self.current = e

    def _replay(self, e: int, ep: Episode, frames: list[int]) -> _Replay:
        from atomvla_core.sim import get_task
        from atomvla_core.sim.collect import _steps_at
        from atomvla_core.sim.expert import PlanningError
        from atomvla_core.study.reward_check import _step_frames

        prov = ep.meta.get("provenance") or {}
        task, seed = prov.get("task"), prov.get("seed")
        if not task or seed is None:
            raise SimRewardError(f"episode {e}: no sim task and layout seed in its provenance (a sim demo is needed)")
        perturbation = prov.get("perturbation") or "none"
        spec = get_task(task)
        sim = self.sim
        obs = sim.reset(task, int(seed), perturbation, render=False)
        assert sim.layout is not None
        side = sim.layout.arm
        rate = float(ep.fps)
        expert = spec.make_expert(self.kin, rate_hz=rate)
        try:
            plan = expert.plan(
                obs.joint_position, side, *spec.expert_poses(sim.object_poses()), torso=sim.torso_position()
            )
        except PlanningError as why:
            raise SimRewardError(f"episode {e} ({task} seed {seed}): the expert no longer plans it ({why})") from None
        T = len(ep)
        targets = np.asarray(plan.targets, dtype=np.float64)
        targets = np.concatenate([targets, np.repeat(targets[-1:], max(0, T - len(targets)), 0)])
        frame_step = _steps_at(rate, sim.config.timestep)
        hand, obj = np.zeros((T, 3)), np.zeros((T, 3))
        saved: dict[int, tuple[dict, int]] = {}
        want = set(frames)
        step = 0
        for k in range(T):
            if k in want:
                saved[k] = (sim.save_state(), step)
            step = _step_frames(sim, targets[k : k + 1], k, frame_step, step)
            hand[k] = sim.grasp_position(side)
            obj[k] = sim.object_poses()[spec.moved_object][:3]
            if k in want:
                diff = np.abs(sim.joint_position() - ep.state[k])
                arm, grip = float(diff[ARM].max()), float(diff[GRIPPERS].max())
                if arm > REPLAY_TOLERANCE_RAD or grip > REPLAY_TOLERANCE_GRIPPER:
                    raise SimRewardError(
                        f"episode {e} ({task} seed {seed}, {perturbation}): the replay leaves the recorded joints "
                        f"at frame {k} (arms by {arm:.3f} rad, grippers by {grip:.2f}; allowed "
                        f"{REPLAY_TOLERANCE_RAD} / {REPLAY_TOLERANCE_GRIPPER}); was it recorded with grasp jitter "
                        "or by another version of the expert?"
                    )
        self.current = e
        return _Replay(
            task,
            int(seed),
            perturbation,
            side,
            rate,
            targets,
            hand,
            obj,
            saved,
            {t: subgoal_frame(ep, t) for t in frames},
        )

    def execute(self, i: int, chunk: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Run one candidate chunk (N, 14) from bank state i; the grasp point and object after it."""
        from atomvla_core.sim import get_task
        from atomvla_core.sim.collect import _steps_at
        from atomvla_core.study.reward_check import _step_frames

        e, t = self.index[i]
        r = self.replays[e]
        if self.current != e:
            self._reset(e)
        state, step0 = r.saved[t]
        self.sim.restore_state(state)
        frame_step = _steps_at(r.rate_hz, self.sim.config.timestep)
        _step_frames(self.sim, chunk, t, frame_step, step0)
        moved = get_task(r.task).moved_object
        return self.sim.grasp_position(r.side), self.sim.object_poses()[moved][:3].copy()

    def __call__(self, idx: Sequence[int], chunks: torch.Tensor) -> dict[str, torch.Tensor]:
        S, K = chunks.shape[:2]
        e_sub, e_goal, dev = (np.zeros((S, K)) for _ in range(3))
        cand = chunks.detach().double().cpu().numpy()
        for j, i in enumerate(idx):
            e, t = self.index[i]
            r = self.replays[e]
            b, last = r.subgoal[t], len(r.hand) - 1
            a_star = self.expert[e][t : t + self.horizon]
            a_star = np.concatenate([a_star, np.repeat(a_star[-1:], self.horizon - len(a_star), 0)])
            for k in range(K):
                hand, obj = self.execute(i, cand[j, k])
                e_sub[j, k] = np.linalg.norm(hand - r.hand[b]) + np.linalg.norm(obj - r.obj[b])
                e_goal[j, k] = np.linalg.norm(hand - r.hand[last]) + np.linalg.norm(obj - r.obj[last])
                dev[j, k] = float((np.abs(cand[j, k] - a_star) / self.std).mean())
        terms = {k: torch.as_tensor(v, dtype=torch.float32) for k, v in (("e_sub", e_sub), ("e_goal", e_goal))}
        terms["deviation"] = torch.as_tensor(dev, dtype=torch.float32)
        w = self.weights
        terms["reward"] = -(
            w.lambda_sub * _group_z(terms["e_sub"])
            + w.lambda_goal * _group_z(terms["e_goal"])
            + w.alpha * _group_z(terms["deviation"])
        )
        return terms


__all__ = ["REPLAY_TOLERANCE_GRIPPER", "REPLAY_TOLERANCE_RAD", "SimRewardError", "SimRewardFn"]

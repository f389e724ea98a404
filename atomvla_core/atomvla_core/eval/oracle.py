"""The oracle policy of `atomvla eval sim --policy oracle`: the scripted expert's own plan, served
as action chunks through the same scheduler, ChunkStreamer and success check as a learned policy.

Its success rate is the ceiling of the execution path (streamer, envelope, latency, physics):
what a perfect policy would score. A learned policy below it is limited by what it predicts; an
oracle below 100 % points at the control path or the task itself.

At each episode start (SimEvaluator's reset_episode hook) the task's expert plans from the sim's
settled state, as `atomvla sim collect` does (object poses + measured joints + torso). Each
predict call (sim time t_obs from the observe hook) returns the plan's targets at
t_obs + i / policy_rate_hz (i < chunk_size), linearly interpolated between the plan's frames,
the last target held past the plan's end. A layout the expert cannot plan holds the measured pose
(the episode times out and the report notes why).
"""

from __future__ import annotations

import numpy as np

from atomvla_core.robot.spec import ACTION_DIM


class OraclePolicy:
    """predict_chunk = the expert plan's targets at the chunk's times (see the module docstring).

    chunk_size:      steps per chunk (10, the R1 Lite setting).
    policy_rate_hz:  chunk step i is t_obs + i / policy_rate_hz; must match the eval's --policy-rate.
    """

    needs_images = False  # plans from ground truth: SimEvaluator renders nothing for it

    def __init__(self, chunk_size: int = 10, policy_rate_hz: float = 15.0, expert=None) -> None:
        if chunk_size < 1:
            raise ValueError(f"chunk_size {chunk_size}: must be >= 1")
        if not policy_rate_hz > 0:
            raise ValueError(f"policy_rate_hz {policy_rate_hz}: must be > 0")
        self.chunk_size = int(chunk_size)
        self.policy_rate_hz = float(policy_rate_hz)
        self._expert = expert
        self.plan = None
        self._t0 = 0.0  # sim time of the plan's frame 0
        self._now = 0.0  # sim time of the current observation

    def expert_for(self, task):
        """The expert for `task` (its kind, object names, release), on one shared kinematics."""
        from atomvla_core.sim.expert import PickPlaceExpert

        if self._expert is None:  # lazily: building the kinematics loads pinocchio
            self._expert = PickPlaceExpert()
        return task.make_expert(self._expert.kin, rate_hz=self._expert.cfg.rate_hz)

    def reset_episode(self, sim, layout) -> str | None:
        """Plan the episode from the settled sim; returns a note when the expert cannot."""
        from atomvla_core.sim.expert import PlanningError
        from atomvla_core.sim.tasks import get_task

        task = get_task(layout.task)
        poses = sim.object_poses()
        self._t0 = self._now = sim.time
        try:
            self.plan = self.expert_for(task).plan(
                sim.joint_position(), layout.arm, *task.expert_poses(poses), torso=sim.torso_position()
            )
        except PlanningError as e:
            self.plan = None
            return f"oracle: the expert could not plan seed {layout.seed} ({e}); holding the start pose"
        return None

    def observe(self, sim) -> None:
        self._now = sim.time

    def predict_chunk(
        self,
        images,
        state,
        instruction: str,
        subtask: str = "",
        *,
        seed: int | None = None,
        num_steps: int | None = None,
    ) -> np.ndarray:
        state = np.asarray(state, dtype=float).reshape(ACTION_DIM)
        if self.plan is None:
            return np.tile(state, (self.chunk_size, 1))
        targets = np.asarray(self.plan.targets, dtype=float)
        frames = (self._now - self._t0 + np.arange(self.chunk_size) / self.policy_rate_hz) / self.plan.dt
        # np.interp clamps to the end points: before frame 0 -> targets[0], past the end -> the last target
        idx = np.arange(len(targets))
        return np.stack([np.interp(frames, idx, targets[:, j]) for j in range(ACTION_DIM)], axis=1)

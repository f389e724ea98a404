"""SimEvaluator: the sims, the policy and the batched policy calls of `atomvla eval sim`."""

from __future__ import annotations

import copy
import dataclasses
import time
from typing import Callable, Sequence

import numpy as np

from .bag_eval import ChunkPredictor, policy_cameras
from .errors import EvalInputError
from .sim_rollout import EpisodeRollout, Request
from .sim_rollout_timing import Timing
from .sim_types import SimEpisodeResult, SimEvalConfig


class SimEvaluator:
    """`envs` SimRobots reused over episodes; `run_episode` is one closed-loop rollout, `run_batch`
    steps several together (one rollout per sim) with one batched policy call per cycle."""

    def __init__(
        self,
        policy: ChunkPredictor,
        config: SimEvalConfig,
        clock: Callable[[], float] = time.perf_counter,
        envs: int | None = None,
    ) -> None:
        from atomvla_core.sim import CameraConfig, RenderConfig, SimConfig, SimRobot
        from atomvla_core.sim.scene import CAMERA_NAMES as SIM_CAMERAS

        self.policy, self.config, self.clock = policy, config, clock
        # --raw-wording: the policy's map is off for this evaluation and restored by close()
        self._saved_map = getattr(policy, "instruction_map", None)
        if not config.trained_wording and self._saved_map is not None:
            policy.instruction_map = None  # type: ignore[attr-defined]
        # ground-truth policies see no images: rendering them would only cost time
        self.cameras = policy_cameras(policy) if getattr(policy, "needs_images", True) else ()
        # policies with per-episode hooks (oracle, privileged) keep episode state: one copy per rollout
        self.episodic = any(hasattr(policy, h) for h in ("reset_episode", "observe"))
        self.batched = hasattr(policy, "predict_chunks") and not self.episodic
        unknown = [c for c in self.cameras if c not in SIM_CAMERAS]
        if unknown:
            raise EvalInputError(
                f"the policy looks at camera(s) {unknown} the sim does not have (sim cameras: {list(SIM_CAMERAS)})"
            )
        self.horizon = getattr(policy, "chunk_size", None)
        if not isinstance(self.horizon, int) or self.horizon < 1:
            raise EvalInputError("the policy does not say its chunk size (policy.chunk_size)")
        render = (
            RenderConfig()
            if config.camera_size is None or not self.cameras
            else RenderConfig(cameras={c: CameraConfig(*config.camera_size) for c in self.cameras})
        )
        base = SimConfig()
        decimation = config.control_period_s / base.timestep
        if abs(decimation - round(decimation)) > 1e-6 or round(decimation) < 1:
            raise EvalInputError(
                f"--control-period {config.control_period_s}: must be a multiple of the sim timestep {base.timestep} s"
            )
        sim_cfg = dataclasses.replace(base, control_decimation=int(round(decimation)), render=render)
        self.sims = [SimRobot(sim_cfg) for _ in range(max(1, envs if envs is not None else config.envs))]
        self.sim = self.sims[0]
        from atomvla_core.robot.kinematics import R1LiteKinematics

        self.kinematics = R1LiteKinematics()  # the hands' positions for the subtask monitor's lift and travel rules
        self._warm = not config.warmup
        self.timing = Timing()

    def close(self) -> None:
        for sim in self.sims:
            sim.close()
        if self._saved_map is not None:
            self.policy.instruction_map = self._saved_map  # type: ignore[attr-defined]

    def _predict(self, requests: Sequence[Request]) -> tuple[list[np.ndarray], float]:
        """Chunks for the requests, and the wall time of the call (one batched call when the
        policy has predict_chunks: AtomVLAPolicy; per request for the others)."""
        kw: dict = {}
        if self.config.num_steps is not None:
            kw["num_steps"] = self.config.num_steps
        if self.config.num_samples is not None:
            kw["num_samples"] = self.config.num_samples
        t0 = self.clock()
        if self.batched and len(requests) > 1:
            chunks = list(
                self.policy.predict_chunks(  # type: ignore[attr-defined]
                    [r.images for r in requests],
                    np.stack([r.state for r in requests]),
                    [r.instruction for r in requests],
                    [r.subtask for r in requests],
                    seeds=[r.seed for r in requests],
                    **kw,
                )
            )
        else:
            chunks = []
            for r in requests:
                pol = r.rollout.policy if r.rollout.policy is not None else self.policy
                hook = getattr(pol, "observe", None)
                if hook is not None:
                    hook(r.rollout.sim)
                chunks.append(pol.predict_chunk(r.images, r.state, r.instruction, r.subtask, seed=r.seed, **kw))
        return [np.asarray(c, dtype=float) for c in chunks], self.clock() - t0

    def _warm_up(self, rollout: EpisodeRollout) -> None:
        """One predict before the first episode, outside sim time (lazy initialisation, caches)."""
        if self._warm:
            return
        self._warm = True
        req = rollout.request()
        rng_state = rollout.rng.bit_generator.state  # the warm-up draws nothing from the episode's stream
        self._predict([Request(req.images, req.state, req.instruction, "", 0, rollout)])
        rollout.rng.bit_generator.state = rng_state

    def _rollout(self, sim, perturbation: str, seed: int) -> EpisodeRollout:
        policy = copy.copy(self.policy) if self.episodic else None
        return EpisodeRollout(self, sim, perturbation, seed, policy)

    def run_episode(self, perturbation: str, seed: int) -> SimEpisodeResult:
        return self.run_batch([(perturbation, seed)])[0]

    def run_batch(
        self,
        runs: Sequence[tuple[str, int]],
        on_done: Callable[[int, SimEpisodeResult], None] | None = None,
        take: Callable[[], int | None] | None = None,
    ) -> list[SimEpisodeResult]:
        """Every (perturbation, seed) of `runs`, up to len(self.sims) at a time; results in run order.
        on_done(index, result) is called as each episode finishes.

        take: where the next episode's index into `runs` comes from (None: no more), called as a
        sim frees up; default: each run in order. Worker processes share one counter through it,
        so none idles while another still has episodes queued (sim_workers.py)."""
        results: list[SimEpisodeResult | None] = [None] * len(runs)
        if take is None:
            order = iter(range(len(runs)))
            take = lambda: next(order, None)  # noqa: E731
        slots: list[tuple[int, EpisodeRollout] | None] = [None] * len(self.sims)
        more = True
        while more or any(slots):
            for k, slot in enumerate(slots):  # a free sim takes the next episode
                if slot is None and more:
                    nxt = take()
                    if nxt is None:
                        more = False
                        continue
                    i, (p, s) = nxt, runs[nxt]
                    r = self._rollout(self.sims[k], p, s)
                    self._warm_up(r)
                    slots[k] = (i, r)
            live = [sl for sl in slots if sl is not None]
            due = [r for _, r in live if r.due()]
            if due:
                requests = [r.request() for r in due]
                chunks, wall = self._predict(requests)
                for r, c in zip(due, chunks, strict=True):
                    r.timing.inference += wall / len(due)
                    r.start(c, wall)
            for k, slot in enumerate(slots):
                if slot is not None and slot[1].advance():
                    i, r = slot
                    res = results[i] = r.result()
                    self.timing.add(r.timing)
                    slots[k] = None
                    if on_done is not None:
                        on_done(i, res)
        return [r for r in results if r is not None]

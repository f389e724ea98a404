"""One closed-loop episode of `atomvla eval sim` as a state machine, so that several can be stepped
together and their policy calls batched (SimEvaluator.run_batch).

Per control cycle (sim time t, period control_period_s):
    rollout.due(t)        deliver a chunk whose inference delay has passed; True when the
                          InferenceScheduler starts an inference now
    rollout.request()     the observation at t (images rendered only then, only the policy's cameras)
    rollout.start(chunk, latency)   the chunk arrives after the inference delay (in sim time)
    rollout.advance()     ChunkStreamer step -> SimRobot step -> subtask monitor; True when it ended
Nothing here depends on the other rollouts: an episode's outcome is a function of its layout, its
noise seeds and the policy's answers, whatever batch those answers came from.
"""

from __future__ import annotations

import time
import zlib
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from .sim_rollout_timing import Timing
from .sim_types import SimEpisodeResult, _thumbnail, object_outcome


def episode_noise_seed(seed: int, perturbation: str) -> list[int]:
    """The seed of an episode's flow-noise stream: (layout seed, perturbation name) alone, not the
    run's first seed nor the perturbation's place in the list (the same episode, the same draws)."""
    return [int(seed), zlib.crc32(perturbation.encode())]


@dataclass
class Request:
    """What the policy is asked for one observation."""

    images: dict[str, np.ndarray]
    state: np.ndarray
    instruction: str
    subtask: str
    seed: int
    rollout: "EpisodeRollout" = field(repr=False)


class EpisodeRollout:
    def __init__(self, evaluator, sim, perturbation: str, seed: int, policy=None) -> None:
        """`evaluator`: the SimEvaluator (config, kinematics, cameras); `sim`: a SimRobot this
        rollout has to itself; `policy`: this episode's instance of a policy with episode hooks."""
        from atomvla_core.control import ChunkStreamer, StreamerConfig
        from atomvla_core.runtime.inference_scheduler import InferenceScheduler, SchedulerConfig
        from atomvla_core.subtasks.progress import SubtaskProgressTracker

        from .subtask_timeline import monitor_plan

        t0 = time.perf_counter()
        self.ev, self.sim, self.policy = evaluator, sim, policy
        self.perturbation, self.seed = perturbation, seed
        cfg = self.cfg = evaluator.config
        self.timing = Timing()
        self.wall0 = time.perf_counter()
        self.dt, self.cp = 1.0 / cfg.policy_rate_hz, cfg.control_period_s
        obs = sim.reset(cfg.task, seed, perturbation, render=False)
        self.notes: list[str] = []
        self.start_poses = sim.object_poses()
        self.instruction = cfg.instruction or obs.instruction  # --instruction: the user's own words
        wording = getattr(evaluator.policy, "instruction_map", None)
        if wording is not None and wording(self.instruction) != self.instruction:
            self.notes.append(f"the policy was given the trained wording '{wording(self.instruction)}'")
        self.q = obs.joint_position
        hook = getattr(policy, "reset_episode", None)
        if hook is not None:
            note = hook(sim, sim.layout)
            if note:  # e.g. the oracle's planning failure
                self.notes.append(str(note))
        self.streamer = ChunkStreamer(self.q, 0.0, StreamerConfig(control_period=self.cp))
        self.sched = InferenceScheduler(
            SchedulerConfig(
                horizon=evaluator.horizon,
                dt=self.dt,
                min_steps_between=min(cfg.min_steps_between, evaluator.horizon),
                margin=cfg.margin_s,
            )
        )
        plan, note = monitor_plan(self.instruction, cfg.plan_file, None, cfg.known_plans)
        if note:
            self.notes.append(note)
        self.tracker = SubtaskProgressTracker(plan, 0.0) if plan is not None else None
        self.rng = np.random.default_rng(episode_noise_seed(seed, perturbation))
        self.pending: tuple[float, np.ndarray, float] | None = None  # (arrival time, chunk, stamp)
        self.rejections: Counter[str] = Counter()
        self.last_rejection = ""
        self.latencies: list[float] = []
        self.chunk_times: list[float] = []
        self.accepted = 0
        self.tt: list[float] = []
        self.tc: list[np.ndarray] = []
        self.tm: list[np.ndarray] = []
        self.success, self.t_success, self.end = False, None, "timeout"
        self.cycle = 0
        self.n_cycles = int(round(cfg.max_duration_s / self.cp))
        self.done = False
        self.timing.bookkeeping += time.perf_counter() - t0

    # ---- the inference
    def due(self) -> bool:
        """Start of a cycle: deliver a chunk that has arrived; should an inference start now?"""
        t0 = time.perf_counter()
        now = self.sim.time
        if self.pending is not None and now >= self.pending[0] - 1e-9:
            self._deliver(now)
        start = self.pending is None and self.sched.should_start(now)
        self.timing.bookkeeping += time.perf_counter() - t0
        return start

    def request(self) -> Request:
        t0 = time.perf_counter()
        cams = self.ev.cameras
        images = self.sim.render(list(cams)) if cams else {}
        self.timing.rendering += time.perf_counter() - t0
        subtask = self.tracker.current if self.tracker is not None else ""
        return Request(images, self.q, self.instruction, subtask, int(self.rng.integers(2**31)), self)

    def start(self, chunk: np.ndarray, latency: float) -> None:
        """The policy answered `chunk` after `latency` wall seconds (the measured delay's source)."""
        now = self.sim.time
        self.latencies.append(latency)
        delay = latency if self.cfg.inference_delay_s is None else self.cfg.inference_delay_s
        self.sched.started(now)
        self.pending = (now + delay, np.asarray(chunk, dtype=float), now)
        if delay <= 1e-9:
            self._deliver(now)

    def _deliver(self, now: float) -> None:
        from atomvla_core.control import ActionChunk, ChunkRejected

        arrival, chunk, stamp = self.pending  # type: ignore[misc]
        self.pending = None
        try:
            self.streamer.submit(ActionChunk.uniform(chunk, stamp, self.dt), now)
        except ChunkRejected as e:
            self.rejections[e.reason.value] += 1
            self.last_rejection = str(e)
            self.sched.finished(now, None)
            return
        self.accepted += 1
        self.chunk_times.append(now)
        self.sched.finished(now, stamp)

    # ---- the control cycle
    def advance(self) -> bool:
        """One control cycle; True once the episode has ended (success, timeout, latched streamer)."""
        from atomvla_core.control.streamer import LATCHED_STATES
        from atomvla_core.robot import LEFT_GRIPPER, RIGHT_GRIPPER
        from atomvla_core.subtasks.progress import hand_positions

        t0 = time.perf_counter()
        sim, cfg = self.sim, self.cfg
        cmd = self.streamer.step(sim.time, feedback=self.q)
        t1 = time.perf_counter()
        obs = sim.step(cmd, render=False)
        t2 = time.perf_counter()
        self.q = q = obs.joint_position
        if self.tracker is not None:
            self.tracker.update(
                sim.time,
                grippers=(float(q[LEFT_GRIPPER]), float(q[RIGHT_GRIPPER])),
                joint_velocities=obs.joint_velocity,
                hand_positions=hand_positions(self.ev.kinematics, q),
            )
        if self.cycle % cfg.trace_every == 0:
            self.tt.append(sim.time)
            self.tc.append(cmd)
            self.tm.append(q)
        self.cycle += 1
        if obs.success:
            self.success, self.t_success, self.end = True, sim.time, "success"
            self.done = True
        elif self.streamer.state in LATCHED_STATES:
            self.end = self.streamer.state.value
            self.notes.append(f"streamer latched ({self.end}) at {sim.time:.2f} s: episode ended")
            self.done = True
        elif self.cycle >= self.n_cycles:
            self.done = True
        self.timing.physics += t2 - t1
        self.timing.bookkeeping += (t1 - t0) + (time.perf_counter() - t2)
        return self.done

    def result(self):
        t0 = time.perf_counter()
        sim = self.sim
        final = _thumbnail(sim.render(["head"])["head"]) if "head" in self.ev.cameras else None
        t1 = time.perf_counter()
        self.timing.rendering += t1 - t0
        to_target, height = object_outcome(self.cfg.task, sim.object_poses(), self.start_poses)
        if self.rejections:
            self.notes.append(
                f"{sum(self.rejections.values())} chunk(s) rejected by the safety envelope; last: {self.last_rejection}"
            )
        tr = self.tracker
        res = SimEpisodeResult(
            perturbation=self.perturbation,
            seed=self.seed,
            instruction=self.instruction,
            success=self.success,
            time_to_success_s=self.t_success,
            duration_s=sim.time,
            end_reason=self.end,
            inferences=len(self.latencies),
            chunks_accepted=self.accepted,
            rejections=dict(self.rejections),
            last_rejection=self.last_rejection,
            streamer=self.streamer.status().as_dict(),
            latencies_s=self.latencies,
            subtask_events=[{"time_s": t, "from": i, "reason": r} for t, i, r in (tr.history if tr else [])],
            final_subtask=tr.current if tr is not None else "",
            trace_times_s=np.asarray(self.tt),
            trace_command=np.asarray(self.tc).reshape(-1, 14),
            trace_measured=np.asarray(self.tm).reshape(-1, 14),
            chunk_times_s=self.chunk_times,
            final_image=final,
            notes=self.notes,
            wall_s=time.perf_counter() - self.wall0,
            object_to_target_m=to_target,
            object_height_m=height,
        )
        self.timing.bookkeeping += time.perf_counter() - t1
        return res

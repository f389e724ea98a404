"""Closed-loop evaluation in the MuJoCo sim (`atomvla eval sim`): success rate with a Wilson 95 %
interval per perturbation.

The loop runs the robot's real control path in-process, on the sim clock:

    sim observation --(InferenceScheduler: when to start)--> policy.predict_chunk
        --(after the inference delay)--> ChunkStreamer.submit (SafetyEnvelope checks, may reject)
    every control period: ChunkStreamer.step(now, feedback) -> 14-D command -> SimRobot.step
    SubtaskProgressTracker (the subtask monitor's logic) picks the subtask the policy is given.

The inference delay is the measured wall time of each predict call (default: what this machine
would do on the robot) or a fixed value (reproducible runs). While an inference is "in flight"
the sim keeps running on the previous chunk, as the real robot does. An episode ends at the first
step the task's success predicate holds, at `max_duration_s`, or when the streamer latches
(tracking fault). Episode i uses seed `seed + i` under every perturbation (paired comparison).

Optional policy hooks (checkpoint policies have none; the ChunkPredictor protocol is unchanged):
  reset_episode(sim, layout)  called right after each SimRobot.reset (the oracle plans here),
  observe(sim)                called before every predict_chunk, with the sim at the observation
                              time (ground-truth policies read object poses and sim time here),
  needs_images = False        nothing is rendered for the policy (no cameras, no GL context).
"""

from __future__ import annotations

import dataclasses
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from .bag_eval import ChunkPredictor, policy_cameras
from .errors import EvalInputError
from .metrics import latency_summary, wilson_interval

METRICS_FORMAT = "atomvla-eval-sim/1"


@dataclass(frozen=True)
class SimEvalConfig:
    task: str = "cube_to_bowl"
    episodes: int = 10  # per perturbation
    perturbations: tuple[str, ...] = ("none",)
    seed: int = 0
    max_duration_s: float = 30.0  # sim seconds per episode
    policy_rate_hz: float = 15.0  # chunk step i is t_obs + i / policy_rate_hz
    control_period_s: float = 0.01  # streamer cycle = sim control step (100 Hz)
    min_steps_between: int = 3  # policy steps between inference starts at the earliest (policy_node's default)
    margin_s: float = 0.03
    inference_delay_s: float | None = None  # None: the measured wall time of each inference
    camera_size: tuple[int, int] | None = None  # (width, height) rendered; None: the sim's default (640x360)
    num_steps: int | None = None  # flow Euler steps (None: the checkpoint's)
    num_samples: int | None = None  # chunks averaged per inference (None: the checkpoint's flow.num_samples)
    plan_file: str | None = None  # subtask plan file for the monitor (else templates)
    trace_every: int = 2  # control cycles per recorded trace sample (plots)
    warmup: bool = True  # one predict call before the first episode, outside sim time

    def __post_init__(self) -> None:
        from atomvla_core.sim.perturbations import get_perturbation
        from atomvla_core.sim.tasks import get_task

        try:
            get_task(self.task)
            for p in self.perturbations:
                get_perturbation(p)
        except (ValueError, KeyError) as e:
            raise EvalInputError(str(e).strip("'\"")) from None
        if not self.perturbations:
            raise EvalInputError("give at least one --perturbation")
        if len(set(self.perturbations)) != len(self.perturbations):
            raise EvalInputError(f"--perturbation lists a name twice: {list(self.perturbations)}")
        if self.episodes < 1:
            raise EvalInputError(f"--episodes {self.episodes}: must be >= 1")
        if not self.max_duration_s > 0:
            raise EvalInputError(f"--max-duration {self.max_duration_s}: must be > 0")
        if not self.policy_rate_hz > 0:
            raise EvalInputError(f"--policy-rate {self.policy_rate_hz}: must be > 0")
        if self.num_samples is not None and self.num_samples < 1:
            raise EvalInputError(f"--samples {self.num_samples}: must be >= 1")
        if self.inference_delay_s is not None and self.inference_delay_s < 0:
            raise EvalInputError(f"--inference-delay {self.inference_delay_s}: must be >= 0")
        if self.min_steps_between < 1:
            raise EvalInputError(f"--min-steps-between {self.min_steps_between}: must be >= 1")
        if self.camera_size is not None and not all(16 <= v <= 4096 for v in self.camera_size):
            raise EvalInputError(f"--camera-size {self.camera_size}: each side must be 16..4096")
        if self.trace_every < 1:
            raise EvalInputError("trace_every must be >= 1")


@dataclass
class SimEpisodeResult:
    perturbation: str
    seed: int
    instruction: str
    success: bool
    time_to_success_s: float | None
    duration_s: float
    end_reason: str  # success | timeout | tracking_fault | estopped
    inferences: int
    chunks_accepted: int
    rejections: dict[str, int]
    last_rejection: str
    streamer: dict
    latencies_s: list[float]
    subtask_events: list[dict]
    final_subtask: str
    trace_times_s: np.ndarray
    trace_command: np.ndarray
    trace_measured: np.ndarray
    chunk_times_s: list[float]
    final_image: np.ndarray | None = None
    notes: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    # where the moved object ended up: horizontal distance to the target's centre (m), and its
    # height above where it started (m); a near miss of the bowl reads differently from a drop
    object_to_target_m: float | None = None
    object_height_m: float | None = None

    def to_dict(self) -> dict:
        return {
            "perturbation": self.perturbation,
            "seed": self.seed,
            "instruction": self.instruction,
            "success": self.success,
            "time_to_success_s": self.time_to_success_s,
            "duration_s": self.duration_s,
            "end_reason": self.end_reason,
            "inferences": self.inferences,
            "chunks_accepted": self.chunks_accepted,
            "rejections": dict(self.rejections),
            "last_rejection": self.last_rejection,
            "streamer": self.streamer,
            "latency": latency_summary(self.latencies_s),
            "subtask_events": self.subtask_events,
            "final_subtask": self.final_subtask,
            "notes": list(self.notes),
            "wall_s": self.wall_s,
            "object_to_target_m": self.object_to_target_m,
            "object_height_m": self.object_height_m,
        }


@dataclass
class SimEvalResult:
    config: SimEvalConfig
    episodes: list[SimEpisodeResult]
    checkpoint: str = ""
    warnings: list[str] = field(default_factory=list)  # e.g. eval seeds the policy trained on (--allow-train-seeds)

    def per_perturbation(self) -> list[dict]:
        rows = []
        for p in self.config.perturbations:
            eps = [e for e in self.episodes if e.perturbation == p]
            k, n = sum(e.success for e in eps), len(eps)
            t = [e.time_to_success_s for e in eps if e.success and e.time_to_success_s is not None]
            rows.append(
                {
                    "perturbation": p,
                    "episodes": n,
                    "successes": k,
                    "rate": k / n if n else 0.0,
                    "ci95": list(wilson_interval(k, n)),
                    "mean_time_to_success_s": float(np.mean(t)) if t else None,
                }
            )
        return rows

    def metrics(self) -> dict:
        k, n = sum(e.success for e in self.episodes), len(self.episodes)
        rej: Counter[str] = Counter()
        for e in self.episodes:
            rej.update(e.rejections)
        cfg = dataclasses.asdict(self.config)
        return {
            "format": METRICS_FORMAT,
            "checkpoint": self.checkpoint,
            "config": cfg,
            "warnings": list(self.warnings),
            "per_perturbation": self.per_perturbation(),
            "overall": {
                "episodes": n,
                "successes": k,
                "rate": k / n if n else 0.0,
                "ci95": list(wilson_interval(k, n)),
                "latency": latency_summary([x for e in self.episodes for x in e.latencies_s]),
                "rejections": dict(rej),
                "end_reasons": dict(Counter(e.end_reason for e in self.episodes)),
            },
            "episodes": [e.to_dict() for e in self.episodes],
        }


def _thumbnail(img: np.ndarray, width: int = 320) -> np.ndarray:
    if img.shape[1] <= width:
        return img
    step = int(np.ceil(img.shape[1] / width))
    return np.ascontiguousarray(img[::step, ::step])


class SimEvaluator:
    """One SimRobot reused over episodes; `run_episode` is one closed-loop rollout."""

    def __init__(
        self, policy: ChunkPredictor, config: SimEvalConfig, clock: Callable[[], float] = time.perf_counter
    ) -> None:
        from atomvla_core.sim import CameraConfig, RenderConfig, SimConfig, SimRobot
        from atomvla_core.sim.scene import CAMERA_NAMES as SIM_CAMERAS

        self.policy, self.config, self.clock = policy, config, clock
        # ground-truth policies see no images: rendering them would only cost time
        self.cameras = policy_cameras(policy) if getattr(policy, "needs_images", True) else ()
        self._reset_hook = getattr(policy, "reset_episode", None)
        self._observe_hook = getattr(policy, "observe", None)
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
        self.sim = SimRobot(dataclasses.replace(base, control_decimation=int(round(decimation)), render=render))
        from atomvla_core.robot.kinematics import R1LiteKinematics

        self.kinematics = R1LiteKinematics()  # the hands' positions for the subtask monitor's lift and travel rules
        self._warm = not config.warmup

    def close(self) -> None:
        self.sim.close()

    def _images(self) -> dict[str, np.ndarray]:
        return self.sim.render(list(self.cameras)) if self.cameras else {}

    def _predict(self, images, q, instruction, subtask, seed) -> tuple[np.ndarray, float]:
        kw: dict = {"seed": seed}
        if self.config.num_steps is not None:
            kw["num_steps"] = self.config.num_steps
        if self.config.num_samples is not None:
            kw["num_samples"] = self.config.num_samples
        t0 = self.clock()
        if self._observe_hook is not None:
            self._observe_hook(self.sim)
        chunk = self.policy.predict_chunk(images, q, instruction, subtask, **kw)
        return np.asarray(chunk, dtype=float), self.clock() - t0

    def run_episode(self, perturbation: str, seed: int) -> SimEpisodeResult:
        from atomvla_core.control import ActionChunk, ChunkRejected, ChunkStreamer, StreamerConfig
        from atomvla_core.control.streamer import LATCHED_STATES
        from atomvla_core.robot import LEFT_GRIPPER, RIGHT_GRIPPER
        from atomvla_core.runtime.inference_scheduler import InferenceScheduler, SchedulerConfig
        from atomvla_core.subtasks.progress import SubtaskProgressTracker, hand_positions

        from .subtask_timeline import monitor_plan

        cfg, sim = self.config, self.sim
        wall0 = time.perf_counter()
        dt, cp = 1.0 / cfg.policy_rate_hz, cfg.control_period_s
        obs = sim.reset(cfg.task, seed, perturbation, render=False)
        start_poses = sim.object_poses()
        instruction = obs.instruction
        q = obs.joint_position
        notes: list[str] = []
        if self._reset_hook is not None:
            note = self._reset_hook(sim, sim.layout)
            if note:  # e.g. the oracle's planning failure
                notes.append(str(note))
        if not self._warm:
            self._predict(self._images(), q, instruction, "", 0)
            self._warm = True
        streamer = ChunkStreamer(q, 0.0, StreamerConfig(control_period=cp))
        sched = InferenceScheduler(
            SchedulerConfig(
                horizon=self.horizon,
                dt=dt,
                min_steps_between=min(cfg.min_steps_between, self.horizon),
                margin=cfg.margin_s,
            )
        )
        plan, note = monitor_plan(instruction, cfg.plan_file, None)
        if note:
            notes.append(note)
        tracker = SubtaskProgressTracker(plan, 0.0) if plan is not None else None
        kin = self.kinematics
        rng = np.random.default_rng([cfg.seed, seed, cfg.perturbations.index(perturbation)])

        pending: tuple[float, np.ndarray, float] | None = None  # (arrival time, chunk, stamp)
        rejections: Counter[str] = Counter()
        last_rejection = ""
        latencies: list[float] = []
        chunk_times: list[float] = []
        accepted = 0
        tt, tc, tm = [], [], []
        success, t_success, end = False, None, "timeout"
        n_cycles = int(round(cfg.max_duration_s / cp))

        def deliver(now: float) -> None:
            nonlocal pending, accepted, last_rejection
            arrival, chunk, stamp = pending  # type: ignore[misc]
            pending = None
            try:
                streamer.submit(ActionChunk.uniform(chunk, stamp, dt), now)
            except ChunkRejected as e:
                rejections[e.reason.value] += 1
                last_rejection = str(e)
                sched.finished(now, None)
                return
            accepted += 1
            chunk_times.append(now)
            sched.finished(now, stamp)

        for c in range(n_cycles):
            now = sim.time
            if pending is not None and now >= pending[0] - 1e-9:
                deliver(now)
            if pending is None and sched.should_start(now):
                subtask = tracker.current if tracker is not None else ""
                chunk, lat = self._predict(self._images(), q, instruction, subtask, int(rng.integers(2**31)))
                latencies.append(lat)
                delay = lat if cfg.inference_delay_s is None else cfg.inference_delay_s
                sched.started(now)
                pending = (now + delay, chunk, now)
                if delay <= 1e-9:
                    deliver(now)
            cmd = streamer.step(now, feedback=q)
            obs = sim.step(cmd, render=False)
            q = obs.joint_position
            if tracker is not None:
                tracker.update(
                    sim.time,
                    grippers=(float(q[LEFT_GRIPPER]), float(q[RIGHT_GRIPPER])),
                    joint_velocities=obs.joint_velocity,
                    hand_positions=hand_positions(kin, q),
                )
            if c % cfg.trace_every == 0:
                tt.append(sim.time)
                tc.append(cmd)
                tm.append(q)
            if obs.success:
                success, t_success, end = True, sim.time, "success"
                break
            if streamer.state in LATCHED_STATES:
                end = streamer.state.value
                notes.append(f"streamer latched ({end}) at {sim.time:.2f} s: episode ended")
                break
        final = _thumbnail(sim.render(["head"])["head"]) if "head" in self.cameras else None
        to_target, height = _object_outcome(sim, cfg.task, start_poses)
        if rejections:
            notes.append(f"{sum(rejections.values())} chunk(s) rejected by the safety envelope; last: {last_rejection}")
        return SimEpisodeResult(
            perturbation=perturbation,
            seed=seed,
            instruction=instruction,
            success=success,
            time_to_success_s=t_success,
            duration_s=sim.time,
            end_reason=end,
            inferences=len(latencies),
            chunks_accepted=accepted,
            rejections=dict(rejections),
            last_rejection=last_rejection,
            streamer=streamer.status().as_dict(),
            latencies_s=latencies,
            subtask_events=[{"time_s": t, "from": i, "reason": r} for t, i, r in (tracker.history if tracker else [])],
            final_subtask=tracker.current if tracker is not None else "",
            trace_times_s=np.asarray(tt),
            trace_command=np.asarray(tc).reshape(-1, 14),
            trace_measured=np.asarray(tm).reshape(-1, 14),
            chunk_times_s=chunk_times,
            final_image=final,
            notes=notes,
            wall_s=time.perf_counter() - wall0,
            object_to_target_m=to_target,
            object_height_m=height,
        )


def _object_outcome(sim, task_name: str, start: dict[str, np.ndarray]) -> tuple[float | None, float | None]:
    return object_outcome(task_name, sim.object_poses(), start)


def object_outcome(
    task_name: str, poses: dict[str, np.ndarray], start: dict[str, np.ndarray]
) -> tuple[float | None, float | None]:
    """(horizontal distance moved object -> target centre, height above its start), in metres,
    from object poses (name -> [x, y, z, ...]) at the end and at the start; (None, None) for a
    task without a moved object and a target (or poses that lack them)."""
    from atomvla_core.sim.tasks import get_task

    task = get_task(task_name)
    obj, tgt = getattr(task, "moved_object", None), getattr(task, "target_object", None)
    if obj not in start:
        return None, None
    if not isinstance(obj, str) or not isinstance(tgt, str) or obj not in poses or tgt not in poses:
        return None, None
    d = float(np.linalg.norm(poses[obj][:2] - poses[tgt][:2]))
    return d, float(poses[obj][2] - start[obj][2])


def evaluate_in_sim(
    policy: ChunkPredictor,
    config: SimEvalConfig = SimEvalConfig(),
    *,
    progress: bool = False,
    clock: Callable[[], float] = time.perf_counter,
    checkpoint: str = "",
) -> SimEvalResult:
    """Every perturbation x `episodes` seeds; see the module docstring."""
    ev = SimEvaluator(policy, config, clock)
    runs: Sequence[tuple[str, int]] = [
        (p, config.seed + i) for p in config.perturbations for i in range(config.episodes)
    ]
    episodes: list[SimEpisodeResult] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(runs), desc=f"eval sim {config.task}", unit="episode")
    try:
        for p, s in runs:
            episodes.append(ev.run_episode(p, s))
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(
                    f"{p} seed {s}: {'success' if episodes[-1].success else episodes[-1].end_reason}; "
                    f"{sum(e.success for e in episodes)}/{len(episodes)} ok"
                )
    finally:
        if bar is not None:
            bar.close()
        ev.close()
    return SimEvalResult(config, episodes, checkpoint)

"""The data of `atomvla eval sim`: its configuration, one episode's result, a run's result (and
its metrics.json), shared by the evaluator (sim_evaluator.py), the rollouts (sim_rollout.py), the
episode store and the ROS evaluation."""

from __future__ import annotations

import dataclasses
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from .errors import EvalInputError
from .metrics import latency_summary, wilson_interval
from .sim_rollout_timing import Timing

METRICS_FORMAT = "atomvla-eval-sim/1"


@dataclass(frozen=True)
class SimEvalConfig:
    task: str = "cube_to_bowl"
    episodes: int = 10  # per perturbation
    perturbations: tuple[str, ...] = ("none",)
    seed: int = 0
    max_duration_s: float | None = None  # sim seconds per episode; None: the task's own (Task.max_episode_s)
    policy_rate_hz: float = 15.0  # chunk step i is t_obs + i / policy_rate_hz
    control_period_s: float = 0.01  # streamer cycle = sim control step (100 Hz)
    min_steps_between: int = 3  # policy steps between inference starts at the earliest (policy_node's default)
    margin_s: float = 0.03
    inference_delay_s: float | None = None  # None: the measured wall time of each inference
    camera_size: tuple[int, int] | None = None  # (width, height) rendered; None: the sim's default (640x360)
    num_steps: int | None = None  # flow Euler steps (None: the checkpoint's)
    num_samples: int | None = None  # chunks averaged per inference (None: the checkpoint's flow.num_samples)
    plan_file: str | None = None  # subtask plan file for the monitor (else templates)
    # The plans the policy was trained on (its checkpoint's training data; the CLI adds the task's
    # own plan): the monitor maps any wording onto one of them (subtasks/known_plans.py) and takes
    # no template plan with steps outside them. None: templates as they read the instruction.
    known_plans: tuple[tuple[str, ...], ...] | None = None
    # The instruction every episode is given instead of its layout's (a user's own wording)
    instruction: str | None = None
    # A checkpoint policy is given the training wording of the plan an instruction names (its
    # InstructionMap, subtasks/known_plans.py; what policy_node and `atomvla serve` do); False: the
    # instruction as worded (the policy before issue 26's last step: for comparisons)
    trained_wording: bool = True
    trace_every: int = 2  # control cycles per recorded trace sample (plots)
    warmup: bool = True  # one predict call before the first episode, outside sim time
    # Throughput, not outcomes: episodes stepped together per process with one batched policy call
    # per cycle (envs), and processes sharing the episodes (workers). An episode's layout and its
    # flow noise depend on (seed, perturbation) only (sim_rollout.episode_noise_seed); batched
    # kernels can differ from single calls by float round-off (benchmarks/eval_throughput.py
    # counts the outcomes that flip).
    envs: int = 1
    workers: int = 1

    def __post_init__(self) -> None:
        from atomvla_core.sim.perturbations import get_perturbation
        from atomvla_core.sim.tasks import get_task

        try:
            t = get_task(self.task)
            if self.max_duration_s is None:
                object.__setattr__(self, "max_duration_s", float(t.max_episode_s))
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
        if not (self.max_duration_s is not None and self.max_duration_s > 0):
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
        if self.envs < 1 or self.workers < 1:
            raise EvalInputError(f"--envs {self.envs} / --workers {self.workers}: each must be >= 1")
        if (self.envs > 1 or self.workers > 1) and self.inference_delay_s is None:
            # a measured delay would be a whole batch's wall time, or a call on a core shared with
            # other workers: a slower policy than the one being evaluated
            raise EvalInputError(
                f"--envs {self.envs} / --workers {self.workers} need a fixed --inference-delay (e.g. 0.05): "
                "a measured delay would time the batch or a shared core, not the policy; measure with --envs 1 --workers 1"
            )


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
    timing: Timing = field(default_factory=Timing)  # wall seconds per part of this run (not in metrics.json)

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

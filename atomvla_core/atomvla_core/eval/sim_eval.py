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
(tracking fault). Episode i uses seed `seed + i` under every perturbation (paired comparison);
its flow noise is seeded by (seed, perturbation name) alone, so the same episode draws the same
noise in any run, batch or order (sim_rollout.py runs it; SimEvaluator.run_batch steps several).

Optional policy hooks (checkpoint policies have none; the ChunkPredictor protocol is unchanged):
  reset_episode(sim, layout)  called right after each SimRobot.reset (the oracle plans here),
  observe(sim)                called before every predict_chunk, with the sim at the observation
                              time (ground-truth policies read object poses and sim time here),
  needs_images = False        nothing is rendered for the policy (no cameras, no GL context).
"""

from __future__ import annotations

import copy
import dataclasses
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from .bag_eval import ChunkPredictor, policy_cameras
from .errors import EvalInputError
from .metrics import latency_summary, wilson_interval
from .sim_rollout import EpisodeRollout, Request, Timing

if TYPE_CHECKING:
    from .episode_store import EpisodeStore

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
        if self.envs < 1 or self.workers < 1:
            raise EvalInputError(f"--envs {self.envs} / --workers {self.workers}: each must be >= 1")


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
        self, runs: Sequence[tuple[str, int]], on_done: Callable[[int, SimEpisodeResult], None] | None = None
    ) -> list[SimEpisodeResult]:
        """Every (perturbation, seed) of `runs`, up to len(self.sims) at a time; results in run order.
        on_done(index, result) is called as each episode finishes."""
        results: list[SimEpisodeResult | None] = [None] * len(runs)
        queue = list(enumerate(runs))[::-1]
        slots: list[tuple[int, EpisodeRollout] | None] = [None] * len(self.sims)
        while queue or any(slots):
            for k, slot in enumerate(slots):  # a free sim takes the next episode
                if slot is None and queue:
                    i, (p, s) = queue.pop()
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
    policy: ChunkPredictor | None,
    config: SimEvalConfig = SimEvalConfig(),
    *,
    progress: bool = False,
    clock: Callable[[], float] = time.perf_counter,
    checkpoint: str = "",
    store: "EpisodeStore | None" = None,
    policy_factory: Callable[[], ChunkPredictor] | None = None,
) -> SimEvalResult:
    """Every perturbation x `episodes` seeds; see the module docstring.

    config.envs episodes run together per process (batched policy calls); config.workers > 1
    splits the episodes over that many processes, each building its policy with the picklable
    `policy_factory` (needed then; `policy` may be None). `store`: finished episodes are saved there
    as they end, and episodes already in it are not run again (resume after an interruption)."""
    runs: list[tuple[str, int]] = [(p, config.seed + i) for p in config.perturbations for i in range(config.episodes)]
    done: dict[tuple[str, int], SimEpisodeResult] = dict(store.load_all()) if store is not None else {}
    todo = [r for r in runs if r not in done]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(runs), initial=len(runs) - len(todo), desc=f"eval sim {config.task}", unit="episode")

    def finished(res: SimEpisodeResult) -> None:
        done[(res.perturbation, res.seed)] = res
        if store is not None:
            store.save(res)
        if bar is not None:
            bar.update(1)
            ok = sum(e.success for e in done.values())
            bar.set_postfix_str(
                f"{res.perturbation} seed {res.seed}: {'success' if res.success else res.end_reason}; {ok}/{len(done)} ok"
            )

    timing = Timing()
    try:
        if todo and config.workers > 1:
            from .sim_workers import run_in_workers

            if policy_factory is None:
                raise EvalInputError("workers > 1 needs a policy_factory (each process builds its own policy)")
            timing = run_in_workers(policy_factory, config, todo, finished, clock)
        elif todo:
            if policy is None:
                assert policy_factory is not None, "give a policy or a policy_factory"
                policy = policy_factory()
            ev = SimEvaluator(policy, config, clock)
            try:
                ev.run_batch(todo, on_done=lambda i, res: finished(res))
            finally:
                ev.close()
            timing = ev.timing
    finally:
        if bar is not None:
            bar.close()
    result = SimEvalResult(config, [done[r] for r in runs], checkpoint)
    result.timing = timing
    return result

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

import time
from typing import TYPE_CHECKING, Callable

from .bag_eval import ChunkPredictor
from .errors import EvalInputError
from .sim_evaluator import SimEvaluator
from .sim_rollout_timing import Timing
from .sim_types import METRICS_FORMAT, SimEpisodeResult, SimEvalConfig, SimEvalResult, object_outcome

if TYPE_CHECKING:
    from .episode_store import EpisodeStore

__all__ = [
    "METRICS_FORMAT",
    "SimEpisodeResult",
    "SimEvalConfig",
    "SimEvalResult",
    "SimEvaluator",
    "evaluate_in_sim",
    "object_outcome",
]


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
    stored: dict = store.load_all() if store is not None else {}
    done: dict[tuple[str, int], SimEpisodeResult] = {r: stored[r] for r in runs if r in stored}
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

"""`eval sim --envs N --workers W` and resume: an episode's outcome is a function of its (seed,
perturbation) and the policy's answers, not of the batch it ran in, the run's first seed, the
order of the perturbations, the process it ran in, or an interruption."""

from __future__ import annotations

import functools
import time

import numpy as np
import pytest

from atomvla_core.eval.episode_store import EpisodeStore
from atomvla_core.eval.errors import EvalInputError
from atomvla_core.eval.sim_eval import SimEvalConfig, evaluate_in_sim

pytestmark = pytest.mark.slow


class NoisyBatchPolicy:
    """A batchable policy whose rows are computed one by one (exact in any batch): it steps the arm
    towards a seeded random pose, so different noise seeds give different motions. Counts its
    calls and the batch sizes it was asked for."""

    chunk_size = 10
    cameras = ("head",)

    def __init__(self) -> None:
        self.batches: list[int] = []

    def _row(self, state, seed) -> np.ndarray:
        rng = np.random.default_rng(seed)
        goal = np.asarray(state, float).copy()
        goal[[0, 1, 2, 7, 8, 9]] += rng.uniform(-0.3, 0.3, 6)
        return np.linspace(state, goal, self.chunk_size)

    def predict_chunk(self, images, state, instruction, subtask="", *, seed=None):
        self.batches.append(1)
        assert images["head"].shape == (24, 32, 3)
        return self._row(state, seed)

    def predict_chunks(self, images, states, instructions, subtasks=None, *, seeds=None):
        self.batches.append(len(images))
        return np.stack([self._row(s, sd) for s, sd in zip(states, seeds, strict=True)])


def make_policy() -> NoisyBatchPolicy:
    return NoisyBatchPolicy()


BASE = dict(max_duration_s=2.0, camera_size=(32, 24), inference_delay_s=0.05, warmup=False)


def _key(res) -> list[tuple]:
    return [(e.perturbation, e.seed, e.success, e.inferences, e.chunks_accepted) for e in res.episodes]


def _same_episodes(a, b) -> None:
    assert _key(a) == _key(b)
    for x, y in zip(a.episodes, b.episodes, strict=True):
        np.testing.assert_array_equal(x.trace_command, y.trace_command)
        np.testing.assert_array_equal(x.trace_measured, y.trace_measured)


def test_batched_envs_and_worker_processes_give_the_same_episodes():
    cfg = SimEvalConfig(episodes=3, perturbations=("none", "position"), seed=1000, **BASE)
    one = evaluate_in_sim(make_policy(), cfg)
    pol = make_policy()
    batched = evaluate_in_sim(pol, SimEvalConfig(**{**cfg.__dict__, "envs": 4}))
    assert max(pol.batches) >= 2, "the envs were never batched"  # the case was exercised
    moved = [np.abs(e.trace_measured[-1] - e.trace_measured[0]).max() for e in one.episodes]
    assert min(moved) > 0.05 and all(e.chunks_accepted >= 3 for e in one.episodes), "the arms did not move"
    _same_episodes(one, batched)


def test_worker_processes_give_the_same_episodes_as_one():
    """Two processes, each building its policy from a picklable factory (the oracle: a policy with
    per-episode hooks, so each rollout keeps its own copy), two sims each."""
    from atomvla_core.eval.policies import build_sim_policy

    factory = functools.partial(build_sim_policy, "oracle", None)
    cfg = SimEvalConfig(episodes=3, perturbations=("none",), seed=1000, **BASE)
    one = evaluate_in_sim(factory(), cfg)
    assert all(e.chunks_accepted >= 3 for e in one.episodes)
    workers = evaluate_in_sim(None, SimEvalConfig(**{**cfg.__dict__, "envs": 2, "workers": 2}), policy_factory=factory)
    _same_episodes(one, workers)


def test_run_batch_starts_the_episodes_its_source_hands_out_and_only_those():
    """Worker processes feed run_batch from one shared counter (sim_workers._take): it must start
    exactly what it is handed, as sims free up, and stop asking once the source is empty."""
    from atomvla_core.eval.sim_evaluator import SimEvaluator

    cfg = SimEvalConfig(episodes=4, perturbations=("none",), seed=1000, **BASE)
    runs = [("none", 1000 + k) for k in range(4)]
    handed = iter([3, 1])
    asked = []

    def take():
        asked.append(1)
        return next(handed, None)

    ev = SimEvaluator(make_policy(), cfg, envs=2)
    try:
        res = ev.run_batch(runs, take=take)
    finally:
        ev.close()
    assert [e.seed for e in res] == [1001, 1003]  # results in run order
    assert len(asked) == 3, asked  # two episodes, one empty answer, then never again
    alone = evaluate_in_sim(make_policy(), SimEvalConfig(episodes=1, perturbations=("none",), seed=1003, **BASE))
    np.testing.assert_array_equal(res[1].trace_command, alone.episodes[0].trace_command)


def test_worker_processes_take_each_episode_once_from_the_shared_counter(monkeypatch):
    import multiprocessing as mp
    import threading

    from atomvla_core.eval import sim_workers

    monkeypatch.setattr(sim_workers, "_NEXT", mp.get_context("spawn").Value("q", 0))
    taken: list[int] = []

    def drain() -> None:
        while (i := sim_workers._take(200)) is not None:
            taken.append(i)

    threads = [threading.Thread(target=drain) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(taken) == list(range(200))


def test_an_episodes_noise_depends_on_its_seed_and_perturbation_only():
    both = evaluate_in_sim(
        make_policy(), SimEvalConfig(episodes=2, perturbations=("paraphrase", "none"), seed=1000, **BASE)
    )
    alone = evaluate_in_sim(make_policy(), SimEvalConfig(episodes=1, perturbations=("none",), seed=1001, **BASE))
    (ep,) = [e for e in both.episodes if (e.perturbation, e.seed) == ("none", 1001)]
    np.testing.assert_array_equal(ep.trace_command, alone.episodes[0].trace_command)


def test_an_interrupted_evaluation_resumes_to_the_uninterrupted_result(tmp_path):
    cfg = SimEvalConfig(episodes=4, seed=1000, envs=2, **BASE)
    straight = evaluate_in_sim(make_policy(), cfg)

    class Stop(Exception):
        pass

    store = EpisodeStore(tmp_path / "episodes", cfg, "fake")
    calls = []

    class StopAfterTwo(EpisodeStore):
        def save(self, ep) -> None:
            super().save(ep)
            calls.append(ep.seed)
            if len(calls) == 2:
                raise Stop  # killed after two episodes were written

    with pytest.raises(Stop):
        evaluate_in_sim(make_policy(), cfg, store=StopAfterTwo(tmp_path / "episodes", cfg, "fake"))
    assert len(store.load_all()) == 2
    pol = make_policy()
    resumed = evaluate_in_sim(pol, cfg, store=EpisodeStore(tmp_path / "episodes", cfg, "fake"))
    assert sum(pol.batches) < sum(make_policy_calls(cfg)), "the resumed run redid finished episodes"
    _same_episodes(straight, resumed)
    measured = {"wall_s": 0, "latency": 0}  # wall-clock figures of each run
    for a, b in zip(straight.episodes, resumed.episodes, strict=True):
        assert a.to_dict() | measured == b.to_dict() | measured
    # another evaluation's folder is refused, not mixed in
    with pytest.raises(EvalInputError, match="another evaluation .*max_duration_s"):
        EpisodeStore(tmp_path / "episodes", SimEvalConfig(**{**cfg.__dict__, "max_duration_s": 3.0}), "fake")
    # fewer seeds: every episode comes from the store (no policy call) and only those are reported
    fewer = SimEvalConfig(**{**cfg.__dict__, "episodes": 3})
    pol = make_policy()
    part = evaluate_in_sim(pol, fewer, store=EpisodeStore(tmp_path / "episodes", fewer, "fake"))
    assert sum(pol.batches) == 0 and [e.seed for e in part.episodes] == [1000, 1001, 1002]
    # more seeds: the stored four are reused, only the fifth runs
    more = SimEvalConfig(**{**cfg.__dict__, "episodes": 5})
    pol = make_policy()
    ext = evaluate_in_sim(pol, more, store=EpisodeStore(tmp_path / "episodes", more, "fake"))
    assert [e.seed for e in ext.episodes] == [1000, 1001, 1002, 1003, 1004]
    assert 0 < sum(pol.batches) < sum(make_policy_calls(more))
    _same_episodes(evaluate_in_sim(make_policy(), more), ext)


@functools.cache
def make_policy_calls(cfg) -> list[int]:
    pol = make_policy()
    evaluate_in_sim(pol, cfg)
    return pol.batches


def test_batched_or_parallel_evaluation_needs_a_fixed_inference_delay():
    measured = {**BASE, "inference_delay_s": None}
    for kw in ({"envs": 2}, {"workers": 2}):
        with pytest.raises(EvalInputError, match="need a fixed --inference-delay"):
            SimEvalConfig(episodes=1, **measured, **kw)
    assert SimEvalConfig(episodes=1, **measured).envs == 1  # one at a time: the measured delay is the policy's


def test_a_failing_worker_is_raised_and_stops_the_pool(tmp_path):
    import multiprocessing as mp

    from atomvla_core.eval.policies import build_sim_policy

    factory = functools.partial(build_sim_policy, "checkpoint", str(tmp_path / "no_such_checkpoint"))
    cfg = SimEvalConfig(episodes=4, perturbations=("none",), seed=1000, envs=1, workers=2, **BASE)
    with pytest.raises(Exception, match="no_such_checkpoint"):
        evaluate_in_sim(None, cfg, policy_factory=factory)
    deadline = time.monotonic() + 10
    while mp.active_children() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not mp.active_children(), mp.active_children()


def test_a_checkpoint_retrained_in_place_is_another_evaluation(tmp_path):
    ckpt = tmp_path / "ckpt"
    ckpt.mkdir()
    (ckpt / "model.safetensors").write_bytes(b"weights v1")
    cfg = SimEvalConfig(episodes=1, seed=1000, **BASE)
    EpisodeStore(tmp_path / "episodes", cfg, str(ckpt))
    EpisodeStore(tmp_path / "episodes", cfg, str(ckpt))  # the same weights: resumes
    (ckpt / "model.safetensors").write_bytes(b"weights v2")
    with pytest.raises(EvalInputError, match="another evaluation .*weights"):
        EpisodeStore(tmp_path / "episodes", cfg, str(ckpt))

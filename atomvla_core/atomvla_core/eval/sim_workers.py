"""`eval sim --workers W`: the episodes of one evaluation shared by W processes (one per core),
each with its own policy (built by a picklable factory) and `envs` sims of its own. Each process
takes the next episode from one shared counter whenever one of its sims frees up (dealt in
advance, a process whose share ran short idled its core while the other finished; an episode's
outcome does not depend on the process that runs it); each reports every finished episode at
once (progress, the episode store), so an interruption loses only the episodes in flight."""

from __future__ import annotations

import multiprocessing as mp
import os
import queue as queue_mod
from collections.abc import Callable, Sequence
from typing import Any
from concurrent.futures import ProcessPoolExecutor

from .sim_rollout import Timing


def _exit_with_parent(parent_pid: int, period_s: float = 1.0) -> None:
    """A worker whose parent was killed (SIGTERM/SIGKILL skip the pool's shutdown) would go on
    evaluating for nobody: leave as soon as the parent is gone."""
    import os
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(period_s)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


_EVENTS: Any = None  # this worker's queue to the parent (set by the pool's initializer)
_NEXT: Any = None  # the shared index of the next episode to start (a multiprocessing Value)


def _init_worker(events, next_index, parent_pid: int) -> None:
    global _EVENTS, _NEXT
    _EVENTS, _NEXT = events, next_index
    _exit_with_parent(parent_pid)


def _take(n_runs: int) -> int | None:
    """The next episode nobody has started yet (None once all have been taken)."""
    with _NEXT.get_lock():
        i = int(_NEXT.value)
        if i >= n_runs:
            return None
        _NEXT.value = i + 1
    return i


def _worker(factory, config, runs, torch_threads: int):
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    # Mesa's llvmpipe rasterises in its own threads (one per core): with a worker per core they
    # only contend; 0 draws in the calling thread (the same pixels; read when GL first starts)
    os.environ.setdefault("LP_NUM_THREADS", "0")
    import torch

    torch.set_num_threads(torch_threads)
    from .sim_evaluator import SimEvaluator

    policy = factory()
    ev = SimEvaluator(policy, config)
    try:
        ev.run_batch(runs, on_done=lambda i, res: _EVENTS.put(res), take=lambda: _take(len(runs)))
    finally:
        ev.close()
    return ev.timing.as_dict()


def run_in_workers(
    factory: Callable[[], object],
    config,
    runs: Sequence[tuple[str, int]],
    on_result: Callable[[object], None],
    clock=None,
    torch_threads: int = 1,
) -> Timing:
    """Run `runs` in config.workers processes; on_result(episode) in this process as each ends.
    A failing worker stops the others (what they finished has reached on_result) and is raised."""
    ctx = mp.get_context("spawn")  # no fork of a process with GL contexts and torch threads
    n = min(config.workers, len(runs))
    timing = Timing()
    # a plain queue and counter handed over at start-up (no Manager process that a killed parent would orphan)
    events = ctx.Queue()
    next_index = ctx.Value("q", 0)
    pool = ProcessPoolExecutor(
        max_workers=n, mp_context=ctx, initializer=_init_worker, initargs=(events, next_index, os.getpid())
    )
    try:
        futures = [pool.submit(_worker, factory, config, list(runs), torch_threads) for _ in range(n)]
        remaining = len(runs)
        while remaining:
            try:
                res = events.get(timeout=1.0)
            except queue_mod.Empty:
                failed = [e for e in (f.exception() for f in futures if f.done()) if e is not None]
                if failed:
                    _drain(events, on_result)
                    raise failed[0] from None
                continue
            on_result(res)
            remaining -= 1
        for f in futures:
            timing.add(Timing(**f.result()))
    except BaseException:
        for proc in list(getattr(pool, "_processes", {}).values()):  # do not wait for the others' shares
            proc.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
    return timing


def _drain(events, on_result) -> None:
    """Episodes the other workers finished before the failure was noticed."""
    while True:
        try:
            on_result(events.get(timeout=0.2))
        except queue_mod.Empty:
            return

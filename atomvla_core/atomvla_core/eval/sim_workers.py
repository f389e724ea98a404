"""`eval sim --workers W`: the episodes of one evaluation shared by W processes (one per core),
each with its own policy (built by a picklable factory) and `envs` sims of its own. Episodes are
dealt round-robin; each process reports every finished episode at once (progress, the episode
store), so an interruption loses only the episodes in flight."""

from __future__ import annotations

import multiprocessing as mp
import os
import queue as queue_mod
from collections.abc import Callable, Sequence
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


def _worker(factory, config, runs, events, torch_threads: int, parent_pid: int):
    import os

    _exit_with_parent(parent_pid)
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    torch.set_num_threads(torch_threads)
    from .sim_evaluator import SimEvaluator

    policy = factory()
    ev = SimEvaluator(policy, config)
    try:
        ev.run_batch(runs, on_done=lambda i, res: events.put(res))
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
    """Run `runs` in config.workers processes; on_result(episode) in this process as each ends."""
    ctx = mp.get_context("spawn")  # no fork of a process with GL contexts and torch threads
    n = min(config.workers, len(runs))
    shares = [list(runs[k::n]) for k in range(n)]
    timing = Timing()
    with ctx.Manager() as manager:
        events = manager.Queue()
        with ProcessPoolExecutor(max_workers=n, mp_context=ctx) as pool:
            futures = [
                pool.submit(_worker, factory, config, share, events, torch_threads, os.getpid()) for share in shares
            ]
            remaining = len(runs)
            while remaining:
                try:
                    res = events.get(timeout=1.0)
                except queue_mod.Empty:
                    failed = [e for e in (f.exception() for f in futures if f.done()) if e is not None]
                    if failed:
                        raise failed[0] from None
                    continue
                on_result(res)
                remaining -= 1
            for f in futures:
                part = Timing(**f.result())
                timing.add(part)
    return timing

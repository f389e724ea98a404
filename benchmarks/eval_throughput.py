"""Closed-loop sim evaluation throughput: episodes per hour of `atomvla eval sim` for --envs 1 (the
single-episode path) against batched envs and worker processes, on the same seeds and checkpoint,
in one run; where each configuration's time goes; and whether the outcomes agree episode by episode.

    .venv/bin/python benchmarks/eval_throughput.py [--quick] [--episodes 48] [--seed 1000]
        [--envs 1,4,8] [--workers 1,2] [--before REV]

--before REV adds the row "before": `eval sim` as the tree at git revision REV ran it (e.g. the
commit before issue 25: 40f06b3), in a subprocess with that tree's atomvla_core first on the
path, its own demo checkpoint, the same seeds, delay and camera size. Its flow noise was seeded
per run, not per episode, so its outcomes (and so its episode lengths) may differ; sim s per
wall s is printed beside episodes/h for that reason.

Every configuration evaluates the same episodes (seeds SEED.., perturbation none) with a fixed
inference delay (default 0.05 s), so an outcome does not depend on machine load. The first row is
the baseline (--envs 1 --workers 1, torch's default threads: what `eval sim` did before --envs).
Printed per configuration: episodes/h (median of --repeats), its ratio to the baseline, the split
of the wall time between physics, rendering, policy inference and bookkeeping (streamer, subtask
monitor, traces, resets; summed over processes), and the episodes whose outcome differs from the
baseline's (batched kernels add float round-off; each flip is listed). Prints, does not assert.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="2 short episodes; envs 1,2; one process; one repeat")
    # 48: three episodes per slot of the largest default configuration (8 envs x 2 workers), so the
    # figure is the steady state of a long evaluation, not the tail of one batch started at once
    ap.add_argument("--episodes", type=int, default=48)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--envs", default="1,4,8")
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--delay", type=float, default=0.05, help="fixed inference delay (s of sim time)")
    ap.add_argument("--max-duration", type=float, default=25.0)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--before", default="", help="git revision whose eval sim is the 'before' row (see above)")
    a = ap.parse_args()
    if a.quick:
        a.episodes, a.envs, a.workers, a.repeats, a.max_duration = 2, "1,2", "1", 1, 3.0
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    from atomvla_core.eval.policies import sim_policy_factory
    from atomvla_core.eval.sim_eval import SimEvalConfig, evaluate_in_sim
    from atomvla_core.paths import demo_checkpoint

    envs = [int(x) for x in a.envs.split(",")]
    workers = [int(x) for x in a.workers.split(",")]
    base = dict(
        episodes=a.episodes,
        seed=a.seed,
        camera_size=(320, 180),
        inference_delay_s=a.delay,
        max_duration_s=a.max_duration,
    )
    configs = [(1, 1, 0)] + [(e, w, 1) for w in workers for e in envs if (e, w) != (1, 1)]
    if 1 not in workers or 1 not in envs:
        configs = configs[1:]
    print(
        f"eval throughput: demo checkpoint, {a.episodes} episodes (seeds {a.seed}..{a.seed + a.episodes - 1}, none), "
        f"fixed inference delay {a.delay} s, max {a.max_duration} s; {os.cpu_count()} CPUs, torch default threads "
        f"{torch.get_num_threads()}; no training ran beside it unless said"
    )
    print(
        f"{'config':<22}{'episodes/h':>11}{'ratio':>7}{'ep wall s':>10}{'sim s/s':>8}   split of time: physics / render / policy / bookkeeping   flips"
    )
    base_rate, base_out = None, None
    before_rate = None
    if a.before:
        before_rate, before_sim, before_out = run_before(a)
        print(
            f"{'before (' + a.before[:9] + ')':<22}{before_rate:>11.0f}{'':>7}{'':>10}{before_sim:>8.2f}   "
            f"(its own code; {sum(before_out)}/{a.episodes} succeed)"
        )
    default_threads = torch.get_num_threads()
    for e, w, threads in configs:
        cfg = SimEvalConfig(**base, envs=e, workers=w)
        _, _, _, factory = sim_policy_factory("checkpoint", demo_checkpoint(), cfg, threads=threads or 0, build=False)
        rates, res = [], None
        for _ in range(a.repeats):
            torch.set_num_threads(threads or default_threads)
            policy = factory() if w == 1 else None
            t0 = time.perf_counter()
            res = evaluate_in_sim(policy, cfg, policy_factory=factory)
            rates.append(3600.0 * a.episodes / (time.perf_counter() - t0))
        assert res is not None
        rate = statistics.median(rates)
        outcomes = [ep.success for ep in res.episodes]
        if base_rate is None:
            base_rate, base_out = rate, outcomes
        flips = [ep.seed for ep, b in zip(res.episodes, base_out, strict=True) if ep.success != b]
        t = res.timing.as_dict()
        total = sum(t.values()) or 1.0
        split = " / ".join(f"{100 * t[k] / total:4.1f} %" for k in ("physics", "rendering", "inference", "bookkeeping"))
        name = f"envs {e} workers {w}" + ("" if threads else f" ({default_threads} thr)")
        ep_wall = statistics.mean(ep.wall_s for ep in res.episodes)
        sim_rate = sum(ep.duration_s for ep in res.episodes) * rate / (3600.0 * a.episodes)
        vs_before = f"; {rate / before_rate:.2f}x before" if before_rate else ""
        print(
            f"{name:<22}{rate:>11.0f}{rate / base_rate:>6.2f}x{ep_wall:>10.2f}{sim_rate:>8.2f}   {split}   "
            f"{len(flips)}/{a.episodes}{' ' + str(flips) if flips else ''}  ({sum(outcomes)}/{a.episodes} succeed{vs_before})"
        )
    sys.stdout.flush()


_BEFORE_CHILD = """
import json, sys, time
import atomvla_core
assert atomvla_core.__file__.startswith(sys.argv[1]), atomvla_core.__file__
from atomvla_core.eval.policies import load_checkpoint
from atomvla_core.eval.sim_eval import SimEvalConfig, evaluate_in_sim
from atomvla_core.paths import demo_checkpoint
episodes, seed, delay, dur = int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5])
policy = load_checkpoint(demo_checkpoint())
cfg = SimEvalConfig(episodes=episodes, seed=seed, camera_size=(320, 180), inference_delay_s=delay, max_duration_s=dur)
t0 = time.perf_counter()
res = evaluate_in_sim(policy, cfg)
wall = time.perf_counter() - t0
print(json.dumps({"wall": wall, "sim": sum(e.duration_s for e in res.episodes), "out": [e.success for e in res.episodes]}))
"""


def run_before(a) -> tuple[float, float, list[bool]]:
    """(episodes/h, sim s per wall s, outcomes) of the tree at --before, run as it was."""
    import json
    import subprocess
    import tempfile
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory(prefix="atomvla_before_") as tmp:
        archive = subprocess.run(["git", "-C", str(repo), "archive", a.before], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", tmp], input=archive.stdout, check=True)
        src = str(Path(tmp) / "atomvla_core")
        env = dict(os.environ, PYTHONPATH=src + os.pathsep + os.environ.get("PYTHONPATH", ""))
        args = [src, str(a.episodes), str(a.seed), str(a.delay), str(a.max_duration)]
        out = subprocess.run(
            [sys.executable, "-c", _BEFORE_CHILD, *args], env=env, capture_output=True, text=True, check=False
        )
        if out.returncode != 0:
            raise SystemExit(f"--before {a.before}: the old tree's eval failed:\n{out.stderr[-2000:]}")
        r = json.loads(out.stdout.strip().splitlines()[-1])
    return 3600.0 * a.episodes / r["wall"], r["sim"] / r["wall"], r["out"]


if __name__ == "__main__":
    main()

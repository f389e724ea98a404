"""LIBERO episodes per hour on this machine's CPU: the published clients' loop (both cameras rendered
on every step) against the harness's (rendered only for the steps whose observation the policy
is given), the same policy, task, init states and protocol, in one run; where an episode's time
goes (reset, env steps, policy). Runs in LIBERO's interpreter:

    PYTHONPATH=atomvla_core .venv/libero/bin/python benchmarks/libero_throughput.py [--episodes 2] [--suite libero_spatial]

The policy is libero.policies.SweepPolicy: a deterministic sweep that asks for images at every
re-plan (every 4 steps) and never succeeds, so every episode runs the suite's full step budget (spatial: 220 steps + 10 settling
steps): the worst case, and the same length in both loops. The policy's own time is ~0 here;
with a model add its inference time per request (55 requests per spatial episode). Prints, does
not assert. No training runs beside it unless said.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from pathlib import Path


sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "atomvla_core"))
os.environ.setdefault("MUJOCO_GL", "egl")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=2, help="per loop (init states 0..N-1 of task 0)")
    ap.add_argument("--suite", default="libero_spatial")
    ap.add_argument("--quick", action="store_true", help="1 episode of 20 steps per loop")
    a = ap.parse_args()
    from libero.libero import benchmark

    from atomvla_core.libero.harness import make_env, run_episode
    from atomvla_core.libero.policies import SweepPolicy
    from atomvla_core.libero.protocol import max_steps

    steps = 20 if a.quick else max_steps(a.suite)
    n = 1 if a.quick else a.episodes
    suite = benchmark.get_benchmark_dict()[a.suite]()
    print(
        f"libero throughput: {a.suite} task 0, {n} episode(s) per loop of {steps} policy steps (+10 settling), "
        f"re-plan every 4, 256x256 cameras; {os.cpu_count()} CPUs; no training ran beside it unless said"
    )
    rows = {}
    for name, every in (("every step (published clients)", True), ("consumed steps only (harness)", False)):
        env = make_env(suite.get_task(0))
        walls, parts = [], []
        try:
            for i in range(n):
                r = run_episode(
                    env,
                    suite.get_task_init_states(0)[i],
                    SweepPolicy(),
                    steps,
                    4,
                    224,
                    render_every_step=every,
                    prompt="x",
                )
                walls.append(r["wall_s"])
                parts.append(r)
        finally:
            env.close()
        wall = statistics.median(walls)
        env_s = statistics.median(p["env_s"] for p in parts)
        pol = statistics.median(p["policy_s"] for p in parts)
        rendered = parts[0]["render_steps"]
        rows[name] = 3600.0 / wall
        print(
            f"  {name:<32} {3600.0 / wall:7.1f} episodes/h  episode {wall:6.1f} s = env steps {env_s:6.1f} s "
            f"({rendered} of {steps + 10} rendered, {1e3 * env_s / (steps + 10):5.1f} ms/step) + policy {pol:5.2f} s "
            f"+ reset and the rest {wall - env_s - pol:5.1f} s"
        )
    (before, after) = rows.values()
    print(
        f"  ratio: {after / before:.2f}x episodes per hour (the policy sees the same pixels: tests/integration/test_libero_env.py)"
    )


if __name__ == "__main__":
    main()

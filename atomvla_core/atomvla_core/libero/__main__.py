"""The LIBERO harness's own command line, for .venv/libero's interpreter (`atomvla eval libero`
runs it; run it by hand to evaluate a server on another host):

    .venv/libero/bin/python -m atomvla_core.libero --suite libero_spatial --server ws://127.0.0.1:8000 --out DIR
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from .protocol import (
    DEFAULT_IMAGE_SIZE,
    DEFAULT_REPLAN,
    ENV_SEED,
    PROMPT_SOURCES,
    WAIT_STEPS,
    ProtocolError,
    max_steps,
    prompt_source,
)


def parse_tasks(text: str | None) -> list[int] | None:
    if not text:
        return None
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ProtocolError(f"--tasks: expected comma-separated task indices like 0,3, got {text!r}") from None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m atomvla_core.libero", description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--suite",
        required=True,
        help="libero_spatial | libero_object | libero_goal | libero_10 | libero_90 | a PRO suite (e.g. libero_spatial_lan)",
    )
    ap.add_argument("--tasks", default=None, help="comma-separated task indices (default: all)")
    ap.add_argument("--trials", type=int, default=50, help="episodes per task, from init states 0..N-1 (default 50)")
    who = ap.add_mutually_exclusive_group(required=True)
    who.add_argument("--server", help="ws://HOST:PORT of a policy speaking openpi's protocol")
    who.add_argument(
        "--policy",
        choices=("expert",),
        help="expert: the scripted pick-and-place expert (libero/expert.py), from the sim's state",
    )
    ap.add_argument(
        "--replan", type=int, default=DEFAULT_REPLAN, help="actions executed per answered chunk (default 4)"
    )
    ap.add_argument(
        "--image-size", type=int, default=None, help="square input size (default: the server's metadata, else 224)"
    )
    ap.add_argument("--max-steps", type=int, default=None, help="policy steps per episode (default: the suite's)")
    ap.add_argument(
        "--render-every-step",
        action="store_true",
        help="render both cameras on every step, as the published clients do (slower; the same observations)",
    )
    ap.add_argument("--videos", type=int, default=2, help="episodes recorded as MP4 (default 2)")
    ap.add_argument(
        "--prompt",
        default="auto",
        choices=PROMPT_SOURCES,
        help="the instruction's wording: task (task.language, openpi's), env (the BDDL's), auto (env for the PRO _lan/_task suites, else task)",
    )
    ap.add_argument(
        "--shard",
        default="0/1",
        help="K/N: run every N-th episode not yet done, from the K-th (N processes side by side; default 0/1)",
    )
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    from .harness import HarnessConfig, run_suite
    from .policies import ServerPolicy

    try:
        if a.replan < 1 or a.trials < 1:
            raise ProtocolError("--replan and --trials must be >= 1")
        try:
            shard = tuple(int(x) for x in a.shard.split("/"))
        except ValueError:
            shard = ()
        if len(shard) != 2 or not 0 <= shard[0] < shard[1]:
            raise ProtocolError(f"--shard: expected K/N with 0 <= K < N, got {a.shard!r}")
        budget = a.max_steps or max_steps(a.suite)
        if a.policy == "expert":
            from .expert import LiberoExpert

            policy: Any = LiberoExpert()
            size = a.image_size or DEFAULT_IMAGE_SIZE
            replan = 1  # closed loop on the sim state: one action per step
        else:
            policy = ServerPolicy(a.server)
            size = a.image_size or policy.image_size or DEFAULT_IMAGE_SIZE
            replan = a.replan
        cfg = HarnessConfig(
            suite=a.suite,
            tasks=parse_tasks(a.tasks),
            trials=a.trials,
            replan=replan,
            image_size=size,
            render_every_step=a.render_every_step,
            videos=a.videos,
            max_steps=budget,
            prompt=a.prompt,
            shard=(shard[0], shard[1]),
        )
        a.out.mkdir(parents=True, exist_ok=True)
        run = {
            "suite": a.suite,
            "tasks": cfg.tasks,
            "trials": a.trials,
            "server": a.server or "",
            "policy": a.policy or "server",
            "server_metadata": {
                k: v for k, v in getattr(policy, "metadata", {}).items() if isinstance(v, (str, int, float, list, bool))
            },
            "protocol": {
                "env_seed": ENV_SEED,
                "wait_steps": WAIT_STEPS,
                "max_steps": budget,
                "replan": replan,
                "image_size": size,
                "camera_resolution": 256,
                "render_every_step": a.render_every_step,
                "prompt": prompt_source(a.suite, a.prompt),
            },
        }
        if shard[0] == 0:  # every shard would write the same
            (a.out / "run.json").write_text(json.dumps(run, indent=1) + "\n")
        run_suite(cfg, policy, a.out, progress=not a.no_progress)
    except ProtocolError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

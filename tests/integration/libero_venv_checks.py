"""Checks that need LIBERO's interpreter (.venv/libero); test_libero_env.py runs this file there and
reads the JSON it prints. Not a test module itself (pytest runs in the main interpreter)."""

from __future__ import annotations

import json
import os
import sys

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")


def resize_matches_openpi() -> bool:
    from openpi_client import image_tools

    from atomvla_core.libero.protocol import resize_with_pad

    rng = np.random.default_rng(0)
    for shape, size in (((256, 256, 3), 224), ((180, 320, 3), 224), ((300, 200, 3), 96)):
        img = rng.integers(0, 256, shape, dtype=np.uint8)
        if not np.array_equal(resize_with_pad(img, size, size), image_tools.resize_with_pad(img, size, size)):
            return False
    return True


def episodes() -> dict:
    """One task, one init state, 24 policy steps: consumed-only rendering against every-step."""
    from libero.libero import benchmark

    from atomvla_core.libero.harness import make_env, run_episode
    from atomvla_core.libero.policies import SweepPolicy

    suite = benchmark.get_benchmark_dict()["libero_spatial"]()
    init = suite.get_task_init_states(0)[0]
    runs = {}
    # A fresh env for each: LIBERO's renders of the same state differ from one episode of an env to
    # the next (materials after its hard reset), so only first episodes compare pixel for pixel.
    for mode in ("consumed", "every"):
        env = make_env(suite.get_task(0))
        try:
            pol, seen = SweepPolicy(), []
            r = run_episode(env, init, pol, 24, 4, 224, render_every_step=(mode == "every"), consumed=seen, prompt="p")
            eef = [s["observation/state"][:3] for s in seen]
            runs[mode] = dict(
                r,
                requests=len(seen),
                eef_moved=float(np.linalg.norm(eef[-1] - eef[0])),
                images=[s["observation/image"] for s in seen] + [s["observation/wrist_image"] for s in seen],
                states=[s["observation/state"] for s in seen],
            )
        finally:
            env.close()
    a, b = runs["consumed"], runs["every"]
    same_images = len(a["images"]) == len(b["images"]) and all(
        np.array_equal(x, y) for x, y in zip(a["images"], b["images"], strict=True)
    )
    same_states = len(a["states"]) == len(b["states"]) and all(
        np.array_equal(x, y) for x, y in zip(a["states"], b["states"], strict=True)
    )
    distinct = len({x.tobytes() for x in a["images"][: a["requests"]]})
    strip = ("images", "states")
    return {
        "same_images": same_images,
        "same_states": same_states,
        "distinct_agentview_images": distinct,
        "consumed": {k: v for k, v in a.items() if k not in strip},
        "every": {k: v for k, v in b.items() if k not in strip},
    }


if __name__ == "__main__":
    out = {"resize_matches_openpi": resize_matches_openpi()}
    if "--episodes" in sys.argv:
        out.update(episodes())
    print("RESULT " + json.dumps(out))

"""The committed demo checkpoint on held-out layouts (seeds >= 1000), closed loop in the sim.

Issue 12's bar is >= 80 % over 50 held-out seeds; this test checks a small slice of it (>= 7/10,
the issue's example) so the suite notices when the checkpoint stops doing the task. The episode
set is deterministic (fixed inference delay, flow noise seeded per episode), so the count is too
(up to the float round-off of the batched inference: 5 episodes at a time, as `eval sim --envs 5`).
The 50-seed figures are in docs/results.md.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from atomvla_core.eval.policies import load_checkpoint
from atomvla_core.paths import demo_checkpoint as default_checkpoint
from atomvla_core.eval.sim_eval import SimEvalConfig, evaluate_in_sim

pytestmark = pytest.mark.slow


def test_demo_checkpoint_succeeds_on_held_out_layouts():
    ckpt: Path = default_checkpoint()
    policy = load_checkpoint(ckpt, "cpu", 1)
    result = evaluate_in_sim(
        policy,
        SimEvalConfig(
            episodes=10, seed=1000, camera_size=(320, 180), inference_delay_s=0.05, max_duration_s=25.0, envs=5
        ),
    )
    assert all(e.chunks_accepted > 0 for e in result.episodes)  # the runs exercised the policy
    successes = sum(e.success for e in result.episodes)
    print(f"demo checkpoint: {successes}/10 held-out layouts (seeds 1000-1009) succeeded")
    assert successes >= 7, (
        f"{successes}/10 held-out layouts succeeded; the committed checkpoints reached 8/10 (stage 5) and >= 7/10 (stage 6)"
    )

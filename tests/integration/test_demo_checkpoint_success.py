"""The committed demo checkpoint on held-out layouts (seeds >= 1000), closed loop in the sim.

Issue 12's bar is >= 80 % over 50 held-out seeds; this test checks a small slice of it
(>= 7/10) so the suite notices when the checkpoint starts (or stops) doing the task. Today's
checkpoint does not meet it (its closing note gives the 50-seed figures), so the test is a
*strict* expected failure: it runs every time, and the day the checkpoint passes, `strict` turns
the unexpected pass into a failure that makes someone remove the mark and claim the result.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from atomvla_core.eval.commands import default_checkpoint, load_checkpoint
from atomvla_core.eval.sim_eval import SimEvalConfig, evaluate_in_sim

pytestmark = pytest.mark.slow


class TooFewSuccesses(Exception):
    """The only failure the xfail mark expects: anything else (no chunks, a crash) fails the test."""


@pytest.mark.xfail(
    strict=True,
    raises=TooFewSuccesses,
    reason="issue 12: the demo checkpoint does not yet complete cube_to_bowl on held-out "
    "layouts (see the issue's closing note for the measured rate)",
)
def test_demo_checkpoint_succeeds_on_held_out_layouts():
    ckpt: Path = default_checkpoint()
    policy = load_checkpoint(ckpt, "cpu", 1)
    result = evaluate_in_sim(
        policy,
        SimEvalConfig(episodes=10, seed=1000, camera_size=(320, 180), inference_delay_s=0.05, max_duration_s=25.0),
    )
    assert all(e.chunks_accepted > 0 for e in result.episodes)  # the runs exercised the policy
    successes = sum(e.success for e in result.episodes)
    if successes < 7:
        raise TooFewSuccesses(f"{successes}/10 held-out layouts succeeded")

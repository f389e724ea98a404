"""Evaluation: open-loop metrics on recorded bags, closed-loop success in the sim, reports, replay.

    evaluate_bags, evaluate_bag, BagEvalConfig      bag_eval     `atomvla eval bag`
    evaluate_in_sim, SimEvalConfig                  sim_eval     `atomvla eval sim`
    write_bag_report, write_sim_report              report       metrics.json + index.html + plots/
    PlaybackSchedule, PlaybackConfig                playback     timing of `atomvla bag play` (ROS-free)
    HorizonErrors, BoundaryJumps, wilson_interval   metrics      pure numpy
    EvalInputError                                  errors       user mistakes (one line, no traceback)
Submodules are imported on use (torch/mujoco/matplotlib stay out of `import atomvla_core.eval`).
"""

from __future__ import annotations

import importlib

_WHERE = {
    "evaluate_bags": "bag_eval",
    "evaluate_bag": "bag_eval",
    "BagEvalConfig": "bag_eval",
    "BagEvaluation": "bag_eval",
    "evaluate_in_sim": "sim_eval",
    "SimEvalConfig": "sim_eval",
    "SimEvaluator": "sim_eval",
    "write_bag_report": "report",
    "write_sim_report": "report",
    "PlaybackSchedule": "playback",
    "PlaybackConfig": "playback",
    "HorizonErrors": "metrics",
    "GripperAgreement": "metrics",
    "BoundaryJumps": "metrics",
    "wilson_interval": "metrics",
    "EvalInputError": "errors",
}
__all__ = sorted(_WHERE)


def __getattr__(name: str):
    mod = _WHERE.get(name)
    if mod is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{mod}"), name)

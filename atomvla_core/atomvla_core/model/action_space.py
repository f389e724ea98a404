"""What the action head's chunk means: absolute joint targets, or arm targets relative to s_t.

"absolute" (the original): a_{t:t+N} are joint targets, the same units the robot takes.
"delta": the arm joints are predicted as a_{t+i} - s_t (the grippers stay absolute: their
commands are open/close, not a motion). The runtime adds the measured s_t back, so the chunk the
streamer gets is absolute either way. Why: with noise on the proprioceptive input (against the
"copycat" policy) an absolute target needs the head to know the exact pose it starts from; the
measured demo policy then drifted towards the average pose (its transport moves were 30-60 % of
the demos' in open loop) and put the cube down near where it picked it up. A delta only needs
where to go from here, which the image says.
"""

from __future__ import annotations

from typing import Literal, TypeVar

import numpy as np
import torch

from atomvla_core.robot.spec import ARM_INDICES

ActionMode = Literal["absolute", "delta"]
ACTION_MODES: tuple[str, ...] = ("absolute", "delta")
_ARM = list(ARM_INDICES)

T = TypeVar("T", np.ndarray, torch.Tensor)


def to_model_actions(chunk: T, state: T, mode: str) -> T:
    """Robot-unit chunk (..., N, 14) and s_t (..., 14) -> what the head is trained on."""
    if mode == "absolute":
        return chunk
    out = chunk.clone() if isinstance(chunk, torch.Tensor) else np.array(chunk, dtype=np.float64, copy=True)
    out[..., _ARM] = out[..., _ARM] - state[..., None, _ARM]
    return out


def from_model_actions(chunk: T, state: T, mode: str) -> T:
    """Inverse of to_model_actions: the head's (unnormalised) chunk -> robot-unit joint targets."""
    if mode == "absolute":
        return chunk
    out = chunk.clone() if isinstance(chunk, torch.Tensor) else np.array(chunk, dtype=np.float64, copy=True)
    out[..., _ARM] = out[..., _ARM] + state[..., None, _ARM]
    return out

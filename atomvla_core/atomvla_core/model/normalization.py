"""Per-dimension normalisation of state and action (robot units <-> the units the head works in).

x_norm = (x - offset) / scale. Arm joints: mean/std or the 1st/99th percentiles mapped to -1..1,
fitted on the training data. Grippers always use the fixed vendor range 0..100 -> -1..1, so an
episode set where a gripper never moved still normalises sensibly; unnormalised gripper outputs
are clipped to 0..100. Stored in the checkpoint as normalization.json.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from atomvla_core.robot.spec import ACTION_DIM, GRIPPER_CLOSED, GRIPPER_INDICES, GRIPPER_OPEN

NORMALIZATION_FILE = "normalization.json"
_MIN_SCALE = 1e-3  # a joint that never moved is not blown up by 1/std


def _stats(x: np.ndarray, kind: str) -> tuple[np.ndarray, np.ndarray]:
    if kind == "mean_std":
        offset, scale = x.mean(axis=0), x.std(axis=0)
    elif kind == "quantile":
        lo, hi = np.quantile(x, [0.01, 0.99], axis=0)
        offset, scale = (hi + lo) / 2, (hi - lo) / 2
    else:
        raise ValueError(f"normalization must be 'mean_std' or 'quantile', got {kind!r}")
    offset, scale = offset.astype(np.float64), np.maximum(scale, _MIN_SCALE).astype(np.float64)
    gi = list(GRIPPER_INDICES)
    offset[gi] = (GRIPPER_OPEN + GRIPPER_CLOSED) / 2
    scale[gi] = (GRIPPER_OPEN - GRIPPER_CLOSED) / 2
    return offset, scale


@dataclass(frozen=True)
class Normalizer:
    kind: str
    state_offset: np.ndarray
    state_scale: np.ndarray
    action_offset: np.ndarray
    action_scale: np.ndarray

    @classmethod
    def fit(cls, states: np.ndarray, actions: np.ndarray, kind: str = "mean_std") -> "Normalizer":
        states, actions = np.asarray(states, np.float64), np.asarray(actions, np.float64)
        if states.ndim != 2 or states.shape[1] != ACTION_DIM or actions.shape[1:] != (ACTION_DIM,) or not len(states):
            raise ValueError(f"fit needs (M, {ACTION_DIM}) states and actions, got {states.shape} and {actions.shape}")
        so, ss = _stats(states, kind)
        ao, as_ = _stats(actions, kind)
        return cls(kind, so, ss, ao, as_)

    @classmethod
    def default(cls) -> "Normalizer":
        """No statistics yet: arms pass through, grippers 0..100 -> -1..1 (fresh, untrained policies)."""
        return cls("mean_std", *_default_arrays())

    # -- conversions (numpy or torch in, same kind out)
    def normalize_state(self, x):
        return _apply(x, self.state_offset, self.state_scale, forward=True)

    def normalize_action(self, a):
        return _apply(a, self.action_offset, self.action_scale, forward=True)

    def unnormalize_action(self, a):
        out = _apply(a, self.action_offset, self.action_scale, forward=False)
        gi = list(GRIPPER_INDICES)
        if isinstance(out, torch.Tensor):
            out[..., gi] = out[..., gi].clamp(GRIPPER_CLOSED, GRIPPER_OPEN)
        else:
            out[..., gi] = np.clip(out[..., gi], GRIPPER_CLOSED, GRIPPER_OPEN)
        return out

    # -- persistence (JSON floats round-trip float64 exactly)
    def to_json(self) -> dict:
        return {
            "kind": self.kind,
            "state": {"offset": self.state_offset.tolist(), "scale": self.state_scale.tolist()},
            "action": {"offset": self.action_offset.tolist(), "scale": self.action_scale.tolist()},
            "gripper_indices": list(GRIPPER_INDICES),
        }

    @classmethod
    def from_json(cls, d: dict) -> "Normalizer":
        arr = lambda v: np.asarray(v, dtype=np.float64)  # noqa: E731
        n = cls(
            d["kind"],
            arr(d["state"]["offset"]),
            arr(d["state"]["scale"]),
            arr(d["action"]["offset"]),
            arr(d["action"]["scale"]),
        )
        for name in ("state_offset", "state_scale", "action_offset", "action_scale"):
            if getattr(n, name).shape != (ACTION_DIM,):
                raise ValueError(f"normalization {name}: expected {ACTION_DIM} values, got {getattr(n, name).shape}")
        if np.any(n.state_scale <= 0) or np.any(n.action_scale <= 0):
            raise ValueError("normalization scales must be > 0")
        return n

    def save(self, directory: str | Path) -> None:
        (Path(directory) / NORMALIZATION_FILE).write_text(json.dumps(self.to_json(), indent=1) + "\n")

    @classmethod
    def load(cls, directory: str | Path) -> "Normalizer":
        path = Path(directory) / NORMALIZATION_FILE
        if not path.is_file():
            raise FileNotFoundError(f"{directory}: no {NORMALIZATION_FILE}")
        return cls.from_json(json.loads(path.read_text()))


def _default_arrays() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    offset, scale = np.zeros(ACTION_DIM), np.ones(ACTION_DIM)
    gi = list(GRIPPER_INDICES)
    offset[gi], scale[gi] = (GRIPPER_OPEN + GRIPPER_CLOSED) / 2, (GRIPPER_OPEN - GRIPPER_CLOSED) / 2
    return offset, scale, offset.copy(), scale.copy()


def _apply(x, offset: np.ndarray, scale: np.ndarray, forward: bool):
    if isinstance(x, torch.Tensor):
        o = torch.as_tensor(offset, dtype=x.dtype if x.is_floating_point() else torch.float32, device=x.device)
        s = torch.as_tensor(scale, dtype=o.dtype, device=x.device)
        return (x - o) / s if forward else x * s + o
    x = np.asarray(x, dtype=np.float64)
    return (x - offset) / scale if forward else x * scale + offset

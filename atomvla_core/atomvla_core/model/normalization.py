"""Per-dimension normalisation of state and action (robot units <-> the units the head works in).

x_norm = (x - offset) / scale, per dimension of the embodiment's state and action
(robot/embodiment.py). Free dimensions (the R1 Lite's arm joints, every Panda state): mean/std or
the 1st/99th percentiles mapped to -1..1, fitted on the training data. Dimensions with a fixed
range (the grippers' commands: R1 Lite 0..100, Panda -1..1) map that range to -1..1, so an episode
set where a gripper never moved still normalises sensibly; unnormalised outputs are clipped to it.
Stored in the checkpoint as normalization.json (with its embodiment; files without one are the
R1 Lite's).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from atomvla_core.robot.embodiment import R1_LITE, Embodiment, get_embodiment

NORMALIZATION_FILE = "normalization.json"
_MIN_SCALE = 1e-3  # a joint that never moved is not blown up by 1/std


def _fix(offset: np.ndarray, scale: np.ndarray, fixed: dict[int, tuple[float, float]]) -> None:
    for i, (lo, hi) in fixed.items():
        offset[i], scale[i] = (hi + lo) / 2, (hi - lo) / 2


def _stats(x: np.ndarray, kind: str, fixed: dict[int, tuple[float, float]]) -> tuple[np.ndarray, np.ndarray]:
    if kind == "mean_std":
        offset, scale = x.mean(axis=0), x.std(axis=0)
    elif kind == "quantile":
        lo, hi = np.quantile(x, [0.01, 0.99], axis=0)
        offset, scale = (hi + lo) / 2, (hi - lo) / 2
    else:
        raise ValueError(f"normalization must be 'mean_std' or 'quantile', got {kind!r}")
    offset, scale = offset.astype(np.float64), np.maximum(scale, _MIN_SCALE).astype(np.float64)
    _fix(offset, scale, fixed)
    return offset, scale


@dataclass(frozen=True)
class Normalizer:
    kind: str
    state_offset: np.ndarray
    state_scale: np.ndarray
    action_offset: np.ndarray
    action_scale: np.ndarray
    embodiment: str = R1_LITE.name

    @property
    def spec(self) -> Embodiment:
        return get_embodiment(self.embodiment)

    @classmethod
    def fit(
        cls, states: np.ndarray, actions: np.ndarray, kind: str = "mean_std", embodiment: str = R1_LITE.name
    ) -> "Normalizer":
        e = get_embodiment(embodiment)
        states, actions = np.asarray(states, np.float64), np.asarray(actions, np.float64)
        if (
            states.ndim != 2
            or states.shape[1] != e.state_dim
            or actions.shape[1:] != (e.action_dim,)
            or not len(states)
        ):
            raise ValueError(
                f"fit needs (M, {e.state_dim}) states and (M, {e.action_dim}) actions for {e.name}, "
                f"got {states.shape} and {actions.shape}"
            )
        so, ss = _stats(states, kind, e.fixed_state)
        ao, as_ = _stats(actions, kind, e.fixed_action)
        return cls(kind, so, ss, ao, as_, e.name)

    @classmethod
    def default(cls, embodiment: str = R1_LITE.name) -> "Normalizer":
        """No statistics yet: free dims pass through, fixed ranges -> -1..1 (fresh, untrained policies)."""
        return cls("mean_std", *_default_arrays(get_embodiment(embodiment)), embodiment)

    # -- conversions (numpy or torch in, same kind out)
    def normalize_state(self, x):
        return _apply(x, self.state_offset, self.state_scale, forward=True)

    def normalize_action(self, a):
        return _apply(a, self.action_offset, self.action_scale, forward=True)

    def unnormalize_action(self, a):
        out = _apply(a, self.action_offset, self.action_scale, forward=False)
        for i, (lo, hi) in self.spec.fixed_action.items():
            if isinstance(out, torch.Tensor):
                out[..., i] = out[..., i].clamp(lo, hi)
            else:
                out[..., i] = np.clip(out[..., i], lo, hi)
        return out

    # -- persistence (JSON floats round-trip float64 exactly)
    def to_json(self) -> dict:
        return {
            "kind": self.kind,
            "state": {"offset": self.state_offset.tolist(), "scale": self.state_scale.tolist()},
            "action": {"offset": self.action_offset.tolist(), "scale": self.action_scale.tolist()},
            "embodiment": self.embodiment,
            "fixed_action": {str(i): list(r) for i, r in self.spec.fixed_action.items()},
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
            str(d.get("embodiment", R1_LITE.name)),
        )
        e = n.spec
        for name, dim in (("state_offset", e.state_dim), ("state_scale", e.state_dim)) + (
            ("action_offset", e.action_dim),
            ("action_scale", e.action_dim),
        ):
            if getattr(n, name).shape != (dim,):
                raise ValueError(
                    f"normalization {name}: expected {dim} values for {e.name}, got {getattr(n, name).shape}"
                )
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


def _default_arrays(e: Embodiment) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    so, ss = np.zeros(e.state_dim), np.ones(e.state_dim)
    ao, as_ = np.zeros(e.action_dim), np.ones(e.action_dim)
    _fix(so, ss, e.fixed_state)
    _fix(ao, as_, e.fixed_action)
    return so, ss, ao, as_


def _apply(x, offset: np.ndarray, scale: np.ndarray, forward: bool):
    if isinstance(x, torch.Tensor):
        o = torch.as_tensor(offset, dtype=x.dtype if x.is_floating_point() else torch.float32, device=x.device)
        s = torch.as_tensor(scale, dtype=o.dtype, device=x.device)
        return (x - o) / s if forward else x * s + o
    x = np.asarray(x, dtype=np.float64)
    return (x - offset) / scale if forward else x * scale + offset

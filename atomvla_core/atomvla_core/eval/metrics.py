"""Evaluation metrics, pure numpy: chunk errors against horizon step, gripper agreement, smoothness
at chunk boundaries, subtask timeline agreement, latency statistics, Wilson intervals.

Conventions: a chunk is (N, 14) in the JOINT_NAMES order (arm rad, grippers 0..100); step i of the
chunk predicted at frame t is compared with the recorded command of frame t + i. Steps past the end
of the recording have no target and are left out (`valid` masks), never padded.
Accumulators keep sums, so metrics of several bags merge exactly (`merge`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from atomvla_core.robot import ARM_INDICES, GRIPPER_INDICES, JOINT_NAMES

ARM = np.asarray(ARM_INDICES)
GRIPPERS = np.asarray(GRIPPER_INDICES)
Z95 = 1.959963984540054  # two-sided 95 % normal quantile


def _finite_or_none(x: float) -> float | None:
    return float(x) if x is not None and np.isfinite(x) else None


def _list(a: np.ndarray) -> list:
    """JSON-safe nested list (NaN -> None)."""
    return [_list(v) if isinstance(v, np.ndarray) and v.ndim else _finite_or_none(v) for v in a]


@dataclass
class HorizonErrors:
    """|predicted - recorded| per horizon step and joint, accumulated over chunks."""

    horizon: int
    abs_sum: np.ndarray = field(init=False)
    sq_sum: np.ndarray = field(init=False)
    count: np.ndarray = field(init=False)  # (N,) chunks with a target at step i

    def __post_init__(self) -> None:
        self.abs_sum = np.zeros((self.horizon, len(JOINT_NAMES)))
        self.sq_sum = np.zeros((self.horizon, len(JOINT_NAMES)))
        self.count = np.zeros(self.horizon, dtype=np.int64)

    def add(self, pred: np.ndarray, target: np.ndarray, valid: np.ndarray) -> None:
        """pred, target (N, 14); valid (N,) bool: step i has a recorded target."""
        err = np.where(valid[:, None], np.asarray(pred, float) - np.asarray(target, float), 0.0)
        self.abs_sum += np.abs(err)
        self.sq_sum += err**2
        self.count += valid.astype(np.int64)

    def merge(self, other: "HorizonErrors") -> None:
        if other.horizon != self.horizon:
            raise ValueError(f"cannot merge horizon {other.horizon} into {self.horizon}")
        self.abs_sum += other.abs_sum
        self.sq_sum += other.sq_sum
        self.count += other.count

    def mae(self) -> np.ndarray:
        """(N, 14); NaN where no chunk had a target at that step."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.abs_sum / self.count[:, None]

    def rmse(self) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.sqrt(self.sq_sum / self.count[:, None])

    def summary(self) -> dict:
        n = int(self.count.sum())
        with np.errstate(invalid="ignore", divide="ignore"):
            joint_mae = self.abs_sum.sum(0) / n if n else np.full(len(JOINT_NAMES), np.nan)
            joint_rmse = np.sqrt(self.sq_sum.sum(0) / n) if n else np.full(len(JOINT_NAMES), np.nan)
            arm_mae = self.abs_sum[:, ARM].sum() / (n * len(ARM)) if n else np.nan
            arm_rmse = math.sqrt(self.sq_sum[:, ARM].sum() / (n * len(ARM))) if n else np.nan
            grip_mae = self.abs_sum[:, GRIPPERS].sum() / (n * len(GRIPPERS)) if n else np.nan
            grip_rmse = math.sqrt(self.sq_sum[:, GRIPPERS].sum() / (n * len(GRIPPERS))) if n else np.nan
        mae, rmse = self.mae(), self.rmse()
        return {
            "horizon": self.horizon,
            "targets_per_step": self.count.tolist(),
            "arm_mae_rad": _finite_or_none(arm_mae),
            "arm_rmse_rad": _finite_or_none(arm_rmse),
            "gripper_mae": _finite_or_none(grip_mae),
            "gripper_rmse": _finite_or_none(grip_rmse),
            "arm_mae_rad_per_step": _list(np.nanmean(mae[:, ARM], axis=1) if n else np.full(self.horizon, np.nan)),
            "arm_rmse_rad_per_step": _list(
                np.sqrt(np.nanmean(rmse[:, ARM] ** 2, axis=1)) if n else np.full(self.horizon, np.nan)
            ),
            "gripper_mae_per_step": _list(np.nanmean(mae[:, GRIPPERS], axis=1) if n else np.full(self.horizon, np.nan)),
            "per_joint": {
                name: {"mae": _finite_or_none(joint_mae[j]), "rmse": _finite_or_none(joint_rmse[j])}
                for j, name in enumerate(JOINT_NAMES)
            },
            "mae_per_step_joint": _list(mae),
            "rmse_per_step_joint": _list(rmse),
        }


def gripper_open(values: np.ndarray, threshold: float) -> np.ndarray:
    """Gripper 0..100 -> open (True) at or above `threshold`."""
    return np.asarray(values) >= threshold


@dataclass
class GripperAgreement:
    """Fraction of (chunk step, gripper) pairs where predicted and recorded open/closed agree."""

    horizon: int
    threshold: float = 50.0
    agree: np.ndarray = field(init=False)  # (N, 2) left, right
    total: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.agree = np.zeros((self.horizon, 2), dtype=np.int64)
        self.total = np.zeros((self.horizon, 2), dtype=np.int64)

    def add(self, pred: np.ndarray, target: np.ndarray, valid: np.ndarray) -> None:
        same = gripper_open(pred[:, GRIPPERS], self.threshold) == gripper_open(target[:, GRIPPERS], self.threshold)
        v = valid[:, None].astype(np.int64)
        self.agree += same.astype(np.int64) * v
        self.total += np.repeat(v, 2, axis=1)

    def merge(self, other: "GripperAgreement") -> None:
        self.agree += other.agree
        self.total += other.total

    def summary(self) -> dict:
        def frac(a, t):
            return float(a) / float(t) if t else None

        return {
            "threshold": self.threshold,
            "overall": frac(self.agree.sum(), self.total.sum()),
            "left": frac(self.agree[:, 0].sum(), self.total[:, 0].sum()),
            "right": frac(self.agree[:, 1].sum(), self.total[:, 1].sum()),
            "per_step": [frac(self.agree[i].sum(), self.total[i].sum()) for i in range(self.horizon)],
            "pairs": int(self.total.sum()),
        }


@dataclass
class BoundaryJumps:
    """Consecutive chunks k, k+1 predicted s frames apart (s = their start-frame difference).

    boundary jump: |c_{k+1}[0] - c_k[s]|: at the switch the robot leaves chunk k at its step s
        (or at its last step when s >= N) and continues from the new chunk's first step.
    overlap: mean over the steps both chunks cover of |c_{k+1}[i] - c_k[i + s]| (only s < N).
    within-chunk step: |c[i+1] - c[i]|, the chunk's own step size, for scale.
    All (pairs, 14); merge() concatenates.
    """

    jumps: list[np.ndarray] = field(default_factory=list)
    overlaps: list[np.ndarray] = field(default_factory=list)
    within: list[np.ndarray] = field(default_factory=list)

    def add_sequence(self, chunks: np.ndarray, start_frames: Sequence[int]) -> None:
        """Chunks (K, N, 14) of one recording in time order with their start frames."""
        chunks = np.asarray(chunks, float)
        if len(chunks) == 0:
            return
        N = chunks.shape[1]
        if N > 1:
            self.within.append(np.abs(np.diff(chunks, axis=1)).reshape(-1, chunks.shape[2]))
        for k in range(len(chunks) - 1):
            s = int(start_frames[k + 1]) - int(start_frames[k])
            if s <= 0:
                raise ValueError(f"start frames must increase, got {start_frames[k]} then {start_frames[k + 1]}")
            old, new = chunks[k], chunks[k + 1]
            self.jumps.append(np.abs(new[0] - old[min(s, N - 1)])[None])
            if s < N:
                self.overlaps.append(np.abs(new[: N - s] - old[s:]).mean(axis=0)[None])

    def merge(self, other: "BoundaryJumps") -> None:
        self.jumps += other.jumps
        self.overlaps += other.overlaps
        self.within += other.within

    @staticmethod
    def _stack(parts: list[np.ndarray]) -> np.ndarray:
        return np.concatenate(parts) if parts else np.zeros((0, len(JOINT_NAMES)))

    def summary(self) -> dict:
        J, O, W = self._stack(self.jumps), self._stack(self.overlaps), self._stack(self.within)

        def stats(x: np.ndarray) -> dict:
            if x.size == 0:
                return {"mean": None, "p90": None, "max": None}
            return {"mean": float(x.mean()), "p90": float(np.quantile(x, 0.9)), "max": float(x.max())}

        arm_jump_max = J[:, ARM].max(axis=1) if len(J) else np.zeros(0)  # worst arm joint per boundary
        within_arm = float(W[:, ARM].mean()) if len(W) else None
        jump_arm = float(J[:, ARM].mean()) if len(J) else None
        return {
            "boundaries": int(len(J)),
            "arm_jump_rad": stats(J[:, ARM]),
            "arm_jump_worst_joint_rad": stats(arm_jump_max),
            "gripper_jump": stats(J[:, GRIPPERS]),
            "arm_overlap_discrepancy_rad": stats(O[:, ARM]),
            "gripper_overlap_discrepancy": stats(O[:, GRIPPERS]),
            "arm_within_chunk_step_rad": stats(W[:, ARM]),
            # ~1: switching chunks is as smooth as following one; >> 1: visible jerks at switches
            "arm_jump_to_step_ratio": (jump_arm / within_arm) if (jump_arm is not None and within_arm) else None,
            "per_joint_mean_jump": {n: (float(J[:, j].mean()) if len(J) else None) for j, n in enumerate(JOINT_NAMES)},
        }


def latency_summary(latencies_s: Sequence[float], warmup: Sequence[float] = (), bins: int = 20) -> dict:
    """p50/p90/mean/max in ms and a histogram; warm-up calls are reported apart, not mixed in."""
    a = np.asarray(latencies_s, float) * 1e3
    out: dict = {"count": int(a.size), "warmup_ms": [float(w * 1e3) for w in warmup]}
    if a.size == 0:
        out.update(
            {
                "p50_ms": None,
                "p90_ms": None,
                "mean_ms": None,
                "max_ms": None,
                "histogram": {"edges_ms": [], "counts": []},
            }
        )
        return out
    counts, edges = np.histogram(a, bins=min(bins, max(1, a.size)))
    out.update(
        {
            "p50_ms": float(np.quantile(a, 0.5)),
            "p90_ms": float(np.quantile(a, 0.9)),
            "mean_ms": float(a.mean()),
            "max_ms": float(a.max()),
            "histogram": {"edges_ms": edges.tolist(), "counts": counts.tolist()},
        }
    )
    return out


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (sound at 0/n and n/n, unlike the normal one)."""
    if n <= 0:
        return (0.0, 1.0)
    if not 0 <= successes <= n:
        raise ValueError(f"successes={successes} must be within 0..n={n}")
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / denom
    lo = 0.0 if successes == 0 else max(0.0, centre - half)  # exact ends (no rounding residue)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return (lo, hi)


def subtask_agreement(annotated: np.ndarray, monitor: np.ndarray, fps: float) -> dict:
    """Per-frame subtask indices (-1 = none) -> frame agreement and the monitor's delay per boundary.

    For each annotated boundary (first frame of subtask j > 0) the offset is (first frame the
    monitor is at index >= j) - boundary, in seconds: positive = the monitor advanced late;
    None = it never got there.
    """
    annotated = np.asarray(annotated)
    monitor = np.asarray(monitor)
    if annotated.shape != monitor.shape:
        raise ValueError(f"timelines differ in length: {annotated.shape} vs {monitor.shape}")
    covered = annotated >= 0
    agree = float(np.mean(annotated[covered] == monitor[covered])) if covered.any() else None
    boundaries = []
    for j in range(1, int(annotated.max(initial=-1)) + 1):
        b = np.flatnonzero(annotated == j)
        if not b.size:
            continue
        reached = np.flatnonzero(monitor >= j)
        offset = (int(reached[0]) - int(b[0])) / fps if reached.size else None
        boundaries.append({"subtask": j, "annotated_s": int(b[0]) / fps, "offset_s": offset})
    offsets = [abs(b["offset_s"]) for b in boundaries if b["offset_s"] is not None]
    return {
        "frame_agreement": agree,
        "frames": int(covered.sum()),
        "boundaries": boundaries,
        "missed_boundaries": sum(1 for b in boundaries if b["offset_s"] is None),
        "mean_abs_offset_s": float(np.mean(offsets)) if offsets else None,
    }

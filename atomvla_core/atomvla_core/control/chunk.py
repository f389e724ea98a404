"""Action chunks: N time-stamped 14-D targets, and the time-indexed reference the streamer follows."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from atomvla_core.robot import JOINT_NAMES


def trajectory_arrays(msg: Any) -> tuple[np.ndarray, float, np.ndarray, list[str]]:
    """A trajectory_msgs/JointTrajectory (rclpy's, or one decoded from an MCAP) -> (positions N x J,
    header stamp s, times_from_start N, joint names). Ragged rows are padded with NaN; nothing is
    validated here (SafetyEnvelope decides what is acceptable)."""
    names = list(msg.joint_names)
    rows = [list(p.positions) for p in msg.points]
    width = max((len(r) for r in rows), default=len(names))
    pos = np.full((len(rows), width), np.nan)
    for i, r in enumerate(rows):
        pos[i, : len(r)] = r
    tfs = np.array([p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in msg.points], dtype=float)
    stamp = float(msg.header.stamp.sec) + float(msg.header.stamp.nanosec) * 1e-9
    return pos, stamp, tfs, names


@dataclass(frozen=True)
class ActionChunk:
    """A chunk as it arrives (unvalidated): row i is the target for `stamp + times_from_start[i]`.

    `stamp` is the time of the observation the chunk was computed from (= time of step 0).
    Nothing is checked here; SafetyEnvelope.validate decides what is acceptable.
    """

    positions: np.ndarray  # N x J
    stamp: float  # s, same clock as the streamer's `now`
    times_from_start: np.ndarray  # N, s
    joint_names: tuple[str, ...] = JOINT_NAMES

    @classmethod
    def uniform(
        cls, positions: np.ndarray, stamp: float, dt: float, joint_names: tuple[str, ...] = JOINT_NAMES
    ) -> ActionChunk:
        """Steps every `dt` seconds from `stamp` (what the policy emits)."""
        pos = np.asarray(positions, dtype=float)
        n = pos.shape[0] if pos.ndim >= 1 else 0
        return cls(pos, float(stamp), np.arange(n) * float(dt), tuple(joint_names))

    @classmethod
    def from_arrays(
        cls, positions: np.ndarray, stamp: float, times_from_start: np.ndarray, joint_names: list[str] | tuple[str, ...]
    ) -> ActionChunk:
        """From trajectory_arrays' output."""
        return cls(
            np.asarray(positions, dtype=float),
            float(stamp),
            np.asarray(times_from_start, dtype=float),
            tuple(joint_names),
        )

    @property
    def end_time(self) -> float:
        return self.stamp + float(self.times_from_start[-1])


class ChunkReference:
    """A validated chunk as a piecewise-linear function of absolute time.

    Before the first step it is the first target, after the last one the last target (both at
    rest); in between the linear interpolation and the segment's finite-difference velocity.
    The envelope checks chunks against it; the streamer follows reference.SmoothReference built
    from it (a least-squares cubic for the arm, which unlike an interpolating spline does not
    amplify the step-to-step noise of real policy output, and a coast past the last step).
    """

    def __init__(self, positions: np.ndarray, times: np.ndarray, stamp: float) -> None:
        self.positions = np.array(positions, dtype=float)  # N x 14, already inside the envelope
        self.times = np.array(times, dtype=float)  # absolute, strictly increasing
        self.stamp = float(stamp)
        if len(self.times) > 1:
            self.segment_velocity = np.diff(self.positions, axis=0) / np.diff(self.times)[:, None]
        else:
            self.segment_velocity = np.zeros((0, self.positions.shape[1]))

    @property
    def end_time(self) -> float:
        return float(self.times[-1])

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(position, velocity) of the reference at absolute time t."""
        times, q = self.times, self.positions
        if t <= times[0]:
            return q[0].copy(), np.zeros(q.shape[1])
        if t >= times[-1]:
            return q[-1].copy(), np.zeros(q.shape[1])
        i = int(np.searchsorted(times, t, side="right")) - 1
        frac = (t - times[i]) / (times[i + 1] - times[i])
        return q[i] + frac * (q[i + 1] - q[i]), self.segment_velocity[i].copy()

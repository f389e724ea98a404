"""What the policy node feeds the model: the newest complete camera set + the current state.

camera_node publishes each synchronised set as one image per camera with one shared stamp;
images of one set arrive separately, so a set counts only when every camera has delivered that
stamp. `snapshot(now)` returns the newest complete set with the latest state, instruction and
subtask, or the reason why there is nothing usable (no frames yet, frames too old, no state,
no instruction) so the node can report it. Times are passed in (seconds).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from atomvla_core.robot import ACTION_DIM


@dataclass(frozen=True)
class Observation:
    stamp: float  # camera set stamp = the observation time the chunk is stamped with
    images: dict[str, np.ndarray]
    state: np.ndarray  # (14,)
    instruction: str
    subtask: str


class ObservationBuffer:
    def __init__(
        self, cameras: tuple[str, ...], max_frame_age: float = 0.5, max_state_age: float = 0.2, keep_sets: int = 4
    ) -> None:
        if not cameras:
            raise ValueError("at least one camera is needed")
        self.cameras = tuple(cameras)
        self.max_frame_age = max_frame_age
        self.max_state_age = max_state_age
        self._sets: OrderedDict[float, dict[str, np.ndarray]] = OrderedDict()
        self._keep = keep_sets
        self._complete: tuple[float, dict[str, np.ndarray]] | None = None
        self._state: np.ndarray | None = None
        self._state_time = float("-inf")
        self.instruction = ""
        self.subtask = ""
        self._not_before = float("-inf")

    def clear(self, not_before: float) -> None:
        """Forget everything (a new episode): frames, state, instruction, subtask. Frames stamped
        before `not_before` are ignored from now on: sets rendered before the reset may still be
        in transit and would show the policy the previous episode's scene."""
        self._sets.clear()
        self._complete = None
        self._state, self._state_time = None, float("-inf")
        self.instruction = self.subtask = ""
        self._not_before = float(not_before)

    def add_image(self, camera: str, stamp: float, image: np.ndarray) -> None:
        if camera not in self.cameras:
            raise KeyError(f"unknown camera {camera!r}; expected one of {self.cameras}")
        if stamp < self._not_before:
            return
        s = self._sets.setdefault(stamp, {})
        s[camera] = image
        if len(s) == len(self.cameras) and (self._complete is None or stamp > self._complete[0]):
            self._complete = (stamp, dict(s))
        while len(self._sets) > self._keep:
            self._sets.popitem(last=False)

    @property
    def newest_stamp(self) -> float | None:
        """Stamp of the newest complete camera set (None: none yet)."""
        return None if self._complete is None else self._complete[0]

    def set_state(self, state: np.ndarray, now: float) -> None:
        state = np.asarray(state, dtype=float)
        if state.shape != (ACTION_DIM,) or not np.all(np.isfinite(state)):
            raise ValueError(f"state must be 14 finite values, got shape {state.shape}")
        self._state, self._state_time = state.copy(), now

    def snapshot(self, now: float, newer_than: float | None = None) -> Observation | str:
        """The newest usable observation, or why there is none. newer_than: the stamp of the last
        observation used; the same frames again would only give the same chunk, later."""
        if not self.instruction:
            return "waiting for an instruction on /atomvla/instruction"
        if self._complete is None:
            return "waiting for a complete camera set"
        stamp, images = self._complete
        if newer_than is not None and stamp <= newer_than:
            return "waiting for a camera set newer than the last one used"
        if now - stamp > self.max_frame_age:
            return f"newest camera set is stale ({now - stamp:.2f} s > {self.max_frame_age} s)"
        if self._state is None or now - self._state_time > self.max_state_age:
            return "no recent joint feedback"
        return Observation(stamp, images, self._state.copy(), self.instruction, self.subtask)

"""The in-memory episode every stage exchanges: extraction, datasets, SFT, world model, eval.

Frame-level and already at the policy rate: frame t holds the synchronised camera images, the
proprioceptive state s_t and the commanded action a_t, in the layout of the episode's embodiment
(robot/embodiment.py): for the R1 Lite the 14-D order of atomvla_core.robot.JOINT_NAMES (arm
radians, gripper 0..100), for LIBERO's Panda the 8-D EEF state and 7-D OSC_POSE action.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from atomvla_core.robot.embodiment import R1_LITE, get_embodiment
from atomvla_core.subtasks.schema import Subtask

CAMERA_NAMES = ("head", "wrist_left", "wrist_right")


@dataclass
class Episode:
    instruction: str
    fps: float
    timestamps: np.ndarray  # (T,) seconds since the episode start
    state: np.ndarray  # (T, state_dim) measured state (R1 Lite: 14 joints)
    action: np.ndarray  # (T, action_dim) commanded action (R1 Lite: 14 joint targets)
    images: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (T, H, W, 3) uint8
    subtasks: list[Subtask] = field(default_factory=list)
    success: bool | None = None
    meta: dict = field(default_factory=dict)
    embodiment: str = R1_LITE.name

    def __post_init__(self) -> None:
        T = len(self.timestamps)
        e = get_embodiment(self.embodiment)
        if self.state.shape != (T, e.state_dim) or self.action.shape != (T, e.action_dim):
            raise ValueError(
                f"episode arrays disagree: {T} timestamps, state {self.state.shape}, action {self.action.shape} "
                f"({e.name} has {e.state_dim}-D state and {e.action_dim}-D actions)"
            )
        for name, img in self.images.items():
            if img.ndim != 4 or img.shape[0] != T or img.shape[3] != 3 or img.dtype != np.uint8:
                raise ValueError(f"camera {name!r}: expected ({T}, H, W, 3) uint8, got {img.shape} {img.dtype}")

    def __len__(self) -> int:
        return len(self.timestamps)

    def subtask_index(self, t: int) -> int:
        """Index of the subtask that covers frame t (-1 when the episode is not annotated)."""
        for i, s in enumerate(self.subtasks):
            if s.start_frame <= t <= s.end_frame:
                return i
        return -1

    def subtask_at(self, t: int) -> str:
        i = self.subtask_index(t)
        return self.subtasks[i].instruction if i >= 0 else ""

    def action_chunk(self, t: int, horizon: int) -> np.ndarray:
        """a_{t:t+N}; past the end the last action repeats (the robot holds)."""
        idx = np.minimum(np.arange(t, t + horizon), len(self) - 1)
        return self.action[idx]

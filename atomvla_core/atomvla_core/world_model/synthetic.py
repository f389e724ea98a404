"""Synthetic episodes whose images are a function of the robot state, for world-model tests.

The world model has to learn how actions change what the cameras see, so the pixels must carry
the state: every camera draws one coloured Gaussian blob per pair of joints, at a position given
by those two joints' normalised values (head: all 14 joints as 7 blobs; each wrist camera: its
arm's 7 joints). The arm moves through random waypoints (one subtask per segment, annotated like
real data); the commanded action is the eased waypoint path plus a slow random wobble, and the
state tracks it with a first-order lag.
"""

from __future__ import annotations

import numpy as np

from atomvla_core.data.episode import Episode
from atomvla_core.robot import home_position, load_joint_limits
from atomvla_core.subtasks.schema import Subtask

_COLORS = np.array(
    [[230, 40, 40], [40, 200, 60], [50, 80, 230], [230, 200, 30], [200, 50, 200], [40, 210, 210], [250, 140, 20]],
    dtype=np.float32,
)
_PAIRS = {
    "head": [(0, 1), (2, 3), (4, 5), (6, 13), (7, 8), (9, 10), (11, 12)],
    "wrist_left": [(0, 1), (2, 3), (4, 5), (6, 0), (1, 2), (3, 4), (5, 6)],
    "wrist_right": [(7, 8), (9, 10), (11, 12), (13, 7), (8, 9), (10, 11), (12, 13)],
}
_SUBTASK_NAMES = (
    "Move arm to the red cube",
    "Pick up red cube",
    "Move arm to the bowl",
    "Place red cube into bowl",
    "Move arm to home",
)


def render_state_images(states: np.ndarray, camera: str, size: int = 64, radius: float = 0.2) -> np.ndarray:
    """(T, 14) joint states -> (T, size, size, 3) uint8: one blob per joint pair of `camera`."""
    lim = load_joint_limits()
    u = (states - lim.lower) / (lim.upper - lim.lower)  # (T, 14) in [0, 1]
    grid = (np.arange(size, dtype=np.float32) + 0.5) / size
    img = np.full((len(states), size, size, 3), 20.0, dtype=np.float32)
    for k, (ix, iy) in enumerate(_PAIRS[camera]):
        cx = 0.08 + 0.84 * u[:, ix]
        cy = 0.08 + 0.84 * u[:, iy]
        wx = np.exp(-((grid[None, :] - cx[:, None]) ** 2) / (2 * radius**2))  # (T, W)
        wy = np.exp(-((grid[None, :] - cy[:, None]) ** 2) / (2 * radius**2))  # (T, H)
        w = wy[:, :, None] * wx[:, None, :]  # (T, H, W)
        img = img * (1 - w[..., None]) + _COLORS[k] * w[..., None]
    return np.clip(img, 0, 255).astype(np.uint8)


def synthetic_episode(
    rng: np.random.Generator,
    frames: int = 40,
    n_subtasks: int = 3,
    image_size: int = 64,
    fps: float = 10.0,
    cameras: tuple[str, ...] = ("head", "wrist_left", "wrist_right"),
    tracking_gain: float = 0.6,
    action_noise: float = 0.5,
    blob_radius: float = 0.2,
) -> Episode:
    unknown = [c for c in cameras if c not in _PAIRS]
    if unknown:
        raise ValueError(f"synthetic episodes have cameras {sorted(_PAIRS)}, not {unknown}")
    if frames < 2 * n_subtasks:
        raise ValueError(f"{frames} frames are too few for {n_subtasks} subtasks")
    lim = load_joint_limits()
    lo, hi = lim.lower, lim.upper
    start = np.clip(home_position() + rng.normal(0, 0.05, 14) * (hi - lo) * 0.2, lo, hi)
    way = [start] + [lo + (hi - lo) * rng.uniform(0.2, 0.8, 14) for _ in range(n_subtasks)]
    bounds = np.linspace(0, frames, n_subtasks + 1).round().astype(int)
    action = np.zeros((frames, 14))
    for k in range(n_subtasks):
        n = bounds[k + 1] - bounds[k]
        s = (1 - np.cos(np.pi * (np.arange(1, n + 1) / n))) / 2  # eased 0 -> 1
        action[bounds[k] : bounds[k + 1]] = way[k] + s[:, None] * (way[k + 1] - way[k])
    # Operator-like wobble: low-pass Gaussian noise (a fraction of the segment motion), so the
    # commanded actions are not a function of the images and a world model must read them.
    if action_noise > 0:
        n = rng.normal(0.0, 1.0, (frames, 14))
        for t in range(1, frames):
            n[t] = 0.7 * n[t - 1] + 0.3 * n[t]
        action = np.clip(action + action_noise * 0.2 * (hi - lo) * n / n.std(0), lo, hi)
    state = np.zeros_like(action)
    state[0] = start
    for t in range(1, frames):
        state[t] = state[t - 1] + tracking_gain * (action[t - 1] - state[t - 1])
    subtasks = [
        Subtask(_SUBTASK_NAMES[k % len(_SUBTASK_NAMES)], int(bounds[k]), int(bounds[k + 1] - 1))
        for k in range(n_subtasks)
    ]
    return Episode(
        instruction="put the red cube into the bowl",
        fps=fps,
        timestamps=np.arange(frames) / fps,
        state=state,
        action=action,
        images={c: render_state_images(state, c, image_size, blob_radius) for c in cameras},
        subtasks=subtasks,
        success=True,
        meta={"source": "synthetic-world-model"},
    )


def synthetic_episodes(n: int, seed: int = 0, **kwargs) -> list[Episode]:
    """n episodes from one seed (deterministic)."""
    rng = np.random.default_rng(seed)
    return [synthetic_episode(rng, **kwargs) for _ in range(n)]

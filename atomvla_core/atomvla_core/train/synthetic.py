"""A synthetic pick-and-place task whose actions depend on both the image and the text.

The head camera sees a red cube, a blue cube and a green bowl at random places, plus a white
marker at the gripper. The instruction names one cube ("put the red cube into the bowl"); the left
arm reaches for that cube during "Pick up ...", closes the gripper, carries it to the bowl during
"Place ...", and opens. The joint targets are a fixed linear map of the planar gripper position,
so a policy can only predict them by finding the named cube and the bowl in the image. The wrist
cameras show a crop around the gripper (left) and a flipped head view (right).
Deterministic for a seed; used by tests and `atomvla train sft --synthetic`.
"""

from __future__ import annotations

import numpy as np

from atomvla_core.data.episode import CAMERA_NAMES, Episode
from atomvla_core.robot.spec import GRIPPER_CLOSED, GRIPPER_OPEN, LEFT_ARM, LEFT_GRIPPER, home_position
from atomvla_core.subtasks.schema import Subtask

CUBE_COLORS = {"red": (220, 40, 40), "blue": (40, 70, 220)}
BOWL_COLOR = (40, 190, 60)
BACKGROUND = (110, 110, 110)
# Planar gripper position (x, y in 0..1, centred) -> left-arm joint offsets [rad].
_JOINT_MAP = np.array([[1.2, 0.0], [0.0, 0.9], [0.6, -0.6], [0.0, 0.8], [0.5, 0.4], [-0.5, 0.3]])
_START = np.array([0.5, 0.9])


def _smoothstep(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3 - 2 * u)


def _square(img: np.ndarray, xy: np.ndarray, half: float, color) -> None:
    h, w = img.shape[:2]
    cx, cy = xy[0] * w, xy[1] * h
    r = max(1, int(round(half * w)))
    x0, x1 = int(np.clip(cx - r, 0, w)), int(np.clip(cx + r, 0, w))
    y0, y1 = int(np.clip(cy - r, 0, h)), int(np.clip(cy + r, 0, h))
    img[y0:y1, x0:x1] = color


def _disk(img: np.ndarray, xy: np.ndarray, radius: float, color) -> None:
    h, w = img.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w]
    img[(xx + 0.5 - xy[0] * w) ** 2 + (yy + 0.5 - xy[1] * h) ** 2 <= (radius * w) ** 2] = color


def _place_objects(rng: np.random.Generator, n: int = 3, min_gap: float = 0.28) -> np.ndarray:
    while True:
        p = rng.uniform(0.15, 0.85, size=(n, 2))
        p[:, 1] = rng.uniform(0.15, 0.65, size=n)  # keep clear of the start position at the bottom
        d = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(n)
        if d.min() >= min_gap:
            return p


def synthetic_episode(
    index: int,
    *,
    length: int = 20,
    image_hw: tuple[int, int] = (64, 64),
    seed: int = 0,
    cameras: tuple[str, ...] = CAMERA_NAMES,
    fps: float = 15.0,
    target: str | None = None,
) -> Episode:
    """Episode `index` of the seed: its layout comes from (seed, index); the named cube alternates
    red / blue with the index unless `target` picks it."""
    rng = np.random.default_rng([seed, index])
    red, blue, bowl = _place_objects(rng)
    color = target or ("red", "blue")[index % 2]
    if color not in CUBE_COLORS:
        raise ValueError(f"target must be one of {sorted(CUBE_COLORS)}, got {color!r}")
    target = red if color == "red" else blue
    T, half = length, length // 2
    t = np.arange(T + 1, dtype=np.float64)  # one extra frame: the action at t is the pose at t + 1
    pick = _smoothstep(t / (half - 2))[:, None]
    place = _smoothstep((t - half) / (T - half - 3))[:, None]
    ee = np.where(t[:, None] < half, _START + pick * (target - _START), target + place * (bowl - target))
    grip = np.full(T + 1, GRIPPER_OPEN)
    grip[(t >= half - 1) & (t < T - 2)] = GRIPPER_CLOSED
    q = np.tile(home_position(), (T + 1, 1))
    q[:, LEFT_ARM] += (ee - 0.5) @ _JOINT_MAP.T
    q[:, LEFT_GRIPPER] = grip
    state, action = q[:T], q[1:]

    h, w = image_hw
    head = np.empty((T, h, w, 3), np.uint8)
    for k in range(T):
        img = np.empty((h, w, 3), np.uint8)
        img[:] = BACKGROUND
        _disk(img, bowl, 0.09, BOWL_COLOR)
        carried = half <= k < T - 2
        for name, xy in (("red", red), ("blue", blue)):
            _square(img, ee[k] if (carried and name == color) else xy, 0.05, CUBE_COLORS[name])
        _square(img, ee[k], 0.025, (255, 255, 255))
        head[k] = img
    images = {}
    for cam in cameras:
        if cam == "head":
            images[cam] = head
        elif cam == "wrist_left":  # a 2x zoom centred on the gripper
            crop = np.empty_like(head)
            for k in range(T):
                cy = int(np.clip(ee[k, 1] * h, h // 4, h - h // 4))
                cx = int(np.clip(ee[k, 0] * w, w // 4, w - w // 4))
                win = head[k, cy - h // 4 : cy + h // 4, cx - w // 4 : cx + w // 4]
                crop[k] = np.repeat(np.repeat(win, 2, axis=0), 2, axis=1)[:h, :w]
            images[cam] = crop
        else:
            images[cam] = np.ascontiguousarray(head[:, :, ::-1])
    return Episode(
        instruction=f"put the {color} cube into the bowl",
        fps=fps,
        timestamps=np.arange(T) / fps,
        state=state,
        action=action,
        images=images,
        subtasks=[
            Subtask(f"Pick up the {color} cube", 0, half - 1),
            Subtask(f"Place the {color} cube into the bowl", half, T - 1),
        ],
        success=True,
        meta={"synthetic": True, "seed": seed, "index": index},
    )


def synthetic_episodes(
    num_episodes: int = 8,
    *,
    length: int = 20,
    image_hw: tuple[int, int] = (64, 64),
    seed: int = 0,
    cameras: tuple[str, ...] = CAMERA_NAMES,
) -> list[Episode]:
    """`num_episodes` episodes, alternating red / blue targets."""
    if num_episodes < 1 or length < 8:
        raise ValueError(f"need num_episodes >= 1 and length >= 8, got {num_episodes}, {length}")
    return [
        synthetic_episode(i, length=length, image_hw=image_hw, seed=seed, cameras=cameras) for i in range(num_episodes)
    ]

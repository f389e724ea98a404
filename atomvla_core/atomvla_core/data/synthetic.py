"""Synthetic teleop episodes in the recorder's exact format (tests, benchmarks, demos).

Joints follow smooth sinusoids, commands lead the feedback by `command_lead_s`, and every camera
frame carries its own index (mod 256) in its pixels, so a test
can tell which frame an extraction picked even after JPEG compression. `Defects` injects the
failures extraction must survive or report.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import cdr
from .mcap_writer import ChunkPolicy, EpisodeMetadata, McapEpisodeWriter
from .recording_topics import (
    CAMERA_TOPICS,
    INSTRUCTION,
    SIDES,
    command_arm,
    command_gripper,
    feedback_arm,
    feedback_gripper,
    recording_topics,
)

NS = 1_000_000_000
T0_NS = 1_700_000_000 * NS


@dataclass(frozen=True)
class Defects:
    camera_gap: tuple[str, float, float] | None = None  # (camera, start s, end s): frames dropped
    corrupt_jpeg: tuple[str, ...] = ()  # "head:12" -> frame 12 of head gets truncated bytes
    shuffle_feedback: bool = False  # feedback messages written out of stamp order
    zero_stamps: int = 0  # the first N feedback_arm/left messages have header.stamp = 0
    omit_topics: tuple[str, ...] = ()
    no_instruction: bool = False
    camera_clock_offset_s: float = 0.0  # head camera stamps on another clock


@dataclass(frozen=True)
class SyntheticEpisode:
    path: Path
    instruction: str
    duration_s: float
    camera_hz: float
    joint_hz: float
    counts: dict[str, int] = field(default_factory=dict)


def joint_trajectory(t: np.ndarray) -> np.ndarray:
    """(N,) seconds -> (N, 14) smooth joint positions (arm rad, gripper 0..100)."""
    t = np.asarray(t, dtype=np.float64)[:, None]
    k = np.arange(14)[None, :]
    q = 0.3 * np.sin(0.5 * t * (1 + 0.1 * k) + k)
    q[:, 6] = 50 + 50 * np.sin(0.4 * t[:, 0])
    q[:, 13] = 50 + 50 * np.cos(0.4 * t[:, 0])
    return q


def frame_image(index: int, width: int, height: int) -> np.ndarray:
    """Frame `index` (mod 256) as two 16-level colour steps, +-7 levels of codec noise tolerated."""
    img = np.empty((height, width, 3), dtype=np.uint8)
    img[..., 0] = (index % 16) * 16 + 8
    img[..., 1] = ((index // 16) % 16) * 16 + 8
    img[..., 2] = np.linspace(0, 255, width, dtype=np.uint8)[None, :]
    return img


def decode_frame_index(img: np.ndarray) -> int:
    """Inverse of frame_image (index mod 256), from the channel medians."""
    r = int(np.median(img[..., 0])) // 16
    g = int(np.median(img[..., 1])) // 16
    return g * 16 + r


def write_synthetic_episode(
    path: str | Path,
    duration_s: float = 3.0,
    camera_hz: float = 30.0,
    joint_hz: float = 200.0,
    command_hz: float = 30.0,
    image_size: tuple[int, int] = (128, 96),
    instruction: str = "put the red cube into the bowl",
    outcome: str = "success",
    defects: Defects = Defects(),
    command_lead_s: float = 0.1,
    chunking: ChunkPolicy = ChunkPolicy(),
    camera_jitter_s: float = 0.003,
    seed: int = 0,
) -> SyntheticEpisode:
    """Write one episode as the recorder would (log time = stamp + a small transport delay)."""
    import simplejpeg

    rng = np.random.default_rng(seed)
    path = Path(path)
    w, h = image_size
    msgs: list[tuple[int, str, bytes, int]] = []  # (log ns, topic, data, sort key)

    for cam, topic in CAMERA_TOPICS.items():
        if topic in defects.omit_topics:
            continue
        n = int(duration_s * camera_hz)
        offset = rng.uniform(0, 0.5 / camera_hz)
        cache: dict[int, bytes] = {}
        for i in range(n):
            t = i / camera_hz + offset + rng.uniform(-camera_jitter_s, camera_jitter_s)
            if (
                defects.camera_gap
                and defects.camera_gap[0] == cam
                and defects.camera_gap[1] <= t < defects.camera_gap[2]
            ):
                continue
            key = i % 4096
            if key not in cache:
                cache[key] = simplejpeg.encode_jpeg(frame_image(i, w, h), quality=90)
            jpeg = cache[key]
            if f"{cam}:{i}" in defects.corrupt_jpeg:
                jpeg = jpeg[: len(jpeg) // 2]
            stamp = T0_NS + int(t * NS)
            if cam == "head" and defects.camera_clock_offset_s:
                stamp += int(defects.camera_clock_offset_s * NS)
            log = T0_NS + int(t * NS) + 2_000_000
            msgs.append((log, topic, cdr.encode_compressed_image(stamp, jpeg, frame_id=cam), 0))

    t_j = np.arange(int(duration_s * joint_hz)) / joint_hz
    q = joint_trajectory(t_j)
    t_c = np.arange(int(duration_s * command_hz)) / command_hz
    q_cmd = joint_trajectory(t_c + command_lead_s)
    for side in SIDES:
        arm = slice(0, 6) if side == "left" else slice(7, 13)
        g = 6 if side == "left" else 13
        for topic, times, values in (
            (feedback_arm(side), t_j, q[:, arm]),
            (feedback_gripper(side), t_j, q[:, g : g + 1]),
            (command_arm(side), t_c, q_cmd[:, arm]),
            (command_gripper(side), t_c, q_cmd[:, g : g + 1]),
        ):
            if topic in defects.omit_topics:
                continue
            for i, (t, v) in enumerate(zip(times, values, strict=True)):
                stamp = T0_NS + int(t * NS)
                if topic == feedback_arm("left") and i < defects.zero_stamps:
                    stamp = 0
                log = T0_NS + int(t * NS) + 500_000
                msgs.append((log, topic, cdr.encode_joint_state(stamp, v), 0))
    msgs.sort(key=lambda m: m[0])
    if defects.shuffle_feedback:
        # Swap neighbouring feedback messages: stamps arrive out of order.
        fb = [i for i, m in enumerate(msgs) if m[1] == feedback_arm("right")]
        for a, b in zip(fb[::2], fb[1::2], strict=False):  # strict=False: an odd last message stays unswapped
            msgs[a], msgs[b] = (msgs[a][0], *msgs[b][1:]), (msgs[b][0], *msgs[a][1:])

    counts: dict[str, int] = {}
    meta = EpisodeMetadata(instruction="" if defects.no_instruction else instruction, source="synthetic")
    with McapEpisodeWriter(path, meta, chunking) as wr:
        for rt in recording_topics():
            if rt.topic not in defects.omit_topics:
                wr.add_topic(rt.topic, rt.type_name, rt.qos)
        if not defects.no_instruction:
            wr.write(INSTRUCTION, cdr.encode_string(instruction), T0_NS)
            counts[INSTRUCTION] = 1
        for log, topic, data, _ in msgs:
            wr.write(topic, data, log)
            counts[topic] = counts.get(topic, 0) + 1
        wr.set_outcome(outcome)  # type: ignore[arg-type]
    return SyntheticEpisode(path, instruction, duration_s, camera_hz, joint_hz, counts)

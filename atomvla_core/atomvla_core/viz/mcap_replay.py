"""Replay a recorded MCAP episode into a VizBridge, paced by its log times (`atomvla viz FILE`)."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from atomvla_core.data.cdr import FAST_DECODERS, generic_decoder
from atomvla_core.data.mcap_reader import BagReader
from atomvla_core.control.chunk import trajectory_arrays
from atomvla_core.data.recording_topics import recording_topics
from atomvla_core.robot.spec import arm_slice, gripper_index

from .foxglove_bridge import VizBridge, diagnostic_status_dicts

SUBTASK_TOPIC = "/atomvla/subtask"
CHUNK_TOPIC = "/atomvla/action_chunk"
DIAGNOSTICS_TOPIC = "/diagnostics"
JOINTS_PERIOD_S = 0.05  # /joints, /tf at 20 Hz of log time


def _index(role: str) -> slice | int:
    kind, side = role.split("/")
    return arm_slice(side) if kind.endswith("arm") else gripper_index(side)  # type: ignore[arg-type]


def replay_mcap(
    path: str | Path,
    bridge: VizBridge,
    speed: float = 1.0,
    stop: threading.Event | None = None,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> int:
    """Send every episode message to the bridge at `speed` x recorded time (0: as fast as possible);
    returns the number of messages sent. Stamps are the recording's log times."""
    if speed < 0:
        raise ValueError(f"speed must be >= 0, got {speed}")
    reader = BagReader(path)
    roles = {t.topic: t.role for t in recording_topics()}
    decoders: dict[int, Callable[[bytes], Any]] = {}
    wall0: float | None = None
    log0 = 0.0
    next_joints: float | None = None
    sent = 0
    dropped = bridge.dropped
    for msg in reader.iter_messages():
        if stop is not None and stop.is_set():
            break
        topic = msg.topic
        role = roles.get(topic)
        if role is None and topic not in (SUBTASK_TOPIC, CHUNK_TOPIC, DIAGNOSTICS_TOPIC):
            continue
        t = msg.log_time_ns * 1e-9
        if wall0 is None:
            wall0, log0 = clock(), t
        if speed > 0:
            wait = (t - log0) / speed - (clock() - wall0)
            if wait > 0:
                sleep(wait)
        try:
            ch = msg.channel
            dec = decoders.get(ch.id)
            if dec is None:
                dec = decoders[ch.id] = FAST_DECODERS.get(ch.type_name) or generic_decoder(ch.type_name, ch.schema_text)
            data: Any = dec(msg.data)
            if role is not None and role.startswith("camera/"):
                bridge.camera(role.split("/")[1], bytes(data.data), t, data.format or "jpeg")
            elif role is not None and role.startswith("feedback_"):
                bridge.joint_feedback(
                    _index(role), np.asarray(data.position, dtype=np.float64)[: 6 if "arm" in role else 1], t
                )
            elif role is not None and role.startswith("command_"):
                bridge.joint_command(
                    _index(role), np.asarray(data.position, dtype=np.float64)[: 6 if "arm" in role else 1], t
                )
            elif role == "instruction":
                bridge.instruction(str(data), t)
            elif topic == SUBTASK_TOPIC:
                bridge.subtask(str(data), t)
            elif topic == CHUNK_TOPIC:
                pos, stamp0, times, names = trajectory_arrays(data)
                if names and pos.size:
                    bridge.chunk(pos, stamp0, times, t, names)
            elif topic == DIAGNOSTICS_TOPIC:
                bridge.diagnostics(diagnostic_status_dicts(data.status), t)
        except Exception as e:  # one undecodable message never ends the replay: count it
            key = f"{topic}: {type(e).__name__}"
            dropped[key] = dropped.get(key, 0) + 1
            continue
        sent += 1
        if next_joints is None or t >= next_joints:
            bridge.publish_joints(t)
            next_joints = t + JOINTS_PERIOD_S
    return sent

"""ROS message <-> numpy conversions (no logic beyond unit-free packing)."""

from __future__ import annotations

from typing import Iterable

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from sensor_msgs.msg import CompressedImage, Image, JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from atomvla_core.control.chunk import trajectory_arrays
from atomvla_core.robot import JOINT_NAMES


def stamp_to_sec(t: Time) -> float:
    return float(t.sec) + float(t.nanosec) * 1e-9


def sec_to_stamp(s: float) -> Time:
    sec = int(np.floor(s))
    return Time(sec=sec, nanosec=int(round((s - sec) * 1e9)) % 1_000_000_000)


def joint_state(positions: Iterable[float], stamp_sec: float, names: Iterable[str] = ()) -> JointState:
    msg = JointState()
    msg.header.stamp = sec_to_stamp(stamp_sec)
    msg.name = list(names)
    msg.position = [float(x) for x in positions]
    return msg


def chunk_to_msg(chunk: np.ndarray, stamp_sec: float, dt: float) -> JointTrajectory:
    """N x 14 chunk -> JointTrajectory (header.stamp = observation time, point i at i*dt)."""
    msg = JointTrajectory()
    msg.header.stamp = sec_to_stamp(stamp_sec)
    msg.joint_names = list(JOINT_NAMES)
    for i, row in enumerate(np.asarray(chunk, dtype=float)):
        p = JointTrajectoryPoint()
        p.positions = [float(x) for x in row]
        t = i * dt
        p.time_from_start.sec = int(t)
        p.time_from_start.nanosec = int(round((t - int(t)) * 1e9))
        msg.points.append(p)
    return msg


def msg_to_chunk(msg: JointTrajectory) -> tuple[np.ndarray, float, np.ndarray, list[str]]:
    """JointTrajectory -> (positions N x J, header stamp s, times_from_start N, joint names):
    atomvla_core.control.chunk.trajectory_arrays (the MCAP replay uses the same)."""
    return trajectory_arrays(msg)


def image_to_numpy(msg: Image) -> np.ndarray:
    if msg.encoding != "rgb8":
        raise ValueError(f"expected rgb8 image, got encoding {msg.encoding!r}")
    return np.frombuffer(bytes(msg.data), dtype=np.uint8).reshape(msg.height, msg.width, 3)


def numpy_to_image(img: np.ndarray, stamp_sec: float, frame_id: str = "") -> Image:
    msg = Image()
    msg.header.stamp = sec_to_stamp(stamp_sec)
    msg.header.frame_id = frame_id
    msg.height, msg.width = int(img.shape[0]), int(img.shape[1])
    msg.encoding = "rgb8"
    msg.step = msg.width * 3
    msg.data = np.ascontiguousarray(img, dtype=np.uint8).tobytes()
    return msg


def compressed_jpeg(data: bytes, stamp_sec: float, frame_id: str = "") -> CompressedImage:
    msg = CompressedImage()
    msg.header.stamp = sec_to_stamp(stamp_sec)
    msg.header.frame_id = frame_id
    msg.format = "rgb8; jpeg compressed bgr8"
    msg.data = data
    return msg


def diagnostic_status(
    name: str, level: int | bytes, message: str, values: dict[str, object], hardware_id: str = ""
) -> DiagnosticStatus:
    """level: DiagnosticStatus.OK/WARN/ERROR/STALE (bytes in rclpy) or the int 0..3."""
    st = DiagnosticStatus()
    st.level = level if isinstance(level, bytes) else bytes([level])
    st.name = name
    st.message = message
    st.hardware_id = hardware_id
    st.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
    return st

"""Vendor-topic messages of one simulated episode, written straight into an episode MCAP.

What `atomvla sim collect` records is byte-for-byte the kind of message the real robot's topics
carry (and atomvla_ros.sim_robot_node publishes), so a scripted demo is read exactly like a
teleop recording:
  /hdas/feedback_arm_<side>       JointState  name[6], position/velocity/effort [6] (rad, rad/s, N m)
  /hdas/feedback_gripper_<side>   JointState  name [<side>_gripper], position/velocity [1] (0..100)
  <camera topics>                 CompressedImage JPEG, format "rgb8; jpeg compressed bgr8"
  /motion_target/target_joint_state_arm_<side>     JointState position [6], names empty
  /motion_target/target_position_gripper_<side>    JointState position [g], 0..100
  /atomvla/instruction            String (latched)
Topics, types and QoS come from atomvla_core.data.recording_topics (what recorder_node records
and extract_episode reads), through the data area's McapEpisodeWriter (ros2 profile, CDR,
offered_qos_profiles, rosbag2 record).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from atomvla_core.data import cdr
from atomvla_core.data.mcap_writer import EpisodeMetadata, McapEpisodeWriter
from atomvla_core.data.recording_topics import (
    CAMERA_TOPICS,
    INSTRUCTION,
    SIDES,
    command_arm,
    command_gripper,
    feedback_arm,
    feedback_gripper,
    recording_topics,
)
from atomvla_core.robot import arm_joint_names, arm_slice, gripper_index

# Camera optical frames, as atomvla_ros.sim_robot_node stamps them (core cannot import the node).
CAMERA_FRAME_IDS = {"head": "camera_head_left_link", "wrist_left": "left_D405_link", "wrist_right": "right_D405_link"}
JPEG_FORMAT = "rgb8; jpeg compressed bgr8"  # what the vendor driver and atomvla_ros.conversions write


class VendorTopicRecorder:
    """Encodes sim state / images / commands as vendor messages and writes them (one episode)."""

    def __init__(
        self, path: str | Path, metadata: EpisodeMetadata, cameras: tuple[str, ...], jpeg_quality: int = 85
    ) -> None:
        if not 1 <= jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality={jpeg_quality}: use 1..100")
        self.cameras = cameras
        self.jpeg_quality = jpeg_quality
        self.writer = McapEpisodeWriter(path, metadata)
        for t in recording_topics(cameras):
            self.writer.add_topic(t.topic, t.type_name, t.qos)
        self._arm_names = {s: arm_joint_names(s) for s in SIDES}
        self._seq: dict[str, int] = {}

    def _write(self, topic: str, data: bytes, t_ns: int) -> None:
        # Publication sequence numbers per topic, as rosbag2 stores them (the recorder counts gaps).
        seq = self._seq.get(topic, 0) + 1
        self._seq[topic] = seq
        self.writer.write(topic, data, log_time_ns=t_ns, publish_time_ns=t_ns, sequence=seq)

    def instruction(self, text: str, t_ns: int) -> None:
        self._write(INSTRUCTION, cdr.encode_string(text), t_ns)

    def feedback(self, t_ns: int, q14: np.ndarray, v14: np.ndarray, effort14: np.ndarray) -> None:
        for s in SIDES:
            a, g = arm_slice(s), gripper_index(s)
            self._write(
                feedback_arm(s), cdr.encode_joint_state(t_ns, q14[a], v14[a], effort14[a], self._arm_names[s]), t_ns
            )
            self._write(
                feedback_gripper(s),
                cdr.encode_joint_state(t_ns, q14[g : g + 1], v14[g : g + 1], (), [f"{s}_gripper"]),
                t_ns,
            )

    def camera_frames(self, t_ns: int, images: dict[str, np.ndarray]) -> int:
        """JPEG-encode and write one frame per camera; returns the JPEG bytes written."""
        import simplejpeg

        n = 0
        for cam in self.cameras:
            jpeg = simplejpeg.encode_jpeg(
                np.ascontiguousarray(images[cam]), quality=self.jpeg_quality, colorspace="RGB"
            )
            self._write(
                CAMERA_TOPICS[cam], cdr.encode_compressed_image(t_ns, jpeg, JPEG_FORMAT, CAMERA_FRAME_IDS[cam]), t_ns
            )
            n += len(jpeg)
        return n

    def commands(self, t_ns: int, q14: np.ndarray) -> None:
        """Both arms and grippers, every frame, as a teleop client streams them."""
        for s in SIDES:
            self._write(command_arm(s), cdr.encode_joint_state(t_ns, q14[arm_slice(s)]), t_ns)
            self._write(
                command_gripper(s), cdr.encode_joint_state(t_ns, q14[gripper_index(s) : gripper_index(s) + 1]), t_ns
            )

    def close(self, outcome: str, notes: str | None = None, **extra: str) -> Path:
        if extra:
            self.writer.update_metadata(extra={**self.writer.metadata.extra, **{k: str(v) for k, v in extra.items()}})
        return self.writer.close(outcome=outcome, operator_notes=notes)  # type: ignore[arg-type]

    def abort(self) -> None:
        self.writer.abort(delete=True)

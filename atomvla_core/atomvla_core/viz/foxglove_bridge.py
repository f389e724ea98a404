"""What `atomvla viz` shows in Foxglove, as Foxglove SDK channels (ROS-free: live ROS and MCAP
replay both feed a VizBridge).

Channels (topic in Foxglove: schema):
  /camera/head, /camera/wrist_left, /camera/wrist_right   foxglove.CompressedImage (the JPEGs as sent)
  /joints          JSON {"feedback": {joint: value}, "command": {joint: value}}  (Plot: feedback vs command)
  /robot/joint_states  foxglove.JointStates of the feedback (arms rad, grippers 0..100)
  /tf              foxglove.FrameTransforms: every URDF link in base_link, by pinocchio FK of the
                   feedback (the 3D panel draws the URDF, served as package://robot_description/...)
  /chunk           JSON {"t": [s ahead of now], "joints": {joint: [targets]}}: the current action
                   chunk, ahead of time (Plot, x = t)
  /subtask         JSON {"text": ...}; /instruction the same
  /diagnostics     JSON {"status": [{"name", "level", "message", "values": {key: value}}]}

docs/foxglove/atomvla_layout.json opens these in the right panels.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike

from atomvla_core.robot.spec import ACTION_DIM, JOINT_NAMES

CAMERA_CHANNELS = {c: f"/camera/{c}" for c in ("head", "wrist_left", "wrist_right")}
JOINTS = "/joints"
JOINT_STATES = "/robot/joint_states"
TF = "/tf"
CHUNK = "/chunk"
SUBTASK = "/subtask"
INSTRUCTION = "/instruction"
DIAGNOSTICS = "/diagnostics"
URDF_URI = "package://robot_description/urdf/r1lite.urdf"


def _ts(stamp_s: float):
    from foxglove.messages import Timestamp

    sec, nsec = divmod(int(round(stamp_s * 1e9)), 1_000_000_000)
    return Timestamp(sec=sec, nsec=nsec)


def diagnostic_status_dicts(status) -> list[dict]:
    """diagnostic_msgs/DiagnosticStatus objects (rclpy or decoded CDR) -> the /diagnostics JSON."""
    return [
        {
            "name": s.name,
            "level": int(s.level[0] if isinstance(s.level, (bytes, bytearray)) else s.level),
            "message": s.message,
            "values": {kv.key: kv.value for kv in s.values},
        }
        for s in status
    ]


class LinkPoses:
    """Poses of every URDF link in base_link from the 14-D joints (+ torso), by pinocchio FK on
    the full URDF model (chassis and fingers at 0)."""

    def __init__(self, urdf_path: str | Path | None = None) -> None:
        import pinocchio as pin

        from atomvla_core.robot.torso import TORSO_DEFAULT, TORSO_JOINT_NAMES

        if urdf_path is None:
            from robot_description import URDF_PATH

            urdf_path = URDF_PATH
        self._pin = pin
        self.model = pin.buildModelFromUrdf(str(urdf_path))
        self.data = self.model.createData()
        self.links = [f for f in self.model.frames if f.type == pin.FrameType.BODY and f.name != "base_link"]
        self._index: list[tuple[int, int]] = []  # (14-D or torso index, q index)
        names = list(JOINT_NAMES) + list(TORSO_JOINT_NAMES)
        for i, n in enumerate(names):
            if self.model.existJointName(n):
                j = self.model.joints[self.model.getJointId(n)]
                if j.nq == 1:
                    self._index.append((i, j.idx_q))
        self.torso = np.asarray(TORSO_DEFAULT, dtype=float)

    def poses(self, q14: np.ndarray, torso: Sequence[float] | None = None) -> dict[str, np.ndarray]:
        pin = self._pin
        values = np.concatenate([np.asarray(q14, dtype=float), self.torso if torso is None else np.asarray(torso)])
        q = pin.neutral(self.model)
        for i, qi in self._index:
            q[qi] = values[i]
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        return {f.name: self.data.oMf[self.model.getFrameId(f.name)].homogeneous for f in self.links}


class VizBridge:
    """The channels above, on the Foxglove SDK's global context (a started server or MCAP sink sees them)."""

    def __init__(self, link_poses: LinkPoses | None = None) -> None:
        import foxglove
        from foxglove.channels import CompressedImageChannel, FrameTransformsChannel, JointStatesChannel

        self.cameras = {c: CompressedImageChannel(t) for c, t in CAMERA_CHANNELS.items()}
        self.joints = foxglove.Channel(JOINTS, message_encoding="json")
        self.joint_states = JointStatesChannel(JOINT_STATES)
        self.tf = FrameTransformsChannel(TF)
        self.chunk_channel = foxglove.Channel(CHUNK, message_encoding="json")
        self.subtask_channel = foxglove.Channel(SUBTASK, message_encoding="json")
        self.instruction_channel = foxglove.Channel(INSTRUCTION, message_encoding="json")
        self.diagnostics_channel = foxglove.Channel(DIAGNOSTICS, message_encoding="json")
        self.link_poses = link_poses or LinkPoses()
        self.feedback = np.full(ACTION_DIM, np.nan)
        self.command = np.full(ACTION_DIM, np.nan)
        self.counts: dict[str, int] = {}  # messages shown, per kind
        self.dropped: dict[str, int] = {}  # messages that could not be shown, per topic and reason

    @staticmethod
    def _ns(stamp_s: float) -> int:
        return int(round(stamp_s * 1e9))

    def _count(self, what: str) -> None:
        self.counts[what] = self.counts.get(what, 0) + 1

    # ---- inputs
    def camera(
        self, name: str, jpeg: bytes, stamp_s: float, fmt: str = "jpeg", log_time_s: float | None = None
    ) -> None:
        """stamp_s: the image's header stamp (kept in the message); log_time_s: when it arrived (the
        timeline, one clock for every channel; default stamp_s)."""
        from foxglove.messages import CompressedImage

        ch = self.cameras.get(name)
        if ch is None:
            raise ValueError(f"unknown camera {name!r}; known: {', '.join(self.cameras)}")
        ch.log(
            CompressedImage(timestamp=_ts(stamp_s), frame_id=name, data=bytes(jpeg), format=fmt),
            log_time=self._ns(stamp_s if log_time_s is None else log_time_s),
        )
        self._count(f"camera/{name}")

    def joint_feedback(self, index: slice | int, values: ArrayLike, stamp_s: float) -> None:
        """Part of the 14-D feedback (an arm's slice or a gripper's index) arrived."""
        self.feedback[index] = (
            np.asarray(values, dtype=float)
            if isinstance(index, slice)
            else float(np.asarray(values, dtype=float).reshape(-1)[0])
        )
        self._count("feedback")

    def joint_command(self, index: slice | int, values: ArrayLike, stamp_s: float) -> None:
        self.command[index] = (
            np.asarray(values, dtype=float)
            if isinstance(index, slice)
            else float(np.asarray(values, dtype=float).reshape(-1)[0])
        )
        self._count("command")

    def publish_joints(self, stamp_s: float) -> None:
        """/joints, /robot/joint_states and /tf from the latest feedback and command (call at a fixed rate)."""
        import pinocchio as pin
        from foxglove.messages import FrameTransform, FrameTransforms, JointState, JointStates, Quaternion, Vector3

        ns = self._ns(stamp_s)

        def named(v: np.ndarray) -> dict[str, float]:
            return {n: float(x) for n, x in zip(JOINT_NAMES, v, strict=True) if np.isfinite(x)}

        self.joints.log(json.dumps({"feedback": named(self.feedback), "command": named(self.command)}), log_time=ns)
        if not np.all(np.isfinite(self.feedback)):
            return  # no robot pose to draw before every arm and gripper has reported
        fb = self.feedback
        self.joint_states.log(
            JointStates(
                timestamp=_ts(stamp_s),
                joints=[JointState(name=n, position=float(x)) for n, x in zip(JOINT_NAMES, fb, strict=True)],
            ),
            log_time=ns,
        )
        transforms = []
        for link, T in self.link_poses.poses(fb).items():
            x, y, z, w = pin.Quaternion(T[:3, :3]).coeffs()
            transforms.append(
                FrameTransform(
                    timestamp=_ts(stamp_s),
                    parent_frame_id="base_link",
                    child_frame_id=link,
                    translation=Vector3(x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
                    rotation=Quaternion(x=float(x), y=float(y), z=float(z), w=float(w)),
                )
            )
        self.tf.log(FrameTransforms(transforms=transforms), log_time=ns)
        self._count("joints")

    def chunk(
        self,
        positions: np.ndarray,
        stamp0_s: float,
        times_s: ArrayLike,
        now_s: float,
        names: Sequence[str] = JOINT_NAMES,
    ) -> None:
        """An action chunk: positions (N, len(names)) at stamp0 + times."""
        times_s = np.asarray(times_s, dtype=float).reshape(-1)
        positions = np.asarray(positions, dtype=float).reshape(len(times_s), -1)
        if positions.shape[1] != len(names):
            raise ValueError(f"chunk has {positions.shape[1]} columns for {len(names)} joint names")
        ahead = [float(stamp0_s + t - now_s) for t in times_s]
        # JSON has no NaN: a column with a missing value is left out
        joints = {
            n: positions[:, i].round(5).tolist() for i, n in enumerate(names) if np.all(np.isfinite(positions[:, i]))
        }
        self.chunk_channel.log(json.dumps({"t": ahead, "joints": joints}), log_time=self._ns(now_s))
        self._count("chunk")

    def subtask(self, text: str, stamp_s: float) -> None:
        self.subtask_channel.log(json.dumps({"text": text}), log_time=self._ns(stamp_s))
        self._count("subtask")

    def instruction(self, text: str, stamp_s: float) -> None:
        self.instruction_channel.log(json.dumps({"text": text}), log_time=self._ns(stamp_s))

    def diagnostics(self, status: list[dict], stamp_s: float) -> None:
        self.diagnostics_channel.log(json.dumps({"status": status}), log_time=self._ns(stamp_s))
        self._count("diagnostics")


def urdf_asset_handler(uri: str) -> bytes | None:
    """Serves the project's URDF to Foxglove's 3D panel (package://robot_description/...)."""
    if uri != URDF_URI:
        return None
    from robot_description import URDF_PATH

    return Path(URDF_PATH).read_bytes()


def layout_path() -> Path:
    """The committed Foxglove layout (docs/foxglove/atomvla_layout.json)."""
    return Path(__file__).resolve().parents[3] / "docs" / "foxglove" / "atomvla_layout.json"

"""Camera ingest: vendor CompressedImage (JPEG) -> decode + resize -> sync on the head stamp ->
/atomvla/camera/<name>/image (rgb8, model resolution, one shared stamp per set).

    python -m atomvla_ros.camera_node [--ros-args -p width:=224 -p height:=224]

Decoding and synchronisation live in atomvla_core.runtime (image_decode, frame_sync). Corrupt
JPEGs, wrong formats and missing cameras are counted on /diagnostics; the node never exits on one.
"""

from __future__ import annotations

import time
from collections import Counter

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from sensor_msgs.msg import CompressedImage, Image

from atomvla_core.runtime.frame_sync import FrameSynchronizer, SyncConfig
from atomvla_core.runtime.image_decode import ImageDecodeError, decode_jpeg_resized

from . import topics
from .conversions import diagnostic_status, numpy_to_image, stamp_to_sec
from .node_main import run_node
from .params import declare_defaults

NODE_NAME = "camera_node"


class CameraNode(Node):
    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        p = declare_defaults(self, NODE_NAME)
        self.cameras = tuple(p["cameras"])
        unknown = [c for c in self.cameras if c not in topics.CAMERA_TOPICS]
        if unknown:
            raise ValueError(f"unknown cameras {unknown}; known: {sorted(topics.CAMERA_TOPICS)}")
        self.size = (int(p["width"]), int(p["height"]))
        self.sync: FrameSynchronizer[np.ndarray] = FrameSynchronizer(
            SyncConfig(
                cameras=self.cameras,
                reference=self.cameras[0],
                max_skew=float(p["max_skew_s"]),
                max_age=float(p["max_age_s"]),
                wait_for_partners=float(p["wait_for_partners_s"]),
            )
        )
        self.missing_after = float(p["missing_after_s"])
        self.errors: Counter[str] = Counter()
        self.decode_ms: list[float] = []
        self.last_rx: dict[str, float] = {}
        self.published = 0
        self.pubs = {c: self.create_publisher(Image, topics.camera_image(c), topics.RELIABLE_QOS) for c in self.cameras}
        for c in self.cameras:
            self.create_subscription(
                CompressedImage, topics.CAMERA_TOPICS[c], lambda m, c=c: self._on_jpeg(c, m), topics.VENDOR_QOS
            )
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, topics.DIAGNOSTICS_QOS)
        self.create_timer(float(p["diagnostics_period_s"]), self._diagnostics)
        self.create_timer(0.02, lambda: self._publish(self.sync.poll(self._now())))  # apply sync timeouts
        self.get_logger().info(f"ingesting {self.cameras} -> {self.size[0]}x{self.size[1]}")

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_jpeg(self, cam: str, msg: CompressedImage) -> None:
        now = self._now()
        self.last_rx[cam] = now
        if "jpeg" not in msg.format.lower() and "jpg" not in msg.format.lower():
            self.errors[f"{cam}_wrong_format"] += 1
            return
        t0 = time.perf_counter()
        try:
            img = decode_jpeg_resized(msg.data, *self.size)
        except ImageDecodeError:
            self.errors[f"{cam}_corrupt_jpeg"] += 1
            return
        self.decode_ms.append((time.perf_counter() - t0) * 1e3)
        del self.decode_ms[:-200]
        self._publish(self.sync.add(cam, stamp_to_sec(msg.header.stamp), img, now))

    def _publish(self, sets: list[tuple[float, dict[str, np.ndarray]]]) -> None:
        for stamp, frames in sets:
            for cam, img in frames.items():
                self.pubs[cam].publish(numpy_to_image(img, stamp, frame_id=cam))
            self.published += 1

    def _diagnostics(self) -> None:
        now = self._now()
        missing = [c for c in self.cameras if now - self.last_rx.get(c, -1e9) > self.missing_after]
        level = (
            DiagnosticStatus.ERROR
            if len(missing) == len(self.cameras)
            else (DiagnosticStatus.WARN if missing or self.errors else DiagnosticStatus.OK)
        )
        msg = f"missing cameras: {missing}" if missing else ("input errors" if self.errors else "ok")
        values: dict[str, object] = {"sets_published": self.published, **dict(self.sync.counts), **dict(self.errors)}
        if self.decode_ms:
            values["decode_ms_p50"] = f"{np.median(self.decode_ms):.2f}"
            values["decode_ms_max"] = f"{np.max(self.decode_ms):.2f}"
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [diagnostic_status(f"{NODE_NAME}: cameras", level, msg, values)]
        self.diag_pub.publish(arr)


def main(argv: list[str] | None = None) -> None:
    run_node(CameraNode, argv)


if __name__ == "__main__":
    main()

"""camera_node on loopback: JPEGs in, synchronised model-size RGB out; corrupt input counted."""

from __future__ import annotations

import numpy as np
import pytest
import simplejpeg
from sensor_msgs.msg import CompressedImage, Image
from diagnostic_msgs.msg import DiagnosticArray

from atomvla_ros import topics
from atomvla_ros.conversions import compressed_jpeg, image_to_numpy, stamp_to_sec

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_sets_share_the_head_stamp_and_bad_frames_are_counted(ros_node, start_node, spin_until):
    proc = start_node("camera_node", width=64, height=48)
    pubs = {
        c: ros_node.create_publisher(CompressedImage, t, topics.VENDOR_QOS) for c, t in topics.CAMERA_TOPICS.items()
    }
    got: dict[str, list[Image]] = {c: [] for c in topics.CAMERAS}
    for c in topics.CAMERAS:
        ros_node.create_subscription(
            Image, topics.camera_image(c), lambda m, c=c: got[c].append(m), topics.RELIABLE_QOS
        )
    diags: list[DiagnosticArray] = []
    ros_node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags.append, topics.DIAGNOSTICS_QOS)
    jpg = simplejpeg.encode_jpeg(np.full((360, 640, 3), (200, 30, 30), np.uint8), colorspace="RGB")

    def now() -> float:
        return ros_node.get_clock().now().nanoseconds * 1e-9

    sent = 0

    def burst(corrupt: bool = False) -> None:
        nonlocal sent
        t = now()
        for i, (c, pub) in enumerate(pubs.items()):
            data = b"\xff\xd8 broken" if corrupt and c == "wrist_left" else jpg
            pub.publish(compressed_jpeg(data, t + 0.003 * i))
        sent += 1

    assert spin_until(
        ros_node,
        lambda: (burst(), ros_node.count_subscribers(topics.CAMERA_TOPICS["head"]) > 0 and len(got["head"]) > 0)[1],
        20,
    ), "camera_node published nothing"
    n0 = len(got["head"])
    for _ in range(5):
        burst(corrupt=True)
        spin_until(ros_node, lambda: False, 0.07)
    for _ in range(10):
        burst()
        spin_until(ros_node, lambda: False, 0.07)
    spin_until(ros_node, lambda: any("corrupt" in kv.key for d in diags for s in d.status for kv in s.values), 3)
    assert proc.poll() is None, "camera_node died"
    assert len(got["head"]) - n0 >= 5
    heads = {stamp_to_sec(m.header.stamp) for m in got["head"]}
    wl = {stamp_to_sec(m.header.stamp) for m in got["wrist_left"]}
    wr = {stamp_to_sec(m.header.stamp) for m in got["wrist_right"]}
    # the wrists arrive (10 good sets were sent after the first), and every wrist image belongs to
    # a set stamped with its head stamp
    assert len(wl) >= 5 and len(wr) >= 5, f"wrist images: left {len(wl)}, right {len(wr)}"
    assert wl <= heads and wr <= heads
    img = image_to_numpy(got["head"][-1])
    assert img.shape == (48, 64, 3) and abs(int(img[..., 0].mean()) - 200) < 10
    keys = {kv.key: kv.value for d in diags for s in d.status if s.name.startswith("camera_node") for kv in s.values}
    assert int(keys.get("wrist_left_corrupt_jpeg", 0)) >= 1

"""docker/fastdds_shm.xml, loaded by real Fast DDS (rclpy's rmw_fastrtps) the way the images load
it: it parses without XMLPARSER errors, gives the process its 32 MiB shared-memory segment, and a
1280x720 rgb8 frame gets through. A run without the profile is the control."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

PROFILE = Path(__file__).resolve().parents[2] / "docker" / "fastdds_shm.xml"

# Publishes a full-size frame to itself, then reports what it received and which Fast DDS
# shared-memory files its own address space maps (this process only, not the other tests').
PROBE = r"""
import time, rclpy
from sensor_msgs.msg import Image
rclpy.init()
node = rclpy.create_node("fastdds_profile_probe")
got = []
node.create_subscription(Image, "/probe/image", lambda m: got.append(len(m.data)), 2)
pub = node.create_publisher(Image, "/probe/image", 2)
img = Image(height=720, width=1280, encoding="rgb8", step=1280 * 3, data=bytes(1280 * 720 * 3))
t0 = time.monotonic()
while len(got) < 3 and time.monotonic() - t0 < 15:
    pub.publish(img)
    rclpy.spin_once(node, timeout_sec=0.05)
maps = {}
for line in open("/proc/self/maps"):
    f = line.split()
    if len(f) >= 6 and f[5].startswith("/dev/shm/fastrtps_"):
        lo, hi = (int(x, 16) for x in f[0].split("-"))
        maps[f[5]] = maps.get(f[5], 0) + hi - lo
print("RECEIVED", len(got), min(got, default=0))
print("MAPPED", max(maps.values(), default=0))
"""


def probe(profile: Path | None) -> tuple[int, int, int, str]:
    env = os.environ.copy()
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    if profile is not None:
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)
    r = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=90, env=env)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    received, size = map(int, re.search(r"RECEIVED (\d+) (\d+)", out).groups())
    mapped = int(re.search(r"MAPPED (\d+)", out).group(1))
    return received, size, mapped, out


@pytest.mark.ros
def test_profile_loads_and_sets_the_shared_memory_segment():
    segment = int(re.search(r"<segment_size>(\d+)</segment_size>", PROFILE.read_text()).group(1))
    assert segment >= 4 * 1280 * 720 * 3, "room for several full-size frames"
    received, size, mapped, out = probe(PROFILE)
    assert "XMLPARSER" not in out, out  # Fast DDS reports profile parse errors under this tag
    assert received >= 3 and size == 1280 * 720 * 3
    assert mapped >= segment, f"no mapped Fast DDS segment of {segment} bytes (largest {mapped})"
    # control: Fast DDS's default segment is far smaller, so the check above means the profile
    _, _, mapped_default, _ = probe(None)
    assert mapped_default < segment

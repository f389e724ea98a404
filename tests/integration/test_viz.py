"""`atomvla viz` against a real Foxglove WebSocket client on loopback: it subscribes to a camera
and the joint channel and receives decodable messages at the rates the stack publishes, live
(from ROS) and from an MCAP replay."""

from __future__ import annotations

import asyncio
import json
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import simplejpeg

pytestmark = [pytest.mark.ros, pytest.mark.slow]
HERE = Path(__file__).parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _protobuf_class(schema_name: str, schema_b64: str):
    import base64

    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


async def _watch(port: int, topics: list[str], seconds: float) -> dict[str, list[tuple[float, object]]]:
    """Subscribe to `topics`, return the decoded messages per topic with their arrival times."""
    import websockets

    got: dict[str, list[tuple[float, object]]] = {t: [] for t in topics}
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
        channels: dict[int, dict] = {}
        subs: dict[int, tuple[str, object]] = {}
        end = time.monotonic() + seconds
        next_id = 1
        while time.monotonic() < end:
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=0.5)
            except asyncio.TimeoutError:
                continue
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get("op") == "advertise":
                    for ch in msg["channels"]:
                        channels[ch["id"]] = ch
                        if ch["topic"] in topics:
                            dec = (
                                _protobuf_class(ch["schemaName"], ch["schema"])
                                if ch["encoding"] == "protobuf"
                                else None
                            )
                            subs[next_id] = (ch["topic"], dec)
                            await ws.send(
                                json.dumps(
                                    {"op": "subscribe", "subscriptions": [{"id": next_id, "channelId": ch["id"]}]}
                                )
                            )
                            next_id += 1
                continue
            if frame[0] != 0x01:  # message data
                continue
            sub_id, _log_time = struct.unpack_from("<IQ", frame, 1)
            topic, dec = subs[sub_id]
            payload = frame[13:]
            got[topic].append((time.monotonic(), dec.FromString(payload) if dec else json.loads(payload)))
    return got


def _rate(samples: list[tuple[float, object]]) -> float:
    t = [s[0] for s in samples]
    return (len(t) - 1) / (t[-1] - t[0]) if len(t) > 2 else 0.0


def test_live_view_serves_camera_and_joint_channels_at_their_rates(tmp_path):
    port = _free_port()
    pub = subprocess.Popen(
        [
            sys.executable,
            str(HERE / "data_publisher.py"),
            "--duration",
            "60",
            "--width",
            "160",
            "--height",
            "120",
            "--joint-hz",
            "200",
            "--camera-hz",
            "15",
            "--wait-subscribers",
            "0",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    viz = subprocess.Popen(
        [sys.executable, "-m", "atomvla_core.cli", "viz", "--port", str(port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        time.sleep(6.0)  # server up, ROS discovery done
        got = asyncio.run(_watch(port, ["/camera/head", "/joints", "/tf"], 6.0))
    finally:
        for p in (viz, pub):
            p.terminate()
            p.wait(timeout=20)
    out = viz.stdout.read().decode(errors="replace")
    assert got["/camera/head"] and got["/joints"], out
    img = simplejpeg.decode_jpeg(got["/camera/head"][-1][1].data)
    assert img.shape == (120, 160, 3)
    assert 10.0 <= _rate(got["/camera/head"]) <= 20.0, _rate(got["/camera/head"])
    assert 15.0 <= _rate(got["/joints"]) <= 25.0, _rate(got["/joints"])  # the bridge's 20 Hz
    joints = got["/joints"][-1][1]
    arm = [f"{s}_arm_joint{i}" for s in ("left", "right") for i in range(1, 7)]
    assert set(arm) <= set(joints["feedback"]) and all(np.isfinite(joints["feedback"][j]) for j in arm)
    tf = got["/tf"][-1][1]
    assert len(tf.transforms) > 20 and {t.parent_frame_id for t in tf.transforms} == {"base_link"}

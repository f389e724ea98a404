"""`atomvla serve` against openpi's own published client (openpi-client's WebsocketClientPolicy,
from its own venv: it pins numpy < 2), our RemotePolicy, raw malformed frames, and the CLI."""

from __future__ import annotations

import json
import threading
import time
import os
import subprocess
import sys
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from atomvla_core.paths import demo_checkpoint
from atomvla_core.serve.client import RemotePolicy, RemotePolicyError
from atomvla_core.serve.server import checkpoint_server

REPO = Path(__file__).resolve().parents[2]
OPENPI_PY = REPO / ".venv" / "openpi-client" / "bin" / "python"

# What openpi's LIBERO example does with the client, plus a malformed request in the middle: the
# client raises the server's error text, and the same connection serves the next request.
OPENPI_SCRIPT = r"""
import json, sys
import numpy as np
from openpi_client import websocket_client_policy
c = websocket_client_policy.WebsocketClientPolicy(host="127.0.0.1", port=int(sys.argv[1]))
meta = c.get_server_metadata()
img = np.load(sys.argv[2])
state = np.linspace(-0.5, 0.5, 14)
r1 = c.infer({"observation/images/head": img, "observation/state": state, "prompt": "put the red cube into the bowl",
              "subtask": "Pick up the red cube", "seed": 7})
lib = c.infer({"observation/image": img, "observation/wrist_image": img, "observation/state": state,
               "prompt": "put the red cube into the bowl", "subtask": "Pick up the red cube", "seed": 7})
try:
    c.infer({"observation/image": img, "observation/state": np.zeros(8), "prompt": "pick up the bowl"})
    err = None
except RuntimeError as e:
    err = str(e)
again = c.infer({"observation/images/head": img, "observation/state": state, "prompt": "put the red cube into the bowl",
                 "subtask": "Pick up the red cube", "seed": 7})
print(json.dumps({"meta": meta, "r1": r1["actions"].tolist(), "dtype": str(r1["actions"].dtype),
                  "libero": lib["actions"].tolist(), "error": err, "again": again["actions"].tolist(),
                  "timing": sorted(r1["server_timing"]), "numpy": np.__version__}))
"""


@pytest.fixture(scope="module")
def server():
    s = checkpoint_server(demo_checkpoint(), "127.0.0.1", 0)
    s.start()
    yield s
    s.stop()


@pytest.fixture(scope="module")
def image(tmp_path_factory):
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (224, 224, 3), dtype=np.uint8)  # openpi's clients send 224 x 224
    path = tmp_path_factory.mktemp("img") / "img.npy"
    np.save(path, img)
    return img, path


def expected(server, img, seed=7):
    return server.policy.predict_chunk(
        {"head": img}, np.linspace(-0.5, 0.5, 14), "put the red cube into the bowl", "Pick up the red cube", seed=seed
    ).astype(np.float32)


def test_openpis_own_client_gets_the_policys_chunk_and_survives_a_bad_request(server, image):
    assert OPENPI_PY.exists(), f"{OPENPI_PY} is made by scripts/setup.sh (make setup)"
    img, path = image
    before = dict(server.counts)
    out = subprocess.run(
        [str(OPENPI_PY), "-c", OPENPI_SCRIPT, str(server.port), str(path)], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr[-3000:]
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["numpy"].startswith("1.")  # really openpi's environment, not ours
    assert r["meta"]["cameras"] == ["head"] and r["meta"]["state_dim"] == 14 and r["meta"]["action_horizon"] == 10
    want = expected(server, img)
    assert r["dtype"] == "float32"
    np.testing.assert_array_equal(np.array(r["r1"], dtype=np.float32), want)  # the in-process chunk, exactly
    np.testing.assert_array_equal(np.array(r["libero"], dtype=np.float32), want)  # LIBERO keys -> the same camera
    np.testing.assert_array_equal(np.array(r["again"], dtype=np.float32), want)
    assert r["error"] is not None and "takes 14 values, got 8" in r["error"], r["error"]
    assert r["timing"] == ["decode_ms", "infer_ms"]
    assert server.counts["requests"] - before.get("requests", 0) == 3
    assert server.counts["bad_requests"] - before.get("bad_requests", 0) == 1


def test_remote_policy_and_malformed_frames(server, image):
    from websockets.sync.client import connect

    img, _ = image
    with RemotePolicy(f"ws://127.0.0.1:{server.port}") as remote:
        assert remote.metadata["server"] == "atomvla"
        chunk = remote.predict_chunk(
            {"head": img}, np.linspace(-0.5, 0.5, 14), "put the red cube into the bowl", "Pick up the red cube", seed=7
        )
        assert chunk.shape == (10, 14)
        np.testing.assert_array_equal(chunk.astype(np.float32), expected(server, img))
        with pytest.raises(RemotePolicyError, match="missing images for cameras"):
            remote.predict_chunk({}, np.zeros(14), "x")
    with connect(f"ws://127.0.0.1:{server.port}", compression=None, max_size=None) as ws:
        ws.recv()  # metadata
        ws.send(b"\xc1 not msgpack")
        assert ws.recv().startswith("bad request: not a msgpack message")
        ws.send("a text frame")
        assert ws.recv() == "bad request: expected a binary msgpack frame, got text"
        ws.send(b"\x93\x01\x02\x03")  # a msgpack list
        assert "expected a dict" in ws.recv()
    with pytest.raises(RemotePolicyError, match="cannot connect"):
        RemotePolicy("ws://127.0.0.1:1", timeout_s=2.0)


def test_atomvla_serve_cli_listens_on_loopback_and_answers_healthz(tmp_path):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "atomvla_core.cli", "serve", "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    try:
        line = ""
        for line in proc.stdout:  # type: ignore[union-attr]
            if "listening on" in line:
                break
        assert "listening on ws://127.0.0.1:" in line, line
        port = int(line.rsplit(":", 1)[1])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/healthz", timeout=10) as r:
            assert r.status == 200 and r.read() == b"OK\n"
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    bad = subprocess.run(
        [sys.executable, "-m", "atomvla_core.cli", "serve", "--checkpoint", str(tmp_path / "none")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and "error:" in bad.stderr, bad.stderr[-2000:]


class Zeros:
    def predict_chunk(self, images, state, instruction, subtask="", *, seed=None, num_steps=None):
        return np.full((10, 14), float(num_steps or 0))


def test_remote_policy_reconnects_to_a_restarted_server_and_passes_num_steps():
    from atomvla_core.serve.server import PolicyServer

    img = np.zeros((8, 8, 3), np.uint8)
    a = PolicyServer(Zeros(), ("head",), 14, {"server": "a", "action_horizon": 10}, "127.0.0.1", 0)
    a.start()
    remote = RemotePolicy(f"ws://127.0.0.1:{a.port}", timeout_s=5.0)
    assert remote.predict_chunk({"head": img}, np.zeros(14), "x", num_steps=3)[0, 0] == 3.0
    a.stop()
    b = PolicyServer(Zeros(), ("head",), 14, {"server": "b", "action_horizon": 10}, "127.0.0.1", a.port)
    b.start()
    try:
        assert remote.predict_chunk({"head": img}, np.zeros(14), "x")[0, 0] == 0.0  # answered by b
        assert remote.reconnects == 1 and remote.metadata["server"] == "b" and remote.chunk_size == 10
    finally:
        remote.close()
        b.stop()


class SlowFirst:
    """Answers num_steps in every cell; the first call is held until the test releases it (after
    the client has given up on it)."""

    def __init__(self) -> None:
        self.calls = 0
        self.release = threading.Event()

    def predict_chunk(self, images, state, instruction, subtask="", *, seed=None, num_steps=None):
        self.calls += 1
        if self.calls == 1:
            assert self.release.wait(30.0)
        return np.full((10, 14), float(num_steps or 0))


def test_a_late_answer_is_never_taken_for_the_next_requests():
    from atomvla_core.serve.server import PolicyServer

    img = np.zeros((8, 8, 3), np.uint8)
    slow = SlowFirst()
    s = PolicyServer(slow, ("head",), 14, {"server": "slow", "action_horizon": 10}, "127.0.0.1", 0)
    s.start()
    try:
        remote = RemotePolicy(f"ws://127.0.0.1:{s.port}", timeout_s=0.5)
        with pytest.raises(RemotePolicyError, match="no answer within 0.5 s"):
            remote.predict_chunk({"head": img}, np.zeros(14), "x", num_steps=7)
        slow.release.set()  # the late answer (7) is produced and sent on the old connection
        end = time.monotonic() + 30.0
        while s.counts["requests"] < 1 and time.monotonic() < end:
            time.sleep(0.01)
        assert s.counts["requests"] == 1
        assert remote.predict_chunk({"head": img}, np.zeros(14), "x", num_steps=2)[0, 0] == 2.0
        assert remote.reconnects == 1
        remote.close()
    finally:
        slow.release.set()
        s.stop()

"""`atomvla serve`: a policy behind a websocket in openpi's protocol (serve/protocol.py).

One thread per connection (websockets' sync server); inferences are serialised by a lock (one
model, torch's own threads). A request the server cannot answer gets a text frame with the
reason and the connection stays open for the next one; the server counts them. GET /healthz
answers 200 (for a load balancer or a container health check). Binds 127.0.0.1 unless told.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from typing import Any, Callable, Protocol, Sequence

import numpy as np

from .protocol import RequestError, observation_from_request, pack, unpack

log = logging.getLogger("atomvla.serve")


class ChunkPolicy(Protocol):
    def predict_chunk(
        self,
        images: dict[str, np.ndarray],
        state: np.ndarray,
        instruction: str,
        subtask: str = "",
        *,
        seed: int | None = None,
        num_steps: int | None = None,
    ) -> np.ndarray: ...


class PolicyServer:
    def __init__(
        self,
        policy: ChunkPolicy,
        cameras: Sequence[str],
        state_dim: int,
        metadata: dict[str, Any] | None = None,
        host: str = "127.0.0.1",
        port: int = 8000,
    ) -> None:
        self.policy, self.cameras, self.state_dim = policy, tuple(cameras), int(state_dim)
        self.metadata = dict(metadata or {})
        self.host, self.port = host, int(port)
        self.counts: Counter[str] = Counter()
        self._lock = threading.Lock()  # one inference at a time
        self._count_lock = threading.Lock()
        self._server: Any = None  # websockets' Server while serving

    # ---- one request, transport aside (tests call it directly)
    def answer(self, frame: bytes | str) -> bytes | str:
        """The reply frame to one request frame: packed actions, or the error text."""
        t0 = time.perf_counter()
        try:
            if isinstance(frame, str):
                raise RequestError("expected a binary msgpack frame, got text")
            try:
                request = unpack(frame)
            except Exception as e:  # msgpack raises several types for garbage
                raise RequestError(f"not a msgpack message ({type(e).__name__}: {e})") from None
            obs = observation_from_request(request, self.cameras, self.state_dim)
            t1 = time.perf_counter()
            with self._lock:
                chunk = self.policy.predict_chunk(
                    obs.images, obs.state, obs.instruction, obs.subtask, seed=obs.seed, num_steps=obs.num_steps
                )
            t2 = time.perf_counter()
            reply = pack(
                {
                    "actions": np.asarray(chunk, dtype=np.float32),
                    "server_timing": {"infer_ms": 1e3 * (t2 - t1), "decode_ms": 1e3 * (t1 - t0)},
                }
            )
        except RequestError as e:
            self._count("bad_requests")
            log.warning("bad request: %s", e)
            return f"bad request: {e}"
        except Exception as e:  # the model failed (or answered something unsendable): say so, keep serving
            self._count("errors")
            log.exception("inference failed")
            return f"inference failed: {type(e).__name__}: {e}"
        self._count("requests")
        return reply

    def _count(self, key: str) -> None:
        with self._count_lock:  # connection threads count side by side
            self.counts[key] += 1

    # ---- transport
    def _handle(self, ws) -> None:
        from websockets.exceptions import ConnectionClosed

        self._count("connections")
        log.info("connection from %s", ws.remote_address)
        try:
            ws.send(pack(self.metadata))
            for frame in ws:
                ws.send(self.answer(frame))
        except ConnectionClosed:
            pass

    @staticmethod
    def _health(connection, request):
        if request.path == "/healthz":
            return connection.respond(200, "OK\n")
        return None

    def serve_forever(self, ready: Callable[[int], None] | None = None) -> None:
        """Serve until stop(); `ready(port)` is called once listening (port 0: an ephemeral one)."""
        from websockets.sync.server import serve

        with serve(
            self._handle, self.host, self.port, compression=None, max_size=None, process_request=self._health
        ) as server:
            self._server = server
            self.port = server.socket.getsockname()[1]
            if ready is not None:
                ready(self.port)
            server.serve_forever()

    def start(self) -> threading.Thread:
        """serve_forever in a daemon thread; returns once listening (self.port is set)."""
        up = threading.Event()
        t = threading.Thread(target=self.serve_forever, kwargs={"ready": lambda _p: up.set()}, daemon=True)
        t.start()
        if not up.wait(30.0):
            raise RuntimeError(f"policy server did not start listening on {self.host}:{self.port}")
        return t

    def stop(self) -> None:
        if self._server is not None:
            self._server.shutdown()


def checkpoint_server(checkpoint, host: str = "127.0.0.1", port: int = 8000, device: str = "cpu") -> PolicyServer:
    """A PolicyServer for an AtomVLA checkpoint, with metadata describing what it expects."""
    from atomvla_core.eval.policies import load_checkpoint
    from atomvla_core.robot.embodiment import LIBERO_PANDA

    from .protocol import IMAGE_PREFIX, LIBERO_IMAGE_KEYS

    from atomvla_core.model.checkpoint import read_training_data

    policy = load_checkpoint(checkpoint, device=device)
    cfg = policy.config
    cameras = tuple(cfg.backbone.cameras)
    libero = cfg.embodiment == LIBERO_PANDA.name
    meta = {
        "server": "atomvla",
        "checkpoint": str(checkpoint),
        "cameras": list(cameras),
        "state_dim": int(cfg.head.state_dim),
        "action_dim": int(cfg.head.action_dim),
        "action_horizon": int(cfg.head.chunk_size),
        "image_keys": list(LIBERO_IMAGE_KEYS[: len(cameras)]) if libero else [IMAGE_PREFIX + c for c in cameras],
        "image_size": [int(x) for x in cfg.backbone.image_size],  # (height, width) the model reads
        "embodiment": cfg.embodiment,
        # instruction_subtask: send the current atomic subtask as "subtask" (the LIBERO harness does)
        "input_mode": cfg.backbone.input_mode,
        # what it trained on (and its ancestors), so a remote evaluation can refuse its training layouts
        "training_data": read_training_data(checkpoint),
    }
    return PolicyServer(policy, cameras, int(cfg.head.state_dim), meta, host, port)

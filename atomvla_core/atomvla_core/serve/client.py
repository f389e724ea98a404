"""RemotePolicy: the policy's predict_chunk() answered by a server in openpi's protocol (ours,
`atomvla serve`, or openpi's own serve_policy.py), so a GPU host can serve the robot."""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from .protocol import IMAGE_PREFIX, NUM_STEPS_KEY, PROMPT_KEY, SEED_KEY, STATE_KEY, SUBTASK_KEY, pack, unpack


class RemotePolicyError(RuntimeError):
    """The server answered with an error text, or the connection failed."""


class RemotePolicy:
    def __init__(self, uri: str = "ws://127.0.0.1:8000", timeout_s: float = 30.0) -> None:
        if not uri.startswith(("ws://", "wss://")):
            uri = f"ws://{uri}"
        self.uri = uri
        self._timeout = timeout_s
        self.reconnects = 0
        self._ws: Any = None
        self._connect()

    def _connect(self) -> None:
        """Open a connection and read the server's metadata; the socket is kept only once both
        worked (a late metadata frame must never be read as a reply)."""
        from websockets.exceptions import WebSocketException
        from websockets.sync.client import connect

        ws = None
        try:
            ws = connect(self.uri, compression=None, max_size=None, open_timeout=self._timeout)
            first = ws.recv(timeout=self._timeout)
        except (OSError, TimeoutError, WebSocketException) as e:  # refused, 503 while shutting down, ...
            if ws is not None:
                ws.close()
            raise RemotePolicyError(f"cannot connect to the policy server at {self.uri}: {e!r}") from None
        if isinstance(first, str):
            ws.close()
            raise RemotePolicyError(f"policy server {self.uri} refused the connection: {first}")
        self.metadata: dict[str, Any] = unpack(first)
        self._ws = ws

    def _drop(self) -> None:
        """Forget the connection (after a timeout or an error): an answer still on its way must not
        be taken for the next request's; the next call connects anew."""
        ws, self._ws = self._ws, None
        if ws is not None:
            try:
                ws.close()
            except Exception:  # closing a broken socket: nothing more to do
                pass

    def _round_trip(self, frame: bytes) -> bytes | str:
        if self._ws is None:
            self._connect()
            self.reconnects += 1
        assert self._ws is not None
        self._ws.send(frame)
        reply: bytes | str = self._ws.recv(timeout=self._timeout)
        return reply

    @property
    def chunk_size(self) -> int:
        return int(self.metadata["action_horizon"])

    @property
    def cameras(self) -> tuple[str, ...]:
        return tuple(self.metadata.get("cameras", ()))

    @property
    def image_size(self) -> tuple[int, int] | None:
        """(height, width) the served model reads, when the server says (ours does)."""
        hw = self.metadata.get("image_size")
        return (int(hw[0]), int(hw[1])) if hw else None

    def infer(self, request: Mapping[str, Any]) -> dict[str, Any]:
        """One raw request dict -> the server's reply dict (openpi's BasePolicy.infer). A dropped
        connection is opened again once per call (a restarted server); if that fails too, or no
        answer comes within the timeout, the call raises RemotePolicyError and the connection is
        dropped (policy_node counts it and the streamer holds the robot)."""
        from websockets.exceptions import ConnectionClosed, WebSocketException

        frame = pack(dict(request))
        try:
            try:
                reply = self._round_trip(frame)
            except ConnectionClosed:  # the server went away since the last call: once more
                self._drop()
                reply = self._round_trip(frame)
        except TimeoutError:
            self._drop()
            raise RemotePolicyError(f"policy server {self.uri}: no answer within {self._timeout} s") from None
        except (OSError, WebSocketException) as e:
            self._drop()
            raise RemotePolicyError(f"policy server {self.uri}: {e!r}") from None
        if isinstance(reply, str):
            raise RemotePolicyError(f"policy server {self.uri}: {reply}")
        out: dict[str, Any] = unpack(reply)
        return out

    def predict_chunk(
        self,
        images: Mapping[str, np.ndarray],
        state: np.ndarray,
        instruction: str,
        subtask: str = "",
        *,
        seed: int | None = None,
        num_steps: int | None = None,
    ) -> np.ndarray:
        """(N, action_dim) chunk, as AtomVLAPolicy.predict_chunk, computed by the server. Only the
        cameras the server reads (its metadata's `cameras`, when it says) are sent."""
        wanted = set(self.cameras) or set(images)
        req: dict[str, Any] = {IMAGE_PREFIX + k: np.asarray(v) for k, v in images.items() if k in wanted}
        req[STATE_KEY] = np.asarray(state, dtype=np.float64)
        req[PROMPT_KEY] = instruction
        if subtask:
            req[SUBTASK_KEY] = subtask
        if seed is not None:
            req[SEED_KEY] = int(seed)
        if num_steps:
            req[NUM_STEPS_KEY] = int(num_steps)
        return np.asarray(self.infer(req)["actions"], dtype=np.float64)

    def close(self) -> None:
        self._drop()

    def __enter__(self) -> "RemotePolicy":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""What the LIBERO harness asks for actions (run in .venv/libero).

ServerPolicy: any policy served with openpi's websocket protocol (`atomvla serve`, openpi's
serve_policy.py), through openpi-client's own WebsocketClientPolicy, so the harness sends exactly
what openpi's LIBERO client sends.
SweepPolicy: a fixed, deterministic motion that reads the cameras at every re-plan and never
solves a task: the harness's own checks and benchmarks/libero_throughput.py (full-length episodes).
(The scripted expert is expert.py.)
"""

from __future__ import annotations

import time
from typing import Any
from urllib.parse import urlparse

import numpy as np

from .subtasks import SubtaskTracker
from .protocol import ProtocolError, check_actions


class ServerPolicy:
    needs_images = True

    def __init__(self, url: str, connect_timeout_s: float = 120.0) -> None:
        u = urlparse(url if "://" in url else f"ws://{url}")
        if u.scheme not in ("ws", "wss") or not u.hostname:
            raise ProtocolError(f"--server: expected ws://HOST:PORT, got {url!r}")
        from openpi_client.websocket_client_policy import WebsocketClientPolicy

        self.url = url
        deadline = time.monotonic() + connect_timeout_s
        # openpi's client waits for the server itself, but forever: bound it so a wrong URL fails
        import socket

        while True:
            try:
                socket.create_connection((u.hostname, u.port or 80), timeout=2.0).close()
                break
            except OSError as e:
                if time.monotonic() > deadline:
                    raise ProtocolError(f"--server {url}: nothing answers there ({e})") from None
                time.sleep(0.5)
        self._client = WebsocketClientPolicy(host=f"{u.scheme}://{u.hostname}", port=u.port)
        self.metadata: dict[str, Any] = dict(self._client.get_server_metadata() or {})
        self._tracker: SubtaskTracker | None = None

    @property
    def image_size(self) -> int | None:
        """The square input size the server asks for, when its metadata says one (else None)."""
        size = self.metadata.get("image_size")
        if isinstance(size, (list, tuple)) and len(size) == 2 and int(size[0]) == int(size[1]):
            return int(size[0])
        if isinstance(size, int):
            return size
        return None

    @property
    def wants_subtask(self) -> bool:
        """An AtomVLA server conditioned on the subtask says so in its metadata (input_mode)."""
        return self.metadata.get("input_mode") == "instruction_subtask"

    def reset(self, env: Any) -> None:
        """A new episode: the server keeps no episode state; the subtask tracker starts over."""
        self._tracker = None

    def observe(self, action: np.ndarray) -> None:
        """The harness executed `action` (the tracker moves on from the pick once it has grasped)."""
        if self._tracker is not None:
            self._tracker.observe(action)

    def infer(self, element: dict) -> np.ndarray:
        if self.wants_subtask:
            if self._tracker is None:
                self._tracker = SubtaskTracker(str(element.get("prompt", "")))
            element = {**element, "subtask": self._tracker.current}
        try:
            out = self._client.infer(element)
        except Exception as e:  # openpi's client raises RuntimeError with the server's error text
            raise ProtocolError(f"the policy server at {self.url} failed: {e}") from None
        if not isinstance(out, dict) or "actions" not in out:
            raise ProtocolError(f"the policy server answered {type(out).__name__} without 'actions'")
        return check_actions(out["actions"])


class SweepPolicy:
    """Sweeps the arm down and sideways, opening and closing the gripper, so the observations change
    from one request to the next; counts its requests."""

    needs_images = True

    def __init__(self) -> None:
        self.calls = 0

    def reset(self, env: Any) -> None:
        self.calls = 0

    def infer(self, element: dict) -> np.ndarray:
        if "observation/image" not in element:
            raise ProtocolError("SweepPolicy reads the cameras: give it the protocol's request")
        self.calls += 1
        a = np.zeros((8, 7))
        a[:, 1] = 0.4 * np.sin(self.calls)
        a[:, 2] = -0.5
        a[:, 6] = 1.0 if self.calls % 2 else -1.0
        return a

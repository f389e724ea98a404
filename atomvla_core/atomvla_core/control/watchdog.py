"""ChunkWatchdog: has the present gone uncovered by any valid chunk for longer than the timeout?"""

from __future__ import annotations


class ChunkWatchdog:
    def __init__(self, timeout: float) -> None:
        if timeout <= 0:
            raise ValueError(f"chunk_timeout must be > 0 s, got {timeout}")
        self.timeout = float(timeout)
        self.covered_until: float | None = None  # time of the last step of the newest valid chunk

    def feed(self, chunk_end: float) -> None:
        self.covered_until = chunk_end

    def clear(self) -> None:
        self.covered_until = None

    def expired(self, now: float) -> bool:
        return self.covered_until is not None and now - self.covered_until > self.timeout

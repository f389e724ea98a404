"""Synchronise camera frames on the head camera's stamp (the live counterpart of episode extraction).

Each camera keeps a short buffer of (stamp, frame). When a head frame arrives, every other camera
contributes its frame nearest in stamp, provided |skew| <= max_skew; the set is emitted with the
head stamp as its one shared stamp. A set is dropped (and counted) when a camera has no frame
within the skew, or when the head frame is older than max_age at the time of matching. Times are
passed in (seconds), so tests drive it with a synthetic clock.
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Generic, TypeVar

T = TypeVar("T")


@dataclass(frozen=True)
class SyncConfig:
    cameras: tuple[str, ...] = ("head", "wrist_left", "wrist_right")
    reference: str = "head"
    max_skew: float = 0.04  # s; cameras at 15 Hz are 67 ms apart, so half a period and a bit less
    max_age: float = 0.3  # s; a head frame older than this when matched is useless to the policy
    buffer: int = 8  # frames kept per camera
    wait_for_partners: float = 0.05  # s a head frame may wait for a later-stamped partner

    def __post_init__(self) -> None:
        if self.reference not in self.cameras:
            raise ValueError(f"reference camera {self.reference!r} not in {self.cameras}")


@dataclass
class FrameSynchronizer(Generic[T]):
    config: SyncConfig = field(default_factory=SyncConfig)

    def __post_init__(self) -> None:
        self._buf: dict[str, deque[tuple[float, T]]] = {
            c: deque(maxlen=self.config.buffer) for c in self.config.cameras
        }
        self._pending: deque[float] = deque(maxlen=self.config.buffer)  # head stamps not yet matched
        self.counts: Counter[str] = Counter()
        self._last_emitted = float("-inf")

    def add(self, camera: str, stamp: float, frame: T, now: float) -> list[tuple[float, dict[str, T]]]:
        """Add a frame; returns the sets (stamp, {camera: frame}) completed by it, oldest first."""
        if camera not in self._buf:
            raise KeyError(f"unknown camera {camera!r}; expected one of {self.config.cameras}")
        buf = self._buf[camera]
        if buf and stamp <= buf[-1][0]:
            self.counts[f"{camera}_out_of_order"] += 1
            return []
        buf.append((stamp, frame))
        self.counts[f"{camera}_frames"] += 1
        if camera == self.config.reference:
            self._pending.append(stamp)
        return self.poll(now)

    def poll(self, now: float) -> list[tuple[float, dict[str, T]]]:
        """Match pending head frames; call it periodically so timeouts are applied."""
        out = []
        while self._pending:
            ref = self._pending[0]
            if now - ref > self.config.max_age:
                self._pending.popleft()
                self.counts["dropped_too_old"] += 1
                continue
            match, waiting = self._match(ref, now)
            if waiting:
                break
            self._pending.popleft()
            if match is None:
                self.counts["dropped_no_partner"] += 1
                continue
            self._last_emitted = ref
            self.counts["sets"] += 1
            out.append((ref, match))
        return out

    def _match(self, ref: float, now: float) -> tuple[dict[str, T] | None, bool]:
        frames: dict[str, T] = {}
        for cam, buf in self._buf.items():
            best = min(buf, key=lambda sf: abs(sf[0] - ref), default=None)
            ok = best is not None and abs(best[0] - ref) <= self.config.max_skew
            if not ok:
                # A partner stamped later may still arrive: wait a little before giving up.
                newest = buf[-1][0] if buf else float("-inf")
                if newest < ref and now - ref < self.config.wait_for_partners:
                    return None, True
                return None, False
            assert best is not None  # ok above
            frames[cam] = best[1]
        return frames, False

"""When each recorded message is due during a replay (`atomvla bag play`), ROS-free.

Messages are replayed in log-time order (the time the recorder received them, as `ros2 bag play`
does) at `rate` x the recorded speed: message m is due at (log_m - t_start) / rate seconds after
playback starts, loop n adds n x the bag's duration / rate. The player (atomvla_ros.tools.bag_player)
sleeps until each due time and publishes; /clock ticks carry `bag_time_at(elapsed)`.

MCAP chunks may overlap in time, so messages are read window by window (`window_s` of log time,
sorted inside each window): memory stays bounded by one window of data for any bag size.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

from atomvla_core.data.mcap_reader import BagError, BagReader, ChannelInfo, TruncatedBagWarning

from .errors import EvalInputError

NS = 1_000_000_000


@dataclass(frozen=True)
class PlaybackConfig:
    rate: float = 1.0
    topics: tuple[str, ...] | None = None  # None: every topic
    loop: bool = False
    start_offset_s: float = 0.0  # skip this much of the bag's beginning
    window_s: float = 2.0  # reorder window (log time)

    def __post_init__(self) -> None:
        if not self.rate > 0:
            raise EvalInputError(f"--rate {self.rate}: must be > 0")
        if self.start_offset_s < 0:
            raise EvalInputError(f"--start-offset {self.start_offset_s}: must be >= 0")
        if not self.window_s > 0:
            raise EvalInputError("window_s must be > 0")


@dataclass(frozen=True)
class PlaybackItem:
    due_s: float  # seconds after playback start
    log_time_ns: int  # recorded receive time
    publish_time_ns: int
    channel: ChannelInfo
    data: bytes
    loop: int

    @property
    def topic(self) -> str:
        return self.channel.topic


class PlaybackSchedule:
    """The replay plan of one bag; iterate it for the messages in due order."""

    def __init__(self, path: str | Path, config: PlaybackConfig = PlaybackConfig()) -> None:
        self.path = Path(path)
        self.config = config
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TruncatedBagWarning)
            try:
                self.reader = BagReader(self.path, warn=False)
            except BagError as e:
                raise EvalInputError(str(e)) from None
        self.damage = self.reader.damage.summary() if self.reader.damage else None
        topics = self.reader.topics()
        if config.topics is not None:
            missing = [t for t in config.topics if t not in topics]
            if missing:
                raise EvalInputError(f"{self.path}: no topic(s) {missing} in the bag; it has {sorted(topics)}")
            topics = {t: topics[t] for t in config.topics}
        if not topics:
            raise EvalInputError(f"{self.path}: the bag has no topics to play")
        self.channels: dict[str, ChannelInfo] = topics
        if not self.reader.chunks:
            raise EvalInputError(f"{self.path}: no readable messages ({self.damage or 'empty bag'})")
        first = min(c.start_ns for c in self.reader.chunks)
        self.end_ns = max(c.end_ns for c in self.reader.chunks)
        self.start_ns = first + int(config.start_offset_s * NS)
        if self.start_ns > self.end_ns:
            raise EvalInputError(
                f"--start-offset {config.start_offset_s}: the bag is only {(self.end_ns - first) / NS:.2f} s long"
            )

    @property
    def duration_s(self) -> float:
        """Recorded span played per loop, in bag time."""
        return (self.end_ns - self.start_ns) / NS

    @property
    def loop_period_s(self) -> float:
        return self.duration_s / self.config.rate

    def bag_time_at(self, elapsed_s: float) -> int:
        """The bag time (ns) the replay is at, `elapsed_s` after it started (for /clock)."""
        p = self.loop_period_s
        if self.config.loop and p > 0:
            elapsed_s = elapsed_s % p
        return self.start_ns + int(min(elapsed_s, p) * self.config.rate * NS)

    def _one_pass(self, loop: int) -> Iterator[PlaybackItem]:
        w = int(self.config.window_s * NS)
        topics = list(self.channels)
        offset = loop * self.loop_period_s
        t = self.start_ns
        while t <= self.end_ns:
            batch = sorted(
                self.reader.iter_messages(topics=topics, start_ns=t, end_ns=t + w), key=lambda m: m.log_time_ns
            )  # stable: equal stamps keep file order
            for m in batch:
                yield PlaybackItem(
                    offset + (m.log_time_ns - self.start_ns) / NS / self.config.rate,
                    m.log_time_ns,
                    m.publish_time_ns,
                    m.channel,
                    m.data,
                    loop,
                )
            t += w

    def __iter__(self) -> Iterator[PlaybackItem]:
        loop = 0
        while True:
            yield from self._one_pass(loop)
            if not self.config.loop:
                return
            loop += 1


def with_clock(items: Iterable[PlaybackItem], hz: float | None) -> Iterator[tuple[float, PlaybackItem | None]]:
    """(due_s, item) in due order with /clock ticks (item None) every 1/hz s interleaved; hz None: none.
    A tick due at the same time as a message comes first, so a subscriber's clock is never behind."""
    if hz is None:
        for it in items:
            yield it.due_s, it
        return
    if not hz > 0:
        raise EvalInputError(f"--clock-hz {hz}: must be > 0")
    k = 0
    for it in items:
        while k / hz <= it.due_s:
            yield k / hz, None
            k += 1
        yield it.due_s, it
    yield k / hz, None  # the bag's end time

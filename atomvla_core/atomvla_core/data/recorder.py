"""The recorder's logic, ROS-free: episode state machine, bounded write queue, counters, rates.

atomvla_ros.recorder_node feeds it serialized messages from raw subscriptions and maps its
start/stop/discard to std_srvs/Trigger services; everything else happens here:

  on_message(topic, cdr_bytes, recv_ns, pub_ns, seq)   any thread; never blocks: while recording the
                                                       message is queued, or dropped and counted
                                                       when the queue is full
  start(metadata) / stop(outcome) / discard()           one file per episode, written by one
                                                       writer thread (FIFO: a stop is applied after
                                                       every message queued before it)
  status(now_ns)                                        counts, rates, drops, file, elapsed time

Publisher-side losses show up as gaps in the publication sequence numbers (`seq_gaps`), counted
per topic, because a best-effort subscription never tells about them otherwise.
"""

from __future__ import annotations

import datetime as _dt
import queue
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

from . import cdr
from .mcap_writer import ChunkPolicy, EpisodeMetadata, McapEpisodeWriter
from .qos import QosProfile
from .recording_topics import INSTRUCTION, RecordedTopic


@dataclass(frozen=True)
class RecorderConfig:
    out_dir: Path
    file_prefix: str = "episode"
    chunking: ChunkPolicy = ChunkPolicy()
    queue_size: int = 4096  # messages; at 3 x 30 Hz cameras + 2 kHz joints that is ~2 s of data
    idle_flush_s: float = 0.1  # how often the writer thread closes a stale chunk when idle
    stop_timeout_s: float = 30.0  # how long stop() waits for the queue to drain into the file


@dataclass
class TopicCounters:
    topic: str
    type_name: str
    qos: tuple[QosProfile, ...]
    received: int = 0  # since the node started
    episode: int = 0  # queued into the current episode
    written: int = 0  # written into the current episode
    drops: int = 0  # queue full, current episode
    seq_gaps: int = 0  # publisher sequence numbers skipped, current episode
    last_seq: int | None = None
    latched: bool = False  # transient-local: the last message is replayed into each new episode
    last_message: tuple[bytes, int, int | None] | None = None
    _rate_count: int = 0
    _rate_t: int | None = None
    rate_hz: float = 0.0


@dataclass
class RecorderStatus:
    state: str  # "idle" | "recording" | "error"
    file: str
    elapsed_s: float
    queue_depth: int
    episodes_saved: int
    last_result: str
    error: str
    topics: dict[str, TopicCounters] = field(default_factory=dict)

    @property
    def drops(self) -> int:
        return sum(t.drops for t in self.topics.values())


_STOP = object()


class EpisodeRecorder:
    def __init__(
        self,
        config: RecorderConfig,
        topics: list[RecordedTopic] | tuple[RecordedTopic, ...],
        clock_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self.config = config
        self.clock_ns = clock_ns
        self.counters = {
            t.topic: TopicCounters(t.topic, t.type_name, (t.qos,), latched=t.qos.durability == "transient_local")
            for t in topics
        }
        self._queue: queue.Queue = queue.Queue(maxsize=config.queue_size)
        self._lock = threading.Lock()
        self._writer: McapEpisodeWriter | None = None
        self._started_ns = 0
        self.latest_instruction = ""
        self.episodes_saved = 0
        self.last_result = ""
        self.error = ""
        self._n = 0
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._thread.start()

    # ---- hot path (executor thread)
    def on_message(
        self, topic: str, data: bytes, recv_ns: int, pub_ns: int | None = None, seq: int | None = None
    ) -> None:
        c = self.counters.get(topic)
        if c is None:
            return
        c.received += 1
        if c.latched:
            c.last_message = (data, recv_ns, pub_ns)
        w = self._writer
        if topic == INSTRUCTION:
            try:
                self.latest_instruction = cdr.decode_string(data)
            except cdr.CdrError:
                pass
            else:
                # the instruction may arrive only after start(): an episode without one takes it
                if w is not None and not w.metadata.instruction and self.latest_instruction:
                    w.update_metadata(instruction=self.latest_instruction)
        if w is None:
            c.last_seq = seq
            return
        if seq is not None and c.last_seq is not None and seq > c.last_seq + 1:
            c.seq_gaps += seq - c.last_seq - 1
        c.last_seq = seq
        try:
            self._queue.put_nowait((w, topic, data, recv_ns, pub_ns))
            c.episode += 1
        except queue.Full:
            c.drops += 1

    def set_offered_qos(self, topic: str, profiles: list[QosProfile] | tuple[QosProfile, ...]) -> None:
        """What the publishers actually offer (discovered from the graph), used from the next start."""
        if topic in self.counters and profiles:
            self.counters[topic].qos = tuple(profiles)

    # ---- episode control (service threads)
    @property
    def recording(self) -> bool:
        return self._writer is not None

    def _next_path(self) -> Path:
        stamp = _dt.datetime.now().strftime("%Y%m%d_%H%M%S")
        while True:
            self._n += 1
            p = self.config.out_dir / f"{self.config.file_prefix}_{stamp}_{self._n:03d}.mcap"
            if not p.exists():
                return p

    def start(self, metadata: EpisodeMetadata) -> tuple[bool, str]:
        with self._lock:
            if self._writer is not None:
                return False, f"already recording {self._writer.path}"
            if not metadata.instruction and self.latest_instruction:
                metadata = replace(metadata, instruction=self.latest_instruction)
            try:
                self.config.out_dir.mkdir(parents=True, exist_ok=True)
                w = McapEpisodeWriter(self._next_path(), metadata, self.config.chunking)
                for c in self.counters.values():
                    w.add_topic(c.topic, c.type_name, c.qos)
            except (OSError, ValueError, LookupError) as e:
                self.error = f"cannot start an episode: {e}"
                return False, self.error
            for c in self.counters.values():
                c.episode = c.written = c.drops = c.seq_gaps = 0
            self.error = ""
            self._started_ns = self.clock_ns()
            # Latched topics (the instruction) were received before the episode began: replay
            # their last message at the start, as a fresh rosbag2 subscription would receive it.
            for c in self.counters.values():
                if c.latched and c.last_message is not None:
                    data, _recv, pub = c.last_message
                    self._queue.put((w, c.topic, data, self._started_ns, pub))
                    c.episode += 1
            self._writer = w
            self.last_result = f"recording {w.path.name}"
            return True, f"recording {w.path}"

    def _finish(self, item: tuple) -> tuple[bool, str]:
        done = threading.Event()
        result: list = []
        try:
            self._queue.put((*item, done, result), timeout=self.config.stop_timeout_s)
        except queue.Full:
            return False, "writer queue stuck; episode not closed"
        if not done.wait(self.config.stop_timeout_s):
            return False, "timed out waiting for the writer thread"
        return result[0]

    def stop(self, outcome: str, operator_notes: str | None = None) -> tuple[bool, str]:
        if outcome not in ("success", "failure", "unknown"):
            return False, f"unknown outcome {outcome!r}"
        with self._lock:
            w, self._writer = self._writer, None
        if w is None:
            return False, "not recording"
        ok, msg = self._finish(("close", w, outcome, operator_notes))
        if ok:
            self.episodes_saved += 1
        self.last_result = msg
        return ok, msg

    def discard(self) -> tuple[bool, str]:
        with self._lock:
            w, self._writer = self._writer, None
        if w is None:
            return False, "not recording"
        ok, msg = self._finish(("discard", w))
        self.last_result = msg
        return ok, msg

    # ---- writer thread
    def _run(self) -> None:
        current: McapEpisodeWriter | None = None
        while True:
            try:
                item = self._queue.get(timeout=self.config.idle_flush_s)
            except queue.Empty:
                if current is not None and not current.closed:
                    try:
                        current.flush_if_stale(self.clock_ns())
                    except OSError as e:
                        self.error = f"write failed: {e}"
                continue
            if item is _STOP:
                return
            kind = item[0]
            if kind == "close" or kind == "discard":
                w = item[1]
                done, result = item[-2], item[-1]
                try:
                    if kind == "close":
                        path = w.close(outcome=item[2], operator_notes=item[3])
                        total = w.message_count
                        result.append((True, f"saved {path} ({total} messages, outcome {item[2]})"))
                    else:
                        w.abort(delete=True)
                        result.append((True, f"discarded {w.path.name}"))
                except OSError as e:
                    self.error = f"closing {w.path} failed: {e}"
                    result.append((False, self.error))
                current = None
                done.set()
                continue
            w, topic, data, recv_ns, pub_ns = item
            if w.closed:
                continue
            current = w
            try:
                w.write(topic, data, recv_ns, pub_ns)
                self.counters[topic].written += 1
            except OSError as e:  # disk full, removed drive: keep running, report, keep counting
                self.error = f"write failed: {e}"

    # ---- status
    def status(self, now_ns: int | None = None) -> RecorderStatus:
        now = self.clock_ns() if now_ns is None else now_ns
        for c in self.counters.values():
            if c._rate_t is not None and now > c._rate_t:
                c.rate_hz = (c.received - c._rate_count) / ((now - c._rate_t) / 1e9)
            c._rate_count, c._rate_t = c.received, now
        w = self._writer
        state = "error" if self.error else ("recording" if w is not None else "idle")
        return RecorderStatus(
            state=state,
            file=str(w.path) if w is not None else "",
            elapsed_s=(now - self._started_ns) / 1e9 if w is not None else 0.0,
            queue_depth=self._queue.qsize(),
            episodes_saved=self.episodes_saved,
            last_result=self.last_result,
            error=self.error,
            topics=self.counters,
        )

    def close(self) -> None:
        """Shut down: an open episode is saved with outcome 'unknown' (never silently lost)."""
        if self._writer is not None:
            self.stop("unknown")
        self._queue.put(_STOP)
        self._thread.join(timeout=self.config.stop_timeout_s)

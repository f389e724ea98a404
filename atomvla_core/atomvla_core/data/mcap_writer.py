"""One demonstration episode -> one MCAP file that rosbag2 itself can read.

ros2 profile, ros2msg schemas (the full concatenated text rosbag2 writes), CDR payloads, channel
metadata `offered_qos_profiles` + `topic_type_hash`, a `rosbag2` metadata record
(`serialized_metadata`: the bag's metadata.yaml content, version 9) and an `atomvla` metadata
record with instruction / operator notes / outcome.

Crash safety: data reaches the file one chunk at a time, so a SIGKILL loses at most the open
chunk. A chunk closes when it holds `chunk_bytes` or spans `max_chunk_duration_s` of log time,
whichever comes first, and is handed to the OS at once (unbuffered file; `fsync=True` also survives
power loss). Defaults: 4 MiB / 0.5 s. At the R1 Lite's data rates (3 JPEG cameras at 15-30 Hz,
~4-18 MB/s, plus ~0.4 MB/s of joints) the byte limit closes a chunk every 0.2-1 s and the time
limit caps it at 0.5 s, so the loss bound is <= 0.5 s of data (<= 1 s promised). Call
`flush_if_stale(now_ns)` when no message arrives for a while, so an idle stream's last chunk
does not stay open.

Example (the scripted expert and the recorder both write this way):
    with McapEpisodeWriter(path, EpisodeMetadata(instruction="put the red cube into the bowl")) as w:
        w.add_topic("/hdas/feedback_arm_left", "sensor_msgs/msg/JointState", VENDOR_QOS)
        w.write("/hdas/feedback_arm_left", cdr.encode_joint_state(t_ns, q6), log_time_ns=t_ns)
        w.set_outcome("success")
"""

from __future__ import annotations

import datetime as _dt
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import yaml
from mcap.data_stream import RecordBuilder
from mcap.records import Channel, Schema
from mcap.writer import CompressionType, Writer

from . import cdr
from .message_definitions import get_definition
from .qos import DEFAULT_QOS, QosProfile, dump_qos_profiles

EPISODE_METADATA_NAME = "atomvla"
ROSBAG2_METADATA_NAME = "rosbag2"
ROSBAG2_METADATA_VERSION = 9
Outcome = Literal["success", "failure", "unknown", "in_progress"]
LIBRARY = "atomvla_core.data"


@dataclass(frozen=True)
class ChunkPolicy:
    """When a chunk is closed and written. Smaller -> less lost in a crash, slightly larger files."""

    chunk_bytes: int = 4 * 1024 * 1024
    max_chunk_duration_s: float = 0.5
    compression: Literal["none", "zstd", "lz4"] = "none"  # JPEG does not compress; rosbag2 default
    fsync: bool = False

    def __post_init__(self) -> None:
        if self.chunk_bytes < 1024:
            raise ValueError(f"chunk_bytes={self.chunk_bytes}: use at least 1024")
        if not self.max_chunk_duration_s > 0:
            raise ValueError(f"max_chunk_duration_s={self.max_chunk_duration_s}: must be > 0")


@dataclass(frozen=True)
class EpisodeMetadata:
    """What the `atomvla` MCAP metadata record holds (all values become strings)."""

    instruction: str = ""
    operator_notes: str = ""
    outcome: Outcome = "in_progress"
    operator: str = ""
    source: str = ""  # "teleop", "scripted_expert", "policy"
    extra: dict[str, str] = field(default_factory=dict)

    def to_record(self) -> dict[str, str]:
        rec = {
            "format": "atomvla_episode/1",
            "instruction": self.instruction,
            "operator_notes": self.operator_notes,
            "outcome": self.outcome,
            "operator": self.operator,
            "source": self.source,
        }
        rec.update({str(k): str(v) for k, v in self.extra.items()})
        return rec

    @classmethod
    def from_record(cls, rec: dict[str, str]) -> "EpisodeMetadata":
        known = {"format", "instruction", "operator_notes", "outcome", "operator", "source"}
        outcome = rec.get("outcome", "unknown")
        if outcome not in ("success", "failure", "unknown", "in_progress"):
            outcome = "unknown"
        return cls(
            instruction=rec.get("instruction", ""),
            operator_notes=rec.get("operator_notes", ""),
            outcome=outcome,  # type: ignore[arg-type]
            operator=rec.get("operator", ""),
            source=rec.get("source", ""),
            extra={k: v for k, v in rec.items() if k not in known},
        )


class _UnbufferedSink:
    """File sink without a user-space buffer: every record mcap writes goes straight to the OS.

    (mcap wraps a raw FileIO into a BufferedWriter, which would hold back up to 8 KiB.)
    """

    def __init__(self, path: Path, fsync: bool) -> None:
        self._f = open(path, "wb", buffering=0)
        self._pos = 0
        self._fsync = fsync

    def write(self, data: bytes | bytearray | memoryview) -> int:
        view = memoryview(data)
        while view:
            n = self._f.write(view)
            view = view[n:]
        self._pos += len(data)
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        if self._fsync:
            os.fsync(self._f.fileno())

    def close(self) -> None:
        self._f.close()


@dataclass
class TopicStats:
    topic: str
    type_name: str
    channel_id: int
    qos: tuple[QosProfile, ...]
    type_hash: str
    count: int = 0
    bytes: int = 0
    first_log_ns: int | None = None
    last_log_ns: int | None = None


def _compression(name: str) -> CompressionType:
    return {"none": CompressionType.NONE, "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}[name]


class McapEpisodeWriter:
    """Writes one episode. Not thread-safe: one writer thread owns it."""

    def __init__(
        self,
        path: str | Path,
        metadata: EpisodeMetadata | None = None,
        chunking: ChunkPolicy = ChunkPolicy(),
        ros_distro: str = "jazzy",
    ) -> None:
        self.path = Path(path)
        if self.path.suffix != ".mcap":
            raise ValueError(f"{self.path}: an episode file must end in .mcap")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.metadata = metadata or EpisodeMetadata()
        self.chunking = chunking
        self.ros_distro = ros_distro
        self._sink = _UnbufferedSink(self.path, chunking.fsync)
        self._mcap = Writer(
            self._sink,  # type: ignore[arg-type]
            chunk_size=chunking.chunk_bytes,
            compression=_compression(chunking.compression),
        )
        self._mcap.start(profile="ros2", library=LIBRARY)
        self._schemas: dict[str, int] = {}
        self.topics: dict[str, TopicStats] = {}
        self._encoders: dict[str, object] = {}
        self._chunk_first_ns: int | None = None  # earliest log time in the open chunk
        self._chunk_max_ns = 0  # latest log time in the open chunk
        self._closed = False
        self.chunks_written = 0
        # Written now, outside any chunk: a crash-truncated file still carries the instruction.
        self._mcap.add_metadata(EPISODE_METADATA_NAME, self.metadata.to_record())

    # ---- topics
    def add_topic(
        self, topic: str, type_name: str, qos: QosProfile | list[QosProfile] | tuple[QosProfile, ...] = DEFAULT_QOS
    ) -> int:
        """Register a topic (idempotent); `qos` is what its publishers offered."""
        if topic in self.topics:
            return self.topics[topic].channel_id
        definition = get_definition(type_name)
        if definition.type_name not in self._schemas:
            sid = self._mcap.register_schema(definition.type_name, "ros2msg", definition.text.encode())
            self._schemas[definition.type_name] = sid
            self._write_outside_chunks(
                Schema(id=sid, name=definition.type_name, encoding="ros2msg", data=definition.text.encode())
            )
        profiles = (qos,) if isinstance(qos, QosProfile) else tuple(qos)
        meta = {"offered_qos_profiles": dump_qos_profiles(profiles), "topic_type_hash": definition.type_hash}
        channel_id = self._mcap.register_channel(topic, "cdr", self._schemas[definition.type_name], meta)
        self._write_outside_chunks(
            Channel(
                id=channel_id,
                topic=topic,
                message_encoding="cdr",
                schema_id=self._schemas[definition.type_name],
                metadata=meta,
            )
        )
        self.topics[topic] = TopicStats(topic, definition.type_name, channel_id, profiles, definition.type_hash)
        return channel_id

    def _write_outside_chunks(self, record) -> None:
        """Also put a schema/channel record in the data section itself (mcap-python keeps them only
        inside the next chunk), as rosbag2's writer does: a damaged first chunk then costs only
        its own messages, not the definitions every later chunk needs."""
        rb = RecordBuilder()
        record.write(rb)
        self._sink.write(rb.end())

    # ---- messages
    def write(
        self,
        topic: str,
        data: bytes | memoryview,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        sequence: int = 0,
    ) -> None:
        """Append one CDR-serialised message (as rclpy raw subscriptions deliver it)."""
        st = self.topics.get(topic)
        if st is None:
            raise KeyError(f"topic {topic!r} not registered: call add_topic(topic, type_name, qos) first")
        if self._closed:
            raise RuntimeError(f"{self.path}: writer already closed")
        log_time_ns = int(log_time_ns)
        # The chunk's span is max - min of its log times, and messages of different topics can
        # arrive slightly out of log-time order (receive stamps of callbacks run late under load):
        # close the chunk before a message would stretch that span to the limit, on either side.
        if self._chunk_first_ns is not None and (
            max(self._chunk_max_ns, log_time_ns) - min(self._chunk_first_ns, log_time_ns)
            >= self.chunking.max_chunk_duration_s * 1e9
        ):
            self._close_chunk()
        pos_before = self._sink.tell()
        self._mcap.add_message(
            st.channel_id,
            log_time=log_time_ns,
            data=bytes(data),
            publish_time=int(publish_time_ns if publish_time_ns is not None else log_time_ns),
            sequence=sequence,
        )
        st.count += 1
        st.bytes += len(data)
        if st.first_log_ns is None:
            st.first_log_ns = log_time_ns
        st.last_log_ns = log_time_ns
        if self._sink.tell() != pos_before:
            # mcap closed the chunk (byte limit) inside add_message; it is already in the OS.
            self._after_chunk()
        elif self._chunk_first_ns is None:
            self._chunk_first_ns = self._chunk_max_ns = log_time_ns
        else:
            self._chunk_first_ns = min(self._chunk_first_ns, log_time_ns)  # earliest log time in the chunk
            self._chunk_max_ns = max(self._chunk_max_ns, log_time_ns)

    def write_message(self, topic: str, message: object, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Encode a dict/object with the topic's schema (mcap_ros2 encoder) and write it."""
        st = self.topics.get(topic)
        if st is None:
            raise KeyError(f"topic {topic!r} not registered: call add_topic first")
        enc = self._encoders.get(st.type_name)
        if enc is None:
            enc = cdr.generic_encoder(st.type_name, get_definition(st.type_name).text)
            self._encoders[st.type_name] = enc
        self.write(topic, enc(message), log_time_ns, publish_time_ns)  # type: ignore[operator]

    def flush_if_stale(self, now_ns: int) -> bool:
        """Close the open chunk if it is older than max_chunk_duration_s (call on idle)."""
        if (
            self._chunk_first_ns is not None
            and now_ns - self._chunk_first_ns >= self.chunking.max_chunk_duration_s * 1e9
        ):
            self._close_chunk()
            return True
        return False

    def _close_chunk(self) -> None:
        self._mcap.flush()
        self._after_chunk()

    def _after_chunk(self) -> None:
        self.chunks_written += 1
        self._chunk_first_ns = None
        self._sink.flush()

    # ---- metadata and closing
    def set_outcome(self, outcome: Outcome, operator_notes: str | None = None) -> None:
        self.metadata = replace(
            self.metadata,
            outcome=outcome,
            operator_notes=self.metadata.operator_notes if operator_notes is None else operator_notes,
        )

    def update_metadata(self, **changes) -> None:
        self.metadata = replace(self.metadata, **changes)

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    def rosbag2_metadata(self) -> dict:
        """The bag metadata rosbag2 would write (metadata.yaml's rosbag2_bagfile_information)."""
        firsts = [t.first_log_ns for t in self.topics.values() if t.first_log_ns is not None]
        lasts = [t.last_log_ns for t in self.topics.values() if t.last_log_ns is not None]
        start = min(firsts) if firsts else 0
        duration = (max(lasts) - start) if lasts else 0
        count = self.message_count
        custom = {k: v for k, v in self.metadata.to_record().items() if v}
        return {
            "version": ROSBAG2_METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.topic,
                        "type": t.type_name,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": [q.to_dict() for q in t.qos],
                        "type_description_hash": t.type_hash,
                    },
                    "message_count": t.count,
                }
                for t in self.topics.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.path.name],
            "files": [
                {
                    "path": self.path.name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": count,
                }
            ],
            "custom_data": custom,
            "ros_distro": self.ros_distro,
        }

    def close(self, outcome: Outcome | None = None, operator_notes: str | None = None) -> Path:
        """Finish the file: last chunk, `atomvla` + `rosbag2` metadata, summary and footer."""
        if self._closed:
            return self.path
        if outcome is not None or operator_notes is not None:
            self.set_outcome(outcome or self.metadata.outcome, operator_notes)
        if self.metadata.outcome == "in_progress":
            self.metadata = replace(self.metadata, outcome="unknown")
        self._mcap.flush()
        record = self.metadata.to_record()
        record["stopped_at"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        self._mcap.add_metadata(EPISODE_METADATA_NAME, record)
        self._mcap.add_metadata(
            ROSBAG2_METADATA_NAME,
            {
                "serialized_metadata": yaml.safe_dump(self.rosbag2_metadata(), sort_keys=False),
                "ROS_DISTRO": self.ros_distro,
            },
        )
        self._mcap.finish()
        self._sink.flush()
        self._sink.close()
        self._closed = True
        return self.path

    def abort(self, delete: bool = True) -> None:
        """Stop without a summary (discarded episode); the file is removed unless delete=False."""
        if self._closed:
            return
        self._closed = True
        self._sink.close()
        if delete:
            self.path.unlink(missing_ok=True)

    def __enter__(self) -> "McapEpisodeWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            # Keep what was written: `atomvla bag recover` can salvage it.
            self.close(outcome="unknown")

"""`atomvla bag info` and `atomvla bag recover`: what is in an episode file, and crash repair."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.writer import CompressionType, Writer

from .mcap_reader import BagError, BagReader, TruncatedBagWarning
from .mcap_writer import EPISODE_METADATA_NAME, LIBRARY, ROSBAG2_METADATA_NAME, ROSBAG2_METADATA_VERSION


@dataclass(frozen=True)
class TopicInfo:
    topic: str
    type_name: str
    count: int
    first_ns: int | None
    last_ns: int | None
    qos: str  # short form, e.g. "best_effort/volatile/keep_last 1"

    @property
    def rate_hz(self) -> float | None:
        if self.count < 2 or self.first_ns is None or self.last_ns is None or self.last_ns <= self.first_ns:
            return None
        return (self.count - 1) / ((self.last_ns - self.first_ns) / 1e9)


@dataclass(frozen=True)
class BagInfo:
    path: Path
    size_bytes: int
    indexed: bool
    damage: str | None
    profile: str
    library: str
    chunks: int
    compression: str
    start_ns: int | None
    end_ns: int | None
    topics: list[TopicInfo]
    metadata: dict[str, dict[str, str]]
    has_rosbag2_record: bool
    channels_with_qos: int

    @property
    def duration_s(self) -> float:
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics)


def _qos_short(ch) -> str:
    q = ch.qos
    if not q:
        return "-"
    p = q[0]
    hist = f"{p.history} {p.depth}" if p.history == "keep_last" else p.history
    return f"{p.reliability}/{p.durability}/{hist}"


def bag_info(path: str | Path) -> BagInfo:
    """Topics, types, counts, rates, duration and metadata of one MCAP file (damaged ones too)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TruncatedBagWarning)
        r = BagReader(path)
        stats = r.per_channel_stats()
    topics = []
    for cid, ch in sorted(r.channels.items(), key=lambda kv: kv[1].topic):
        n, a, b = stats.get(cid, (0, None, None))
        topics.append(TopicInfo(ch.topic, ch.type_name, n, a, b, _qos_short(ch)))
    starts = [t.first_ns for t in topics if t.first_ns is not None]
    ends = [t.last_ns for t in topics if t.last_ns is not None]
    metadata: dict[str, dict[str, str]] = {}
    for name, rec in r.metadata_records:
        metadata[name] = rec  # the last record of a name wins
    return BagInfo(
        path=r.path,
        size_bytes=r.file_size,
        indexed=r.indexed,
        damage=r.damage.summary() if r.damage else None,
        profile=r.profile,
        library=r.library,
        chunks=len(r.chunks),
        compression=",".join(sorted({c.compression or "none" for c in r.chunks})) or "none",
        start_ns=min(starts) if starts else None,
        end_ns=max(ends) if ends else None,
        topics=topics,
        metadata=metadata,
        has_rosbag2_record=ROSBAG2_METADATA_NAME in metadata,
        channels_with_qos=sum(1 for ch in r.channels.values() if ch.metadata.get("offered_qos_profiles")),
    )


def render_bag_info(info: BagInfo, console=None) -> None:
    """Rich table of `bag_info` output."""
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    status = "complete (indexed)" if info.indexed and not info.damage else f"[yellow]damaged[/]: {info.damage}"
    console.print(
        f"[bold]{info.path}[/]  {info.size_bytes / 1e6:.1f} MB, profile {info.profile or '-'}, {info.library}"
    )
    console.print(
        f"duration {info.duration_s:.3f} s, {info.message_count} messages, {info.chunks} chunks ({info.compression}), {status}"
    )
    table = Table(show_header=True, header_style="bold")
    for col in ("topic", "type", "count", "rate Hz", "offered QoS"):
        table.add_column(col, justify="right" if col in ("count", "rate Hz") else "left")
    for t in info.topics:
        rate = f"{t.rate_hz:.1f}" if t.rate_hz is not None else "-"
        table.add_row(t.topic, t.type_name, str(t.count), rate, t.qos)
    console.print(table)
    ep = info.metadata.get(EPISODE_METADATA_NAME)
    if ep:
        meta = Table(show_header=False, title="episode metadata")
        meta.add_column("key")
        meta.add_column("value")
        for k, v in ep.items():
            meta.add_row(k, v)
        console.print(meta)
    others = [n for n in info.metadata if n != EPISODE_METADATA_NAME]
    console.print(
        f"rosbag2 record: {'yes' if info.has_rosbag2_record else 'no'}; "
        f"offered_qos_profiles on {info.channels_with_qos}/{len(info.topics)} channels"
        + (f"; other metadata: {', '.join(others)}" if others else "")
    )


@dataclass
class RecoveryReport:
    source: Path
    output: Path
    chunks_recovered: int
    messages_recovered: dict[str, int]
    damage: str | None
    lost_bytes: int
    lost_time_s: float | None
    corrupt_chunks: int
    notes: list[str] = field(default_factory=list)

    @property
    def total_messages(self) -> int:
        return sum(self.messages_recovered.values())

    def lines(self) -> list[str]:
        out = [f"recovered {self.total_messages} messages in {self.chunks_recovered} chunks -> {self.output}"]
        for t, n in sorted(self.messages_recovered.items()):
            out.append(f"  {t}: {n}")
        if self.damage:
            out.append(f"lost: {self.damage}")
        else:
            out.append("nothing lost: the source file was complete")
        if self.lost_time_s is not None:
            out.append(f"lost time span: {self.lost_time_s:.3f} s (the chunk that was being written)")
        out.extend(self.notes)
        return out


def recover_bag(src: str | Path, dst: str | Path | None = None, overwrite: bool = False) -> RecoveryReport:
    """Copy every complete chunk of `src` into a valid, indexed MCAP at `dst`.

    Schemas, channels (with their QoS metadata), messages and metadata records are kept as they
    were; the `atomvla` record gets recovered=true, and a fresh `rosbag2` record describes what
    was salvaged. Default dst: <src stem>.recovered.mcap next to the source.
    """
    src = Path(src)
    dst = Path(dst) if dst is not None else src.with_name(src.stem + ".recovered.mcap")
    if dst.resolve() == src.resolve():
        raise BagError("recover writes a new file: give an output path different from the input")
    if dst.exists() and not overwrite:
        raise BagError(f"{dst} exists; pass --overwrite or another --out")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TruncatedBagWarning)
        reader = BagReader(src)
    counts: dict[str, int] = {}
    first: dict[str, int] = {}
    last: dict[str, int] = {}
    tmp = dst.with_suffix(".mcap.part")
    with open(tmp, "wb") as f:
        w = Writer(f, compression=CompressionType.NONE)
        w.start(profile=reader.profile or "ros2", library=f"{LIBRARY} (recovered)")
        schema_ids: dict[tuple[str, str, str], int] = {}
        channel_ids: dict[int, int] = {}
        for cid, ch in sorted(reader.channels.items()):
            key = (ch.type_name, ch.schema_encoding, ch.schema_text)
            if key not in schema_ids:
                schema_ids[key] = w.register_schema(ch.type_name, ch.schema_encoding, ch.schema_text.encode())
            channel_ids[cid] = w.register_channel(ch.topic, ch.message_encoding, schema_ids[key], dict(ch.metadata))
        for m in reader.iter_messages():
            w.add_message(channel_ids[m.channel.id], m.log_time_ns, m.data, m.publish_time_ns, m.sequence)
            counts[m.topic] = counts.get(m.topic, 0) + 1
            first.setdefault(m.topic, m.log_time_ns)
            first[m.topic] = min(first[m.topic], m.log_time_ns)
            last[m.topic] = max(last.get(m.topic, 0), m.log_time_ns)
        damage = reader.damage
        ep = dict(reader.metadata(EPISODE_METADATA_NAME) or {})
        if ep.get("outcome") == "in_progress":
            ep["outcome"] = "unknown"  # the operator never stopped this episode
        ep["recovered"] = "true"
        ep["recovered_from"] = src.name
        if damage:
            ep["recovery_loss"] = damage.summary()
        for name, rec in reader.metadata_records:
            if name not in (EPISODE_METADATA_NAME, ROSBAG2_METADATA_NAME):
                w.add_metadata(name, rec)
        w.add_metadata(EPISODE_METADATA_NAME, ep)
        start = min(first.values()) if first else 0
        end = max(last.values()) if last else 0
        topics_meta = []
        for _cid, ch in sorted(reader.channels.items()):
            qos = [q.to_dict() for q in ch.qos]
            topics_meta.append(
                {
                    "topic_metadata": {
                        "name": ch.topic,
                        "type": ch.type_name,
                        "serialization_format": ch.message_encoding,
                        "offered_qos_profiles": qos,
                        "type_description_hash": ch.metadata.get("topic_type_hash", ""),
                    },
                    "message_count": counts.get(ch.topic, 0),
                }
            )
        total = sum(counts.values())
        rosbag2 = {
            "version": ROSBAG2_METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": end - start},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total,
            "topics_with_message_count": topics_meta,
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [dst.name],
            "files": [
                {
                    "path": dst.name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": end - start},
                    "message_count": total,
                }
            ],
            "custom_data": {k: v for k, v in ep.items() if v},
            "ros_distro": "jazzy",
        }
        w.add_metadata(
            ROSBAG2_METADATA_NAME,
            {"serialized_metadata": yaml.safe_dump(rosbag2, sort_keys=False), "ROS_DISTRO": "jazzy"},
        )
        w.finish()
    tmp.replace(dst)
    lost_time = None
    if damage and damage.lost_chunk_time_ns:
        a, b = damage.lost_chunk_time_ns
        lost_time = (b - a) / 1e9
    notes = []
    if damage and damage.unknown_channel_messages:
        notes.append(f"{damage.unknown_channel_messages} messages dropped: their channel was defined in a lost chunk")
    return RecoveryReport(
        source=src,
        output=dst,
        chunks_recovered=len(reader.chunks) - (len(damage.corrupt_chunks) if damage and reader.indexed else 0),
        messages_recovered=counts,
        damage=damage.summary() if damage else None,
        lost_bytes=damage.lost_bytes if damage else 0,
        lost_time_s=lost_time,
        corrupt_chunks=len(damage.corrupt_chunks) if damage else 0,
        notes=notes,
    )

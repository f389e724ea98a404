"""Read episode MCAP files without ROS: indexed when the file is complete, sequential when not.

A complete file is read through its summary (chunk index -> seek to each chunk). A file without a
valid summary (the recorder was killed, the disk filled up) is read front to back: every complete
chunk is returned, a `TruncatedBagWarning` says what was lost, and `BagReader.damage` holds the
details. Chunks whose CRC does not match are skipped and reported, never returned.

    reader = BagReader("episode_0003.mcap")
    for m in reader.iter_messages(topics=["/hdas/feedback_arm_left"]):
        js = reader.decode(m)          # fast path for JointState/CompressedImage/String
"""

from __future__ import annotations

import struct
import warnings
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Callable, Iterable, Iterator, NamedTuple

from . import cdr
from .qos import QosProfile, parse_qos_profiles

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_METADATA, OP_DATA_END = 0x07, 0x08, 0x0C, 0x0F
_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_CHUNK_HEAD = struct.Struct("<QQQI")
MAX_RECORD = 4 * 2**30


class BagError(ValueError):
    """The file is not a readable MCAP episode."""


class TruncatedBagWarning(UserWarning):
    """The file has no valid summary; it was read sequentially (see BagReader.damage)."""


@dataclass(frozen=True)
class ChannelInfo:
    id: int
    topic: str
    type_name: str
    schema_encoding: str
    schema_text: str
    message_encoding: str
    metadata: dict[str, str]

    @property
    def qos(self) -> list[QosProfile]:
        try:
            return parse_qos_profiles(self.metadata.get("offered_qos_profiles", ""))
        except ValueError:
            return []


class RawMessage(NamedTuple):
    """One message as stored (a tuple: cheap to make for every 500 Hz joint message)."""

    channel: ChannelInfo
    sequence: int
    log_time_ns: int
    publish_time_ns: int
    data: bytes

    @property
    def topic(self) -> str:
        return self.channel.topic


@dataclass
class ChunkInfo:
    offset: int
    length: int
    start_ns: int
    end_ns: int
    compression: str
    # per channel id: (count, first log ns, last log ns); filled from message indexes when indexed
    channel_times: dict[int, tuple[int, int, int]] = field(default_factory=dict)


@dataclass
class DamageReport:
    """What a sequential read of a damaged file could not use."""

    file_size: int
    readable_until: int  # byte offset of the first unusable byte
    truncated: bool  # the file ends inside a record / before the footer
    reason: str
    corrupt_chunks: list[tuple[int, str]] = field(default_factory=list)  # (offset, why)
    lost_chunk_time_ns: tuple[int, int] | None = None  # time span of a partially written chunk
    unknown_channel_messages: int = 0

    @property
    def lost_bytes(self) -> int:
        return self.file_size - self.readable_until

    def summary(self) -> str:
        parts = [self.reason]
        if self.lost_bytes:
            parts.append(f"{self.lost_bytes} bytes at the end unusable")
        if self.lost_chunk_time_ns:
            a, b = self.lost_chunk_time_ns
            parts.append(f"an incomplete chunk covering {(b - a) / 1e9:.3f} s was lost")
        if self.corrupt_chunks:
            parts.append(f"{len(self.corrupt_chunks)} corrupt chunk(s) skipped")
        if self.unknown_channel_messages:
            parts.append(f"{self.unknown_channel_messages} message(s) on channels whose definition was lost")
        return "; ".join(parts)


# ---- low-level record parsing
def _string(buf, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    if pos + n > len(buf):
        raise BagError("string runs past its record")
    return bytes(buf[pos : pos + n]).decode("utf-8", errors="replace"), pos + n


def _string_map(buf, pos: int) -> tuple[dict[str, str], int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    end = pos + n
    out = {}
    while pos < end:
        k, pos = _string(buf, pos)
        v, pos = _string(buf, pos)
        out[k] = v
    return out, end


def parse_schema(body) -> tuple[int, str, str, bytes]:
    (sid,) = _U16.unpack_from(body, 0)
    name, pos = _string(body, 2)
    enc, pos = _string(body, pos)
    (n,) = _U32.unpack_from(body, pos)
    return sid, name, enc, bytes(body[pos + 4 : pos + 4 + n])


def parse_channel(body) -> tuple[int, int, str, str, dict[str, str]]:
    cid, sid = struct.unpack_from("<HH", body, 0)
    topic, pos = _string(body, 4)
    enc, pos = _string(body, pos)
    meta, pos = _string_map(body, pos)
    return cid, sid, topic, enc, meta


def parse_metadata(body) -> tuple[str, dict[str, str]]:
    name, pos = _string(body, 0)
    meta, _ = _string_map(body, pos)
    return name, meta


@dataclass
class ParsedChunk:
    start_ns: int
    end_ns: int
    compression: str
    records: bytes  # decompressed inner records


def parse_chunk(body, validate_crc: bool = True) -> ParsedChunk:
    """Chunk record body -> its inner records (decompressed, CRC-checked when the CRC is set)."""
    start, end, usize, crc = _CHUNK_HEAD.unpack_from(body, 0)
    compression, pos = _string(body, _CHUNK_HEAD.size)
    (rlen,) = _U64.unpack_from(body, pos)
    pos += 8
    raw = body[pos : pos + rlen]
    if len(raw) != rlen:
        raise BagError("chunk data shorter than its declared length")
    if compression == "":
        data = bytes(raw)
    elif compression == "zstd":
        import zstandard

        data = zstandard.ZstdDecompressor().decompress(bytes(raw), max_output_size=usize)
    elif compression == "lz4":
        import lz4.frame

        data = lz4.frame.decompress(bytes(raw))
    else:
        raise BagError(f"unsupported chunk compression {compression!r}")
    if len(data) != usize:
        raise BagError(f"chunk decompressed to {len(data)} bytes, header says {usize}")
    if validate_crc and crc and zlib.crc32(data) != crc:
        raise BagError("chunk CRC mismatch")
    return ParsedChunk(start, end, compression, data)


def iter_chunk_records(records: bytes) -> Iterator[tuple[int, memoryview]]:
    view = memoryview(records)
    pos, n = 0, len(records)
    while pos + 9 <= n:
        op, length = _REC.unpack_from(view, pos)
        pos += 9
        if pos + length > n:
            raise BagError("record runs past the end of its chunk")
        yield op, view[pos : pos + length]
        pos += length


class BagReader:
    """An MCAP episode file. `indexed` tells which way it was read."""

    def __init__(self, path: str | Path, validate_crcs: bool = True, warn: bool = True) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise BagError(f"{self.path}: no such file")
        self.validate_crcs = validate_crcs
        self.file_size = self.path.stat().st_size
        self._schemas: dict[int, tuple[str, str, bytes]] = {}
        self.channels: dict[int, ChannelInfo] = {}
        self.metadata_records: list[tuple[str, dict[str, str]]] = []
        self.chunks: list[ChunkInfo] = []
        self.profile = ""
        self.library = ""
        self.damage: DamageReport | None = None
        self.message_counts: dict[int, int] | None = None  # from the Statistics record
        self.time_range_ns: tuple[int, int] | None = None
        self._decoders: dict[int, Callable] = {}
        with open(self.path, "rb") as f:
            self._read_header(f)
            self.indexed = self._read_summary(f)
            if not self.indexed:
                self._scan(f)
        if self.damage is not None and warn:
            warnings.warn(
                TruncatedBagWarning(
                    f"{self.path}: no valid summary ({self.damage.summary()}); read sequentially: "
                    f"{len(self.chunks)} complete chunk(s) usable. `atomvla bag recover {self.path}` writes a repaired copy."
                ),
                stacklevel=2,
            )

    # ---- structure
    def _read_header(self, f: BinaryIO) -> None:
        head = f.read(8)
        if head != MAGIC:
            raise BagError(f"{self.path}: not an MCAP file (starts with {head[:8]!r}, expected {MAGIC!r})")
        rec = f.read(9)
        if len(rec) < 9:
            raise BagError(f"{self.path}: file ends inside the MCAP header")
        op, length = _REC.unpack(rec)
        if op != OP_HEADER or length > 1 << 20:
            raise BagError(f"{self.path}: first record is not an MCAP header (opcode {op:#x})")
        body = f.read(length)
        if len(body) < length:
            raise BagError(
                f"{self.path}: file ends inside the MCAP header ({self.file_size} bytes): nothing was recorded"
            )
        self.profile, pos = _string(body, 0)
        self.library, _ = _string(body, pos)
        self._data_start = 8 + 9 + length

    def _add_schema(self, body) -> None:
        sid, name, enc, data = parse_schema(body)
        self._schemas[sid] = (name, enc, data)

    def _add_channel(self, body) -> None:
        cid, sid, topic, enc, meta = parse_channel(body)
        if cid in self.channels:
            return
        name, senc, data = self._schemas.get(sid, ("", "", b""))
        self.channels[cid] = ChannelInfo(cid, topic, name, senc, data.decode("utf-8", errors="replace"), enc, meta)

    def _read_summary(self, f: BinaryIO) -> bool:
        """Parse footer + summary section. False when the file has none (or a broken one)."""
        if self.file_size < 8 + 9 + 20 + 8:
            return False
        f.seek(self.file_size - 8 - 29)
        tail = f.read(37)
        if tail[-8:] != MAGIC or tail[0] != OP_FOOTER:
            return False
        summary_start, _summary_offset_start, _crc = struct.unpack_from("<QQI", tail, 9)
        footer_start = self.file_size - 8 - 29
        if summary_start == 0 or summary_start > footer_start:
            return False
        f.seek(summary_start)
        summary = f.read(footer_start - summary_start)
        chunk_indexes, metadata_offsets = [], []
        try:
            pos = 0
            while pos + 9 <= len(summary):
                op, length = _REC.unpack_from(summary, pos)
                pos += 9
                body = memoryview(summary)[pos : pos + length]
                pos += length
                if op == OP_SCHEMA:
                    self._add_schema(body)
                elif op == OP_CHANNEL:
                    self._add_channel(body)
                elif op == OP_CHUNK_INDEX:
                    chunk_indexes.append(self._parse_chunk_index(body))
                elif op == 0x0D:  # metadata index
                    off, ln = struct.unpack_from("<QQ", body, 0)
                    metadata_offsets.append((off, ln))
                elif op == 0x0B:  # statistics
                    self._parse_statistics(body)
            if not chunk_indexes and self.message_counts and sum(self.message_counts.values()):
                return False  # messages outside chunks: read sequentially
            for off, ln in metadata_offsets:
                f.seek(off)
                rec = f.read(ln)
                op, length = _REC.unpack_from(rec, 0)
                if op == OP_METADATA:
                    self.metadata_records.append(parse_metadata(memoryview(rec)[9 : 9 + length]))
        except (struct.error, BagError, UnicodeDecodeError):
            self._schemas.clear()
            self.channels.clear()
            self.metadata_records.clear()
            return False
        self.chunks = sorted(chunk_indexes, key=lambda c: (c.start_ns, c.offset))
        # A summary that does not repeat the channels of its messages: read the file sequentially.
        if not self.channels and self.message_counts and sum(self.message_counts.values()):
            return False
        return True

    def _parse_chunk_index(self, body) -> ChunkInfo:
        start, end, offset, length = struct.unpack_from("<QQQQ", body, 0)
        (map_len,) = _U32.unpack_from(body, 32)
        pos = 36 + map_len
        (_mi_len,) = _U64.unpack_from(body, pos)
        compression, _ = _string(body, pos + 8)
        info = ChunkInfo(offset, length, start, end, compression)
        info._message_index_offsets = [struct.unpack_from("<HQ", body, 36 + i) for i in range(0, map_len, 10)]  # type: ignore[attr-defined]
        return info

    def _parse_statistics(self, body) -> None:
        (_count,) = _U64.unpack_from(body, 0)
        start, end = struct.unpack_from("<QQ", body, 8 + 2 + 4 + 4 + 4 + 4)
        (map_len,) = _U32.unpack_from(body, 42)
        counts = {}
        for i in range(map_len // 10):
            cid, n = struct.unpack_from("<HQ", body, 46 + 10 * i)
            counts[cid] = n
        self.message_counts = counts
        self.time_range_ns = (start, end)

    def _scan(self, f: BinaryIO) -> None:
        """Sequential pass over a damaged file: keep every complete, valid chunk."""
        self.chunks = []
        pos = self._data_start
        f.seek(pos)
        reason = "file ends before the footer (recording was interrupted)"
        truncated = True
        corrupt: list[tuple[int, str]] = []
        lost_span = None
        unknown = 0
        while True:
            head = f.read(9)
            if len(head) < 9:
                if not head:
                    reason = "file ends between records (recording was interrupted)"
                break
            op, length = _REC.unpack(head)
            if length > MAX_RECORD or pos + 9 + length > self.file_size:
                if op == OP_CHUNK and length <= MAX_RECORD:
                    part = f.read(_CHUNK_HEAD.size)
                    if len(part) == _CHUNK_HEAD.size:
                        s, e, _, _ = _CHUNK_HEAD.unpack(part)
                        lost_span = (s, e)
                    reason = "file ends inside a chunk (recording was interrupted while writing)"
                elif length > MAX_RECORD:
                    reason = f"corrupt record length at byte {pos}"
                    truncated = False
                break
            body = f.read(length)
            try:
                if op == OP_SCHEMA:
                    self._add_schema(body)
                elif op == OP_CHANNEL:
                    self._add_channel(body)
                elif op == OP_METADATA:
                    self.metadata_records.append(parse_metadata(body))
                elif op == OP_CHUNK:
                    chunk = parse_chunk(body, self.validate_crcs)
                    for rop, rbody in iter_chunk_records(chunk.records):
                        if rop == OP_SCHEMA:
                            self._add_schema(rbody)
                        elif rop == OP_CHANNEL:
                            self._add_channel(rbody)
                    self.chunks.append(ChunkInfo(pos, 9 + length, chunk.start_ns, chunk.end_ns, chunk.compression))
                elif op == OP_DATA_END:
                    reason = "data section complete but the summary/footer is missing or broken"
                    truncated = False
                    pos += 9 + length
                    break
                elif op == OP_FOOTER:
                    reason = "footer present but its summary is unreadable"
                    truncated = False
                    pos += 9 + length
                    break
            except (BagError, struct.error, UnicodeDecodeError, Exception) as e:  # noqa: BLE001 - any damage
                if op != OP_CHUNK:
                    reason = f"corrupt record (opcode {op:#x}) at byte {pos}: {e}"
                    truncated = False
                    break
                corrupt.append((pos, str(e)))
            pos += 9 + length
        self.damage = DamageReport(self.file_size, pos, truncated, reason, corrupt, lost_span, unknown)

    # ---- messages
    def _chunk_records(self, f: BinaryIO, info: ChunkInfo) -> bytes | None:
        f.seek(info.offset)
        rec = f.read(info.length)
        op, length = _REC.unpack_from(rec, 0)
        if op != OP_CHUNK:
            raise BagError(f"{self.path}: chunk index points at opcode {op:#x} at byte {info.offset}")
        try:
            return parse_chunk(memoryview(rec)[9 : 9 + length], self.validate_crcs).records
        except BagError as e:
            if self.damage is None:
                self.damage = DamageReport(self.file_size, self.file_size, False, "corrupt chunk(s) in an indexed file")
            self.damage.corrupt_chunks.append((info.offset, str(e)))
            warnings.warn(TruncatedBagWarning(f"{self.path}: chunk at byte {info.offset} skipped: {e}"), stacklevel=3)
            return None

    def iter_messages(
        self, topics: Iterable[str] | None = None, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[RawMessage]:
        """Messages in file order (chunk by chunk); filter by topic and [start_ns, end_ns)."""
        wanted = None
        if topics is not None:
            tset = set(topics)
            wanted = {cid for cid, ch in self.channels.items() if ch.topic in tset}
        unknown = 0
        with open(self.path, "rb") as f:
            for info in self.chunks:
                if start_ns is not None and info.end_ns < start_ns:
                    continue
                if end_ns is not None and info.start_ns >= end_ns:
                    continue
                records = self._chunk_records(f, info)
                if records is None:
                    continue
                for op, body in iter_chunk_records(records):
                    if op != OP_MESSAGE:
                        if op == OP_CHANNEL and not self.indexed:
                            continue
                        continue
                    cid, seq, log_t, pub_t = _MSG.unpack_from(body, 0)
                    if wanted is not None and cid not in wanted:
                        continue
                    if (start_ns is not None and log_t < start_ns) or (end_ns is not None and log_t >= end_ns):
                        continue
                    ch = self.channels.get(cid)
                    if ch is None:
                        unknown += 1
                        continue
                    yield RawMessage(ch, seq, log_t, pub_t, bytes(body[_MSG.size :]))
        if unknown and self.damage is not None:
            self.damage.unknown_channel_messages = max(self.damage.unknown_channel_messages, unknown)

    def decode(self, msg: RawMessage):
        """CDR -> fast tuple for JointState/CompressedImage/String/Bool, else mcap_ros2 object."""
        fast = cdr.FAST_DECODERS.get(msg.channel.type_name)
        if fast is not None:
            return fast(msg.data)
        dec = self._decoders.get(msg.channel.id)
        if dec is None:
            if msg.channel.schema_encoding != "ros2msg":
                raise BagError(
                    f"{msg.topic}: schema encoding {msg.channel.schema_encoding!r} not supported (need ros2msg)"
                )
            dec = cdr.generic_decoder(msg.channel.type_name, msg.channel.schema_text)
            self._decoders[msg.channel.id] = dec
        return dec(msg.data)

    # ---- metadata
    def metadata(self, name: str) -> dict[str, str] | None:
        """The last metadata record called `name` (later records supersede earlier ones)."""
        found = None
        for n, m in self.metadata_records:
            if n == name:
                found = m
        return found

    def topics(self) -> dict[str, ChannelInfo]:
        return {ch.topic: ch for ch in self.channels.values()}

    def per_channel_stats(self) -> dict[int, tuple[int, int, int]]:
        """channel id -> (count, first log ns, last log ns). Uses message indexes when indexed."""
        out: dict[int, list[int]] = {}
        if self.indexed and all(hasattr(c, "_message_index_offsets") for c in self.chunks):
            with open(self.path, "rb") as f:
                for c in self.chunks:
                    for cid, off in c._message_index_offsets:  # type: ignore[attr-defined]
                        f.seek(off)
                        head = f.read(9)
                        op, length = _REC.unpack(head)
                        if op != OP_MESSAGE_INDEX:
                            continue
                        body = f.read(length)
                        (n,) = _U32.unpack_from(body, 2)
                        times = [_U64.unpack_from(body, 6 + 16 * i)[0] for i in range(n // 16)]
                        if not times:
                            continue
                        s = out.setdefault(cid, [0, min(times), max(times)])
                        s[0] += len(times)
                        s[1] = min(s[1], min(times))
                        s[2] = max(s[2], max(times))
            if out or not self.message_counts:
                return {k: (v[0], v[1], v[2]) for k, v in out.items()}
        for m in self.iter_messages():
            s = out.setdefault(m.channel.id, [0, m.log_time_ns, m.log_time_ns])
            s[0] += 1
            s[1] = min(s[1], m.log_time_ns)
            s[2] = max(s[2], m.log_time_ns)
        return {k: (v[0], v[1], v[2]) for k, v in out.items()}

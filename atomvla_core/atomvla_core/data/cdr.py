"""Fast CDR codecs for the message types the stack records (no rclpy).

Wire-compatible with rclpy.serialization (Fast CDR, XCDR1 little endian: a 4-byte encapsulation
header 00 01 00 00, then each primitive aligned to its size relative to the end of that header,
strings as uint32 length including the NUL): rclpy deserialises what these write and these read
what rclpy writes. Bytes differ only in padding (zero here; Fast CDR leaves padding and a few
trailing bytes uninitialised). The generic decoder of mcap_ros2 reads any type but
costs ~20-50 us per JointState; these take a few microseconds, which is what extraction needs at
500 Hz feedback. Other types go through `generic_decoder(schema_name, schema_text)`.
"""

from __future__ import annotations

import struct
from typing import Callable, Iterable, NamedTuple, Sequence

import numpy as np

ENCAPSULATION_LE = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_I32U32 = struct.Struct("<iI")
_III = struct.Struct("<iII")
_EMPTY = np.zeros(0)
_EMPTY.setflags(write=False)


class CdrError(ValueError):
    """Bytes that are not a valid CDR message of the expected type."""


class _Builder:
    __slots__ = ("buf",)

    def __init__(self) -> None:
        self.buf = bytearray(ENCAPSULATION_LE)

    def align(self, n: int) -> None:
        pad = (-(len(self.buf) - 4)) % n
        if pad:
            self.buf += b"\x00" * pad

    def u32(self, v: int) -> None:
        self.align(4)
        self.buf += _U32.pack(v)

    def stamp(self, stamp_ns: int) -> None:
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        if not -(2**31) <= sec < 2**31:
            raise CdrError(f"stamp {stamp_ns} ns does not fit builtin_interfaces/Time (int32 seconds)")
        self.align(4)
        self.buf += _I32U32.pack(sec, nsec)

    def string(self, s: str) -> None:
        b = s.encode("utf-8")
        self.u32(len(b) + 1)
        self.buf += b + b"\x00"

    def f64_seq(self, values: Iterable[float] | np.ndarray) -> None:
        arr = np.ascontiguousarray(np.asarray(values, dtype="<f8").ravel())
        self.u32(len(arr))
        if len(arr):
            self.align(8)
            self.buf += arr.tobytes()

    def byte_seq(self, data: bytes | bytearray | memoryview) -> None:
        self.u32(len(data))
        self.buf += data


class _Cursor:
    __slots__ = ("buf", "pos")

    def __init__(self, buf: bytes | memoryview) -> None:
        if len(buf) < 4 or bytes(buf[:2]) != b"\x00\x01":
            raise CdrError("not little-endian CDR (bad encapsulation header)")
        self.buf = buf
        self.pos = 4

    def align(self, n: int) -> None:
        self.pos += (-(self.pos - 4)) % n

    def u32(self) -> int:
        self.align(4)
        if self.pos + 4 > len(self.buf):
            raise CdrError("message truncated")
        (v,) = _U32.unpack_from(self.buf, self.pos)
        self.pos += 4
        return v

    def stamp_ns(self) -> int:
        self.align(4)
        if self.pos + 8 > len(self.buf):
            raise CdrError("message truncated in header stamp")
        sec, nsec = _I32U32.unpack_from(self.buf, self.pos)
        self.pos += 8
        return sec * 1_000_000_000 + nsec

    def string(self) -> str:
        n = self.u32()
        end = self.pos + n
        if n == 0 or end > len(self.buf):
            raise CdrError("bad string length")
        s = bytes(self.buf[self.pos : end - 1]).decode("utf-8", errors="replace")
        self.pos = end
        return s

    def f64_seq(self) -> np.ndarray:
        n = self.u32()
        if n == 0:
            return np.zeros(0)
        self.align(8)
        end = self.pos + 8 * n
        if end > len(self.buf):
            raise CdrError("float64 sequence runs past the message end")
        arr = np.frombuffer(self.buf, dtype="<f8", count=n, offset=self.pos)
        self.pos = end
        return arr

    def byte_seq(self) -> memoryview:
        n = self.u32()
        end = self.pos + n
        if end > len(self.buf):
            raise CdrError("byte sequence runs past the message end")
        out = memoryview(self.buf)[self.pos : end]
        self.pos = end
        return out


# ---- std_msgs/Header-prefixed messages
def header_stamp_ns(buf: bytes | memoryview) -> int:
    """header.stamp of any message that starts with std_msgs/Header, in ns."""
    if len(buf) < 12:
        raise CdrError("message too short for a header stamp")
    sec, nsec = _I32U32.unpack_from(buf, 4)
    return sec * 1_000_000_000 + nsec


# ---- sensor_msgs/msg/JointState
class JointStateData(NamedTuple):
    stamp_ns: int
    frame_id: str
    name: list[str]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


def encode_joint_state(
    stamp_ns: int,
    position: Sequence[float] | np.ndarray,
    velocity: Sequence[float] | np.ndarray = (),
    effort: Sequence[float] | np.ndarray = (),
    name: Sequence[str] = (),
    frame_id: str = "",
) -> bytes:
    b = _Builder()
    b.stamp(stamp_ns)
    b.string(frame_id)
    b.u32(len(name))
    for n in name:
        b.string(n)
    b.f64_seq(position)
    b.f64_seq(velocity)
    b.f64_seq(effort)
    return bytes(b.buf)


def decode_joint_state(buf: bytes | memoryview) -> JointStateData:
    # Inlined cursor arithmetic: this runs for every 500 Hz feedback message (~2 us instead of ~6).
    n = len(buf)
    if n < 20 or buf[0] != 0 or buf[1] != 1:
        raise CdrError("not a little-endian CDR JointState")
    sec, nsec, flen = _III.unpack_from(buf, 4)
    p = 16 + flen
    if flen == 0 or p > n:
        raise CdrError("bad frame_id length")
    frame_id = bytes(buf[16 : p - 1]).decode("utf-8", errors="replace")
    p += (-(p - 4)) % 4
    if p + 4 > n:
        raise CdrError("message truncated")
    (count,) = _U32.unpack_from(buf, p)
    p += 4
    names = []
    for _ in range(count):
        p += (-(p - 4)) % 4
        if p + 4 > n:
            raise CdrError("message truncated in names")
        (ln,) = _U32.unpack_from(buf, p)
        end = p + 4 + ln
        if ln == 0 or end > n:
            raise CdrError("bad name length")
        names.append(bytes(buf[p + 4 : end - 1]).decode("utf-8", errors="replace"))
        p = end
    arrays = []
    for _ in range(3):
        p += (-(p - 4)) % 4
        if p + 4 > n:
            raise CdrError("message truncated in a float64 sequence")
        (k,) = _U32.unpack_from(buf, p)
        p += 4
        if k:
            p += (-(p - 4)) % 8
            end = p + 8 * k
            if end > n:
                raise CdrError("float64 sequence runs past the message end")
            arrays.append(np.frombuffer(buf, dtype="<f8", count=k, offset=p))
            p = end
        else:
            arrays.append(_EMPTY)
    return JointStateData(sec * 1_000_000_000 + nsec, frame_id, names, arrays[0], arrays[1], arrays[2])


# ---- sensor_msgs/msg/CompressedImage
class CompressedImageData(NamedTuple):
    stamp_ns: int
    frame_id: str
    format: str
    data: memoryview


def encode_compressed_image(
    stamp_ns: int, data: bytes, format: str = "rgb8; jpeg compressed bgr8", frame_id: str = ""
) -> bytes:
    b = _Builder()
    b.stamp(stamp_ns)
    b.string(frame_id)
    b.string(format)
    b.byte_seq(data)
    return bytes(b.buf)


def decode_compressed_image(buf: bytes | memoryview) -> CompressedImageData:
    c = _Cursor(buf)
    stamp = c.stamp_ns()
    frame_id = c.string()
    fmt = c.string()
    data = c.byte_seq()
    return CompressedImageData(stamp, frame_id, fmt, data)


# ---- std_msgs/msg/String, std_msgs/msg/Bool
def encode_string(text: str) -> bytes:
    b = _Builder()
    b.string(text)
    return bytes(b.buf)


def decode_string(buf: bytes | memoryview) -> str:
    return _Cursor(buf).string()


def encode_bool(value: bool) -> bytes:
    return ENCAPSULATION_LE + (b"\x01" if value else b"\x00")


def decode_bool(buf: bytes | memoryview) -> bool:
    _Cursor(buf)
    if len(buf) < 5:
        raise CdrError("message truncated")
    return bool(buf[4])


FAST_DECODERS: dict[str, Callable[[bytes | memoryview], object]] = {
    "sensor_msgs/msg/JointState": decode_joint_state,
    "sensor_msgs/msg/CompressedImage": decode_compressed_image,
    "std_msgs/msg/String": decode_string,
    "std_msgs/msg/Bool": decode_bool,
}


def generic_decoder(schema_name: str, schema_text: str) -> Callable[[bytes], object]:
    """mcap_ros2's dynamic decoder for any ros2msg schema (slow, complete)."""
    from mcap_ros2._dynamic import generate_dynamic

    decoders = generate_dynamic(schema_name, schema_text)
    if schema_name not in decoders:
        raise CdrError(f"cannot build a decoder for {schema_name} from its schema")
    return decoders[schema_name]


def generic_encoder(schema_name: str, schema_text: str) -> Callable[[object], bytes]:
    """mcap_ros2's dynamic encoder: dict/object -> CDR bytes (for types without a fast path)."""
    from mcap_ros2._dynamic import serialize_dynamic

    encoders = serialize_dynamic(schema_name, schema_text)
    if schema_name not in encoders:
        raise CdrError(f"cannot build an encoder for {schema_name} from its schema")
    return encoders[schema_name]

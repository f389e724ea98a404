"""Look at a recorded episode: a contact sheet PNG and an mp4 of one camera, from the MCAP.

    sheet = write_contact_sheet("ep.mcap", "ep_head_sheet.png")   # 4x4 frames, time + subtask labels
    video = write_camera_video("ep.mcap", "ep_head.mp4")          # PyAV (libx264), header-stamp timing

Frames come from the camera's CompressedImage (JPEG) topic, so this works on any recording (run
sim, teleop, rosbag2). The subtask label is the latest /atomvla/subtask message logged at or
before the frame ("-" when none was recorded yet).
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np

from . import cdr
from .mcap_reader import BagReader
from .recording_topics import CAMERA_TOPICS

SUBTASK_TOPIC = "/atomvla/subtask"
NS = 1_000_000_000


class EpisodeVideoError(ValueError):
    """The recording cannot give the pictures asked for; the message says why."""


@dataclass(frozen=True)
class CameraFrames:
    stamps_s: np.ndarray  # header stamps (s), ascending
    log_ns: np.ndarray  # log times (ns), for matching logged topics without a header
    jpegs: list[bytes]
    subtasks: list[tuple[int, str]]  # (log ns, subtask)

    def subtask_at(self, i: int) -> str:
        cur = "-"
        for t, s in self.subtasks:
            if t > self.log_ns[i]:
                break
            cur = s
        return cur


def read_camera_frames(path: str | Path, camera: str = "head") -> CameraFrames:
    if camera not in CAMERA_TOPICS:
        raise EpisodeVideoError(f"unknown camera {camera!r}; choose one of {sorted(CAMERA_TOPICS)}")
    topic = CAMERA_TOPICS[camera]
    reader = BagReader(path, warn=False)
    recorded = reader.topics()
    if topic not in recorded:
        raise EpisodeVideoError(f"{path}: no {camera} camera topic {topic} (recorded: {sorted(recorded)})")
    frames: list[tuple[int, int, bytes]] = []
    subtasks: list[tuple[int, str]] = []
    for m in reader.iter_messages([topic, SUBTASK_TOPIC]):
        if m.topic == SUBTASK_TOPIC:
            subtasks.append((m.log_time_ns, cdr.decode_string(m.data)))
            continue
        img = cdr.decode_compressed_image(m.data)
        if "jpeg" not in img.format.lower() and "jpg" not in img.format.lower():
            continue
        stamp = img.stamp_ns or m.log_time_ns  # a zero stamp falls back to the log time
        frames.append((stamp, m.log_time_ns, bytes(img.data)))
    if not frames:
        raise EpisodeVideoError(f"{path}: the {camera} camera topic has no JPEG frames")
    frames.sort(key=lambda f: f[0])
    subtasks.sort()
    return CameraFrames(
        np.array([f[0] for f in frames]) / NS, np.array([f[1] for f in frames]), [f[2] for f in frames], subtasks
    )


def _decode(jpeg: bytes) -> np.ndarray | None:
    import simplejpeg

    try:
        return simplejpeg.decode_jpeg(jpeg, colorspace="RGB")
    except ValueError:  # a corrupt frame: skipped, the sheet shows its neighbour
        return None


def write_contact_sheet(
    path: str | Path, out: str | Path, camera: str = "head", rows: int = 4, cols: int = 4, tile_width: int = 320
) -> Path:
    """rows x cols frames evenly spaced over the episode, each labelled 't=..s  <subtask>'."""
    from PIL import Image, ImageDraw, ImageFont

    fr = read_camera_frames(path, camera)
    n = len(fr.jpegs)
    # evenly spaced in time (dropped frames would skew index spacing): the frame nearest each time
    want = np.linspace(fr.stamps_s[0], fr.stamps_s[-1], rows * cols)
    idx = np.clip(np.searchsorted(fr.stamps_s, want), 1, max(1, n - 1))
    nearer_left = (want - fr.stamps_s[idx - 1]) < (fr.stamps_s[np.minimum(idx, n - 1)] - want)
    picks = np.unique(np.where(nearer_left | (n == 1), idx - 1, idx).clip(0, n - 1))
    tiles: list[tuple[np.ndarray, str]] = []
    t0 = fr.stamps_s[0]
    for i in picks:
        img = _decode(fr.jpegs[i])
        if img is None and i + 1 < n:
            img = _decode(fr.jpegs[i + 1])
        if img is not None:
            tiles.append((img, f"t={fr.stamps_s[i] - t0:.1f}s  {fr.subtask_at(i)}"))
    if not tiles:
        raise EpisodeVideoError(f"{path}: no {camera} frame could be decoded")
    h0, w0 = tiles[0][0].shape[:2]
    tw = min(tile_width, w0)
    th = max(1, round(h0 * tw / w0))
    label_h = 18
    font = ImageFont.load_default(size=12)
    sheet = Image.new("RGB", (cols * tw, rows * (th + label_h)), "white")
    draw = ImageDraw.Draw(sheet)
    for k, (img, label) in enumerate(tiles):
        r, c = divmod(k, cols)
        x, y = c * tw, r * (th + label_h)
        sheet.paste(Image.fromarray(img).resize((tw, th)), (x, y + label_h))
        while len(label) > 4 and draw.textlength(label, font=font) > tw - 6:  # keep a label inside its tile
            label = label[:-2] + "…"
        draw.text((x + 3, y + 2), label, fill="black", font=font)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(out)
    return out


def av_available() -> bool:
    try:
        import av  # noqa: F401
    except ImportError:
        return False
    return True


def write_camera_video(path: str | Path, out: str | Path, camera: str = "head", progress: bool = False) -> Path:
    """The camera as H.264 mp4 (even-sized frames), timed by the header stamps (variable frame rate)."""
    import av

    fr = read_camera_frames(path, camera)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    first = next((img for img in map(_decode, fr.jpegs[:10]) if img is not None), None)
    if first is None:
        raise EpisodeVideoError(f"{path}: no {camera} frame could be decoded")
    h, w = (first.shape[0] // 2) * 2, (first.shape[1] // 2) * 2  # yuv420p needs even sides
    dt = np.diff(fr.stamps_s)
    rate = int(round(1.0 / float(np.median(dt)))) if len(dt) and np.median(dt) > 0 else 15
    it = range(len(fr.jpegs))
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=f"mp4 {camera}", unit="frame")
    with av.open(str(out), "w") as container:
        stream = container.add_stream("libx264" if "libx264" in av.codecs_available else "mpeg4", rate=max(1, rate))
        stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
        ms = Fraction(1, 1000)  # pts in milliseconds of header-stamp time
        stream.codec_context.time_base = ms
        last_pts = -1
        for i in it:
            img = _decode(fr.jpegs[i])
            if img is None:
                continue
            pts = int(round((fr.stamps_s[i] - fr.stamps_s[0]) * 1000))
            if pts <= last_pts:  # duplicate stamps: the encoder needs increasing pts
                continue
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(img[:h, :w]), format="rgb24")
            frame.pts, frame.time_base, last_pts = pts, ms, pts
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return out


def write_episode_media(path: str | Path, camera: str = "head") -> dict[str, Path]:
    """Contact sheet (+ mp4 when PyAV is installed) next to the MCAP: <stem>_<camera>_sheet.png, <stem>_<camera>.mp4."""
    path = Path(path)
    media = {"contact_sheet": write_contact_sheet(path, path.with_name(f"{path.stem}_{camera}_sheet.png"), camera)}
    if av_available():
        media["video"] = write_camera_video(path, path.with_name(f"{path.stem}_{camera}.mp4"), camera)
    return media

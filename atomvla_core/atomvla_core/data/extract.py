"""MCAP episode -> `Episode` at the policy rate.

Timeline: a grid at `fps` from the moment every required stream has data to the moment the first
one ends. Frame k takes the head-camera frame nearest to grid time t_k; its header stamp is the
frame's sample time (so everything is synced to the head stamp). Then, at that sample time:
  - wrist cameras: the frame nearest in stamp, within `max_camera_skew_s` (else the newest older
    frame within `max_frame_age_s`, counted as stale; else a gap),
  - state s_t: feedback arm position[:6] / gripper position[0], linearly interpolated,
  - action a_t: the latest command at or before the sample time (the vendor controller holds a
    target until the next one); before the first command of a group, the measured state (hold).
Everything in the 14-D order of atomvla_core.robot.JOINT_NAMES.

Bad input never disappears silently: header stamps out of order are sorted, zero stamps fall back
to the log time, duplicates keep the last message, corrupt JPEGs are replaced by the previous good
frame, camera gaps up to `max_gap_fill_s` repeat the last frame; each is counted in the
`ExtractionReport` (also in `episode.meta["extraction_report"]`). Missing topics, longer gaps and
inconsistent clocks raise `ExtractionError` with what to do.

    ep = extract_episode("episodes/ep_0001.mcap")                 # decodes every image
    plan = plan_episode("episodes/ep_0001.mcap")                  # no image decoded yet
    for frames in plan.iter_frame_sets(): ...                     # {camera: HxWx3} per frame
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from atomvla_core.robot import JOINT_NAMES, LEFT_GRIPPER, RIGHT_GRIPPER, arm_slice, gripper_index

from . import cdr
from .episode import CAMERA_NAMES, Episode
from .mcap_reader import BagError, BagReader, TruncatedBagWarning
from .mcap_writer import EPISODE_METADATA_NAME, EpisodeMetadata
from .recording_topics import (
    CAMERA_TOPICS,
    INSTRUCTION,
    SIDES,
    command_arm,
    command_gripper,
    feedback_arm,
    feedback_gripper,
)

NS = 1_000_000_000


class ExtractionError(ValueError):
    """The episode cannot be turned into frames; the message says why and what to do."""


@dataclass(frozen=True)
class ExtractionConfig:
    fps: float = 15.0
    cameras: tuple[str, ...] = CAMERA_NAMES
    image_size: tuple[int, int] | None = None  # (width, height) for every camera; None = as recorded
    max_camera_skew_s: float = 0.05
    max_frame_age_s: float = 0.15
    max_gap_fill_s: float = 0.5
    max_state_gap_s: float = 0.1
    stamp_source: str = "header"  # "header" (acquisition time) or "log_time" (receive time)
    max_clock_offset_s: float = 1.0  # header stamps of two topics may not disagree by more
    instruction: str | None = None  # override (else /atomvla/instruction, else metadata)

    def __post_init__(self) -> None:
        if not self.fps > 0:
            raise ValueError(f"fps={self.fps}: must be > 0")
        if self.stamp_source not in ("header", "log_time"):
            raise ValueError(f"stamp_source={self.stamp_source!r}: use 'header' or 'log_time'")
        unknown = [c for c in self.cameras if c not in CAMERA_TOPICS]
        if unknown or "head" not in self.cameras:
            raise ValueError(f"cameras={self.cameras}: must include 'head' and only {tuple(CAMERA_TOPICS)}")


@dataclass
class ExtractionReport:
    source: str
    frames: int = 0
    duration_s: float = 0.0
    counters: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def count(self, key: str, n: int = 1) -> None:
        if n:
            self.counters[key] = self.counters.get(key, 0) + int(n)

    @property
    def clean(self) -> bool:
        return not self.counters and not self.notes

    def lines(self) -> list[str]:
        out = [f"{self.source}: {self.frames} frames, {self.duration_s:.2f} s"]
        out += [f"  {k}: {v}" for k, v in sorted(self.counters.items())]
        out += [f"  note: {n}" for n in self.notes]
        return out

    def to_dict(self) -> dict:
        return {
            "source": self.source,
            "frames": self.frames,
            "duration_s": self.duration_s,
            "counters": dict(self.counters),
            "notes": list(self.notes),
        }


@dataclass
class Stream:
    """One topic's samples sorted by stamp: stamps (ns), values (N, D) or message ordinals."""

    topic: str
    stamps: np.ndarray
    values: np.ndarray  # float (N, D) for joints; int ordinals (N,) for cameras
    log_times: np.ndarray


def _sorted_stream(topic: str, stamps: list[int], logs: list[int], values, report: ExtractionReport) -> Stream:
    st = np.asarray(stamps, dtype=np.int64)
    lg = np.asarray(logs, dtype=np.int64)
    vals = np.asarray(values)
    if len(st) > 1:
        back = int(np.sum(np.diff(st) < 0))
        report.count(f"out_of_order_stamps:{topic}", back)
        order = np.argsort(st, kind="stable")
        st, lg, vals = st[order], lg[order], vals[order]
        # Same stamp twice: keep the later-received message.
        keep = np.ones(len(st), dtype=bool)
        keep[:-1] = st[1:] != st[:-1]
        report.count(f"duplicate_stamps:{topic}", int((~keep).sum()))
        st, lg, vals = st[keep], lg[keep], vals[keep]
    return Stream(topic, st, vals, lg)


def _interp(stream: Stream, t: np.ndarray, max_gap_ns: int, report: ExtractionReport, key: str) -> np.ndarray:
    """Linear interpolation of stream.values at times t (ns), counting holes and clamps."""
    st, v = stream.stamps, stream.values
    idx = np.searchsorted(st, t, side="right")
    lo = np.clip(idx - 1, 0, len(st) - 1)
    hi = np.clip(idx, 0, len(st) - 1)
    span = (st[hi] - st[lo]).astype(np.float64)
    w = np.where(span > 0, (t - st[lo]) / np.where(span > 0, span, 1.0), 0.0)
    w = np.clip(w, 0.0, 1.0)[:, None]
    out = v[lo] * (1 - w) + v[hi] * w
    report.count(f"state_gaps:{key}", int(np.sum(span > max_gap_ns)))
    report.count(f"state_clamped:{key}", int(np.sum((t < st[0]) | (t > st[-1]))))
    return out


def _hold(stream: Stream, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Latest value at or before t; second output is False where none exists yet."""
    idx = np.searchsorted(stream.stamps, t, side="right") - 1
    have = idx >= 0
    return stream.values[np.clip(idx, 0, None)], have


def _nearest(stamps: np.ndarray, t: np.ndarray) -> np.ndarray:
    idx = np.searchsorted(stamps, t)
    lo = np.clip(idx - 1, 0, len(stamps) - 1)
    hi = np.clip(idx, 0, len(stamps) - 1)
    return np.where(np.abs(stamps[hi] - t) < np.abs(t - stamps[lo]), hi, lo)


@dataclass
class EpisodePlan:
    """Everything of an episode except decoded pixels; images come from `iter_frame_sets`."""

    path: Path
    config: ExtractionConfig
    instruction: str
    success: bool | None
    sample_times_ns: np.ndarray  # (T,) the head stamp of each frame (grid time when it was filled)
    state: np.ndarray
    action: np.ndarray
    camera_ordinals: dict[str, np.ndarray]  # camera -> (T,) ordinal of the message within its topic
    report: ExtractionReport
    metadata: EpisodeMetadata
    subtasks: list = field(default_factory=list)  # set by dataset export from the sidecar

    def __len__(self) -> int:
        return len(self.sample_times_ns)

    @property
    def timestamps(self) -> np.ndarray:
        return (np.arange(len(self)) / self.config.fps).astype(np.float64)

    def _decode(self, data: bytes, camera: str, shape: list) -> np.ndarray | None:
        import simplejpeg

        try:
            img = simplejpeg.decode_jpeg(data, colorspace="RGB", strict=True)
        except ValueError:
            self.report.count(f"corrupt_jpeg:{camera}")
            return None
        size = self.config.image_size
        if size is not None and (img.shape[1], img.shape[0]) != tuple(size):
            from PIL import Image

            img = np.asarray(Image.fromarray(img).resize(tuple(size), Image.Resampling.BILINEAR))
        if shape[0] is None:
            shape[0] = img.shape
        elif img.shape != shape[0]:
            from PIL import Image

            self.report.count(f"resized_mismatched_frames:{camera}")
            img = np.asarray(Image.fromarray(img).resize((shape[0][1], shape[0][0]), Image.Resampling.BILINEAR))
        return img

    def iter_frame_sets(self) -> Iterator[dict[str, np.ndarray]]:
        """{camera: (H, W, 3) uint8} for frame 0..T-1, one pass over the file, O(few frames) memory."""
        topics = {CAMERA_TOPICS[c]: c for c in self.config.cameras}
        need: dict[str, dict[int, list[int]]] = {c: {} for c in self.config.cameras}
        for cam, ords in self.camera_ordinals.items():
            for k, o in enumerate(ords):
                need[cam].setdefault(int(o), []).append(k)
        pending: dict[int, dict[str, np.ndarray]] = {}
        last_good: dict[str, np.ndarray] = {}
        shapes = {c: [None] for c in self.config.cameras}
        seen = {c: -1 for c in self.config.cameras}
        next_k = 0
        T = len(self)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TruncatedBagWarning)
            reader = BagReader(self.path, warn=False)
        for m in reader.iter_messages(topics=list(topics)):
            cam = topics[m.topic]
            seen[cam] += 1
            frames = need[cam].get(seen[cam])
            if not frames:
                continue
            img = self._decode(bytes(cdr.decode_compressed_image(m.data).data), cam, shapes[cam])
            if img is None:
                img = last_good.get(cam)
            else:
                last_good[cam] = img
            for k in frames:
                pending.setdefault(k, {})[cam] = img  # type: ignore[assignment]
            while next_k < T and len(pending.get(next_k, {})) == len(self.config.cameras):
                yield self._complete(pending.pop(next_k), last_good, shapes)
                next_k += 1
        while next_k < T:  # frames whose images were all corrupt or unreadable
            yield self._complete(pending.pop(next_k, {}), last_good, shapes)
            next_k += 1

    def _complete(self, frame: dict, last_good: dict, shapes: dict) -> dict[str, np.ndarray]:
        out = {}
        for cam in self.config.cameras:
            img = frame.get(cam)
            if img is None:
                img = last_good.get(cam)
            if img is None:
                shp = shapes[cam][0] or (360, 640, 3)
                self.report.count(f"blank_frames:{cam}")
                img = np.zeros(shp, dtype=np.uint8)
            out[cam] = img
        return out

    def to_episode(self, progress: bool = False) -> Episode:
        T = len(self)
        images: dict[str, np.ndarray] = {}
        it = self.iter_frame_sets()
        if progress:
            from tqdm import tqdm

            it = tqdm(it, total=T, desc=f"decode {self.path.name}", unit="frame")
        for k, frames in enumerate(it):
            for cam, img in frames.items():
                if cam not in images:
                    images[cam] = np.empty((T,) + img.shape, dtype=np.uint8)
                if img.shape != images[cam].shape[1:]:
                    from PIL import Image

                    img = np.asarray(Image.fromarray(img).resize((images[cam].shape[2], images[cam].shape[1])))
                images[cam][k] = img
        return Episode(
            instruction=self.instruction,
            fps=self.config.fps,
            timestamps=self.timestamps,
            state=self.state.astype(np.float32),
            action=self.action.astype(np.float32),
            images=images,
            success=self.success,
            meta=self.meta(),
        )

    def meta(self) -> dict:
        return {
            "source": str(self.path),
            "start_time_ns": int(self.sample_times_ns[0]) if len(self) else 0,
            "sample_times_ns": self.sample_times_ns.copy(),
            "operator_notes": self.metadata.operator_notes,
            "outcome": self.metadata.outcome,
            "extraction_report": self.report.to_dict(),
        }


def _stamp(data: bytes, log_ns: int, source: str) -> int:
    if source == "log_time":
        return log_ns
    s = cdr.header_stamp_ns(data)
    return s if s > 0 else -1


def plan_episode(path: str | Path, config: ExtractionConfig = ExtractionConfig()) -> EpisodePlan:
    """Pass 1: read joints, commands, camera stamps and the instruction; build the frame timeline."""
    path = Path(path)
    report = ExtractionReport(str(path))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TruncatedBagWarning)
        try:
            reader = BagReader(path)
        except BagError as e:
            raise ExtractionError(str(e)) from None
    if reader.damage is not None:
        report.notes.append(f"damaged file read sequentially: {reader.damage.summary()}")
    del caught

    cam_topics = {c: CAMERA_TOPICS[c] for c in config.cameras}
    joint_topics: dict[str, str] = {}
    for side in SIDES:
        joint_topics[f"feedback_arm/{side}"] = feedback_arm(side)
        joint_topics[f"feedback_gripper/{side}"] = feedback_gripper(side)
        joint_topics[f"command_arm/{side}"] = command_arm(side)
        joint_topics[f"command_gripper/{side}"] = command_gripper(side)
    present = reader.topics()
    required = list(cam_topics.values()) + list(joint_topics.values())
    missing = [t for t in required if t not in present]
    if missing:
        hint = ""
        if any(t in missing for t in (CAMERA_TOPICS["wrist_left"], CAMERA_TOPICS["wrist_right"])):
            hint = " To extract without a wrist camera pass cameras=('head', ...) (--cameras)."
        raise ExtractionError(f"{path}: required topic(s) missing: {missing}. Present: {sorted(present)}.{hint}")
    want = set(required) | {INSTRUCTION}
    samples: dict[str, tuple[list[int], list[int], list]] = {t: ([], [], []) for t in required}
    width = {"feedback_arm": 6, "command_arm": 6, "feedback_gripper": 1, "command_gripper": 1}
    role_of = {t: r for r, t in joint_topics.items()}
    ordinal = {t: -1 for t in cam_topics.values()}
    instructions: list[str] = []
    for m in reader.iter_messages(topics=want):
        t = m.topic
        if t == INSTRUCTION:
            try:
                instructions.append(cdr.decode_string(m.data))
            except cdr.CdrError:
                report.count(f"bad_messages:{t}")
            continue
        try:
            stamp = _stamp(m.data, m.log_time_ns, config.stamp_source)
        except cdr.CdrError:
            report.count(f"bad_messages:{t}")
            if t in ordinal:
                ordinal[t] += 1
            continue
        if stamp < 0:
            report.count(f"zero_stamps:{t}")
            stamp = m.log_time_ns
        st, lg, vals = samples[t]
        if t in ordinal:
            ordinal[t] += 1
            try:
                img = cdr.decode_compressed_image(m.data)
                ok = _jpeg_ok(img.data)
            except cdr.CdrError:
                ok = False
            if not ok:
                report.count(f"corrupt_jpeg:{t}")
                continue
            st.append(stamp)
            lg.append(m.log_time_ns)
            vals.append(ordinal[t])
            continue
        n = width[role_of[t].split("/")[0]]
        try:
            pos = cdr.decode_joint_state(m.data).position
        except cdr.CdrError:
            report.count(f"bad_messages:{t}")
            continue
        if len(pos) < n:
            report.count(f"bad_messages:{t}")
            continue
        st.append(stamp)
        lg.append(m.log_time_ns)
        vals.append(pos[:n])  # finiteness is checked once per topic below

    for t in joint_topics.values():
        st, lg, vals = samples[t]
        if vals:
            arr = np.stack(vals).astype(np.float64)
            ok = np.all(np.isfinite(arr), axis=1)
            if not ok.all():
                report.count(f"bad_messages:{t}", int((~ok).sum()))
                keep = np.flatnonzero(ok)
                samples[t] = ([st[i] for i in keep], [lg[i] for i in keep], arr[ok])
            else:
                samples[t] = (st, lg, arr)
    empty = [t for t, (st, _, _) in samples.items() if not len(st)]
    if empty:
        raise ExtractionError(f"{path}: no usable messages on {empty} (recorded but empty or all corrupt)")
    streams = {t: _sorted_stream(t, *samples[t], report) for t in required}

    # Header stamps of all topics must share one clock (a sim-time camera next to wall-time joints
    # would shift everything).
    if config.stamp_source == "header":
        offsets = {t: float(np.median(s.log_times - s.stamps)) / NS for t, s in streams.items()}
        spread = max(offsets.values()) - min(offsets.values())
        if spread > config.max_clock_offset_s:
            worst = sorted(offsets.items(), key=lambda kv: kv[1])
            raise ExtractionError(
                f"{path}: header stamps of different topics disagree by {spread:.2f} s "
                f"(receive-minus-stamp: {worst[0][0]} {worst[0][1]:+.2f} s, {worst[-1][0]} {worst[-1][1]:+.2f} s). "
                "Their publishers use different clocks; extract with stamp_source='log_time' (--stamp-source log_time)."
            )

    head = streams[cam_topics["head"]]
    feedback = [streams[joint_topics[f"{k}/{s}"]] for k in ("feedback_arm", "feedback_gripper") for s in SIDES]
    t_start = max(
        [head.stamps[0]] + [s.stamps[0] for s in feedback] + [streams[cam_topics[c]].stamps[0] for c in config.cameras]
    )
    t_end = min([head.stamps[-1]] + [s.stamps[-1] for s in feedback])
    trimmed = float(t_start - head.stamps[0]) / NS
    if trimmed > 0.5 / config.fps:
        late = max(feedback + [streams[cam_topics[c]] for c in config.cameras], key=lambda s: s.stamps[0])
        report.notes.append(f"first {trimmed:.2f} s dropped: waiting for {late.topic}")
    if t_end <= t_start:
        raise ExtractionError(
            f"{path}: the streams do not overlap in time (no frame where every required topic has data)"
        )
    period = NS / config.fps
    grid = t_start + (np.arange(int((t_end - t_start) // period) + 1) * period).astype(np.int64)

    # Head camera: nearest frame per grid time; too far away is a gap.
    hidx = _nearest(head.stamps, grid)
    age = np.abs(head.stamps[hidx] - grid)
    gap = age > config.max_frame_age_s * NS
    if gap.any():
        _check_gaps(gap, grid, config, path, "head")
        report.count("gap_frames_filled:head", int(gap.sum()))
        # During a gap hold the last frame before it.
        prev = np.clip(np.searchsorted(head.stamps, grid, side="right") - 1, 0, None)
        hidx = np.where(gap, prev, hidx)
    sample_t = np.where(gap, grid, head.stamps[hidx])
    report.count("head_frames_reused", int(np.sum(hidx[1:] == hidx[:-1])))
    cam_ords = {"head": head.values[hidx].astype(np.int64)}

    for cam in config.cameras:
        if cam == "head":
            continue
        s = streams[cam_topics[cam]]
        near = _nearest(s.stamps, sample_t)
        skew = np.abs(s.stamps[near] - sample_t)
        prev = np.searchsorted(s.stamps, sample_t, side="right") - 1
        prev_ok = prev >= 0
        prev_age = np.where(prev_ok, sample_t - s.stamps[np.clip(prev, 0, None)], np.iinfo(np.int64).max)
        fresh = skew <= config.max_camera_skew_s * NS
        stale = ~fresh & (prev_age <= config.max_frame_age_s * NS)
        cgap = ~fresh & ~stale
        if cgap.any():
            _check_gaps(cgap, grid, config, path, cam)
            report.count(f"gap_frames_filled:{cam}", int(cgap.sum()))
        report.count(f"stale_frames:{cam}", int(stale.sum()))
        choice = np.where(fresh, near, np.clip(prev, 0, None))
        cam_ords[cam] = s.values[choice].astype(np.int64)

    T = len(grid)
    state = np.zeros((T, 14))
    action = np.zeros((T, 14))
    gap_ns = int(config.max_state_gap_s * NS)
    for side in SIDES:
        arm, g = arm_slice(side), gripper_index(side)
        state[:, arm] = _interp(streams[feedback_arm(side)], sample_t, gap_ns, report, f"feedback_arm/{side}")
        state[:, g] = _interp(streams[feedback_gripper(side)], sample_t, gap_ns, report, f"feedback_gripper/{side}")[
            :, 0
        ]
        for topic, sl, name in ((command_arm(side), arm, "arm"), (command_gripper(side), g, "gripper")):
            held, have = _hold(streams[topic], sample_t)
            held = held if held.ndim == 2 else held[:, None]
            vals = held if isinstance(sl, slice) else held[:, 0]
            action[:, sl] = np.where(have[:, None] if isinstance(sl, slice) else have, vals, state[:, sl])
            n_hold = int((~have).sum())
            if n_hold:
                report.notes.append(
                    f"{n_hold} frame(s) before the first {side} {name} command: action = measured state (hold)"
                )
    assert state.shape[1] == len(JOINT_NAMES) and LEFT_GRIPPER == 6 and RIGHT_GRIPPER == 13

    meta_rec = reader.metadata(EPISODE_METADATA_NAME)
    metadata = EpisodeMetadata.from_record(meta_rec) if meta_rec else EpisodeMetadata(outcome="unknown")
    instruction = _pick_instruction(config, instructions, metadata, report, path)
    success = {"success": True, "failure": False}.get(metadata.outcome)
    report.frames = T
    report.duration_s = T / config.fps
    return EpisodePlan(
        path, config, instruction, success, sample_t.astype(np.int64), state, action, cam_ords, report, metadata
    )


def _jpeg_ok(data) -> bool:
    """Cheap validity check: JPEG SOI/EOI markers and a parsable header."""
    import simplejpeg

    b = bytes(data[:2]), bytes(data[-2:])
    if b[0] != b"\xff\xd8" or b[1] != b"\xff\xd9":
        return False
    try:
        simplejpeg.decode_jpeg_header(bytes(data[:65536]) if len(data) > 65536 else bytes(data), strict=False)
    except ValueError:
        return False
    return True


def _check_gaps(gap: np.ndarray, grid: np.ndarray, config: ExtractionConfig, path: Path, cam: str) -> None:
    """Raise if any run of gap frames is longer than max_gap_fill_s."""
    run = 0
    for k, g in enumerate(gap):
        run = run + 1 if g else 0
        if run / config.fps > config.max_gap_fill_s:
            start = k - run + 1
            t0 = (grid[start] - grid[0]) / NS
            raise ExtractionError(
                f"{path}: camera {cam!r} has no frame for more than {config.max_gap_fill_s:.2f} s starting "
                f"{t0:.2f} s into the episode (max_frame_age_s={config.max_frame_age_s}). Cut the episode there, "
                "or raise max_gap_fill_s (--max-gap) to repeat the last frame across it."
            )


def _pick_instruction(
    config: ExtractionConfig, topic_values: list[str], metadata: EpisodeMetadata, report: ExtractionReport, path: Path
) -> str:
    if config.instruction:
        return config.instruction
    from_topic = [s.strip() for s in topic_values if s.strip()]
    if len(set(from_topic)) > 1:
        report.notes.append(f"instruction changed during the episode ({len(set(from_topic))} values); using the first")
    meta = metadata.instruction.strip()
    if from_topic:
        if meta and meta != from_topic[0]:
            report.notes.append(
                f"metadata instruction {meta!r} differs from {INSTRUCTION} {from_topic[0]!r}; using the topic"
            )
        return from_topic[0]
    if meta:
        return meta
    raise ExtractionError(
        f"{path}: no instruction: nothing on {INSTRUCTION} and none in the {EPISODE_METADATA_NAME!r} metadata. "
        "Pass instruction='...' (--instruction)."
    )


def extract_episode(path: str | Path, config: ExtractionConfig = ExtractionConfig(), progress: bool = False) -> Episode:
    """One MCAP file -> Episode (all images decoded, at config.fps)."""
    return plan_episode(path, config).to_episode(progress=progress)

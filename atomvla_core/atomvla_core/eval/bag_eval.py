"""Open-loop evaluation of a policy on recorded episodes (`atomvla eval bag`).

Each MCAP file (ours, rosbag2's, or written by the `rosbags` library) is turned into the
observation stream at the policy rate by the data area's extraction (plan_episode: head-stamp
synced cameras, interpolated state, held commands), then at every `stride`-th frame t the policy
predicts a chunk from (images_t, state_t, instruction, subtask_t), and step i of the chunk is
compared with the recorded command of frame t + i:

  horizon errors     per-joint MAE / RMSE against horizon step (steps past the end: no target)
  gripper agreement  open/closed (>= threshold) of predicted vs recorded gripper command
  smoothness         jump between consecutive chunks at the switch, and over their overlap
  subtask timeline   annotated (`<bag>.subtasks.json`) vs the subtask monitor's logic replayed
  latency            wall time of each predict_chunk call (first call reported as warm-up)

A damaged (truncated) bag is evaluated on its readable part; `damage` says what was lost. A bag
that cannot be used raises EvalInputError with the reason (missing topics are listed).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Literal, Mapping, Protocol, Sequence

import numpy as np

from atomvla_core.data.episode import CAMERA_NAMES

from .errors import EvalInputError
from .metrics import BoundaryJumps, GripperAgreement, HorizonErrors, latency_summary, subtask_agreement
from .subtask_timeline import SubtaskTimeline, annotated_timeline, load_annotation, monitor_plan, monitor_timeline

SubtaskSource = Literal["auto", "annotated", "monitor", "none"]
METRICS_FORMAT = "atomvla-eval-bag/1"


class ChunkPredictor(Protocol):
    """What the evaluation needs of a policy (AtomVLAPolicy satisfies it; tests pass fakes)."""

    def predict_chunk(
        self,
        images: Mapping[str, np.ndarray],
        state: np.ndarray,
        instruction: str,
        subtask: str = "",
        *,
        seed: int | None = None,
    ) -> np.ndarray: ...


def policy_cameras(policy: object) -> tuple[str, ...]:
    """The cameras the policy looks at (AtomVLAPolicy: config.backbone.cameras)."""
    cfg = getattr(policy, "config", None)
    cams = getattr(getattr(cfg, "backbone", None), "cameras", None) or getattr(policy, "cameras", None)
    return tuple(cams) if cams else CAMERA_NAMES


@dataclass(frozen=True)
class BagEvalConfig:
    fps: float = 15.0  # policy rate: chunk step i is frame t + i
    stride: int = 1  # predict at every stride-th frame
    max_frames: int | None = None  # evaluate only the first frames (quick look)
    subtask_source: SubtaskSource = "auto"  # what the policy gets: annotated, monitor, auto (annotated if any), none
    plan_file: str | None = None  # runtime plan file for the monitor replay (else templates)
    gripper_threshold: float = 50.0  # open at or above (0..100)
    seed: int = 0  # policy noise seed of frame t = seed + t (reproducible, same for equal content)
    num_steps: int | None = None  # flow Euler steps (None: the checkpoint's)
    stamp_source: str = "header"
    max_gap_s: float = 0.5
    warmup_calls: int = 1  # first predict calls of the run, reported apart from the latency stats

    def __post_init__(self) -> None:
        if not self.fps > 0:
            raise EvalInputError(f"--fps {self.fps}: must be > 0")
        if self.stride < 1:
            raise EvalInputError(f"--stride {self.stride}: must be >= 1")
        if self.max_frames is not None and self.max_frames < 1:
            raise EvalInputError(f"--max-frames {self.max_frames}: must be >= 1")
        if self.subtask_source not in ("auto", "annotated", "monitor", "none"):
            raise EvalInputError(f"--subtask-source {self.subtask_source!r}: use auto, annotated, monitor or none")
        if not 0 < self.gripper_threshold < 100:
            raise EvalInputError(f"--gripper-threshold {self.gripper_threshold}: must be inside (0, 100)")
        if self.stamp_source not in ("header", "log_time"):
            raise EvalInputError(f"--stamp-source {self.stamp_source!r}: use header or log_time")


@dataclass
class BagDamage:
    """What a damaged file lost (from the sequential read of BagReader)."""

    summary: str
    file_bytes: int
    lost_bytes: int
    truncated: bool
    lost_chunk_span_s: float | None
    corrupt_chunks: int
    readable_span_s: float  # log time covered by the usable chunks

    def to_dict(self) -> dict:
        return dict(self.__dict__)

    def line(self) -> str:
        pct = 100.0 * self.lost_bytes / self.file_bytes if self.file_bytes else 0.0
        parts = [f"damaged bag: {self.summary}"]
        if self.lost_bytes:
            parts.append(f"{self.lost_bytes} of {self.file_bytes} bytes ({pct:.1f} %) unusable")
        if self.lost_chunk_span_s:
            parts.append(f"messages of the last {self.lost_chunk_span_s:.2f} s before the cut are lost")
        if self.corrupt_chunks and not self.truncated:
            parts.append(
                f"evaluated over {self.readable_span_s:.2f} s with the gap(s) bridged (see the extraction counters)"
            )
        else:
            parts.append(f"evaluated on the readable {self.readable_span_s:.2f} s")
        return "; ".join(parts)


def inspect_damage(path: Path) -> BagDamage | None:
    from atomvla_core.data.mcap_reader import BagError, BagReader, TruncatedBagWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TruncatedBagWarning)
        try:
            r = BagReader(path, warn=False)
        except BagError as e:
            raise EvalInputError(str(e)) from None
    d = r.damage
    if d is None:
        return None
    span = (max(c.end_ns for c in r.chunks) - min(c.start_ns for c in r.chunks)) / 1e9 if r.chunks else 0.0
    lost = (d.lost_chunk_time_ns[1] - d.lost_chunk_time_ns[0]) / 1e9 if d.lost_chunk_time_ns else None
    return BagDamage(d.summary(), d.file_size, d.lost_bytes, d.truncated, lost, len(d.corrupt_chunks), span)


@dataclass
class BagEvaluation:
    """Everything measured on one bag (arrays kept for the plots)."""

    path: Path
    instruction: str
    fps: float
    times_s: np.ndarray  # (T,) frame times since the first frame
    state: np.ndarray  # (T, 14) measured
    action: np.ndarray  # (T, 14) recorded commands
    chunk_frames: np.ndarray  # (K,) frame each chunk was predicted at
    chunks: np.ndarray  # (K, N, 14)
    latencies_s: list[float]
    warmup_latencies_s: list[float]
    errors: HorizonErrors
    gripper: GripperAgreement
    smoothness: BoundaryJumps
    policy_subtasks: list[str]  # (K,) the subtask text given to the policy
    policy_subtask_source: str
    annotated: SubtaskTimeline | None
    monitor: SubtaskTimeline | None
    extraction: dict
    damage: BagDamage | None
    notes: list[str] = field(default_factory=list)

    @property
    def frames(self) -> int:
        return len(self.times_s)

    @property
    def horizon(self) -> int:
        return self.errors.horizon

    def subtask_metrics(self) -> dict | None:
        if self.annotated is None or self.monitor is None:
            return None
        return subtask_agreement(self.annotated.index, self.monitor.index, self.fps)

    def metrics(self) -> dict:
        return {
            "file": str(self.path),
            "instruction": self.instruction,
            "fps": self.fps,
            "frames": self.frames,
            "duration_s": self.frames / self.fps,
            "chunks": int(len(self.chunks)),
            "horizon": self.horizon,
            "horizon_errors": self.errors.summary(),
            "gripper_agreement": self.gripper.summary(),
            "smoothness": self.smoothness.summary(),
            "latency": latency_summary(self.latencies_s, self.warmup_latencies_s),
            "subtasks": {
                "policy_input": self.policy_subtask_source,
                "annotated": self.annotated.to_dict() if self.annotated else None,
                "monitor": self.monitor.to_dict() if self.monitor else None,
                "agreement": self.subtask_metrics(),
            },
            "extraction": self.extraction,
            "damage": self.damage.to_dict() if self.damage else None,
            "notes": list(self.notes),
        }


@dataclass
class BagEvalResult:
    config: BagEvalConfig
    bags: list[BagEvaluation]
    failures: list[tuple[str, str]]  # (file, reason)
    checkpoint: str = ""

    def overall(self) -> dict:
        if not self.bags:
            return {}
        N = self.bags[0].horizon
        err, grip, smooth = HorizonErrors(N), GripperAgreement(N, self.config.gripper_threshold), BoundaryJumps()
        lat, warm = [], []
        agree_frames, agree_sum, offsets = 0, 0.0, []
        for b in self.bags:
            err.merge(b.errors)
            grip.merge(b.gripper)
            smooth.merge(b.smoothness)
            lat += b.latencies_s
            warm += b.warmup_latencies_s
            s = b.subtask_metrics()
            if s and s["frame_agreement"] is not None:
                agree_frames += s["frames"]
                agree_sum += s["frame_agreement"] * s["frames"]
                offsets += [abs(x["offset_s"]) for x in s["boundaries"] if x["offset_s"] is not None]
        return {
            "bags": len(self.bags),
            "frames": sum(b.frames for b in self.bags),
            "chunks": sum(len(b.chunks) for b in self.bags),
            "horizon": N,
            "dt_s": 1.0 / self.config.fps,
            "horizon_errors": err.summary(),
            "gripper_agreement": grip.summary(),
            "smoothness": smooth.summary(),
            "latency": latency_summary(lat, warm),
            "subtasks": {
                "bags_compared": sum(1 for b in self.bags if b.subtask_metrics()),
                "frame_agreement": agree_sum / agree_frames if agree_frames else None,
                "mean_abs_boundary_offset_s": float(np.mean(offsets)) if offsets else None,
            },
            "damaged_bags": [str(b.path) for b in self.bags if b.damage],
        }

    def metrics(self) -> dict:
        import dataclasses

        return {
            "format": METRICS_FORMAT,
            "checkpoint": self.checkpoint,
            "config": dataclasses.asdict(self.config),
            "overall": self.overall(),
            "bags": [b.metrics() for b in self.bags],
            "failures": [{"file": f, "reason": r} for f, r in self.failures],
        }

    def combined_errors(self) -> HorizonErrors | None:
        if not self.bags:
            return None
        e = HorizonErrors(self.bags[0].horizon)
        for b in self.bags:
            e.merge(b.errors)
        return e


def resolve_bag_paths(files: Sequence[str | Path]) -> list[Path]:
    """Files as given; a rosbag2 directory stands for the .mcap files inside it."""
    out: list[Path] = []
    for f in files:
        p = Path(f)
        if p.is_dir():
            found = sorted(p.glob("*.mcap"))
            if not found:
                hint = " (a .db3 bag: convert it to MCAP with `ros2 bag convert`)" if any(p.glob("*.db3")) else ""
                raise EvalInputError(f"{p}: a directory without .mcap files{hint}")
            out += found
        elif not p.exists():
            raise EvalInputError(f"{p}: no such file")
        elif p.suffix == ".db3":
            raise EvalInputError(
                f"{p}: SQLite rosbag2 storage is not supported; convert it to MCAP (`ros2 bag convert`)"
            )
        else:
            out.append(p)
    if not out:
        raise EvalInputError("no bag given")
    return out


def required_topics(cameras: Sequence[str]) -> list[str]:
    """What extraction needs for a policy with these cameras: images, joint feedback, commands."""
    from atomvla_core.data.recording_topics import (
        CAMERA_TOPICS,
        SIDES,
        command_arm,
        command_gripper,
        feedback_arm,
        feedback_gripper,
    )

    unknown = [c for c in cameras if c not in CAMERA_TOPICS]
    if unknown:
        raise EvalInputError(f"the policy looks at camera(s) {unknown}; recordings have {list(CAMERA_TOPICS)}")
    out = [CAMERA_TOPICS[c] for c in cameras]
    for side in SIDES:
        out += [feedback_arm(side), feedback_gripper(side), command_arm(side), command_gripper(side)]
    return out


def missing_topics(path: str | Path, cameras: Sequence[str]) -> list[str]:
    """Required topics the bag does not have (reads only the file's channel records)."""
    from atomvla_core.data.mcap_reader import BagError, BagReader, TruncatedBagWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TruncatedBagWarning)
        try:
            present = BagReader(path, warn=False).topics()
        except BagError as e:
            raise EvalInputError(str(e)) from None
    return [t for t in required_topics(cameras) if t not in present]


def preflight(paths: Sequence[Path], cameras: Sequence[str]) -> list[tuple[str, str]]:
    """Cheap check of every bag before the model is loaded: (file, reason) for the unusable ones."""
    bad = []
    for p in paths:
        try:
            miss = missing_topics(p, cameras)
        except EvalInputError as e:
            bad.append((str(p), str(e)))
            continue
        if miss:
            bad.append(
                (
                    str(p),
                    f"{p}: required topic(s) missing: {miss} (the policy sees {', '.join(cameras)}; "
                    f"eval also needs joint feedback and the commands)",
                )
            )
    return bad


def _policy_subtasks(
    source: SubtaskSource, annotated: SubtaskTimeline | None, monitor: SubtaskTimeline | None, notes: list[str]
) -> tuple[SubtaskTimeline | None, str]:
    if source == "none":
        return None, "none"
    if source == "annotated" and annotated is None:
        notes.append(
            "--subtask-source annotated but the bag has no usable sidecar: the policy gets the monitor's subtask"
        )
        source = "monitor"
    if source in ("auto", "annotated") and annotated is not None:
        return annotated, "annotated"
    if monitor is not None:
        return monitor, "monitor"
    return None, "none"


def evaluate_bag(
    path: str | Path,
    policy: ChunkPredictor,
    config: BagEvalConfig = BagEvalConfig(),
    *,
    progress: bool = False,
    clock: Callable[[], float] = time.perf_counter,
    calls_before: int = 0,
) -> BagEvaluation:
    """Run the policy open-loop over one recording (see the module docstring).
    `calls_before`: predict calls already made in this run (warm-up accounting).

    Chunks found corrupt while reading (CRC mismatch in an indexed file) are skipped by the
    reader; their warnings end up in the evaluation's notes and damage, not on the console."""
    from atomvla_core.data.mcap_reader import TruncatedBagWarning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TruncatedBagWarning)
        ev = _evaluate_bag(Path(path), policy, config, progress, clock, calls_before)
    skipped: list[str] = []
    for w in caught:
        if issubclass(w.category, TruncatedBagWarning):
            if str(w.message) not in skipped:
                skipped.append(str(w.message))
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    if skipped:
        ev.notes += [f"{m}: the messages in it are lost" for m in skipped]
        if ev.damage is None:
            ev.damage = BagDamage(
                f"{len(skipped)} corrupt chunk(s) skipped",
                ev.path.stat().st_size,
                0,
                False,
                None,
                len(skipped),
                ev.frames / ev.fps,
            )
            ev.notes.insert(0, ev.damage.line())
    return ev


def _evaluate_bag(
    path: Path,
    policy: ChunkPredictor,
    config: BagEvalConfig,
    progress: bool,
    clock: Callable[[], float],
    calls_before: int,
) -> BagEvaluation:
    from atomvla_core.data.extract import ExtractionConfig, ExtractionError, plan_episode
    from atomvla_core.data.mcap_reader import BagError

    if not path.is_file():
        raise EvalInputError(f"{path}: no such file")
    damage = inspect_damage(path)
    cameras = policy_cameras(policy)
    try:
        xcfg = ExtractionConfig(
            fps=config.fps, cameras=cameras, stamp_source=config.stamp_source, max_gap_fill_s=config.max_gap_s
        )
    except ValueError as e:
        raise EvalInputError(f"policy cameras {cameras}: {e}") from None
    try:
        plan = plan_episode(path, xcfg)
    except (ExtractionError, BagError) as e:
        msg = str(e)
        if "missing" in msg:
            msg += f" (eval needs the cameras the policy sees: {', '.join(cameras)}, joint feedback and the commands)"
        raise EvalInputError(msg) from None
    T = len(plan)
    if T < 2:
        raise EvalInputError(f"{path}: only {T} frame(s) at {config.fps:g} fps; nothing to evaluate")
    notes = list(plan.report.notes)
    times = plan.timestamps
    state, action = np.asarray(plan.state, float), np.asarray(plan.action, float)

    subs, note = load_annotation(path, T, config.fps)
    if note:
        notes.append(note)
    annotated = annotated_timeline(subs, T, f"annotation:{path.name}") if subs else None
    mplan, note = monitor_plan(plan.instruction, config.plan_file, subs)
    if note:
        notes.append(note)
    monitor = monitor_timeline(mplan, times, state) if mplan is not None else None
    feed, feed_source = _policy_subtasks(config.subtask_source, annotated, monitor, notes)

    last = T if config.max_frames is None else min(T, config.max_frames)
    frames_at = list(range(0, last, config.stride))
    chunks: list[np.ndarray] = []
    lat: list[float] = []
    warm: list[float] = []
    given: list[str] = []
    N: int | None = None
    errors = grip = None
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=last, desc=f"eval {path.name}", unit="frame", leave=False)
    wanted = set(frames_at)
    try:
        for k, images in enumerate(plan.iter_frame_sets()):
            if k >= last:
                break
            if bar is not None:
                bar.update(1)
            if k not in wanted:
                continue
            subtask = feed.instruction_at(k) if feed is not None else ""
            t0 = clock()
            chunk = policy.predict_chunk(images, state[k], plan.instruction, subtask, **_predict_kwargs(config, k))
            dt = clock() - t0
            (warm if calls_before + len(lat) + len(warm) < config.warmup_calls else lat).append(dt)
            chunk = np.asarray(chunk, dtype=float)
            if N is None:
                if chunk.ndim != 2 or chunk.shape[1] != 14 or chunk.shape[0] < 1:
                    raise EvalInputError(f"the policy returned a chunk of shape {chunk.shape}; expected (N, 14)")
                N = chunk.shape[0]
                errors, grip = HorizonErrors(N), GripperAgreement(N, config.gripper_threshold)
            elif chunk.shape != (N, 14):
                raise EvalInputError(
                    f"the policy returned a chunk of shape {chunk.shape} at frame {k}, earlier ones were ({N}, 14)"
                )
            idx = np.arange(k, k + N)
            valid = idx < T
            target = action[np.minimum(idx, T - 1)]
            errors.add(chunk, target, valid)
            grip.add(chunk, target, valid)
            chunks.append(chunk)
            given.append(subtask)
    finally:
        if bar is not None:
            bar.close()
    if not chunks:
        raise EvalInputError(f"{path}: no frame could be evaluated (the camera frames could not be read)")
    if len(chunks) < len(frames_at):
        notes.append(f"only {len(chunks)} of {len(frames_at)} frames had camera images; the rest were not evaluated")
    chunk_frames = np.asarray(frames_at[: len(chunks)])
    smooth = BoundaryJumps()
    smooth.add_sequence(np.stack(chunks), chunk_frames)
    if config.max_frames is not None and last < T:
        notes.append(f"--max-frames {config.max_frames}: evaluated the first {last} of {T} frames")
    if damage is not None:  # replaces extraction's shorter note on the same damage
        notes = [damage.line()] + [n for n in notes if not n.startswith("damaged file read sequentially")]
    return BagEvaluation(
        path=path,
        instruction=plan.instruction,
        fps=config.fps,
        times_s=times,
        state=state,
        action=action,
        chunk_frames=chunk_frames,
        chunks=np.stack(chunks),
        latencies_s=lat,
        warmup_latencies_s=warm,
        errors=errors,
        gripper=grip,
        smoothness=smooth,
        policy_subtasks=given,
        policy_subtask_source=feed_source,
        annotated=annotated,
        monitor=monitor,
        extraction=plan.report.to_dict(),
        damage=damage,
        notes=notes,
    )


def _predict_kwargs(config: BagEvalConfig, frame: int) -> dict:
    kw: dict = {"seed": config.seed + frame}
    if config.num_steps is not None:
        kw["num_steps"] = config.num_steps
    return kw


def evaluate_bags(
    files: Sequence[str | Path],
    policy: ChunkPredictor,
    config: BagEvalConfig = BagEvalConfig(),
    *,
    progress: bool = False,
    clock: Callable[[], float] = time.perf_counter,
    checkpoint: str = "",
) -> BagEvalResult:
    """Evaluate every bag; a bag that cannot be used is listed in `failures`, the others go on.
    Raises EvalInputError when none could be evaluated."""
    paths = resolve_bag_paths(files)
    bags: list[BagEvaluation] = []
    failures: list[tuple[str, str]] = []
    calls = 0
    it = paths
    if progress and len(paths) > 1:
        from tqdm import tqdm

        it = tqdm(paths, desc="bags", unit="bag")
    for p in it:
        try:
            ev = evaluate_bag(p, policy, config, progress=progress, clock=clock, calls_before=calls)
        except EvalInputError as e:
            failures.append((str(p), str(e)))
            continue
        if bags and ev.horizon != bags[0].horizon:
            failures.append((str(p), f"chunk length {ev.horizon} differs from the first bag's {bags[0].horizon}"))
            continue
        calls += len(ev.latencies_s) + len(ev.warmup_latencies_s)
        bags.append(ev)
    if not bags:
        raise EvalInputError("no bag could be evaluated: " + "; ".join(r for _, r in failures))
    return BagEvalResult(config, bags, failures, checkpoint)

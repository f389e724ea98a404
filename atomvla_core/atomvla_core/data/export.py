"""`atomvla dataset export DIR --out DATASET`: a folder of MCAP episodes -> one LeRobot v3 dataset.

Subtask annotations come from a sidecar next to each episode, written by the annotator:
    <episode>.mcap  ->  <episode>.subtasks.json  =  {"tasks": [{"instruction", "start_frame", "end_frame"}, ...],
                                                     "num_frames": T, "fps": 15.0}    # both optional
Frame indices are those of `extract_episode(<episode>.mcap)` (default 15 Hz). When the sidecar
states another fps, or a num_frames different from this extraction's, boundaries are rescaled. An episode without a sidecar is
exported without subtasks (subtask_index = -1) and the report says so.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from atomvla_core.subtasks.schema import Subtask

from .extract import ExtractionConfig, ExtractionError, plan_episode
from .lerobot import DatasetError, LeRobotDatasetWriter, VideoConfig
from .mcap_reader import BagError

SIDECAR_SUFFIX = ".subtasks.json"


def sidecar_path(mcap: Path) -> Path:
    return mcap.with_name(mcap.stem + SIDECAR_SUFFIX)


def load_subtasks(mcap: Path, num_frames: int, fps: float) -> tuple[list[Subtask], str | None]:
    """Subtasks of an episode from its sidecar; (subtasks, problem or None). [] when absent."""
    candidates = [sidecar_path(mcap)]
    if mcap.stem.endswith(".recovered"):
        candidates.append(mcap.with_name(mcap.stem.removesuffix(".recovered") + SIDECAR_SUFFIX))
    path = next((p for p in candidates if p.is_file()), None)
    if path is None:
        return [], "no subtask annotation (exported without subtasks)"
    try:
        doc = json.loads(path.read_text())
        items = doc["tasks"]
        if "fps" in doc:
            scale = fps / float(doc["fps"])
        elif doc.get("num_frames"):
            scale = num_frames / int(doc["num_frames"])  # annotated on an extraction of another length
        else:
            scale = 1.0
        subs = [
            Subtask(
                str(t["instruction"]),
                int(round(int(t["start_frame"]) * scale)),
                int(round((int(t["end_frame"]) + 1) * scale)) - 1,
            )
            for t in items
        ]
    except (OSError, ValueError, KeyError, TypeError) as e:
        return [], f"{path.name} unreadable ({e}); exported without subtasks"
    subs.sort(key=lambda s: s.start_frame)
    if subs:
        # Rescaling or a shorter extraction can leave the last boundary past the end: clip it.
        last = subs[-1]
        if last.end_frame != num_frames - 1 and abs(last.end_frame - (num_frames - 1)) <= max(2, int(0.2 * fps)):
            subs[-1] = Subtask(last.instruction, last.start_frame, num_frames - 1)
    problems = []
    for a, b in zip(subs, subs[1:], strict=False):  # strict=False: pairwise (the [1:] side is one shorter)
        if b.start_frame != a.end_frame + 1:
            problems.append(f"{a.instruction!r} ends at {a.end_frame} but {b.instruction!r} starts at {b.start_frame}")
    if subs and (subs[0].start_frame != 0 or subs[-1].end_frame != num_frames - 1):
        problems.append(
            f"subtasks cover {subs[0].start_frame}..{subs[-1].end_frame}, episode has frames 0..{num_frames - 1}"
        )
    if any(s.end_frame < s.start_frame for s in subs):
        problems.append("a subtask ends before it starts")
    if problems:
        return [], f"{path.name} rejected ({'; '.join(problems)}); exported without subtasks"
    return subs, None


@dataclass
class ExportReport:
    dataset: Path
    exported: list[str] = field(default_factory=list)
    skipped: list[tuple[str, str]] = field(default_factory=list)  # (file, reason)
    notes: list[str] = field(default_factory=list)
    frames: int = 0
    with_subtasks: int = 0

    def lines(self) -> list[str]:
        out = [
            f"{self.dataset}: {len(self.exported)} episodes, {self.frames} frames, {self.with_subtasks} with subtasks"
        ]
        out += [f"  skipped {f}: {why}" for f, why in self.skipped]
        out += [f"  {n}" for n in self.notes]
        return out


def find_episodes(src: Path) -> tuple[list[Path], list[str]]:
    """*.mcap in src; X.recovered.mcap replaces X.mcap (the crash-damaged original)."""
    if not src.is_dir():
        raise DatasetError(f"{src}: not a directory of MCAP episodes")
    files = sorted(p for p in src.glob("*.mcap") if p.is_file())
    recovered = {p.name.removesuffix(".recovered.mcap") + ".mcap" for p in files if p.name.endswith(".recovered.mcap")}
    notes = [f"{name}: using its .recovered.mcap" for name in sorted(recovered) if (src / name).exists()]
    return [p for p in files if p.name not in recovered], notes


def export_dataset(
    src: str | Path,
    out: str | Path,
    config: ExtractionConfig = ExtractionConfig(),
    video: VideoConfig = VideoConfig(),
    include_failures: bool = False,
    strict: bool = False,
    overwrite: bool = False,
    progress: bool = True,
) -> ExportReport:
    """Extract every episode of `src` and write them as one LeRobot v3 dataset at `out`."""
    src, out = Path(src), Path(out)
    files, notes = find_episodes(src)
    if not files:
        raise DatasetError(f"{src}: no .mcap files")
    report = ExportReport(out, notes=notes)
    writer = LeRobotDatasetWriter(out, config.fps, config.cameras, video=video, overwrite=overwrite)
    it = files
    if progress:
        from tqdm import tqdm

        it = tqdm(files, desc="export", unit="episode")
    try:
        for path in it:
            try:
                plan = plan_episode(path, config)
            except (ExtractionError, BagError) as e:
                if strict:
                    raise
                report.skipped.append((path.name, str(e)))
                continue
            if plan.success is False and not include_failures:
                report.skipped.append((path.name, "outcome=failure (pass --include-failures to keep it)"))
                continue
            subs, problem = load_subtasks(path, len(plan), config.fps)
            plan.subtasks = subs
            if problem:
                report.notes.append(f"{path.name}: {problem}")
            writer.add_episode(plan)
            report.exported.append(path.name)
            report.frames += len(plan)
            report.with_subtasks += bool(subs)
            if not plan.report.clean:
                report.notes.extend(f"{path.name}: {line.strip()}" for line in plan.report.lines()[1:])
        if not report.exported:
            raise DatasetError(
                f"{src}: no episode could be exported: " + "; ".join(f"{f}: {w}" for f, w in report.skipped)
            )
        writer.finalize()
    except BaseException:
        writer.__exit__(RuntimeError, None, None)
        raise
    return report

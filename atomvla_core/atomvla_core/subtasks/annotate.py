"""`atomvla annotate DIR`: annotate every <name>.mcap episode, write <name>.subtasks.json sidecars.

The sidecar: {"tasks": [{"instruction", "start_frame", "end_frame"}, ...], "annotator", "model",
"repairs", "num_frames", "fps", "instruction", "source"} (frames of the extraction at that fps). Dataset export reads it back with
`load_sidecar_subtasks(mcap_path)`.
"""

from __future__ import annotations

import importlib
import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Protocol

from atomvla_core.data.episode import Episode
from atomvla_core.subtasks.schema import Annotation, AnnotationError, Subtask
from atomvla_core.subtasks.validate import check_invariants

log = logging.getLogger("atomvla.subtasks.annotate")

SIDECAR_SUFFIX = ".subtasks.json"
EpisodeLoader = Callable[[Path], Episode]


class Annotator(Protocol):
    name: str

    def annotate(self, episode: Episode) -> Annotation: ...


def sidecar_path(episode_file: str | Path) -> Path:
    """<dir>/<name>.mcap -> <dir>/<name>.subtasks.json"""
    p = Path(episode_file)
    return p.with_name(p.name[: -len(p.suffix)] + SIDECAR_SUFFIX if p.suffix else p.name + SIDECAR_SUFFIX)


def write_sidecar(path: Path, annotation: Annotation, episode: Episode, source: str) -> None:
    doc = annotation.to_sidecar(
        num_frames=len(episode), fps=float(episode.fps), instruction=episode.instruction, source=source
    )
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n")
    os.replace(tmp, path)


def load_sidecar_subtasks(
    episode_file: str | Path, num_frames: int | None = None, instruction: str | None = None
) -> list[Subtask] | None:
    """The subtasks annotated for an episode file (None when it has no sidecar). With num_frames
    and instruction given, the sidecar is checked against the episode (ValueError if it differs)."""
    p = sidecar_path(episode_file)
    if not p.is_file():
        return None
    doc = json.loads(p.read_text())
    subs = [Subtask.from_json(d) for d in doc["tasks"]]
    if num_frames is not None and instruction is not None:
        problems = check_invariants(subs, num_frames, instruction)
        if problems:
            raise ValueError(
                f"{p}: does not fit its episode ({num_frames} frames, '{instruction}'): {'; '.join(problems)}"
            )
    return subs


_LOADER_CANDIDATES = (
    ("atomvla_core.data.extract", "extract_episode"),
    ("atomvla_core.data.episodes", "extract_episode"),
    ("atomvla_core.data", "extract_episode"),
    ("atomvla_core.data", "load_episode"),
)


def default_episode_loader() -> EpisodeLoader:
    """The data area's MCAP -> Episode extraction (atomvla_core.data)."""
    for mod_name, fn in _LOADER_CANDIDATES:
        try:
            mod = importlib.import_module(mod_name)
        except ImportError:
            continue
        f = getattr(mod, fn, None)
        if callable(f):
            return f
    raise ValueError("atomvla_core.data has no MCAP episode extraction (extract_episode) in this build yet")


@dataclass
class EpisodeOutcome:
    name: str
    status: str  # annotated | repaired | rejected | failed | skipped
    reason: str = ""
    num_subtasks: int = 0
    cached: bool = False


@dataclass
class AnnotateSummary:
    outcomes: list[EpisodeOutcome] = field(default_factory=list)

    def count(self, status: str) -> int:
        return sum(o.status == status for o in self.outcomes)

    @property
    def ok(self) -> bool:
        return not any(o.status in ("rejected", "failed") for o in self.outcomes)

    def render(self, console=None) -> None:
        from rich.console import Console
        from rich.table import Table

        console = console or Console()
        t = Table(title="atomvla annotate")
        t.add_column("episode", overflow="fold", min_width=12)
        t.add_column("status", no_wrap=True, min_width=8)
        t.add_column("subtasks", justify="right", no_wrap=True)
        t.add_column("detail", overflow="ellipsis", no_wrap=True, max_width=32)
        for o in self.outcomes:
            t.add_row(o.name, o.status + (" (cached)" if o.cached else ""), str(o.num_subtasks or ""), o.reason)
        console.print(t)
        for o in self.outcomes:  # full reasons, one line each (the table cuts them short)
            if o.status in ("rejected", "failed"):
                console.print(f"{o.status} {o.name}: {o.reason}", soft_wrap=True, markup=False, highlight=False)
        counts = ", ".join(f"{self.count(s)} {s}" for s in ("annotated", "repaired", "rejected", "failed", "skipped"))
        console.print(f"{len(self.outcomes)} episodes: {counts}")


def find_episode_files(directory: Path) -> list[Path]:
    directory = Path(directory)
    if not directory.is_dir():
        raise ValueError(f"{directory} is not a directory (expected a folder of <name>.mcap episodes)")
    files = sorted(p for p in directory.iterdir() if p.suffix == ".mcap" and p.is_file())
    if not files:
        raise ValueError(f"{directory} holds no .mcap files")
    return files


def annotate_episodes(
    items: Iterable[tuple[str, Callable[[], Episode]]],
    annotator: Annotator,
    write: Callable[[str, Annotation, Episode], None],
    *,
    progress: bool = True,
    total: int | None = None,
) -> AnnotateSummary:
    """Annotate (name, load) pairs; one bad episode never stops the run, its reason is recorded."""
    from tqdm import tqdm

    summary = AnnotateSummary()
    for name, load in tqdm(
        list(items) if total is None else items, total=total, desc="annotate", unit="ep", disable=not progress
    ):
        try:
            ep = load()
        except Exception as e:  # noqa: BLE001 - a corrupt file is reported, the rest go on
            summary.outcomes.append(EpisodeOutcome(name, "failed", f"cannot load: {e}"))
            continue
        try:
            ann = annotator.annotate(ep)
        except AnnotationError as e:
            summary.outcomes.append(EpisodeOutcome(name, "rejected", e.reason))
            continue
        write(name, ann, ep)
        status = "repaired" if ann.repairs else "annotated"
        summary.outcomes.append(EpisodeOutcome(name, status, "; ".join(ann.repairs), len(ann.subtasks), ann.cached))
    return summary


def annotate_directory(
    directory: Path,
    annotator: Annotator,
    *,
    loader: EpisodeLoader | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> AnnotateSummary:
    files = find_episode_files(directory)
    loader = loader or default_episode_loader()
    todo, skipped = [], []
    for f in files:
        (todo if overwrite or not sidecar_path(f).exists() else skipped).append(f)
    by_name = {f.name: f for f in todo}

    def write(name: str, ann: Annotation, ep: Episode) -> None:
        write_sidecar(sidecar_path(by_name[name]), ann, ep, source=name)

    summary = annotate_episodes(
        ((f.name, (lambda f=f: loader(f))) for f in todo), annotator, write, progress=progress, total=len(todo)
    )
    summary.outcomes[:0] = [
        EpisodeOutcome(f.name, "skipped", f"{sidecar_path(f).name} exists (--overwrite to redo)") for f in skipped
    ]
    return summary


def make_annotator(
    kind: str,
    *,
    base_url: str | None = None,
    model: str | None = None,
    cache_dir: Path | None = None,
    frames: int = 12,
    camera: str = "head",
) -> Annotator:
    if kind == "heuristic":
        from atomvla_core.subtasks.heuristic import HeuristicAnnotator

        return HeuristicAnnotator()
    if kind == "llm":
        from atomvla_core.subtasks.llm_annotator import LLMAnnotator, LLMAnnotatorConfig
        from atomvla_core.subtasks.llm_client import DEFAULT_BASE_URL, DEFAULT_MODEL, LLMClientConfig, OpenAIChatClient

        client = OpenAIChatClient(LLMClientConfig(base_url=base_url or DEFAULT_BASE_URL, model=model or DEFAULT_MODEL))
        return LLMAnnotator(client, LLMAnnotatorConfig(num_frames=frames, camera=camera), cache_dir=cache_dir)
    raise ValueError(f"--annotator {kind!r}: choose 'heuristic' (offline) or 'llm' (OpenAI-compatible endpoint)")


def annotate_command(
    directory: Path,
    annotator: str = "heuristic",
    *,
    base_url: str | None = None,
    model: str | None = None,
    cache_dir: Path | None = None,
    frames: int = 12,
    overwrite: bool = False,
    loader: EpisodeLoader | None = None,
    console=None,
) -> int:
    """The whole command: annotate DIR, print the summary table; exit code 1 if any episode failed."""
    ann = make_annotator(annotator, base_url=base_url, model=model, cache_dir=cache_dir, frames=frames)
    summary = annotate_directory(Path(directory), ann, loader=loader, overwrite=overwrite)
    summary.render(console)
    return 0 if summary.ok else 1

"""LeRobot v3 datasets (codebase_version "v3.0"): writer and lazy reader of `Episode`s.

Layout (as LeRobot v3 writes it; several episodes per file, files rotated by size):
    meta/info.json                                   features, fps, totals, path templates
    meta/stats.json                                  min/max/mean/std/count/q01..q99 per feature
    meta/tasks.parquet                               high-level task (index "task") -> task_index
    meta/subtasks.parquet                            subtask instruction (index "subtask") -> subtask_index
    meta/episodes/chunk-000/file-000.parquet         one row per episode: length, tasks, data and
                                                     video file indexes, videos/<key>/from_timestamp
                                                     and to_timestamp, stats/<feature>/<stat>,
                                                     plus success, source, the subtask list and
                                                     the provenance atomvla/{source,task,seed,
                                                     perturbation} (data/provenance.py; seed null
                                                     for teleop recordings)
    data/chunk-000/file-000.parquet                  one row per frame: observation.state, action,
                                                     timestamp, frame_index, episode_index, index,
                                                     task_index, subtask_index (-1 = not annotated)
    videos/observation.images.<camera>/chunk-000/file-000.mp4   PyAV (h264 by default)

Reading, for trainers:
    from atomvla_core.data.lerobot import read_dataset
    episodes = read_dataset("datasets/cube_to_bowl")    # Sequence[Episode], decoded on access
    ep = episodes[3]                                      # images decoded now: {camera: (T,H,W,3)}
    ep.subtask_at(t), ep.action_chunk(t, 10)
    read_dataset(path, load_images=False)                 # state/action/subtasks only (fast)
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from atomvla_core.robot.embodiment import EMBODIMENTS, R1_LITE, get_embodiment
from atomvla_core.subtasks.schema import Subtask

from .episode import Episode
from .provenance import PROVENANCE_COLUMNS, episode_provenance, provenance_from_row, summarize_training_data

CODEBASE_VERSION = "v3.0"
CHUNK_FILE_PATTERN = "chunk-{chunk_index:03d}/file-{file_index:03d}"
DATA_PATH = "data/" + CHUNK_FILE_PATTERN + ".parquet"
VIDEO_PATH = "videos/{video_key}/" + CHUNK_FILE_PATTERN + ".mp4"
EPISODES_PATH = "meta/episodes/" + CHUNK_FILE_PATTERN + ".parquet"
STATE_KEY = "observation.state"
ACTION_KEY = "action"
ROBOT_TYPE = R1_LITE.name  # info.json robot_type: the embodiment (robot/embodiment.py)
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)


def video_key(camera: str) -> str:
    return f"observation.images.{camera}"


def camera_of(key: str) -> str:
    return key.removeprefix("observation.images.")


class DatasetError(ValueError):
    """A dataset directory that is not a readable LeRobot v3 dataset (or a bad write request)."""


@dataclass(frozen=True)
class VideoConfig:
    codec: str = "libx264"  # LeRobot also reads libsvtav1 / hevc files; h264 decodes fastest on CPU
    pix_fmt: str = "yuv420p"
    crf: int = 18
    preset: str = "veryfast"
    gop: int | None = None  # keyframe interval in frames; None = one per second


def _fps_value(fps: float) -> int | float:
    return int(fps) if float(fps).is_integer() else float(fps)


def _advance(chunk: int, file: int, chunks_size: int) -> tuple[int, int]:
    file += 1
    if file >= chunks_size:
        return chunk + 1, 0
    return chunk, file


def _stats(x: np.ndarray) -> dict[str, np.ndarray]:
    """LeRobot-style stats over axis 0 (x: (N, D) or (N,))."""
    x = np.asarray(x, dtype=np.float64)
    out = {
        "min": x.min(axis=0),
        "max": x.max(axis=0),
        "mean": x.mean(axis=0),
        "std": x.std(axis=0),
        "count": np.array([len(x)]),
    }
    for q in QUANTILES:
        out[f"q{int(round(q * 100)):02d}"] = np.quantile(x, q, axis=0)
    return out


def _image_stats(samples: list[np.ndarray], total: int) -> dict[str, np.ndarray]:
    """Per-channel stats of images scaled to [0, 1], shaped (3, 1, 1) like LeRobot."""
    px = np.concatenate([s.reshape(-1, 3) for s in samples]).astype(np.float64) / 255.0
    out = {
        "min": px.min(axis=0),
        "max": px.max(axis=0),
        "mean": px.mean(axis=0),
        "std": px.std(axis=0),
    }
    for q in QUANTILES:
        out[f"q{int(round(q * 100)):02d}"] = np.quantile(px, q, axis=0)
    res = {k: v.reshape(3, 1, 1) for k, v in out.items()}
    res["count"] = np.array([total])
    return res


def _merge_stats(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Combine per-episode stats (count-weighted mean/variance; quantiles count-weighted)."""
    counts = np.array([float(p["count"][0]) for p in parts])
    w = counts / counts.sum()
    mean = sum(wi * p["mean"] for wi, p in zip(w, parts, strict=True))
    var = sum(wi * (p["std"] ** 2 + (p["mean"] - mean) ** 2) for wi, p in zip(w, parts, strict=True))
    out = {
        "min": np.min(np.stack([p["min"] for p in parts]), axis=0),
        "max": np.max(np.stack([p["max"] for p in parts]), axis=0),
        "mean": mean,
        "std": np.sqrt(var),
        "count": np.array([int(counts.sum())]),
    }
    for k in parts[0]:
        if k.startswith("q"):
            out[k] = sum(wi * p[k] for wi, p in zip(w, parts, strict=True))
    return out


def _jsonable(stats: dict[str, dict[str, np.ndarray]]) -> dict:
    return {f: {k: np.asarray(v).tolist() for k, v in s.items()} for f, s in stats.items()}


def _indexed_table(index_name: str, value_name: str, items: list[str]) -> pa.Table:
    """A parquet table that pandas reads with `index_name` as its index (LeRobot's tasks layout)."""
    table = pa.table({value_name: pa.array(range(len(items)), pa.int64()), index_name: pa.array(items, pa.string())})
    pandas_meta = {
        "index_columns": [index_name],
        "column_indexes": [
            {
                "name": None,
                "field_name": None,
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": {"encoding": "UTF-8"},
            }
        ],
        "columns": [
            {
                "name": value_name,
                "field_name": value_name,
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {
                "name": index_name,
                "field_name": index_name,
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.3",
    }
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


def _read_indexed_table(path: Path, index_name: str, value_name: str) -> dict[int, str]:
    t = pq.read_table(path).to_pydict()
    if index_name not in t or value_name not in t:
        raise DatasetError(f"{path}: expected columns {index_name!r} and {value_name!r}, found {sorted(t)}")
    return {int(i): str(s) for s, i in zip(t[index_name], t[value_name], strict=True)}


class _VideoFile:
    """One open mp4 receiving the frames of consecutive episodes of one camera."""

    def __init__(self, path: Path, fps: float, width: int, height: int, cfg: VideoConfig) -> None:
        import av

        if width % 2 or height % 2:
            raise DatasetError(
                f"{path}: {width}x{height} has an odd side; {cfg.pix_fmt} needs even sizes (resize the images)"
            )
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.container = av.open(str(path), "w")
        rate = Fraction(fps).limit_denominator(1001)
        self.stream = self.container.add_stream(cfg.codec, rate=rate)
        self.stream.width, self.stream.height = width, height
        self.stream.pix_fmt = cfg.pix_fmt
        gop = cfg.gop or max(1, int(round(fps)))
        opts = {"g": str(gop)}
        if cfg.codec in ("libx264", "libx265"):
            opts.update({"crf": str(cfg.crf), "preset": cfg.preset})
        elif cfg.codec == "libsvtav1":
            opts.update({"crf": str(cfg.crf), "preset": "8"})
        self.stream.options = opts
        self.frames = 0
        self.shape = (height, width, 3)

    def add(self, img: np.ndarray) -> None:
        import av

        if img.shape != self.shape:
            raise DatasetError(f"{self.path}: frame {img.shape} does not match the video's {self.shape}")
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")
        frame.pts = self.frames
        for p in self.stream.encode(frame):
            self.container.mux(p)
        self.frames += 1

    def close(self) -> None:
        for p in self.stream.encode():
            self.container.mux(p)
        self.container.close()

    @property
    def size_mb(self) -> float:
        return self.path.stat().st_size / 1e6 if self.path.exists() else 0.0


@dataclass
class _EpisodeIn:
    """What the writer needs of an episode: Episode or extract.EpisodePlan both adapt to this."""

    instruction: str
    timestamps: np.ndarray
    state: np.ndarray
    action: np.ndarray
    subtasks: list[Subtask]
    success: bool | None
    frames: Iterable[dict[str, np.ndarray]]
    source: str
    report: dict
    provenance: dict | None = None  # data/provenance.py: task, seed, perturbation (None: unknown)


class LeRobotDatasetWriter:
    """Append episodes, then `finalize()`. Videos stream frame by frame (no episode held in RAM)."""

    def __init__(
        self,
        root: str | Path,
        fps: float,
        cameras: Sequence[str],
        video: VideoConfig = VideoConfig(),
        robot_type: str = ROBOT_TYPE,
        overwrite: bool = False,
        chunks_size: int = 1000,
        data_files_size_in_mb: int = 100,
        video_files_size_in_mb: int = 500,
    ) -> None:
        self.root = Path(root)
        if self.root.exists() and any(self.root.iterdir()):
            if not overwrite:
                raise DatasetError(
                    f"{self.root} exists and is not empty; pass overwrite=True (--overwrite) or another --out"
                )
            shutil.rmtree(self.root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.fps = float(fps)
        self.cameras = tuple(cameras)
        self.video = video
        self.robot_type = get_embodiment(robot_type).name
        self.chunks_size = chunks_size
        self.data_mb = data_files_size_in_mb
        self.video_mb = video_files_size_in_mb
        self.tasks: list[str] = []
        self.subtask_texts: list[str] = []
        self.episode_rows: list[dict] = []
        self.episode_stats: list[dict[str, dict[str, np.ndarray]]] = []
        self.total_frames = 0
        self._data_pos = (0, 0)
        self._data_rows: list[pa.Table] = []
        self._data_bytes = 0
        self._video_pos = {c: (0, 0) for c in self.cameras}
        self._videos: dict[str, _VideoFile] = {}
        self._video_shapes: dict[str, tuple[int, int, int]] = {}
        self._finalized = False

    # ---- episodes
    def add_episode(self, episode) -> int:
        """Episode (images in memory) or EpisodePlan (images streamed from the MCAP). Returns its index."""
        ep = self._adapt(episode)
        T = len(ep.timestamps)
        emb = get_embodiment(self.robot_type)
        ds, da = emb.state_dim, emb.action_dim
        if ep.state.shape[1:] != (ds,) or ep.action.shape[1:] != (da,):
            raise DatasetError(
                f"{ep.source}: state {ep.state.shape} / action {ep.action.shape} do not fit the dataset's "
                f"embodiment {emb.name} ({ds}-D state, {da}-D action)"
            )
        if T == 0:
            raise DatasetError(f"{ep.source}: episode has no frames")
        idx = len(self.episode_rows)
        if ep.instruction not in self.tasks:
            self.tasks.append(ep.instruction)
        task_index = self.tasks.index(ep.instruction)
        sub_idx = np.full(T, -1, dtype=np.int64)
        for s in ep.subtasks:
            if s.instruction not in self.subtask_texts:
                self.subtask_texts.append(s.instruction)
            sub_idx[max(0, s.start_frame) : min(T, s.end_frame + 1)] = self.subtask_texts.index(s.instruction)

        # videos: frames of this episode go at the end of each camera's current file
        starts: dict[str, float] = {}
        samples: dict[str, list[np.ndarray]] = {c: [] for c in self.cameras}
        stride = max(1, T // 50)
        n_frames = 0
        for k, frames in enumerate(ep.frames):
            missing = [c for c in self.cameras if c not in frames]
            if missing:
                raise DatasetError(f"{ep.source}: frame {k} has no image for {missing}")
            for cam in self.cameras:
                img = frames[cam]
                vf = self._video_for(cam, img.shape)
                if k == 0:
                    starts[cam] = vf.frames / self.fps
                vf.add(img)
                if k % stride == 0:
                    samples[cam].append(img[::8, ::8])
            n_frames += 1
        if n_frames != T:
            raise DatasetError(f"{ep.source}: {n_frames} image frames for {T} timestamps")

        index0 = self.total_frames
        table = pa.table(
            {
                STATE_KEY: pa.FixedSizeListArray.from_arrays(pa.array(ep.state.astype(np.float32).ravel()), ds),
                ACTION_KEY: pa.FixedSizeListArray.from_arrays(pa.array(ep.action.astype(np.float32).ravel()), da),
                "timestamp": pa.array(ep.timestamps.astype(np.float32)),
                "frame_index": pa.array(np.arange(T, dtype=np.int64)),
                "episode_index": pa.array(np.full(T, idx, dtype=np.int64)),
                "index": pa.array(np.arange(index0, index0 + T, dtype=np.int64)),
                "task_index": pa.array(np.full(T, task_index, dtype=np.int64)),
                "subtask_index": pa.array(sub_idx),
            }
        )
        data_chunk, data_file = self._data_pos
        self._data_rows.append(table)
        self._data_bytes += table.nbytes

        stats = {
            STATE_KEY: _stats(ep.state),
            ACTION_KEY: _stats(ep.action),
            "timestamp": _stats(ep.timestamps),
            "frame_index": _stats(np.arange(T)),
            "episode_index": _stats(np.full(T, idx)),
            "index": _stats(np.arange(index0, index0 + T)),
            "task_index": _stats(np.full(T, task_index)),
            "subtask_index": _stats(sub_idx),
        }
        for cam in self.cameras:
            stats[video_key(cam)] = _image_stats(samples[cam], T)
        self.episode_stats.append(stats)

        row: dict = {
            "episode_index": idx,
            "tasks": [ep.instruction],
            "length": T,
            "data/chunk_index": data_chunk,
            "data/file_index": data_file,
            "dataset_from_index": index0,
            "dataset_to_index": index0 + T,
        }
        for cam in self.cameras:
            ck, fk = self._video_pos[cam]
            key = video_key(cam)
            row[f"videos/{key}/chunk_index"] = ck
            row[f"videos/{key}/file_index"] = fk
            row[f"videos/{key}/from_timestamp"] = starts[cam]
            row[f"videos/{key}/to_timestamp"] = starts[cam] + T / self.fps
        row["meta/episodes/chunk_index"] = 0
        row["meta/episodes/file_index"] = 0
        for feat, s in stats.items():
            for k, v in s.items():
                row[f"stats/{feat}/{k}"] = np.asarray(v).tolist()
        row["success"] = ep.success
        row["source"] = ep.source
        row["subtasks"] = [
            {"instruction": s.instruction, "start_frame": int(s.start_frame), "end_frame": int(s.end_frame)}
            for s in ep.subtasks
        ]
        row["extraction_report"] = json.dumps(ep.report)
        for k, col in PROVENANCE_COLUMNS.items():  # flat nullable columns: readable by any parquet tool
            row[col] = (ep.provenance or {}).get(k)
        self.episode_rows.append(row)
        self.total_frames += T

        # rotate files between episodes, as LeRobot does
        if self._data_bytes / 1e6 >= self.data_mb:
            self._flush_data()
        for cam in self.cameras:
            vf = self._videos.get(cam)
            if vf is not None and vf.size_mb >= self.video_mb:
                vf.close()
                del self._videos[cam]
                self._video_pos[cam] = _advance(*self._video_pos[cam], self.chunks_size)
        return idx

    def _video_for(self, cam: str, shape: tuple[int, ...]) -> _VideoFile:
        vf = self._videos.get(cam)
        if vf is None:
            if cam in self._video_shapes and self._video_shapes[cam] != tuple(shape):
                raise DatasetError(
                    f"camera {cam!r}: {shape} differs from the dataset's {self._video_shapes[cam]}; resize to one size"
                )
            ck, fk = self._video_pos[cam]
            path = self.root / VIDEO_PATH.format(video_key=video_key(cam), chunk_index=ck, file_index=fk)
            vf = _VideoFile(path, self.fps, shape[1], shape[0], self.video)
            self._videos[cam] = vf
            self._video_shapes[cam] = tuple(shape)  # type: ignore[assignment]
        elif vf.shape != tuple(shape):
            raise DatasetError(f"camera {cam!r}: {shape} differs from the dataset's {vf.shape}; resize to one size")
        return vf

    def _flush_data(self) -> None:
        if not self._data_rows:
            return
        ck, fk = self._data_pos
        path = self.root / DATA_PATH.format(chunk_index=ck, file_index=fk)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.concat_tables(self._data_rows), path)
        self._data_rows, self._data_bytes = [], 0
        self._data_pos = _advance(ck, fk, self.chunks_size)

    @staticmethod
    def _adapt(episode) -> _EpisodeIn:
        if isinstance(episode, Episode):
            cams = list(episode.images)
            frames = ({c: episode.images[c][k] for c in cams} for k in range(len(episode)))
            return _EpisodeIn(
                episode.instruction,
                np.asarray(episode.timestamps),
                episode.state,
                episode.action,
                list(episode.subtasks),
                episode.success,
                frames,
                str(episode.meta.get("source", "")),
                episode.meta.get("extraction_report", {}),
                episode.meta.get("provenance"),
            )
        # extract.EpisodePlan (duck-typed to keep this module free of the MCAP side)
        return _EpisodeIn(
            episode.instruction,
            episode.timestamps,
            episode.state,
            episode.action,
            list(episode.subtasks),
            episode.success,
            episode.iter_frame_sets(),
            str(episode.path),
            episode.report.to_dict(),
            episode_provenance(episode.metadata.source, episode.metadata.extra),
        )

    # ---- finish
    def finalize(self) -> Path:
        if self._finalized:
            return self.root
        if not self.episode_rows:
            raise DatasetError(f"{self.root}: no episodes were added")
        for vf in self._videos.values():
            vf.close()
        self._videos.clear()
        self._flush_data()
        meta = self.root / "meta"
        (meta / "episodes" / "chunk-000").mkdir(parents=True, exist_ok=True)
        pq.write_table(_indexed_table("task", "task_index", self.tasks), meta / "tasks.parquet")
        pq.write_table(_indexed_table("subtask", "subtask_index", self.subtask_texts), meta / "subtasks.parquet")
        episodes = pa.Table.from_pylist(self.episode_rows)
        pq.write_table(episodes, self.root / EPISODES_PATH.format(chunk_index=0, file_index=0))
        total = {f: _merge_stats([s[f] for s in self.episode_stats]) for f in self.episode_stats[0]}
        (meta / "stats.json").write_text(json.dumps(_jsonable(total), indent=2))
        (meta / "info.json").write_text(json.dumps(self.info(), indent=2))
        self._finalized = True
        return self.root

    def info(self) -> dict:
        emb = get_embodiment(self.robot_type)
        features: dict = {
            STATE_KEY: {"dtype": "float32", "shape": [emb.state_dim], "names": list(emb.state_names)},
            ACTION_KEY: {"dtype": "float32", "shape": [emb.action_dim], "names": list(emb.action_names)},
        }
        codec_name = {"libx264": "h264", "libx265": "hevc", "libsvtav1": "av1"}.get(self.video.codec, self.video.codec)
        for cam in self.cameras:
            h, w, c = self._video_shapes[cam]
            features[video_key(cam)] = {
                "dtype": "video",
                "shape": [h, w, c],
                "names": ["height", "width", "channels"],
                "info": {
                    "video.height": h,
                    "video.width": w,
                    "video.codec": codec_name,
                    "video.pix_fmt": self.video.pix_fmt,
                    "video.is_depth_map": False,
                    "video.fps": _fps_value(self.fps),
                    "video.channels": c,
                    "has_audio": False,
                },
            }
        for k in ("timestamp",):
            features[k] = {"dtype": "float32", "shape": [1], "names": None}
        for k in ("frame_index", "episode_index", "index", "task_index", "subtask_index"):
            features[k] = {"dtype": "int64", "shape": [1], "names": None}
        n = len(self.episode_rows)
        return {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": self.robot_type,
            "total_episodes": n,
            "total_frames": self.total_frames,
            "total_tasks": len(self.tasks),
            "chunks_size": self.chunks_size,
            "data_files_size_in_mb": self.data_mb,
            "video_files_size_in_mb": self.video_mb,
            "fps": _fps_value(self.fps),
            "splits": {"train": f"0:{n}"},
            "data_path": DATA_PATH,
            "video_path": VIDEO_PATH,
            "features": features,
        }

    def __enter__(self) -> "LeRobotDatasetWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.finalize()
        else:
            for vf in self._videos.values():
                try:
                    vf.close()
                except Exception:  # noqa: BLE001 - keep the original error
                    pass


def write_dataset(
    root: str | Path,
    episodes: Iterable[Episode],
    fps: float | None = None,
    overwrite: bool = False,
    video: VideoConfig = VideoConfig(),
) -> Path:
    """Write in-memory episodes as one LeRobot v3 dataset (convenience for tests and small sets)."""
    writer = None
    for ep in episodes:
        if writer is None:
            writer = LeRobotDatasetWriter(
                root, fps or ep.fps, tuple(ep.images), video=video, robot_type=ep.embodiment, overwrite=overwrite
            )
        writer.add_episode(ep)
    if writer is None:
        raise DatasetError("no episodes to write")
    return writer.finalize()


# ---------------------------------------------------------------- reading
class LeRobotEpisodes(Sequence):
    """Lazy `Sequence[Episode]` over a LeRobot v3 dataset: frames are decoded on access."""

    def __init__(
        self,
        root: str | Path,
        cameras: Sequence[str] | None = None,
        load_images: bool | str = True,
        size: tuple[int, int] | None = None,
    ) -> None:
        """load_images: True (decode each episode's frames when it is accessed), False (none), or
        "lazy" (images are LazyVideoFrames: one frame decoded per index, resized to `size` (H, W))."""
        self.root = Path(root)
        self.size = size
        info_path = self.root / "meta" / "info.json"
        if not info_path.is_file():
            raise DatasetError(f"{self.root}: no meta/info.json; not a LeRobot dataset")
        self.info = json.loads(info_path.read_text())
        version = str(self.info.get("codebase_version", ""))
        if not version.startswith("v3"):
            raise DatasetError(f"{self.root}: codebase_version {version!r}; this reader reads v3.x datasets")
        self.fps = float(self.info["fps"])
        robot = str(self.info.get("robot_type", ROBOT_TYPE))
        # datasets written before embodiments existed (or by other tools) hold the R1 Lite's 14 joints
        self.embodiment = robot if robot in EMBODIMENTS else ROBOT_TYPE
        feats = self.info["features"]
        all_cams = [camera_of(k) for k, v in feats.items() if v.get("dtype") == "video"]
        if cameras is not None:
            unknown = [c for c in cameras if c not in all_cams]
            if unknown:
                raise DatasetError(f"{self.root}: no camera(s) {unknown}; dataset has {all_cams}")
        self.cameras = list(cameras) if cameras is not None else all_cams
        self.load_images = load_images
        self.tasks = _read_indexed_table(self.root / "meta" / "tasks.parquet", "task", "task_index")
        sub_path = self.root / "meta" / "subtasks.parquet"
        self.subtask_texts = _read_indexed_table(sub_path, "subtask", "subtask_index") if sub_path.is_file() else {}
        rows: list[dict] = []
        for p in sorted((self.root / "meta" / "episodes").glob("chunk-*/file-*.parquet")):
            rows.extend(pq.read_table(p).to_pylist())
        if not rows:
            raise DatasetError(f"{self.root}: meta/episodes/ holds no episode rows")
        self.episode_rows = sorted(rows, key=lambda r: r["episode_index"])
        self._data_cache: dict[tuple[int, int], dict[str, np.ndarray]] = {}

    def __len__(self) -> int:
        return len(self.episode_rows)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(f"episode {i} out of range (dataset has {len(self)})")
        return self._load(self.episode_rows[i])

    def __iter__(self) -> Iterator[Episode]:
        for i in range(len(self)):
            yield self[i]

    def _data(self, chunk: int, file: int) -> dict[str, np.ndarray]:
        key = (chunk, file)
        if key not in self._data_cache:
            if len(self._data_cache) > 4:
                self._data_cache.clear()
            path = self.root / self.info.get("data_path", DATA_PATH).format(chunk_index=chunk, file_index=file)
            t = pq.read_table(path)
            cols = {}
            for name in t.column_names:
                col = t.column(name).combine_chunks()
                if pa.types.is_fixed_size_list(col.type) or pa.types.is_list(col.type):
                    width = len(col[0]) if len(col) else 0
                    cols[name] = np.asarray(col.flatten().to_numpy(zero_copy_only=False)).reshape(len(col), width)
                else:
                    cols[name] = col.to_numpy(zero_copy_only=False)
            self._data_cache[key] = cols
        return self._data_cache[key]

    def _load(self, row: dict) -> Episode:
        data = self._data(row["data/chunk_index"], row["data/file_index"])
        sel = data["episode_index"] == row["episode_index"]
        order = np.argsort(data["frame_index"][sel], kind="stable")
        state = data[STATE_KEY][sel][order].astype(np.float32)
        action = data[ACTION_KEY][sel][order].astype(np.float32)
        ts = data["timestamp"][sel][order].astype(np.float64)
        T = len(ts)
        if T != row["length"]:
            raise DatasetError(
                f"{self.root}: episode {row['episode_index']} has {T} data rows, episodes table says {row['length']}"
            )
        task = self.tasks.get(int(data["task_index"][sel][0]), row["tasks"][0] if row.get("tasks") else "")
        subtasks = self._subtasks(row, data["subtask_index"][sel][order] if "subtask_index" in data else None)
        images: dict = {}
        if self.load_images == "lazy":  # decoded per frame on access (data/video_frames.py)
            for cam in self.cameras:
                images[cam] = self._lazy_frames(row, cam, T)
        elif self.load_images:
            for cam in self.cameras:
                images[cam] = self._frames(row, cam, T)
        return Episode(
            instruction=task,
            fps=self.fps,
            timestamps=ts,
            state=state,
            action=action,
            images=images,
            subtasks=subtasks,
            success=row.get("success"),
            meta={
                "episode_index": row["episode_index"],
                "dataset": str(self.root),
                "source": row.get("source", ""),
                "provenance": provenance_from_row(row),
            },
            embodiment=self.embodiment,
        )

    def _subtasks(self, row: dict, per_frame: np.ndarray | None) -> list[Subtask]:
        listed = row.get("subtasks")
        if listed:
            return [Subtask(s["instruction"], int(s["start_frame"]), int(s["end_frame"])) for s in listed]
        if per_frame is None or not len(per_frame) or np.all(per_frame < 0):
            return []
        out, start = [], 0
        for k in range(1, len(per_frame) + 1):
            if k == len(per_frame) or per_frame[k] != per_frame[start]:
                if per_frame[start] >= 0:
                    out.append(Subtask(self.subtask_texts.get(int(per_frame[start]), ""), start, k - 1))
                start = k
        return out

    def _video_path(self, row: dict, key: str) -> Path:
        return self.root / self.info.get("video_path", VIDEO_PATH).format(
            video_key=key, chunk_index=row[f"videos/{key}/chunk_index"], file_index=row[f"videos/{key}/file_index"]
        )

    def _lazy_frames(self, row: dict, cam: str, T: int):
        from atomvla_core.data.video_frames import LazyVideoFrames

        key = video_key(cam)
        h, w, _ = self.info["features"][key]["shape"]
        return LazyVideoFrames(
            self._video_path(row, key), float(row[f"videos/{key}/from_timestamp"]), self.fps, T, (h, w, 3), self.size
        )

    def _frames(self, row: dict, cam: str, T: int) -> np.ndarray:
        key = video_key(cam)
        path = self._video_path(row, key)
        h, w, _ = self.info["features"][key]["shape"]
        try:
            return decode_video_frames(path, float(row[f"videos/{key}/from_timestamp"]), self.fps, T, (h, w))
        except DatasetError as e:
            raise DatasetError(f"{e} (episode {row['episode_index']})") from None


def decode_video_frames(path: Path, t0: float, fps: float, T: int, hw: tuple[int, int]) -> np.ndarray:
    """T frames of the video at `path` from time t0 (s), as (T, H, W, 3) uint8."""
    import av

    half = 0.5 / fps
    out = np.empty((T, *hw, 3), dtype=np.uint8)
    n = 0
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        s.thread_type = "AUTO"
        c.seek(max(0, int((t0 - half) / s.time_base)), stream=s, backward=True, any_frame=False)
        for f in c.decode(s):
            t = float(f.pts * s.time_base)
            if t < t0 - half:
                continue
            if n >= T:
                break
            out[n] = f.to_ndarray(format="rgb24")
            n += 1
    if n != T:
        raise DatasetError(f"{path}: decoded {n} frames (expected {T} from {t0:.3f} s)")
    return out


def read_dataset(
    root: str | Path,
    cameras: Sequence[str] | None = None,
    load_images: bool | str = True,
    size: tuple[int, int] | None = None,
) -> LeRobotEpisodes:
    """A LeRobot v3 dataset as a lazy Sequence[Episode] (list(read_dataset(p)) loads them all;
    load_images="lazy": frames decoded one at a time on access, resized to `size`)."""
    return LeRobotEpisodes(root, cameras=cameras, load_images=load_images, size=size)


def dataset_training_data(dataset: str | Path) -> dict:
    """The training record (provenance.summarize_training_data) of a dataset's episodes, read without
    their images."""
    eps = read_dataset(dataset, load_images=False)
    return {**summarize_training_data(e.meta.get("provenance") for e in eps), "dataset": str(Path(dataset).resolve())}

"""LIBERO demonstrations -> `Episode`s for the libero_panda embodiment (`atomvla dataset import-libero`).

Two forms: the LeRobot-format LIBERO datasets (v2.1 and v3.0, read_libero_lerobot below), and
LIBERO's original HDF5 layout, one file per task (what LIBERO's download script fetches,
and what `python -m atomvla_core.libero.record` writes from the scripted expert):

    data (attrs: problem_info JSON with language_instruction)
      demo_N/actions (T, 7)  demo_N/dones (T,)
      demo_N/obs/agentview_rgb, eye_in_hand_rgb (T, H, W, 3) uint8, upside down as rendered
      demo_N/obs/ee_states (T, 6) (or ee_pos + ee_ori)  demo_N/obs/gripper_states (T, 2)

Each demo becomes an Episode at LIBERO's 20 Hz control rate: cameras "image" and "wrist_image"
turned 180 degrees (the view the evaluation gives the policy, protocol.camera_image), state =
ee_states + gripper_states (protocol.robot_state's 8-D layout), the 7-D actions as they are.
Subtasks: the demo's `atomvla_subtasks` attribute where the recorder wrote one, else the
heuristic annotation of libero/subtasks.py (the runtime tracker's rule on the demo's actions).
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from atomvla_core.libero.subtasks import subtask_segments
from atomvla_core.robot.embodiment import LIBERO_PANDA
from atomvla_core.subtasks.schema import Subtask

from .episode import Episode

LIBERO_FPS = 20.0  # LIBERO's control rate (robosuite control_freq 20)


class LiberoImportError(ValueError):
    pass


def hdf5_files(src: Path) -> list[Path]:
    src = Path(src)
    if src.is_file():
        return [src]
    files = sorted(src.rglob("*.hdf5"))
    if not files:
        raise LiberoImportError(f"{src}: no *.hdf5 files (LIBERO's demos are <task>_demo.hdf5)")
    return files


def _instruction(f, path: Path) -> str:
    info = f["data"].attrs.get("problem_info")
    if info is not None:
        text = json.loads(info).get("language_instruction", "")
        if isinstance(text, list):  # some LIBERO files store it as a list of words
            text = " ".join(text)
        if text:
            return " ".join(str(text).split())
    # LIBERO's file names are the instruction: [SCENE_]pick_up_the_..._demo.hdf5
    stem = re.sub(r"_demo$", "", path.stem)
    stem = re.sub(r"^(?:[A-Z0-9]+_)+", "", stem)  # libero_10 / 90 prefix the scene, e.g. KITCHEN_SCENE3_
    return stem.replace("_", " ")


def _demo_key(name: str) -> int:
    m = re.match(r"demo_(\d+)$", name)
    return int(m.group(1)) if m else 1 << 30


def _state(obs, path: Path, demo: str) -> np.ndarray:
    if "ee_states" in obs:
        ee = np.asarray(obs["ee_states"], np.float64)
    elif "ee_pos" in obs and "ee_ori" in obs:
        ee = np.concatenate([np.asarray(obs["ee_pos"], np.float64), np.asarray(obs["ee_ori"], np.float64)], axis=1)
    else:
        raise LiberoImportError(f"{path}:{demo}: obs has neither ee_states nor ee_pos + ee_ori")
    if "gripper_states" not in obs:
        raise LiberoImportError(f"{path}:{demo}: obs has no gripper_states")
    grip = np.asarray(obs["gripper_states"], np.float64)
    if ee.shape[1:] != (6,) or grip.shape[1:] != (2,):
        raise LiberoImportError(
            f"{path}:{demo}: ee_states {ee.shape} / gripper_states {grip.shape}; expected (T, 6) / (T, 2)"
        )
    return np.concatenate([ee, grip], axis=1)


def read_libero_hdf5(src: Path, cameras: bool = True) -> Iterator[Episode]:
    """Every demo of every HDF5 file under `src` (or the one file), in file then demo order."""
    import h5py

    for path in hdf5_files(src):
        with h5py.File(path, "r") as f:
            if "data" not in f:
                raise LiberoImportError(f"{path}: no 'data' group; not a LIBERO demo file")
            instruction = _instruction(f, path)
            task = re.sub(r"_demo$", "", path.stem)
            for demo in sorted((k for k in f["data"].keys() if k.startswith("demo_")), key=_demo_key):
                g = f["data"][demo]
                try:
                    obs = g["obs"]
                    actions = np.asarray(g["actions"], np.float64)
                except KeyError as e:
                    raise LiberoImportError(f"{path}:{demo}: missing {e.args[0]}") from None
                state = _state(obs, path, demo)
                T = len(actions)
                if actions.shape != (T, 7) or len(state) != T:
                    raise LiberoImportError(f"{path}:{demo}: actions {actions.shape}, {len(state)} states")
                images = {}
                if cameras:
                    for name, key in (("image", "agentview_rgb"), ("wrist_image", "eye_in_hand_rgb")):
                        if key not in obs:
                            raise LiberoImportError(f"{path}:{demo}: obs has no {key}")
                        frames = np.asarray(obs[key])
                        if frames.shape[0] != T or frames.ndim != 4 or frames.dtype != np.uint8:
                            raise LiberoImportError(f"{path}:{demo}: {key} is {frames.shape} {frames.dtype}")
                        images[name] = np.ascontiguousarray(frames[:, ::-1, ::-1])  # the policy's upright view
                listed = g.attrs.get("atomvla_subtasks")
                segs = json.loads(listed) if listed is not None else subtask_segments(instruction, actions)
                seed = g.attrs.get("seed")
                yield Episode(
                    instruction=instruction,
                    fps=LIBERO_FPS,
                    timestamps=np.arange(T) / LIBERO_FPS,
                    state=state,
                    action=actions,
                    images=images,
                    subtasks=[Subtask(s["instruction"], int(s["start_frame"]), int(s["end_frame"])) for s in segs],
                    success=True,  # LIBERO keeps successful demos only (and so does the recorder)
                    meta={
                        "source": f"{path.name}:{demo}",
                        "provenance": {
                            "source": "libero_expert" if seed is not None else "libero_hdf5",
                            "task": task,
                            "seed": int(seed) if seed is not None else None,
                            "perturbation": None,
                        },
                    },
                    embodiment=LIBERO_PANDA.name,
                )


# ---------------------------------------------------------------- LeRobot-format LIBERO datasets
# The conversions users download (HuggingFace's LIBERO sets, v2.1 and v3.0): 8-D observation.state,
# 7-D action, the agent view as observation.images.image and the wrist as .wrist_image or .image2,
# already upright; stored as videos (mp4) or as PNG images in the parquet files. openpi's own
# conversion names them image / wrist_image / state / actions; both are read.
_CAMERA_KEYS = {
    "image": ("observation.images.image", "image"),
    "wrist_image": ("observation.images.wrist_image", "observation.images.image2", "wrist_image"),
}
_STATE_KEYS = ("observation.state", "state")
_ACTION_KEYS = ("action", "actions")


def is_lerobot_dataset(src: Path) -> bool:
    return (Path(src) / "meta" / "info.json").is_file()


def _pick(names, options: tuple[str, ...], what: str, root: Path) -> str:
    for k in options:
        if k in names:
            return k
    raise LiberoImportError(f"{root}: no {what} feature (looked for {', '.join(options)}; it has {sorted(names)})")


def _tasks(root: Path, version: str) -> dict[int, str]:
    from .lerobot import _read_indexed_table

    if (root / "meta" / "tasks.parquet").is_file():  # v3
        return _read_indexed_table(root / "meta" / "tasks.parquet", "task", "task_index")
    path = root / "meta" / "tasks.jsonl"  # v2.x
    if not path.is_file():
        raise LiberoImportError(f"{root}: no meta/tasks.parquet or meta/tasks.jsonl ({version})")
    rows = [json.loads(x) for x in path.read_text().splitlines() if x.strip()]
    return {int(r["task_index"]): str(r["task"]) for r in rows}


def _png_frames(column) -> np.ndarray:
    import io

    from PIL import Image

    frames = []
    for cell in column:
        data = cell["bytes"] if isinstance(cell, dict) else cell
        frames.append(np.asarray(Image.open(io.BytesIO(data)).convert("RGB")))
    return np.stack(frames)


def read_libero_lerobot(src: Path) -> Iterator[Episode]:
    """The episodes of a LeRobot-format LIBERO dataset (v2.1 or v3.0), in episode order."""
    import pyarrow.parquet as pq

    from .lerobot import decode_video_frames

    root = Path(src)
    info = json.loads((root / "meta" / "info.json").read_text())
    version = str(info.get("codebase_version", ""))
    if not (version.startswith("v2") or version.startswith("v3")):
        raise LiberoImportError(f"{root}: codebase_version {version!r}; LeRobot v2.x and v3.x are read")
    feats = info.get("features", {})
    fps = float(info.get("fps", 10))
    state_key, action_key = _pick(feats, _STATE_KEYS, "state", root), _pick(feats, _ACTION_KEYS, "action", root)
    cams = {name: _pick(feats, keys, f"{name} camera", root) for name, keys in _CAMERA_KEYS.items()}
    if feats[state_key].get("shape") != [8] or feats[action_key].get("shape") != [7]:
        raise LiberoImportError(
            f"{root}: {state_key} {feats[state_key].get('shape')} / {action_key} {feats[action_key].get('shape')}; "
            "LIBERO's Panda has 8-D state and 7-D actions"
        )
    tasks = _tasks(root, version)
    files = sorted((root / "data").rglob("*.parquet"))
    if not files:
        raise LiberoImportError(f"{root}: data/ holds no parquet files")
    v3_rows: dict[int, dict] = {}
    if version.startswith("v3"):
        for p in sorted((root / "meta" / "episodes").rglob("*.parquet")):
            for r in pq.read_table(p).to_pylist():
                v3_rows[int(r["episode_index"])] = r
    for path in files:
        table = pq.read_table(path)
        ep_index = np.asarray(table.column("episode_index").to_numpy(zero_copy_only=False))
        for e in sorted(set(ep_index.tolist())):
            sel = np.flatnonzero(ep_index == e)
            part = table.take(sel)
            order = np.argsort(np.asarray(part.column("frame_index").to_numpy(zero_copy_only=False)), kind="stable")
            part = part.take(order)
            T = part.num_rows
            state = np.asarray(part.column(state_key).to_pylist(), np.float64)
            action = np.asarray(part.column(action_key).to_pylist(), np.float64)
            task_index = int(part.column("task_index")[0].as_py()) if "task_index" in part.column_names else 0
            instruction = " ".join(tasks.get(task_index, "").split())
            images = {}
            for name, key in cams.items():
                if feats[key].get("dtype") == "video":
                    h, w = feats[key]["shape"][:2]
                    if version.startswith("v3"):
                        r = v3_rows[e]
                        vpath = root / info["video_path"].format(
                            video_key=key,
                            chunk_index=r[f"videos/{key}/chunk_index"],
                            file_index=r[f"videos/{key}/file_index"],
                        )
                        t0 = float(r[f"videos/{key}/from_timestamp"])
                    else:
                        chunk = e // int(info.get("chunks_size", 1000))
                        vpath = root / info["video_path"].format(episode_chunk=chunk, video_key=key, episode_index=e)
                        t0 = 0.0
                    images[name] = decode_video_frames(vpath, t0, fps, T, (h, w))
                else:
                    images[name] = _png_frames(part.column(key).to_pylist())
            yield Episode(
                instruction=instruction,
                fps=fps,
                timestamps=np.arange(T) / fps,
                state=state,
                action=action,
                images=images,
                subtasks=[
                    Subtask(s["instruction"], int(s["start_frame"]), int(s["end_frame"]))
                    for s in subtask_segments(instruction, action)
                ],
                success=True,
                meta={
                    "source": f"{root.name}:episode_{e}",
                    "provenance": {"source": "libero_lerobot", "task": instruction, "seed": None, "perturbation": None},
                },
                embodiment=LIBERO_PANDA.name,
            )


def read_libero(src: Path) -> Iterator[Episode]:
    """LIBERO demos in either form: a LeRobot dataset folder, or HDF5 files."""
    return read_libero_lerobot(src) if is_lerobot_dataset(src) else read_libero_hdf5(src)


def import_libero(
    src: Path, out: Path, overwrite: bool = False, progress: bool = True, crf: int = 18, annotator=None
) -> dict:
    """Write the demos under `src` as one LeRobot v3 dataset at `out`; returns counts.

    annotator: an `atomvla annotate` annotator (subtasks.annotate.make_annotator, e.g. the LLM one on
    the agentview camera "image") that re-segments every demo; a demo it cannot annotate (the
    endpoint fails, or its answer is refused after the re-ask) keeps the heuristic's (or the
    recorder's) subtasks, counted in "fallbacks" with the reason, so the import loses nothing."""
    from atomvla_core.data.lerobot import LeRobotDatasetWriter, VideoConfig
    from atomvla_core.subtasks.schema import AnnotationError

    lerobot = is_lerobot_dataset(src)
    files = [src] if lerobot else hdf5_files(src)
    fps = float(json.loads((Path(src) / "meta" / "info.json").read_text()).get("fps", 10)) if lerobot else LIBERO_FPS
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(desc="import-libero", unit="demo")
    n = frames = annotated = 0
    fallbacks: list[str] = []
    writer = LeRobotDatasetWriter(
        out, fps, LIBERO_PANDA.cameras, VideoConfig(crf=crf), robot_type=LIBERO_PANDA.name, overwrite=overwrite
    )
    with writer:
        for ep in read_libero(src):
            if annotator is not None:
                try:
                    ep.subtasks = list(annotator.annotate(ep).subtasks)
                    annotated += 1
                except AnnotationError as e:
                    fallbacks.append(f"{ep.meta.get('source', n)}: {e}")
            writer.add_episode(ep)
            n += 1
            frames += len(ep)
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    report = {"files": len(files), "episodes": n, "frames": frames, "out": str(out)}
    if annotator is not None:
        report.update(annotator=annotator.name, annotated=annotated, fallbacks=fallbacks)
    return report

"""LIBERO demonstrations -> `Episode`s for the libero_panda embodiment (`atomvla dataset import-libero`).

Reads LIBERO's original HDF5 layout, one file per task (what LIBERO's download script fetches,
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


def import_libero(src: Path, out: Path, overwrite: bool = False, progress: bool = True, crf: int = 18) -> dict:
    """Write the demos under `src` as one LeRobot v3 dataset at `out`; returns counts."""
    from atomvla_core.data.lerobot import LeRobotDatasetWriter, VideoConfig

    files = hdf5_files(src)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(desc="import-libero", unit="demo")
    n = frames = 0
    writer = LeRobotDatasetWriter(
        out, LIBERO_FPS, LIBERO_PANDA.cameras, VideoConfig(crf=crf), robot_type=LIBERO_PANDA.name, overwrite=overwrite
    )
    with writer:
        for ep in read_libero_hdf5(src):
            writer.add_episode(ep)
            n += 1
            frames += len(ep)
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    return {"files": len(files), "episodes": n, "frames": frames, "out": str(out)}

"""LIBERO instructions as subtasks, the runtime tracker, and the HDF5 importer on a fixture written
in LIBERO's own layout."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from atomvla_core.libero.subtasks import GRASP_STEPS, SubtaskTracker, subtask_plan, subtask_segments


@pytest.mark.parametrize(
    "instruction, plan",
    [
        (
            "pick up the alphabet soup and place it in the basket",
            ["pick up the alphabet soup", "place the alphabet soup in the basket"],
        ),
        ("pick the ketchup and place it in the basket", ["pick up the ketchup", "place the ketchup in the basket"]),
        (
            "pick up the black bowl between the plate and the ramekin and place it on the plate",
            ["pick up the black bowl between the plate and the ramekin", "place the black bowl on the plate"],
        ),
        (
            "Pick up the black bowl next to the cookie box and place it on the plate.",
            ["pick up the black bowl next to the cookie box", "place the black bowl on the plate"],
        ),
        ("open the middle drawer of the cabinet", ["open the middle drawer of the cabinet"]),
        ("put the bowl on the stove", ["put the bowl on the stove"]),
    ],
)
def test_plans_of_libero_wordings(instruction, plan):
    assert subtask_plan(instruction) == plan


def _actions(close_at: list[int], T: int) -> np.ndarray:
    a = np.zeros((T, 7))
    a[:, 6] = -1.0
    for t in close_at:
        a[t, 6] = 1.0
    return a


def test_the_tracker_moves_on_after_a_held_grasp_and_never_back():
    tr = SubtaskTracker("pick up the ketchup and place it in the basket")
    for a in _actions(list(range(3)), 10):  # a brief close (a twitch) is not a grasp
        tr.observe(a)
    assert tr.index == 0
    for t, a in enumerate(_actions(list(range(GRASP_STEPS)), 40)):
        tr.observe(a)
        assert tr.index == (1 if t >= GRASP_STEPS - 1 else 0)
    assert tr.current == "place the ketchup in the basket"  # and the release after it did not go back


def test_one_subtask_plans_never_move():
    tr = SubtaskTracker("open the top drawer of the cabinet")
    for a in _actions(list(range(30)), 30):
        tr.observe(a)
    assert tr.index == 0


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 80), st.lists(st.integers(0, 79), max_size=60))
def test_segments_tile_the_demo_and_switch_where_the_tracker_does(T, closed):
    a = _actions([t for t in closed if t < T], T)
    instruction = "pick up the ketchup and place it in the basket"
    segs = subtask_segments(instruction, a)
    assert segs[0]["start_frame"] == 0 and segs[-1]["end_frame"] == T - 1
    for s, nxt in zip(segs, segs[1:], strict=False):
        assert nxt["start_frame"] == s["end_frame"] + 1
    tr = SubtaskTracker(instruction)
    given_at = []
    for t in range(T):  # frame t is observed with the subtask the tracker names before a_t
        given_at.append(tr.current)
        tr.observe(a[t])
    for s in segs:
        assert set(given_at[s["start_frame"] : s["end_frame"] + 1]) == {s["instruction"]}


# ---- the HDF5 importer, on a file in LIBERO's layout
def _write_libero_file(path, demos: int = 2, T: int = 20, stages: bool = False, ee_states: bool = True):
    import h5py

    path.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["problem_info"] = json.dumps(
            {"language_instruction": "pick up the ketchup and place it in the basket"}
        )
        for i in range(demos):
            g = data.create_group(f"demo_{i}")
            a = _actions(list(range(5, 5 + GRASP_STEPS + 3)), T)
            a[:, :6] = rng.uniform(-1, 1, (T, 6))
            g.create_dataset("actions", data=a)
            g.create_dataset("dones", data=np.r_[np.zeros(T - 1), 1].astype(np.uint8))
            obs = g.create_group("obs")
            img = np.zeros((T, 16, 16, 3), np.uint8)
            img[:, 0, 0] = 255  # top-left as rendered: bottom-right once turned upright
            obs.create_dataset("agentview_rgb", data=img)
            obs.create_dataset("eye_in_hand_rgb", data=img[:, :, :, ::-1].copy())
            pos, ori = rng.normal(size=(T, 3)), rng.normal(size=(T, 3))
            if ee_states:
                obs.create_dataset("ee_states", data=np.concatenate([pos, ori], 1))
            else:
                obs.create_dataset("ee_pos", data=pos)
                obs.create_dataset("ee_ori", data=ori)
            obs.create_dataset("gripper_states", data=rng.normal(size=(T, 2)))
            obs.create_dataset("joint_states", data=rng.normal(size=(T, 7)))
            if stages:
                g.attrs["seed"] = 7 + i
                g.attrs["atomvla_subtasks"] = json.dumps(
                    [
                        {"instruction": "pick up the ketchup", "start_frame": 0, "end_frame": 9},
                        {"instruction": "place the ketchup in the basket", "start_frame": 10, "end_frame": T - 1},
                    ]
                )


def test_import_libero_hdf5_reads_libero_layout_upright_with_subtasks(tmp_path):
    from atomvla_core.data.libero_import import import_libero, read_libero_hdf5
    from atomvla_core.data.lerobot import read_dataset

    _write_libero_file(tmp_path / "src" / "pick_up_the_ketchup_and_place_it_in_the_basket_demo.hdf5", demos=2)
    _write_libero_file(tmp_path / "src" / "other_demo.hdf5", demos=1, stages=True, ee_states=False)
    eps = list(read_libero_hdf5(tmp_path / "src"))
    assert len(eps) == 3 and {e.embodiment for e in eps} == {"libero_panda"}
    e = eps[1]
    assert e.state.shape == (20, 8) and e.action.shape == (20, 7) and e.fps == 20.0
    assert e.images["image"][0, -1, -1].tolist() == [255] * 3 and e.images["image"][0, 0, 0].max() == 0  # turned 180
    # heuristic subtasks: the tracker's switch after GRASP_STEPS closing commands from step 5
    assert [(s.instruction, s.start_frame) for s in e.subtasks] == [
        ("pick up the ketchup", 0),
        ("place the ketchup in the basket", 5 + GRASP_STEPS),
    ]
    recorded = eps[0]  # other_demo.hdf5 sorts first: the recorder's own boundaries and seed
    assert recorded.subtasks[1].start_frame == 10 and recorded.meta["provenance"]["seed"] == 7
    report = import_libero(tmp_path / "src", tmp_path / "ds", progress=False)
    assert report["episodes"] == 3 and report["frames"] == 60
    back = read_dataset(tmp_path / "ds")
    assert back[0].embodiment == "libero_panda" and len(back) == 3
    np.testing.assert_allclose(back[2].action, eps[2].action, atol=1e-6)


def test_import_libero_says_what_is_missing(tmp_path):
    import h5py
    from atomvla_core.data.libero_import import LiberoImportError, read_libero_hdf5

    with pytest.raises(LiberoImportError, match="no \\*.hdf5 files"):
        list(read_libero_hdf5(tmp_path))
    with h5py.File(tmp_path / "bad_demo.hdf5", "w") as f:
        g = f.create_group("data/demo_0")
        g.create_dataset("actions", data=np.zeros((4, 7)))
        g.create_group("obs").create_dataset("gripper_states", data=np.zeros((4, 2)))
    with pytest.raises(LiberoImportError, match="neither ee_states nor ee_pos"):
        list(read_libero_hdf5(tmp_path))


# ---- the LeRobot-format LIBERO datasets users download (v2.1 with PNG images, v3.0 with videos)
def _libero_frames(T: int, seed: int):
    rng = np.random.default_rng(seed)
    action = np.zeros((T, 7))
    action[:, :6] = rng.uniform(-1, 1, (T, 6))
    action[:, 6] = np.where(np.arange(T) >= 4, 1.0, -1.0)
    return rng.normal(size=(T, 8)), action


def test_import_libero_reads_a_lerobot_v21_dataset_with_png_images(tmp_path):
    import io

    import pyarrow as pa
    import pyarrow.parquet as pq
    from PIL import Image

    from atomvla_core.data.lerobot import read_dataset
    from atomvla_core.data.libero_import import import_libero

    root = tmp_path / "libero_v21"
    (root / "meta").mkdir(parents=True)
    (root / "data" / "chunk-000").mkdir(parents=True)
    img = {"dtype": "image", "shape": [16, 16, 3], "names": ["height", "width", "channel"]}
    info = {
        "codebase_version": "v2.1",
        "robot_type": "panda",
        "fps": 10,
        "chunks_size": 1000,
        "data_path": "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
        "features": {
            "observation.images.image": img,
            "observation.images.wrist_image": img,
            "observation.state": {"dtype": "float32", "shape": [8]},
            "action": {"dtype": "float32", "shape": [7]},
        },
    }
    (root / "meta" / "info.json").write_text(json.dumps(info))
    (root / "meta" / "tasks.jsonl").write_text(
        json.dumps({"task_index": 0, "task": "pick up the ketchup and place it in the basket"}) + "\n"
    )
    T = 6 + GRASP_STEPS

    def png(v: int) -> dict:
        buf = io.BytesIO()
        Image.fromarray(np.full((16, 16, 3), v, np.uint8)).save(buf, format="PNG")
        return {"bytes": buf.getvalue(), "path": None}

    states = {}
    for e in range(2):
        state, action = _libero_frames(T, e)
        states[e] = state
        pq.write_table(
            pa.table(
                {
                    "observation.images.image": [png(10 * t) for t in range(T)],
                    "observation.images.wrist_image": [png(200) for _ in range(T)],
                    "observation.state": state.astype(np.float32).tolist(),
                    "action": action.astype(np.float32).tolist(),
                    "timestamp": (np.arange(T) / 10).astype(np.float32),
                    "frame_index": np.arange(T)[::-1].copy(),  # out of order on disk: the reader sorts
                    "episode_index": np.full(T, e),
                    "index": np.arange(T) + e * T,
                    "task_index": np.zeros(T, np.int64),
                }
            ),
            root / "data" / "chunk-000" / f"episode_{e:06d}.parquet",
        )
    report = import_libero(root, tmp_path / "ds", progress=False)
    assert report["episodes"] == 2
    back = read_dataset(tmp_path / "ds")
    ep = back[1]
    assert ep.embodiment == "libero_panda" and ep.fps == 10.0 and len(ep) == T
    np.testing.assert_allclose(ep.state, states[1][::-1], atol=1e-6)  # frame_index order
    assert [s.instruction for s in ep.subtasks] == ["pick up the ketchup", "place the ketchup in the basket"]
    assert abs(int(ep.images["wrist_image"][0].mean()) - 200) <= 3  # video round trip


def test_import_libero_reads_a_lerobot_v30_dataset_with_videos_and_image2(tmp_path):
    from atomvla_core.data.episode import Episode
    from atomvla_core.data.lerobot import read_dataset, write_dataset
    from atomvla_core.data.libero_import import import_libero

    T = 12
    eps = []
    for e in range(2):
        state, action = _libero_frames(T, e)
        frames = np.zeros((T, 32, 32, 3), np.uint8)
        frames[:, :16] = 255  # upright already: the top half bright stays on top
        eps.append(
            Episode(
                "pick up the milk and place it in the basket",
                10.0,
                np.arange(T) / 10,
                state,
                action,
                images={"image": frames, "image2": np.zeros_like(frames)},
                embodiment="libero_panda",
            )
        )
    write_dataset(tmp_path / "hf", eps)  # the v3.0 layout, with HuggingFace's camera names
    info_path = tmp_path / "hf" / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["robot_type"] = "panda"
    info_path.write_text(json.dumps(info))
    import_libero(tmp_path / "hf", tmp_path / "ds", progress=False)
    back = read_dataset(tmp_path / "ds")
    assert len(back) == 2 and set(back[0].images) == {"image", "wrist_image"}
    top, bottom = back[0].images["image"][0, :12].mean(), back[0].images["image"][0, 20:].mean()
    assert top > 200 and bottom < 50
    np.testing.assert_allclose(back[1].action, eps[1].action, atol=1e-6)


def test_import_libero_with_an_llm_annotator_keeps_the_heuristic_where_the_model_fails(tmp_path, monkeypatch):
    """--annotator llm on LIBERO demos: a local OpenAI-compatible endpoint (loopback) segments the
    agentview frames; a demo whose answer is refused twice keeps the heuristic's subtasks and is named."""
    import threading
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

    from typer.testing import CliRunner

    from atomvla_core.cli import app
    from atomvla_core.data.lerobot import read_dataset

    answers = [
        json.dumps(
            {
                "tasks": [
                    {"instruction": "Pick up the ketchup", "start_frame": 0, "end_frame": 7},
                    {"instruction": "Place the ketchup into the basket", "start_frame": 8, "end_frame": 19},
                ]
            }
        ),  # fmt: skip
        "no idea",  # demo 2: refused, re-asked, refused again -> the heuristic's subtasks stay
        "still no idea",
    ]
    seen: list[dict] = []

    class Chat(BaseHTTPRequestHandler):
        def log_message(self, *a) -> None:
            pass

        def do_POST(self) -> None:
            seen.append(json.loads(self.rfile.read(int(self.headers["Content-Length"]))))
            body = json.dumps({"choices": [{"message": {"role": "assistant", "content": answers.pop(0)}}]}).encode()
            self.send_response(200)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

    import h5py

    path = tmp_path / "src" / "pick_up_the_ketchup_and_place_it_in_the_basket_demo.hdf5"
    _write_libero_file(path, demos=2)
    with h5py.File(path, "a") as f:  # demo 1 looks different (else the answer cache would hold it)
        f["data/demo_1/obs/agentview_rgb"][:, 5, 5] = 128
    monkeypatch.setenv("ATOMVLA_LLM_API_KEY", "test-key")
    srv = ThreadingHTTPServer(("127.0.0.1", 0), Chat)
    threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True).start()
    try:
        res = CliRunner().invoke(app, [
            "dataset", "import-libero", str(tmp_path / "src"), "--out", str(tmp_path / "ds"), "--no-progress",
            "--annotator", "llm", "--model", "local-vlm", "--base-url", f"http://127.0.0.1:{srv.server_address[1]}/v1",
            "--cache-dir", str(tmp_path / "cache"), "--frames", "4",
        ])  # fmt: skip
    finally:
        srv.shutdown()
        srv.server_close()
    assert res.exit_code == 0, res.output
    assert "llm: 1 annotated, 1 kept the heuristic's" in res.output and ":demo_1:" in res.output
    assert len(seen) == 3 and seen[0]["model"] == "local-vlm"
    images = [p for p in seen[0]["messages"][1]["content"] if p["type"] == "image_url"]
    assert len(images) == 4  # the agentview frames went to the model
    back = read_dataset(tmp_path / "ds", load_images=False)
    assert [(s.instruction, s.start_frame, s.end_frame) for s in back[0].subtasks] == [
        ("Pick up the ketchup", 0, 7),
        ("Place the ketchup into the basket", 8, 19),
    ]
    assert [(s.instruction, s.start_frame) for s in back[1].subtasks] == [
        ("pick up the ketchup", 0),
        ("place the ketchup in the basket", 5 + GRASP_STEPS),
    ]

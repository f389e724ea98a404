"""`atomvla annotate DIR` end to end: sidecars, summary table, rejected/failed episodes, LLM mode
against a loopback server. The MCAP -> Episode loader is injected (the data area owns it)."""

from __future__ import annotations

import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from atomvla_core.cli import app
from atomvla_core.data.episode import Episode
from atomvla_core.subtasks import annotate as annotate_mod
from atomvla_core.subtasks.annotate import load_sidecar_subtasks, sidecar_path

KEY = "sk-cli-test-KEY-never-printed-42"
FPS = 15.0


def _pick_place_episode(instruction: str = "put the red cube into the bowl", grasp: bool = True) -> Episode:
    # still 10, move 20, still/close 10, move 30, still/open 10, move 10 (frames)
    speeds = np.r_[np.zeros(10), np.ones(20), np.zeros(10), np.ones(30), np.zeros(10), np.ones(10)] * 0.05
    T = len(speeds)
    q = np.cumsum(speeds)
    state = np.zeros((T, 14))
    state[:, 7:13] = q[:, None]
    state[:, [6, 13]] = 100.0
    if grasp:
        state[30:70, 13] = 40.0
    action = state.copy()
    head = np.zeros((T, 24, 32, 3), np.uint8)
    head[:, :, :, 0] = np.arange(T, dtype=np.uint8)[:, None, None]
    return Episode(instruction, FPS, np.arange(T) / FPS, state, action, images={"head": head})


EPISODES = {
    "ep_good.mcap": lambda: _pick_place_episode(),
    "ep_nograsp.mcap": lambda: _pick_place_episode(grasp=False),
    "ep_mug.mcap": lambda: _pick_place_episode("pick up the white mug and place it on the left plate"),
}


def _loader(path: Path) -> Episode:
    if path.name == "ep_corrupt.mcap":
        raise ValueError("truncated MCAP: 0 messages")
    return EPISODES[path.name]()


@pytest.fixture
def episode_dir(tmp_path: Path, monkeypatch) -> Path:
    for name in list(EPISODES) + ["ep_corrupt.mcap"]:
        (tmp_path / name).write_bytes(b"")  # content is read by the injected loader
    (tmp_path / "notes.txt").write_text("not an episode")
    monkeypatch.setattr(annotate_mod, "default_episode_loader", lambda: _loader)
    return tmp_path


def test_heuristic_annotate_directory(episode_dir: Path) -> None:
    r = CliRunner().invoke(app, ["annotate", str(episode_dir)])
    assert r.exit_code == 1, r.output  # one rejected, one failed
    side = json.loads(sidecar_path(episode_dir / "ep_good.mcap").read_text())
    assert side["annotator"] == "heuristic" and side["model"] is None and side["num_frames"] == 90
    assert [t["instruction"] for t in side["tasks"]] == ["Pick up the red cube", "Place the red cube into the bowl"]
    assert side["tasks"][0]["start_frame"] == 0 and side["tasks"][-1]["end_frame"] == 89
    assert abs(side["tasks"][0]["end_frame"] - 39) <= 2  # the arm resumes at frame 40
    mug = load_sidecar_subtasks(episode_dir / "ep_mug.mcap", 90, "pick up the white mug and place it on the left plate")
    assert [s.instruction for s in mug] == ["Pick up the white mug", "Place the white mug on the left plate"]
    assert not sidecar_path(episode_dir / "ep_nograsp.mcap").exists()
    assert not sidecar_path(episode_dir / "ep_corrupt.mcap").exists()
    out = " ".join(r.output.split())
    assert "needs 1 grasp but 0 gripper close events" in out and "cannot load: truncated MCAP" in out
    assert "4 episodes: 2 annotated, 0 repaired, 1 rejected, 1 failed, 0 skipped" in out
    r2 = CliRunner().invoke(app, ["annotate", str(episode_dir)])
    assert "2 skipped" in " ".join(r2.output.split())


def test_bad_arguments_are_user_errors(tmp_path: Path) -> None:
    from atomvla_core.cli import UserError, main  # noqa: F401  (main maps UserError to exit 2)

    r = CliRunner().invoke(app, ["annotate", str(tmp_path / "missing")])
    assert isinstance(r.exception, UserError) and "is not a directory" in str(r.exception)
    r = CliRunner().invoke(app, ["annotate", str(tmp_path), "--annotator", "magic"])
    assert isinstance(r.exception, UserError) and "choose 'heuristic'" in str(r.exception)


class _Chat(BaseHTTPRequestHandler):
    answers: list[str] = []

    def log_message(self, *a) -> None:
        pass

    def do_POST(self) -> None:
        self.rfile.read(int(self.headers["Content-Length"]))
        assert self.headers["Authorization"] == f"Bearer {KEY}"
        content = self.answers.pop(0)
        body = json.dumps({"choices": [{"message": {"role": "assistant", "content": content}}]}).encode()
        self.send_response(200)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)


def test_llm_annotate_directory(episode_dir: Path, monkeypatch, tmp_path: Path) -> None:
    for n in ("ep_nograsp.mcap", "ep_corrupt.mcap"):
        (episode_dir / n).unlink()
    monkeypatch.setenv("ATOMVLA_LLM_API_KEY", KEY)
    good = {
        "tasks": [
            {"instruction": "Pick up the red cube", "start_frame": 0, "end_frame": 40},
            {"instruction": "Place the red cube into the bowl", "start_frame": 40, "end_frame": 95},
        ]
    }
    mug = {
        "tasks": [
            {"instruction": "Pick up the white mug", "start_frame": 0, "end_frame": 39},
            {"instruction": "Place the white mug on the left plate", "start_frame": 40, "end_frame": 89},
        ]
    }
    _Chat.answers = ["```json\n" + json.dumps(good) + "\n```", json.dumps(mug)]  # files are sorted: ep_good, ep_mug
    srv = ThreadingHTTPServer(("127.0.0.1", 0), _Chat)
    th = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    th.start()
    try:
        r = CliRunner().invoke(
            app,
            [
                "annotate",
                str(episode_dir),
                "--annotator",
                "llm",
                "--model",
                "local-vlm",
                "--base-url",
                f"http://127.0.0.1:{srv.server_address[1]}/v1",
                "--cache-dir",
                str(tmp_path / "c"),
            ],
        )
    finally:
        srv.shutdown()
        srv.server_close()
    assert r.exit_code == 0, r.output
    assert KEY not in r.output
    side = json.loads(sidecar_path(episode_dir / "ep_good.mcap").read_text())
    assert side["annotator"] == "llm" and side["model"] == "local-vlm"
    assert [(t["start_frame"], t["end_frame"]) for t in side["tasks"]] == [(0, 39), (40, 89)]
    assert len(side["repairs"]) == 2  # overlap of 1 at the boundary, end clipped to 89
    assert "1 annotated, 1 repaired" in " ".join(r.output.split())


def test_real_mcap_episodes_through_the_data_loader(tmp_path: Path, monkeypatch) -> None:
    """No injected loader: MCAP files written in the recorder's format, read by
    atomvla_core.data.extract, annotated (heuristic, then LLM), read back by the dataset export."""
    from atomvla_core.data.export import load_subtasks
    from atomvla_core.data.extract import extract_episode
    from atomvla_core.data.synthetic import write_synthetic_episode

    mcap = tmp_path / "demo.mcap"
    write_synthetic_episode(mcap, duration_s=2.0, camera_hz=15.0, joint_hz=100.0, image_size=(64, 48))
    ep = extract_episode(mcap)
    T = len(ep)
    r = CliRunner().invoke(app, ["annotate", str(tmp_path)])
    out = " ".join(r.output.split())
    assert "1 episodes:" in out and "0 failed" in out, r.output  # loaded; annotated or rejected with a reason
    monkeypatch.setenv("ATOMVLA_LLM_API_KEY", KEY)
    cut = T // 2
    _Chat.answers = [
        json.dumps(
            {
                "tasks": [
                    {"instruction": "Pick up the red cube", "start_frame": 0, "end_frame": cut},
                    {"instruction": "Place the red cube into the bowl", "start_frame": cut + 1, "end_frame": T - 1},
                ]
            }
        )
    ]
    srv = ThreadingHTTPServer(("127.0.0.1", 0), _Chat)
    th = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    th.start()
    try:
        r = CliRunner().invoke(
            app,
            [
                "annotate",
                str(tmp_path),
                "--annotator",
                "llm",
                "--overwrite",
                "--cache-dir",
                str(tmp_path / "c"),
                "--base-url",
                f"http://127.0.0.1:{srv.server_address[1]}/v1",
            ],
        )
    finally:
        srv.shutdown()
        srv.server_close()
    assert r.exit_code == 0, r.output
    subs, problem = load_subtasks(mcap, T, ep.fps)
    assert problem is None
    assert [(s.instruction, s.start_frame, s.end_frame) for s in subs] == [
        ("Pick up the red cube", 0, cut),
        ("Place the red cube into the bowl", cut + 1, T - 1),
    ]

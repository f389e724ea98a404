"""LLM annotator against a local OpenAI-compatible HTTP server on loopback (started here).

Covers good, malformed, partial, overlapping answers, 5xx/429/timeouts with retry, the cache,
and that the API key never shows in logs or output.
"""

from __future__ import annotations

import base64
import json
import logging
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest

from atomvla_core.data.episode import Episode
from atomvla_core.subtasks.llm_annotator import LLMAnnotator, LLMAnnotatorConfig, sample_frame_indices
from atomvla_core.subtasks.llm_client import LLMClientConfig, LLMError, OpenAIChatClient
from atomvla_core.subtasks.schema import SubtaskParseError, SubtaskValidationError

KEY = "sk-test-DO-NOT-LEAK-0123456789abcdef"
INSTR = "put the red cube into the bowl"
T = 90


def _tasks(*rows) -> str:
    return json.dumps({"tasks": [{"instruction": i, "start_frame": s, "end_frame": e} for i, s, e in rows]})


GOOD = _tasks(("Pick up the red cube", 0, 39), ("Place the red cube into the bowl", 40, 89))


class FakeOpenAI(ThreadingHTTPServer):
    """Answers POST /v1/chat/completions from a script of (status, content, delay_s, headers)."""

    daemon_threads = True

    def __init__(self) -> None:
        super().__init__(("127.0.0.1", 0), _Handler)
        self.script: list[tuple[int, str, float, dict]] = []
        self.requests: list[dict] = []

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.server_address[1]}/v1"

    def answer(self, content: str, status: int = 200, delay_s: float = 0.0, headers: dict | None = None) -> None:
        self.script.append((status, content, delay_s, headers or {}))


class _Handler(BaseHTTPRequestHandler):
    server: FakeOpenAI

    def log_message(self, *args) -> None:  # keep test output clean
        pass

    def do_POST(self) -> None:
        body = self.rfile.read(int(self.headers["Content-Length"]))
        self.server.requests.append({"path": self.path, "headers": dict(self.headers), "json": json.loads(body)})
        status, content, delay, headers = (
            self.server.script.pop(0) if self.server.script else (500, "script exhausted", 0, {})
        )
        if delay:
            time.sleep(delay)
        if status == 200:
            payload = json.dumps(
                {
                    "id": "c1",
                    "object": "chat.completion",
                    "choices": [
                        {"index": 0, "message": {"role": "assistant", "content": content}, "finish_reason": "stop"}
                    ],
                }
            )
        else:
            payload = json.dumps({"error": {"message": content}})
        data = payload.encode()
        try:
            self.send_response(status)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(data)))
            for k, v in headers.items():
                self.send_header(k, v)
            self.end_headers()
            self.wfile.write(data)
        except (BrokenPipeError, ConnectionResetError):  # the client gave up (timeout test)
            pass


@pytest.fixture
def server():
    srv = FakeOpenAI()
    th = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    th.start()
    yield srv
    srv.shutdown()
    srv.server_close()
    th.join(5)


@pytest.fixture
def episode() -> Episode:
    rng = np.random.default_rng(0)
    head = rng.integers(0, 255, (T, 36, 64, 3), dtype=np.uint8)
    return Episode(INSTR, 15.0, np.arange(T) / 15.0, np.zeros((T, 14)), np.zeros((T, 14)), images={"head": head})


@pytest.fixture
def sleeps() -> list[float]:
    return []


@pytest.fixture
def make_annotator(server, tmp_path, monkeypatch, sleeps):
    monkeypatch.setenv("ATOMVLA_LLM_API_KEY", KEY)

    fresh = iter(range(1000))

    def make(cache_dir=None, **cfg) -> LLMAnnotator:
        # A fresh cache per annotator unless the test shares one (the cache would answer instead).
        cache_dir = cache_dir or tmp_path / f"cache{next(fresh)}"
        client_cfg = LLMClientConfig(
            base_url=server.base_url,
            model=cfg.pop("model", "test-vlm"),
            backoff_s=0.5,
            timeout_s=cfg.pop("timeout_s", 10.0),
            max_retries=cfg.pop("max_retries", 3),
        )
        client = OpenAIChatClient(client_cfg, sleep=sleeps.append)
        return LLMAnnotator(client, LLMAnnotatorConfig(num_frames=6, **cfg), cache_dir=cache_dir)

    return make


@pytest.fixture(autouse=True)
def no_key_in_logs(caplog, capsys):
    caplog.set_level(logging.DEBUG)
    yield
    out, err = capsys.readouterr()
    assert KEY not in caplog.text and KEY not in out and KEY not in err


def test_good_answer_and_request_shape(server, make_annotator, episode) -> None:
    server.answer(GOOD)
    ann = make_annotator().annotate(episode)
    assert [(s.instruction, s.start_frame, s.end_frame) for s in ann.subtasks] == [
        ("Pick up the red cube", 0, 39),
        ("Place the red cube into the bowl", 40, 89),
    ]
    assert ann.repairs == () and ann.annotator == "llm" and ann.model == "test-vlm" and not ann.cached
    (req,) = server.requests
    assert req["path"] == "/v1/chat/completions" and req["headers"]["Authorization"] == f"Bearer {KEY}"
    body = req["json"]
    assert body["model"] == "test-vlm"
    system, user = body["messages"]
    assert (
        system["role"] == "system"
        and "JSON only" in system["content"]
        and '"Pick up the <object>"' in system["content"]
    )
    assert "Approaching an object and grasping it are ONE subtask" in system["content"]
    parts = user["content"]
    idx = sample_frame_indices(T, 6)
    assert idx[0] == 0 and idx[-1] == T - 1 and len(idx) == 6
    assert (
        INSTR in parts[0]["text"]
        and f"indices 0 to {T - 1}" in parts[0]["text"]
        and '"red cube", "bowl"' in parts[0]["text"]
    )
    labels = [p["text"] for p in parts[1::2]]
    images = [p["image_url"]["url"] for p in parts[2::2]]
    assert labels == [f"Frame {i}:" for i in idx]
    assert all(u.startswith("data:image/jpeg;base64,") for u in images)
    assert base64.b64decode(images[0].split(",", 1)[1])[:2] == b"\xff\xd8"


def test_malformed_answer_is_reasked_then_rejected(server, make_annotator, episode) -> None:
    server.answer("Sorry, I can't tell from these frames.")
    server.answer("Still not sure.")
    with pytest.raises(SubtaskParseError, match=r"the answer is not JSON .* \(after 1 re-ask\)"):
        make_annotator().annotate(episode)
    second = server.requests[1]["json"]["messages"]
    assert (
        second[-2]["role"] == "assistant"
        and "Your answer was rejected: the answer is not JSON" in second[-1]["content"]
    )


def test_malformed_then_fenced_good_answer_is_accepted(server, make_annotator, episode) -> None:
    server.answer("{not json")
    server.answer("```json\n" + GOOD + "\n```\nHope this helps!")
    ann = make_annotator().annotate(episode)
    assert len(ann.subtasks) == 2 and len(server.requests) == 2


def test_partial_answers(server, make_annotator, episode) -> None:
    server.answer(_tasks(("Pick up the red cube", 0, 39), ("Place the red cube into the bowl", 40, 50)))
    with pytest.raises(SubtaskValidationError, match=r"frames 51..89 are not covered"):
        make_annotator(max_reasks=0).annotate(episode)
    server.answer(
        '{"tasks": [{"instruction": "Pick up the red cube", "start_frame": 0, "end_frame": 39}, {"instruction": "Place the red cube into the bowl", "start_frame": 40}]}'
    )
    ann = make_annotator(max_reasks=0).annotate(episode)
    assert ann.subtasks[-1].end_frame == T - 1 and "end_frame missing: set to 89" in ann.repairs[0]
    server.answer(GOOD[: len(GOOD) // 2])  # cut off mid-answer
    with pytest.raises(SubtaskParseError, match="truncated JSON"):
        make_annotator(max_reasks=0).annotate(episode)


def test_overlapping_answers(server, make_annotator, episode) -> None:
    server.answer(_tasks(("Pick up the red cube", 0, 40), ("Place the red cube into the bowl", 40, 89)))
    ann = make_annotator(max_reasks=0).annotate(episode)
    assert (
        ann.subtasks[0].end_frame == 39 and ann.subtasks[1].start_frame == 40 and "overlap of 1 frame" in ann.repairs[0]
    )
    server.answer(_tasks(("Pick up the red cube", 0, 60), ("Place the red cube into the bowl", 30, 89)))
    with pytest.raises(
        SubtaskValidationError, match=r"overlap of 31 frames between subtask 1 \(ends 60\) and subtask 2 \(starts 30\)"
    ):
        make_annotator(max_reasks=0).annotate(episode)


def test_vocabulary_repairs_and_rejections(server, make_annotator, episode) -> None:
    server.answer(_tasks(("Move arm to the cube", 0, 20), ("grasp the cube", 21, 39), ("put it in the bowl", 40, 89)))
    ann = make_annotator(max_reasks=0).annotate(episode)
    assert [s.instruction for s in ann.subtasks] == ["Pick up the red cube", "Place the red cube into the bowl"]
    server.answer(_tasks(("Pick up the red cube", 0, 39), ("Toss the red cube into the bowl", 40, 89)))
    with pytest.raises(
        SubtaskValidationError,
        match="subtask 2 'Toss the red cube into the bowl' uses verb 'Toss' not in the vocabulary",
    ):
        make_annotator(max_reasks=0).annotate(episode)


def test_500_then_success_retries_with_backoff(server, make_annotator, episode, sleeps) -> None:
    server.answer(f"internal error; request had Authorization: Bearer {KEY}", status=500)
    server.answer("overloaded", status=503)
    server.answer("slow down", status=429, headers={"Retry-After": "3"})
    server.answer(GOOD)
    ann = make_annotator().annotate(episode)
    assert len(ann.subtasks) == 2 and len(server.requests) == 4
    assert sleeps == [0.5, 1.0, 3.0]  # exponential, and Retry-After honoured


def test_timeout_is_retried(server, make_annotator, episode, sleeps) -> None:
    server.answer(GOOD, delay_s=1.0)
    server.answer(GOOD)
    ann = make_annotator(timeout_s=0.3).annotate(episode)
    assert len(ann.subtasks) == 2 and sleeps == [0.5]


def test_persistent_5xx_gives_up_and_401_is_not_retried(server, make_annotator, episode, sleeps) -> None:
    for _ in range(3):
        server.answer("down", status=502)
    with pytest.raises(LLMError, match=r"HTTP 502 .* \(gave up after 3 tries\)"):
        make_annotator(max_retries=2).annotate(episode)
    server.answer(f"Incorrect API key provided: {KEY}", status=401)
    with pytest.raises(LLMError, match=r"HTTP 401 .*\*\*\*.*check the API key variable") as ei:
        make_annotator().annotate(episode)
    assert KEY not in str(ei.value) and len(server.requests) == 4


def test_answers_are_cached_per_episode(server, make_annotator, episode, tmp_path) -> None:
    cache = tmp_path / "shared-cache"
    server.answer(GOOD)
    first = make_annotator(cache_dir=cache).annotate(episode)
    again = make_annotator(cache_dir=cache).annotate(episode)
    assert again.cached and again.subtasks == first.subtasks and len(server.requests) == 1
    assert len(list(cache.glob("*.json"))) == 1
    server.answer(GOOD)
    make_annotator(cache_dir=cache, model="another-vlm").annotate(episode)  # the model is part of the key
    assert len(server.requests) == 2
    episode.images["head"][0, 0, 0, 0] ^= 1  # so is every sampled frame's content
    server.answer(GOOD)
    make_annotator(cache_dir=cache).annotate(episode)
    assert len(server.requests) == 3
    server.answer("no json here")
    server.answer("still none")
    episode.instruction = "put the red cube on the bowl"  # a rejected answer is not cached
    with pytest.raises(SubtaskParseError):
        make_annotator(cache_dir=cache).annotate(episode)
    assert len(list(cache.glob("*.json"))) == 3


def test_local_server_without_key_and_public_default_needs_one(server, monkeypatch, episode, tmp_path) -> None:
    monkeypatch.delenv("ATOMVLA_LLM_API_KEY", raising=False)
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    server.answer(GOOD)
    client = OpenAIChatClient(LLMClientConfig(base_url=server.base_url, model="local"))
    LLMAnnotator(client, cache_dir=tmp_path).annotate(episode)
    assert "Authorization" not in server.requests[0]["headers"]
    with pytest.raises(
        ValueError, match="no API key for https://api.openai.com/v1: set one of ATOMVLA_LLM_API_KEY, OPENAI_API_KEY"
    ):
        OpenAIChatClient(LLMClientConfig())
    assert KEY not in repr(OpenAIChatClient(LLMClientConfig(base_url=server.base_url), env={"OPENAI_API_KEY": KEY}))


def test_episode_without_head_frames_is_a_clear_error(make_annotator) -> None:
    ep = Episode(INSTR, 15.0, np.arange(10) / 15.0, np.zeros((10, 14)), np.zeros((10, 14)))
    with pytest.raises(Exception, match="no 'head' camera frames"):
        make_annotator().annotate(ep)

"""`eval sim --server`: a policy served in openpi's protocol, evaluated in the same closed loop as a
checkpoint loaded in process (how a peer's policy, LeRobot's, or one on a GPU host is compared).
Served and in-process runs of the same checkpoint on the same seeds give the same episodes (to
float32 on the wire); the
server's training record keeps its training layouts out; another embodiment is refused."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from atomvla_core.cli import app
from atomvla_core.paths import demo_checkpoint
from atomvla_core.serve.server import checkpoint_server

pytestmark = pytest.mark.slow
COMMON = ["--task", "cube_to_bowl", "--episodes", "2", "--seed", "1000", "--max-duration", "5"]
COMMON += ["--inference-delay", "0.05", "--camera-size", "160x90"]


def _said(res) -> str:
    return res.output + (str(res.exception) if res.exception else "")


@pytest.fixture(scope="module")
def served():
    s = checkpoint_server(demo_checkpoint(), "127.0.0.1", 0)
    s.start()
    yield f"ws://127.0.0.1:{s.port}"
    s.stop()


def test_a_served_checkpoint_scores_what_it_scores_in_process(served, tmp_path):
    remote = CliRunner().invoke(app, ["eval", "sim", "--server", served, "--out", str(tmp_path / "r"), *COMMON])
    assert remote.exit_code == 0, _said(remote)
    local = CliRunner().invoke(
        app, ["eval", "sim", "--checkpoint", str(demo_checkpoint()), "--out", str(tmp_path / "l"), *COMMON]
    )
    assert local.exit_code == 0, _said(local)
    r = json.loads((tmp_path / "r" / "metrics.json").read_text())
    loc = json.loads((tmp_path / "l" / "metrics.json").read_text())
    assert r["checkpoint"].startswith(f"server:{served}") and str(demo_checkpoint()) in r["checkpoint"]
    # the same chunks up to the wire's float32 (the server sends openpi's dtype), so the same episodes up
    # to the physics' sensitivity to a 1e-7 rad difference
    keys = ("seed", "success", "inferences", "chunks_accepted", "final_subtask")
    got = [{k: e[k] for k in keys} for e in r["episodes"]]
    want = [{k: e[k] for k in keys} for e in loc["episodes"]]
    assert got == want and all(e["chunks_accepted"] >= 10 for e in got)  # and the robot was driven
    for a, b in zip(r["episodes"], loc["episodes"], strict=True):
        assert abs(a["object_to_target_m"] - b["object_to_target_m"]) < 0.01


def test_the_servers_training_layouts_are_refused(served, tmp_path):
    args = ["eval", "sim", "--server", served, "--out", str(tmp_path / "t"), "--task", "cube_to_bowl"]
    res = CliRunner().invoke(app, [*args, "--seed", "0", "--episodes", "2"])
    assert res.exit_code != 0 and f"the policy served at {served} was trained on" in _said(res), _said(res)
    res = CliRunner().invoke(app, ["eval", "sim", "--server", served, "--checkpoint", str(demo_checkpoint()),
                                   "--out", str(tmp_path / "u")])  # fmt: skip
    assert res.exit_code != 0 and "no --checkpoint" in _said(res)


def test_a_server_of_another_embodiment_or_none_at_all_is_named(tmp_path):
    from atomvla_core.paths import REPO_ROOT

    s = checkpoint_server(REPO_ROOT / "checkpoints" / "libero_object", "127.0.0.1", 0)
    s.start()
    try:
        res = CliRunner().invoke(
            app, ["eval", "sim", "--server", f"ws://127.0.0.1:{s.port}", "--out", str(tmp_path / "p"), *COMMON]
        )
        assert res.exit_code != 0 and "serves a libero_panda policy" in _said(res), _said(res)
    finally:
        s.stop()
    res = CliRunner().invoke(app, ["eval", "sim", "--server", f"ws://127.0.0.1:{s.port}", "--out", str(tmp_path / "q"),
                                   *COMMON])  # fmt: skip
    assert res.exit_code != 0 and "cannot connect to the policy server" in _said(res), _said(res)

"""The study's peer row end to end with LeRobot itself (issue 27's R0): `lerobot-train` of a small ACT on
a LeRobot v3 export of sim demos, served from LeRobot's venv by atomvla_core/peers/lerobot_server.py,
and scored by `atomvla eval sim --policy server` through `atomvla study serve-eval`; the server's
metadata carries the dataset's seeds, so an evaluation on a training layout is refused.

Needs .venv/lerobot (`make lerobot-venv`, ~8 GB, not part of `make setup`): without it the test is
skipped and says so."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from atomvla_core.cli import app
from atomvla_core.study.peer import LAST, lerobot_train_argv, resume_lerobot_train

REPO = Path(__file__).resolve().parents[2]
LEROBOT_PY = REPO / ".venv" / "lerobot" / "bin" / "python"

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        not LEROBOT_PY.is_file(), reason="needs .venv/lerobot (make lerobot-venv, ~8 GB; not in make setup)"
    ),
]


def test_a_lerobot_act_trained_on_our_export_is_served_to_eval_sim(tmp_path):
    demos, dataset, row = tmp_path / "demos", tmp_path / "dataset", tmp_path / "rows" / "R0"
    r = CliRunner()
    res = r.invoke(
        app,
        [
            "sim",
            "collect",
            "--task",
            "cube_to_bowl",
            "--episodes",
            "2",
            "--seed",
            "0",
            "--out",
            str(demos),
            "--image-size",
            "64x36",
            "--cameras",
            "head",
        ],
    )
    assert res.exit_code == 0, res.output
    res = r.invoke(app, ["dataset", "export", str(demos), "--out", str(dataset), "--cameras", "head"])
    assert res.exit_code == 0, res.output
    small = {
        "policy.dim_model": 64,
        "policy.n_heads": 2,
        "policy.dim_feedforward": 128,
        "policy.n_encoder_layers": 1,
        "policy.chunk_size": 10,
        "policy.n_action_steps": 10,
    }
    peer = {"python": str(LEROBOT_PY), "steps": 2, "batch_size": 2, "save_every": 2, "num_workers": 0, "options": small}
    argv = resume_lerobot_train(lerobot_train_argv(peer, "lerobot_act", dataset, row))
    done = subprocess.run(argv, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert (row / LAST / "config.json").is_file()
    assert resume_lerobot_train(argv)[3].startswith("--config_path=")  # what a rerun would do

    out = tmp_path / "eval"
    common = [
        "--task",
        "cube_to_bowl",
        "--episodes",
        "1",
        "--envs",
        "1",
        "--workers",
        "1",
        "--max-duration",
        "2.0",
        "--inference-delay",
        "0.05",
    ]
    cmd = [
        sys.executable,
        "-m",
        "atomvla_core.cli",
        "study",
        "serve-eval",
        "--python",
        str(LEROBOT_PY),
        "--checkpoint",
        str(row / LAST),
        "--",
    ]
    ok = subprocess.run(
        [*cmd, *common, "--seed", "1000", "--out", str(out)], capture_output=True, text=True, timeout=900
    )
    assert ok.returncode == 0, ok.stdout[-3000:] + ok.stderr[-3000:]
    assert "listening on ws://127.0.0.1:" in ok.stdout  # loopback only
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["checkpoint"].startswith("server:ws://127.0.0.1:")  # scored through the socket, not in process
    assert [e["seed"] for e in metrics["episodes"]] == [1000]
    ep = metrics["episodes"][0]
    # chunks came back over the socket, every one judged by the streamer: a 2-step ACT's chunks jump
    # from the arm's pose and are refused (the robot stays safe), a trained one's are accepted
    assert ep["inferences"] >= 3
    judged = ep["chunks_accepted"] + sum(ep["rejections"].values())
    assert ep["inferences"] - 1 <= judged <= ep["inferences"]  # the last may still be in flight at the end
    # a training layout (seed 0 was a demo) is refused, as for our own checkpoints
    bad = subprocess.run(
        [*cmd, *common, "--seed", "0", "--out", str(tmp_path / "bad")], capture_output=True, text=True, timeout=900
    )
    assert bad.returncode != 0 and "0" in bad.stdout + bad.stderr
    assert "train" in (bad.stdout + bad.stderr).lower()

"""`atomvla train sft` and `atomvla model info` as a user runs them (in-process typer runner)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from atomvla_core.cli import app
from atomvla_core.train.metrics import read_metrics

runner = CliRunner()


@pytest.fixture(autouse=True)
def one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _run(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


def test_train_sft_synthetic_then_resume_then_info(tmp_path):
    out = tmp_path / "ck"
    base = [
        "train",
        "sft",
        "--config",
        "tiny",
        "--synthetic",
        "--episodes",
        "2",
        "--episode-length",
        "8",
        "--batch-size",
        "2",
        "--repeats",
        "2",
        "--out",
        str(out),
        "--device",
        "cpu",
        "--no-progress",
    ]
    r = _run(*base, "--steps", "2")
    assert r.exit_code == 0, r.output
    assert "steps 0..2 on 2 episodes (16 frames)" in r.output
    r = _run(*base, "--steps", "4", "--resume")
    assert r.exit_code == 0, r.output
    assert "steps 2..4" in r.output
    assert [m["step"] for m in read_metrics(out)] == [1, 2, 3, 4]
    r = _run("model", "info", "--checkpoint", str(out))
    assert r.exit_code == 0, r.output
    assert "trained steps: 4" in r.output and "backbone.language_model" in r.output
    total = [ln for ln in r.output.splitlines() if ln.strip().startswith("total ")][0]
    assert total.split()[1] == "424,366"


def test_train_sft_on_a_lerobot_dataset(tmp_path):
    """The data area's LeRobot v3 writer -> this trainer's --dataset reader (videos re-decoded)."""
    from atomvla_core.data.lerobot import write_dataset
    from atomvla_core.train.synthetic import synthetic_episodes

    write_dataset(tmp_path / "ds", synthetic_episodes(2, length=8))
    r = _run(
        "train",
        "sft",
        "--dataset",
        str(tmp_path / "ds"),
        "--steps",
        "1",
        "--batch-size",
        "2",
        "--repeats",
        "1",
        "--out",
        str(tmp_path / "ck"),
        "--device",
        "cpu",
        "--no-progress",
    )
    assert r.exit_code == 0, r.output
    assert "on 2 episodes (16 frames)" in r.output
    from atomvla_core.model.checkpoint import load_policy

    policy = load_policy(tmp_path / "ck")
    stats = policy.normalizer
    assert np.all(np.isfinite(stats.action_offset)) and stats.action_scale[6] == 50.0


def test_train_sft_streaming_frames_from_the_videos_matches_the_in_ram_run(tmp_path):
    """--stream --workers 1 (frames decoded per sample in a spawned worker): the same weights as
    decoding everything up front, since the samples are the same pixels."""
    from safetensors.torch import load_file

    from atomvla_core.data.lerobot import write_dataset
    from atomvla_core.train.synthetic import synthetic_episodes

    write_dataset(tmp_path / "ds", synthetic_episodes(2, length=8))
    common = ["train", "sft", "--dataset", str(tmp_path / "ds"), "--steps", "2", "--batch-size", "2"]
    common += ["--repeats", "1", "--device", "cpu", "--no-progress"]
    assert _run(*common, "--out", str(tmp_path / "ram")).exit_code == 0
    r = _run(*common, "--out", str(tmp_path / "stream"), "--stream", "--workers", "1")
    assert r.exit_code == 0, r.output
    a, b = load_file(tmp_path / "ram" / "model.safetensors"), load_file(tmp_path / "stream" / "model.safetensors")
    assert all(np.array_equal(a[k].numpy(), b[k].numpy()) for k in a)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--synthetic", "--dataset", "x"], "exactly one of --dataset"),
        ([], "exactly one of --dataset"),
        (["--dataset", "/nonexistent/ds"], "does not exist"),
        (["--synthetic", "--config", "huge"], "unknown policy config 'huge'"),
        (["--synthetic", "--input-mode", "audio"], "input_mode must be one of"),
    ],
)
def test_bad_options_are_one_line_errors(tmp_path, args, message):
    from atomvla_core.cli import UserError

    with pytest.raises(UserError, match=message):
        runner.invoke(
            app, ["train", "sft", "--steps", "1", "--out", str(tmp_path / "o"), *args], catch_exceptions=False
        )


def test_model_info_for_the_4b_config():
    r = _run("model", "info", "--config", "qwen3vl-4b")
    assert r.exit_code == 0, r.output
    line = [ln for ln in r.output.splitlines() if ln.strip().startswith("backbone ")][0]
    assert line.split()[1] == "4,437,815,808"
    assert "weights_bf16" in r.output


def test_train_sft_records_the_datasets_seeds_in_the_checkpoint(tmp_path):
    """dataset provenance -> config.json training_data, which `eval sim` checks its seeds against."""
    import json

    from atomvla_core.data.lerobot import write_dataset
    from atomvla_core.train.synthetic import synthetic_episodes

    eps = synthetic_episodes(3, length=8)
    for ep, seed in zip(eps, (12, 3, None), strict=True):  # two sim layouts and one teleop recording (no seed)
        ep.meta["provenance"] = {
            "source": "teleop" if seed is None else "scripted_expert",
            "task": None if seed is None else "cube_to_bowl",
            "seed": seed,
            "perturbation": None if seed is None else "none",
        }
    write_dataset(tmp_path / "ds", eps)
    r = _run(
        "train",
        "sft",
        "--dataset",
        str(tmp_path / "ds"),
        "--steps",
        "1",
        "--batch-size",
        "2",
        "--repeats",
        "1",
        "--out",
        str(tmp_path / "ck"),
        "--device",
        "cpu",
        "--no-progress",
    )
    assert r.exit_code == 0, r.output
    td = json.loads((tmp_path / "ck/config.json").read_text())["training_data"]
    assert td["seeds"] == [3, 12] and td["task"] == "cube_to_bowl" and td["perturbations"] == ["none"]
    assert td["episodes"] == 3 and td["unseeded_episodes"] == 1
    r = _run(
        "train",
        "sft",
        "--synthetic",
        "--episodes",
        "2",
        "--episode-length",
        "8",
        "--steps",
        "1",
        "--batch-size",
        "2",
        "--repeats",
        "1",
        "--out",
        str(tmp_path / "syn"),
        "--device",
        "cpu",
        "--no-progress",
    )
    assert r.exit_code == 0, r.output
    td = json.loads((tmp_path / "syn/config.json").read_text())["training_data"]
    # no layouts (nothing for eval sim to refuse), and the subtask plans the runtime planner may use
    eps = synthetic_episodes(2, length=8)
    plans = sorted({tuple(s.instruction for s in e.subtasks) for e in eps})
    assert len(plans) == 2 and all(len(p) == 2 for p in plans)
    # and per plan the instruction its episodes were given (the wording the policy is handed)
    said = [next(e.instruction for e in eps if tuple(s.instruction for s in e.subtasks) == p) for p in plans]
    assert td == {"episodes": 2, "sources": ["synthetic"], "plans": [list(p) for p in plans], "plan_instructions": said}

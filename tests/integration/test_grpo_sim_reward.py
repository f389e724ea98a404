"""GRPO scored by the sim itself (train/sim_reward.py, the study's R7): real `sim collect` demos,
exported, replayed in MuJoCo; the expert's own chunk from a saved state lands where the demo went,
each term is the distance the sim shows after the candidate, a demo the replay does not reproduce is refused, and
`train grpo --reward sim` trains from a dataset with no world model."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from atomvla_core.data.lerobot import read_dataset
from atomvla_core.train.sim_reward import SimRewardError, SimRewardFn
from atomvla_core.world_model.reward import RewardWeights

pytestmark = pytest.mark.slow
ENV = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
STRIDE, N = 40, 10
CAMS = "head,wrist_left,wrist_right"  # the tiny policy config reads all three


def _atomvla(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "atomvla_core.cli", *args], env=ENV, capture_output=True, text=True, timeout=timeout
    )


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("simreward")
    for task in ("cube_to_bowl", "open_drawer"):
        p = _atomvla("sim", "collect", "--task", task, "--episodes", "1", "--seed", "3", "--image-size", "64x36",
                     "--cameras", CAMS, "--out", str(root / "demos"))  # fmt: skip
        assert p.returncode == 0, p.stderr[-2000:]
    p = _atomvla("dataset", "export", str(root / "demos"), "--out", str(root / "ds"), "--cameras", CAMS)
    assert p.returncode == 0, p.stderr[-2000:]
    return root


def _z(x: np.ndarray) -> np.ndarray:
    return (x - x.mean()) / (x.std() + 1e-6)


def test_the_experts_chunk_replays_the_demo_and_each_term_is_what_the_sim_measured(dataset):
    eps = list(read_dataset(dataset / "ds", load_images=False))
    fn = SimRewardFn(eps, STRIDE, N)
    d_only = SimRewardFn(eps, STRIDE, N, RewardWeights(lambda_sub=0.0, lambda_goal=0.0, alpha=1.0))
    assert len(fn.index) == sum(len(range(0, len(ep), STRIDE)) for ep in eps) > 4
    rng = np.random.default_rng(0)
    checked = 0
    for i, (e, t) in enumerate(fn.index):
        r = fn.replays[e]
        if t + N > len(eps[e]):
            continue
        # the recorded commands are the plan the replay stepped (float32 in the dataset)
        np.testing.assert_allclose(eps[e].action[t : t + N], r.targets[t : t + N], atol=1e-5)
        hand, obj = fn.execute(i, eps[e].action[t : t + N])
        assert np.linalg.norm(hand - r.hand[t + N - 1]) < 1e-3 and np.linalg.norm(obj - r.obj[t + N - 1]) < 1e-3
        # K candidates: the expert's and ramped offsets of 0.5-4 action stds on the arm joints
        scales = np.array([0.0, 0.5, 1.0, 2.0, 4.0])
        direction = rng.choice([-1.0, 1.0], size=14) * fn.std
        direction[[6, 13]] = 0.0  # grippers: the offset is in the arm joints
        ramp = np.linspace(0.1, 1.0, N)[:, None]
        cands = np.stack([eps[e].action[t : t + N] + s * ramp * direction for s in scales])
        terms = fn([i], torch.as_tensor(cands, dtype=torch.float32)[None])
        assert terms["reward"].shape == (1, len(scales))
        dev = terms["deviation"][0].numpy()
        assert dev[0] == pytest.approx(0.0, abs=1e-5) and np.all(np.diff(dev) > 0)
        # e_sub / e_goal: the distances the sim shows after each candidate, to the demo's subgoal and last frame
        b, last = r.subgoal[t], len(r.hand) - 1
        for k, c in enumerate(cands):
            h, o = fn.execute(i, c.astype(np.float32))
            want = np.linalg.norm(h - r.hand[b]) + np.linalg.norm(o - r.obj[b])
            assert terms["e_sub"][0, k].item() == pytest.approx(want, abs=1e-5)
            want = np.linalg.norm(h - r.hand[last]) + np.linalg.norm(o - r.obj[last])
            assert terms["e_goal"][0, k].item() == pytest.approx(want, abs=1e-5)
        # the reward: each term standardised within the group, then weighted (0.3 / 0.4 / 0.3)
        sub, goal = terms["e_sub"][0].numpy(), terms["e_goal"][0].numpy()
        want = -(0.3 * _z(sub) + 0.4 * _z(goal) + 0.3 * _z(dev))
        np.testing.assert_allclose(terms["reward"][0].numpy(), want, atol=1e-4)
        # D alone prefers the expert; progress toward b(t) need not (a chunk is 0.67 s of a longer subtask)
        ranked = d_only([i], torch.as_tensor(cands, dtype=torch.float32)[None])["reward"][0]
        assert int(ranked.argmax()) == 0
        checked += 1
    assert checked >= 4


def test_a_demo_the_replay_does_not_reproduce_is_refused_by_name(dataset):
    eps = list(read_dataset(dataset / "ds", load_images=False))
    ep = eps[0]
    ep.meta = dict(ep.meta, provenance={**ep.meta["provenance"], "seed": 4})  # another layout than recorded
    with pytest.raises(SimRewardError, match="leaves the recorded joints"):
        SimRewardFn([ep], STRIDE, N)
    ep.meta = dict(ep.meta, provenance={"source": "teleop", "task": None, "seed": None})
    with pytest.raises(SimRewardError, match="no sim task and layout seed"):
        SimRewardFn([ep], STRIDE, N)


def test_train_grpo_with_the_sim_reward_needs_no_world_model(dataset):
    sft = dataset / "sft"
    p = _atomvla("train", "sft", "--config", "tiny", "--dataset", str(dataset / "ds"), "--steps", "1",
                 "--batch-size", "2", "--out", str(sft))  # fmt: skip
    assert p.returncode == 0, p.stderr[-2000:]
    out = dataset / "grpo"
    args = ["train", "grpo", "--init", str(sft), "--dataset", str(dataset / "ds"), "--reward", "sim", "--out", str(out)]
    args += ["--steps", "2", "--states-per-step", "2", "--candidates", "3", "--state-stride", str(STRIDE)]
    p = _atomvla(*args, "--flow-steps", "2", "--device", "cpu")
    assert p.returncode == 0, p.stderr[-3000:]
    meta = json.loads((out / "config.json").read_text())
    assert meta["grpo_reward"] == "sim" and meta["grpo_world_model"] is None
    recs = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert len(recs) == 2 and all(r["e_sub_group_std"] >= 0 and np.isfinite(r["reward_mean"]) for r in recs)
    assert any(r["deviation_group_std"] > 0 for r in recs)  # the candidates differed, so were scored
    for bad, msg in (
        (["--reward", "sim", "--world-model", str(sft)], "no --world-model"),
        (["--reward", "world-model"], "needs --world-model"),
        (["--reward", "oracle"], "choose one of"),
    ):
        base = ["train", "grpo", "--init", str(sft), "--dataset", str(dataset / "ds"), "--out", str(dataset / "x")]
        p = _atomvla(*base, *bad, "--steps", "1")
        assert p.returncode != 0 and msg in p.stderr + p.stdout, (bad, p.stderr[-1500:])

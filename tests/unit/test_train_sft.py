"""SFT: the tiny config memorises a small synthetic set; resume continues the exact loss curve."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from atomvla_core.model.checkpoint import load_policy
from atomvla_core.model.config import get_policy_config
from atomvla_core.robot.spec import GRIPPER_INDICES
from atomvla_core.train.metrics import read_metrics
from atomvla_core.train.sft import SFTConfig, learning_rate, train_sft
from atomvla_core.train.synthetic import synthetic_episodes

ARMS = [i for i in range(14) if i not in GRIPPER_INDICES]


@pytest.fixture(autouse=True)
def one_thread():
    """The tiny model's ops are too small to gain from a second thread, and on a shared 2-core box
    spinning OpenMP threads cost several times the run time."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.mark.slow
def test_tiny_policy_overfits_and_replays_its_memorised_chunks(tmp_path):
    episodes = synthetic_episodes(2, length=12)  # a red-cube and a blue-cube episode, 24 samples
    cfg = SFTConfig(
        steps=300,
        batch_size=8,
        lr=3e-3,
        lr_schedule="cosine",
        warmup_steps=10,
        diffusion_repeats=4,
        device="cpu",
        progress=False,
        seed=0,
    )
    res = train_sft(get_policy_config("tiny"), episodes, tmp_path / "ck", cfg)
    first, last = res.losses[0], float(np.mean(res.losses[-20:]))
    print(f"loss {first:.3f} -> {last:.4f} ({first / last:.1f}x)")
    assert first / last > 10

    policy = load_policy(tmp_path / "ck")
    errors, baseline = [], []
    mean_chunk = np.mean([ep.action_chunk(t, 10) for ep in episodes for t in range(len(ep))], axis=0)
    for ep in episodes:
        for t in (0, 4, 8, 11):
            chunk = policy.predict_chunk(
                {c: ep.images[c][t] for c in ep.images}, ep.state[t], ep.instruction, ep.subtask_at(t), seed=t
            )
            truth = ep.action_chunk(t, 10)
            errors.append(np.abs(chunk - truth))
            baseline.append(np.abs(mean_chunk - truth))
    err, base = np.mean(errors, axis=0), np.mean(baseline, axis=0)
    arm_mae, grip_mae = err[:, ARMS].mean(), err[:, list(GRIPPER_INDICES)].mean()
    print(
        f"memorised chunks: arm MAE {arm_mae:.4f} rad (mean-chunk baseline {base[:, ARMS].mean():.4f}), "
        f"gripper MAE {grip_mae:.2f} / 100 (baseline {base[:, list(GRIPPER_INDICES)].mean():.2f})"
    )
    # Tolerance: 0.05 rad per arm joint and 15 gripper units (of 0..100) on average over the chunk,
    # and well under the error of predicting the dataset's mean chunk.
    assert arm_mae < 0.05 and grip_mae < 15
    assert arm_mae < 0.3 * base[:, ARMS].mean()


def _quick(steps: int, **kw) -> SFTConfig:
    return SFTConfig(steps=steps, batch_size=4, diffusion_repeats=2, lr=1e-3, device="cpu", progress=False, **kw)


def test_resume_continues_the_loss_curve_exactly(tmp_path):
    episodes = synthetic_episodes(2, length=8)
    cfg = get_policy_config("tiny")
    straight = train_sft(cfg, episodes, tmp_path / "a", _quick(6, save_every=3))
    part = train_sft(cfg, episodes, tmp_path / "b", _quick(3))
    assert json.loads((tmp_path / "b" / "train_state" / "trainer_state.json").read_text())["step"] == 3
    rest = train_sft(cfg, episodes, tmp_path / "b", _quick(6), resume=True)
    assert (rest.start_step, rest.end_step) == (3, 6)
    np.testing.assert_allclose(part.losses + rest.losses, straight.losses, rtol=1e-5, atol=1e-6)
    wa, wb = load_file(tmp_path / "a" / "model.safetensors"), load_file(tmp_path / "b" / "model.safetensors")
    for k in wa:
        torch.testing.assert_close(wb[k], wa[k], rtol=1e-5, atol=1e-6, msg=k)
    logged = read_metrics(tmp_path / "b")
    assert [r["step"] for r in logged] == [1, 2, 3, 4, 5, 6]
    np.testing.assert_allclose([r["loss"] for r in logged], straight.losses, rtol=1e-5)
    assert all(np.isfinite(r["grad_norm"]) and r["lr"] == 1e-3 for r in logged)
    # at the target already: nothing to do
    assert train_sft(cfg, episodes, tmp_path / "b", _quick(6), resume=True).losses == []


def test_an_existing_checkpoint_is_not_overwritten_by_accident(tmp_path):
    eps = synthetic_episodes(1, length=8)
    train_sft(get_policy_config("tiny"), eps, tmp_path / "c", _quick(1))
    with pytest.raises(FileExistsError, match="--resume to continue it, --overwrite"):
        train_sft(get_policy_config("tiny"), eps, tmp_path / "c", _quick(1))
    assert len(train_sft(get_policy_config("tiny"), eps, tmp_path / "c", _quick(1), overwrite=True).losses) == 1


def test_resume_needs_a_training_state(tmp_path):
    with pytest.raises(FileNotFoundError, match="no train_state"):
        train_sft(get_policy_config("tiny"), synthetic_episodes(1, length=8), tmp_path, _quick(2), resume=True)


def test_frozen_backbone_stays_at_its_initial_weights(tmp_path):
    torch.manual_seed(0)
    cfg = get_policy_config("tiny").replace(**{"backbone.trainable": False})
    train_sft(cfg, synthetic_episodes(2, length=8), tmp_path / "f", _quick(2, seed=4))
    w = load_file(tmp_path / "f" / "model.safetensors")
    torch.manual_seed(4)
    from atomvla_core.model.policy import AtomVLAPolicy

    fresh = AtomVLAPolicy.build(cfg).state_dict()
    backbone = [k for k in w if k.startswith("backbone.")]
    head = [k for k in w if k.startswith("head.")]
    assert backbone and all(torch.equal(w[k], fresh[k]) for k in backbone)
    assert any(not torch.equal(w[k], fresh[k]) for k in head)


def test_learning_rate_schedules_and_config_checks():
    c = SFTConfig(steps=10, lr=1.0, warmup_steps=2, lr_schedule="cosine")
    lrs = [learning_rate(c, s) for s in range(10)]
    assert (
        lrs[:2] == [0.5, 1.0]
        and lrs[2] == 1.0
        and all(a >= b for a, b in zip(lrs[2:], lrs[3:], strict=False))
        and lrs[-1] > 0
    )  # strict=False: pairwise (the [1:] side is one shorter)
    assert learning_rate(SFTConfig(steps=10, lr=0.1), 7) == 0.1
    with pytest.raises(ValueError, match="mixed_precision"):
        SFTConfig(mixed_precision="fp8")
    with pytest.raises(ValueError, match="lr_schedule"):
        SFTConfig(lr_schedule="linear")


def test_gradient_checkpointing_gives_the_same_steps(tmp_path):
    eps = synthetic_episodes(1, length=8)
    a = train_sft(get_policy_config("tiny"), eps, tmp_path / "a", _quick(2))
    b = train_sft(get_policy_config("tiny"), eps, tmp_path / "b", _quick(2, gradient_checkpointing=True))
    np.testing.assert_allclose(a.losses, b.losses, rtol=1e-5)


def test_bf16_autocast_step_runs_on_cpu(tmp_path):
    res = train_sft(
        get_policy_config("tiny"), synthetic_episodes(1, length=8), tmp_path / "bf", _quick(1, mixed_precision="bf16")
    )
    assert len(res.losses) == 1 and np.isfinite(res.losses[0])


def test_stop_after_keeps_the_schedule_of_steps_and_resumes_it_exactly(tmp_path):
    episodes = synthetic_episodes(2, length=8)
    cfg = get_policy_config("tiny")
    cos = dict(lr_schedule="cosine")
    straight = train_sft(cfg, episodes, tmp_path / "a", _quick(6, **cos))
    part = train_sft(cfg, episodes, tmp_path / "b", _quick(6, stop_after=4, **cos))
    assert (part.start_step, part.end_step) == (0, 4) and len(part.losses) == 4
    rest = train_sft(cfg, episodes, tmp_path / "b", _quick(6, **cos), resume=True)
    np.testing.assert_allclose(part.losses + rest.losses, straight.losses, rtol=1e-5, atol=1e-6)


def test_warm_start_copies_weights_and_allows_only_new_zero_initialised_parameters(tmp_path):
    episodes = synthetic_episodes(2, length=8)
    old = get_policy_config("tiny")
    train_sft(old, episodes, tmp_path / "old", _quick(2))
    new = old.replace(**{"head.context_positions": 40})
    # zero steps of change would be ideal; one step at a tiny lr shows the copy happened
    res = train_sft(
        new, episodes, tmp_path / "new", dataclasses.replace(_quick(1, init_from=str(tmp_path / "old")), lr=1e-9)
    )
    assert len(res.losses) == 1
    wo, wn = load_file(tmp_path / "old" / "model.safetensors"), load_file(tmp_path / "new" / "model.safetensors")
    assert "head.context_position" in wn and "head.context_position" not in wo
    for k in wo:
        torch.testing.assert_close(wn[k], wo[k], rtol=1e-4, atol=1e-6, msg=k)
    # a checkpoint of another shape is refused with the names that do not fit
    wide = old.replace(**{"head.width": 32, "head.num_heads": 4})
    with pytest.raises(ValueError, match="does not fit this config"):
        train_sft(wide, episodes, tmp_path / "w", _quick(1, init_from=str(tmp_path / "old")))
    with pytest.raises(FileNotFoundError, match="no model.safetensors"):
        train_sft(old, episodes, tmp_path / "x", _quick(1, init_from=str(tmp_path / "nothing")))


def test_state_noise_and_dropout_change_training_and_are_validated(tmp_path):
    episodes = synthetic_episodes(2, length=8)
    cfg = get_policy_config("tiny")
    clean = train_sft(cfg, episodes, tmp_path / "a", _quick(3))
    noisy = train_sft(cfg, episodes, tmp_path / "b", _quick(3, state_noise=0.5, state_dropout=0.5))
    again = train_sft(cfg, episodes, tmp_path / "c", _quick(3, state_noise=0.5, state_dropout=0.5))
    assert clean.losses[0] == noisy.losses[0]  # the zero-initialised head ignores its inputs at step 0
    assert clean.losses[1:] != noisy.losses[1:]
    np.testing.assert_allclose(noisy.losses, again.losses, rtol=1e-6)  # seeded: reproducible
    with pytest.raises(ValueError, match="state_dropout"):
        SFTConfig(steps=1, state_dropout=1.0)
    with pytest.raises(ValueError, match="state_noise"):
        SFTConfig(steps=1, state_noise=-0.1)

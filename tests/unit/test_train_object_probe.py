"""The object-probe auxiliary loss: targets from the demos' sim layouts, a readout that learns them,
checkpoints that keep it, warm starts that add it, and clear errors when it is misconfigured."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from atomvla_core.model.checkpoint import load_policy
from atomvla_core.model.config import PolicyConfig, get_policy_config
from atomvla_core.model.object_probe import ObjectProbe
from atomvla_core.model.policy import AtomVLAPolicy
from atomvla_core.sim.tasks import make_layout
from atomvla_core.train.metrics import read_metrics
from atomvla_core.train.object_targets import episode_object_targets, target_statistics
from atomvla_core.train.sft import SFTConfig, train_sft
from atomvla_core.train.synthetic import synthetic_episodes


@pytest.fixture(autouse=True)
def one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _sim_episodes(n: int, length: int = 8, perturbation: str = "none"):
    """Synthetic frames that claim the provenance of sim layouts (seeds 3, 4, ...)."""
    eps = synthetic_episodes(n, length=length)
    return [
        dataclasses.replace(
            ep, meta={**ep.meta, "provenance": {"task": "cube_to_bowl", "seed": 3 + i, "perturbation": perturbation}}
        )
        for i, ep in enumerate(eps)
    ]


def _quick(steps: int, **kw) -> SFTConfig:
    return SFTConfig(steps=steps, batch_size=4, diffusion_repeats=2, lr=1e-3, device="cpu", progress=False, **kw)


@pytest.mark.parametrize("perturbation", ["none", "position"])
def test_targets_are_the_layout_positions_and_the_cube_only_counts_while_it_is_picked(perturbation):
    ep = _sim_episodes(1, length=12, perturbation=perturbation)[0]
    assert ep.subtasks and ep.subtasks[0].end_frame < len(ep) - 1  # the case: a later subtask exists
    values, valid = episode_object_targets(ep)
    lay = make_layout("cube_to_bowl", 3, perturbation)
    np.testing.assert_allclose(values[0], [*lay.object("bowl").pos[:2], *lay.object("red_cube").pos[:2]])
    assert (values == values[0]).all()
    pick_end = ep.subtasks[0].end_frame
    assert valid[:, :2].all()
    assert valid[: pick_end + 1, 2:].all() and not valid[pick_end + 1 :, 2:].any()


def test_episodes_without_a_sim_layout_have_no_valid_target():
    ep = synthetic_episodes(1, length=8)[0]  # no provenance: like a teleop demo
    _, valid = episode_object_targets(ep)
    assert not valid.any()
    with pytest.raises(ValueError, match="sim demos only"):
        target_statistics([episode_object_targets(ep)])


def test_probe_fits_object_positions_from_the_context_tokens():
    """The readout alone: two kinds of context (an object's token in one place or another) map to
    two layouts; standardised targets, so predicting the mean would score ~1."""
    torch.manual_seed(0)
    probe = ObjectProbe(32, 4)
    ctx = torch.randn(2, 20, 32) * 0.1
    ctx[0, 3] += 3.0  # "the bowl" shows up in token 3 of the first context, token 15 of the second
    ctx[1, 15] += 3.0
    ctx = ctx.repeat(8, 1, 1)
    targets = torch.tensor([[0.40, 0.10, 0.50, 0.20], [0.60, 0.30, 0.45, 0.25]]).repeat(8, 1)
    valid = torch.ones_like(targets)
    valid[1::2, 2:] = 0  # a masked entry does not count
    probe.set_statistics(targets.mean(0), targets.std(0))
    opt = torch.optim.Adam(probe.parameters(), lr=1e-2)
    with torch.no_grad():
        first = float(probe.loss(ctx, torch.ones(16, 20, dtype=torch.bool), targets, valid))
    for _ in range(150):
        loss = probe.loss(ctx, torch.ones(16, 20, dtype=torch.bool), targets, valid)
        loss.backward()
        opt.step()
        opt.zero_grad()
    assert first > 0.5 and loss.item() < 0.05
    pos = probe.positions_m(ctx[:2], torch.ones(2, 20, dtype=torch.bool))
    np.testing.assert_allclose(pos[:, :2].detach().numpy(), targets[:2, :2].numpy(), atol=0.03)
    assert (
        float(probe.loss(ctx, torch.ones(16, 20, dtype=torch.bool), targets, torch.zeros_like(valid)).detach()) == 0.0
    )


def test_sft_trains_the_probe_through_the_shared_context_and_keeps_it_in_the_checkpoint(tmp_path):
    episodes = _sim_episodes(2)
    plain = train_sft(get_policy_config("tiny"), episodes, tmp_path / "plain", _quick(4))
    cfg = get_policy_config("tiny").replace(object_probe=True)
    res = train_sft(cfg, episodes, tmp_path / "ck", _quick(4, object_loss_weight=1.0))
    rows = read_metrics(tmp_path / "ck")
    assert len(rows) == 4 and all(np.isfinite(r["object_loss"]) and r["object_loss"] > 0 for r in rows)
    # step 0 is the same (the zero-initialised head), later steps differ: the probe's gradient
    # reached the weights the flow loss shares with it (backbone, context projection)
    assert res.losses[0] == plain.losses[0] and res.losses[1:] != plain.losses[1:]
    policy = load_policy(tmp_path / "ck")
    assert policy.config.object_probe and policy.object_probe is not None
    mean, std = target_statistics([episode_object_targets(e) for e in episodes])
    np.testing.assert_allclose(policy.object_probe.mean.numpy(), mean, rtol=1e-6)
    np.testing.assert_allclose(policy.object_probe.std.numpy(), np.maximum(std, 1e-3), rtol=1e-6)
    # inference does not need it: a chunk comes out as usual
    ep = episodes[0]
    chunk = policy.predict_chunk({c: ep.images[c][0] for c in ep.images}, ep.state[0], ep.instruction, seed=0)
    assert chunk.shape == (10, 14) and np.isfinite(chunk).all()


def test_config_round_trip_and_old_configs_have_no_probe():
    cfg = get_policy_config("tiny").replace(object_probe=True)
    assert PolicyConfig.from_dict(cfg.to_dict()).object_probe
    old = cfg.to_dict()
    del old["object_probe"]  # written before the field existed
    assert not PolicyConfig.from_dict(old).object_probe


def test_warm_start_adds_a_fresh_probe_and_keeps_the_flow_weights(tmp_path):
    episodes = _sim_episodes(2)
    plain = get_policy_config("tiny")
    train_sft(plain, episodes, tmp_path / "old", _quick(2))
    res = train_sft(
        plain.replace(object_probe=True),
        episodes,
        tmp_path / "new",
        dataclasses.replace(_quick(1, object_loss_weight=0.5, init_from=str(tmp_path / "old")), lr=1e-9),
    )
    assert len(res.losses) == 1
    old, new = load_policy(tmp_path / "old"), load_policy(tmp_path / "new")
    for (k, a), b in zip(old.head.state_dict().items(), new.head.state_dict().values(), strict=True):
        torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-6, msg=k)
    assert new.object_probe is not None and old.object_probe is None


def test_misconfigured_object_loss_is_refused(tmp_path):
    episodes = _sim_episodes(1)
    with pytest.raises(ValueError, match="needs a policy config with object_probe"):
        train_sft(get_policy_config("tiny"), episodes, tmp_path / "a", _quick(1, object_loss_weight=1.0))
    with pytest.raises(ValueError, match="--object-loss is 0"):
        train_sft(get_policy_config("tiny").replace(object_probe=True), episodes, tmp_path / "b", _quick(1))
    with pytest.raises(ValueError, match="object_loss_weight"):
        SFTConfig(steps=1, object_loss_weight=-1.0)


# ---- the head conditioned on the probe's readout (head.object_inputs, train sft --object-conditioning)
def _conditioned():
    return get_policy_config("tiny").replace(object_probe=True, **{"head.object_inputs": 4})


def test_object_inputs_need_the_probe():
    with pytest.raises(ValueError, match="needs object_probe"):
        get_policy_config("tiny").replace(**{"head.object_inputs": 4})
    assert PolicyConfig.from_dict(_conditioned().to_dict()).head.object_inputs == 4


def test_warm_start_into_a_conditioned_head_computes_the_same_chunks_then_learns_to_use_it(tmp_path):
    episodes = _sim_episodes(2)
    probe_cfg = get_policy_config("tiny").replace(object_probe=True)
    train_sft(probe_cfg, episodes, tmp_path / "old", _quick(2, object_loss_weight=0.5))
    init = _quick(1, object_loss_weight=0.5, init_from=str(tmp_path / "old"))
    train_sft(_conditioned(), episodes, tmp_path / "same", dataclasses.replace(init, lr=1e-9))
    old, same = load_policy(tmp_path / "old"), load_policy(tmp_path / "same")
    assert same.head.object_in is not None and old.head.object_in is None
    ep = episodes[0]
    obs = [{c: ep.images[c][t] for c in ep.images} for t in (0, 5)]
    a = old.predict_chunks(obs, ep.state[[0, 5]], [ep.instruction] * 2, seed=0)
    b = same.predict_chunks(obs, ep.state[[0, 5]], [ep.instruction] * 2, seed=0)
    np.testing.assert_allclose(b, a, atol=1e-4)  # the new input starts at zero
    # trained on, the chunk depends on the estimate: move it and the velocity field changes
    train_sft(_conditioned(), episodes, tmp_path / "new", dataclasses.replace(init, steps=6))
    new = load_policy(tmp_path / "new")
    assert float(new.head.object_in.weight.detach().abs().sum()) > 0
    with torch.no_grad():
        ctx = new.encode_observations(obs, ep.state[[0, 5]], [ep.instruction] * 2, ["", ""])
        assert ctx.objects is not None and ctx.objects.shape == (2, 4)
        x, tau = torch.randn(2, 10, 14), torch.full((2,), 0.5)
        v = new.velocity_fn(ctx)(x, tau)
        ctx.objects = ctx.objects + 1.0
        assert (new.velocity_fn(ctx)(x, tau) - v).abs().max() > 1e-6


def test_the_flow_loss_does_not_train_the_probe_through_the_estimate():
    """Detached: only the probe's own loss moves it (else the flow loss could turn the readout into
    something other than where the objects are)."""
    torch.manual_seed(0)
    policy = AtomVLAPolicy.build(_conditioned())
    for m in policy.head.modules():  # the zero-initialised layers as after training
        if isinstance(m, torch.nn.Linear) and not m.weight.any():
            torch.nn.init.normal_(m.weight, std=0.1)
    ep = _sim_episodes(1)[0]
    inputs = policy.prepare_inputs([{c: ep.images[c][0] for c in ep.images}], [ep.instruction], [""])
    state = torch.zeros(1, 14)
    loss = policy(inputs, state, torch.randn(1, 10, 14), torch.randn(1, 1, 10, 14), torch.rand(1, 1))
    loss.backward()
    assert policy.head.object_in.weight.grad is not None and policy.head.object_in.weight.grad.abs().sum() > 0
    assert all(p.grad is None or not p.grad.any() for p in policy.object_probe.parameters())

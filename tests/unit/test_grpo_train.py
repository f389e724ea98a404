"""GRPO on the tiny policy: KL to pi_ref, only the head changes, a known reward goes up."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from atomvla_core.model.checkpoint import load_policy, save_policy
from atomvla_core.model.config import get_policy_config
from atomvla_core.model.normalization import Normalizer
from atomvla_core.model.policy import AtomVLAPolicy
from atomvla_core.train.grpo import GRPOConfig, run_grpo_training, train_grpo
from atomvla_core.train.grpo_sde import FlowSDESampler
from atomvla_core.world_model import JointNormalization, LatentWorldModel, get_world_model_config
from atomvla_core.world_model.synthetic import synthetic_episodes

pytestmark = pytest.mark.slow


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """Tiny tensors: intra-op threads only add synchronisation (and fight other processes)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _policy(episodes, seed: int = 0, object_conditioned: bool = False) -> AtomVLAPolicy:
    torch.manual_seed(seed)
    st = np.concatenate([e.state for e in episodes])
    ac = np.concatenate([e.action for e in episodes])
    cfg = get_policy_config("tiny")
    if object_conditioned:  # the head also reads the object probe's estimate (train sft --object-conditioning)
        cfg = cfg.replace(object_probe=True, **{"head.object_inputs": 4})
    return AtomVLAPolicy.build(cfg, normalizer=Normalizer.fit(st, ac))


@pytest.fixture(scope="module")
def sft_and_wm(tmp_path_factory):
    root = tmp_path_factory.mktemp("grpo")
    eps = synthetic_episodes(2, seed=1000, frames=12)  # what run_grpo_training(--synthetic) generates
    policy = _policy(eps)
    save_policy(policy, root / "sft")
    wm = LatentWorldModel(get_world_model_config("tiny"), JointNormalization.fit(eps[0].state, eps[0].action))
    torch.manual_seed(1)
    torch.nn.init.normal_(wm.predictor.out.weight, std=0.05)  # untrained but action-dependent
    wm.save(root / "wm")
    return root


def test_kl_zero_at_start_positive_after_update_and_only_head_changes(sft_and_wm):
    root = sft_and_wm
    res = run_grpo_training(
        root / "sft",
        root / "wm",
        root / "grpo",
        steps=3,
        synthetic=True,
        synthetic_episodes=2,
        state_stride=4,
        states_per_step=2,
        num_candidates=4,
        lr=1e-3,
        device="cpu",
        progress=False,
    )
    h = res.history
    assert h[0]["kl"] == 0.0  # the first update is evaluated at pi = pi_ref
    assert h[1]["kl"] > 0 and h[2]["kl"] > 0
    assert all(r["log_prob_recompute_err"] < 1e-3 for r in h)  # log pi of the loss = log pi of the sampler
    assert all(np.isfinite([r["reward_mean"], r["grad_norm"], r["reward_group_std"]]).all() for r in h)
    # each term's within-group spread is logged, and the reward's spread is no more than the weighted
    # sum of theirs (r = -(0.3 E_sub + 0.4 E_goal + 0.3 D), per group: the triangle inequality)
    for r in h:
        spread = 0.3 * r["e_sub_group_std"] + 0.4 * r["e_goal_group_std"] + 0.3 * r["deviation_group_std"]
        assert 0 < r["reward_group_std"] <= spread + 1e-6, r

    sft = load_file(str(root / "sft" / "model.safetensors"))
    grpo = load_file(str(root / "grpo" / "model.safetensors"))
    assert sft.keys() == grpo.keys()
    changed = {k for k in sft if not torch.equal(sft[k], grpo[k])}
    assert changed and all(k.startswith("head.") for k in changed), sorted(changed)[:5]
    assert any(k.startswith("backbone.") for k in sft)  # the backbone is in both files, unchanged

    meta = json.loads((root / "grpo" / "config.json").read_text())
    assert meta["trainer"] == "grpo" and meta["grpo_config"]["num_candidates"] == 4
    lines = (root / "grpo" / "metrics.jsonl").read_text().splitlines()
    assert len(lines) == 3 and {"reward_mean", "kl", "grad_norm", "reward_group_std"} <= json.loads(lines[-1]).keys()
    # a normal policy checkpoint: loads and predicts with the ODE sampler
    policy = load_policy(root / "grpo")
    ep = synthetic_episodes(1, seed=5, frames=4, n_subtasks=2)[0]
    chunk = policy.predict_chunk({c: ep.images[c][0] for c in ep.images}, ep.state[0], ep.instruction, seed=0)
    assert chunk.shape == (10, 14) and np.isfinite(chunk).all()


def test_grpo_raises_a_known_reward():
    eps = synthetic_episodes(1, seed=0, frames=8, n_subtasks=2)
    policy = _policy(eps)
    norm = policy.normalizer
    target = torch.as_tensor(norm.unnormalize_action(np.ones((10, 14))), dtype=torch.float32)
    scale = torch.as_tensor(norm.action_scale, dtype=torch.float32)

    def reward_fn(idx, chunks):  # known optimum: every action at +1 normalised unit
        return {"reward": -((chunks - target).abs() / scale).mean((-2, -1))}

    def evaluate() -> float:  # mean reward of 64 SDE samples from fixed noise
        with torch.no_grad():
            ep = eps[0]
            ctx = policy.encode_observations(
                [{c: ep.images[c][0] for c in ep.images}], ep.state[:1], [ep.instruction], [ep.subtask_at(0)]
            ).repeat(64)
            out = policy.sample(
                ctx, num_steps=5, generator=torch.Generator().manual_seed(0), sampler=FlowSDESampler(0.7)
            )
            chunks = norm.unnormalize_action(out.actions.double()).float()
        return float(reward_fn(None, chunks)["reward"].mean())

    before = evaluate()
    cfg = GRPOConfig(
        steps=20,
        states_per_step=2,
        num_candidates=8,
        lr=3e-3,
        kl_weight=0.0,
        num_flow_steps=5,
        state_stride=2,
        progress=False,
        device="cpu",
    )
    res = train_grpo(policy, eps, cfg, None, reward_fn=reward_fn)
    after = evaluate()
    first = np.mean([h["reward_mean"] for h in res.history[:5]])
    last = np.mean([h["reward_mean"] for h in res.history[-5:]])
    assert after > before + 0.15, (before, after)
    assert last > first + 0.1, (first, last)


@pytest.mark.parametrize("object_conditioned", [False, True])
def test_batched_step_means_equal_the_sequential_ones(object_conditioned):
    from atomvla_core.train.grpo import StateBank, all_step_means
    from atomvla_core.train.grpo_sde import chain_step_means

    eps = synthetic_episodes(1, seed=0, frames=4, n_subtasks=2)
    policy = _policy(eps, object_conditioned=object_conditioned)
    torch.manual_seed(3)
    for p in policy.head.parameters():  # leave the zero init: a head whose output depends on everything
        torch.nn.init.normal_(p, std=0.05)
    ep = eps[0]
    with torch.no_grad():
        ctx = policy.encode_observations(
            [{c: ep.images[c][t] for c in ep.images} for t in (0, 3)],
            ep.state[[0, 3]],
            [ep.instruction] * 2,
            ["a", "a longer subtask text"],
        )
        chain = FlowSDESampler(0.7)(
            policy.velocity_fn(ctx), torch.randn(2, 10, 14), 4, generator=torch.Generator().manual_seed(0)
        ).chain
        seq = chain_step_means(policy.velocity_fn(ctx), chain, 0.7)
        bat = all_step_means(policy.head, ctx, chain, 0.7)
        # the state bank caches what the head conditions on, the object estimate included
        bank = StateBank()
        bank.add_episode(policy, 0, ep, stride=3)
        cached = bank.context([0, 1], "cpu")
        fresh = policy.encode_observations(
            [{c: ep.images[c][t] for c in ep.images} for t in (0, 3)],
            ep.state[[0, 3]],
            [ep.instruction] * 2,
            [ep.subtask_at(t) for t in (0, 3)],
        )
        assert (cached.objects is not None) == object_conditioned
        if object_conditioned:
            torch.testing.assert_close(cached.objects, fresh.objects)
        from_bank = all_step_means(policy.head, cached, chain, 0.7)
        seq_fresh = chain_step_means(policy.velocity_fn(fresh), chain, 0.7)
    assert float(seq.abs().mean()) > 0.1
    assert torch.allclose(bat, seq, atol=1e-5)
    assert torch.allclose(from_bank, seq_fresh, atol=1e-5)

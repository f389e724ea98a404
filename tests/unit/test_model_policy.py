"""AtomVLAPolicy: the DiT head, normalisation, predict_chunk in robot units, cached contexts."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from atomvla_core.model.action_head import DiTActionHead
from atomvla_core.model.config import ActionHeadConfig, get_policy_config
from atomvla_core.model.normalization import Normalizer
from atomvla_core.model.policy import AtomVLAPolicy
from atomvla_core.robot.spec import GRIPPER_INDICES, home_position

INSTR, SUB = "put the red cube into the bowl", "Pick up the red cube"


def _images(seed: int = 0):
    rng = np.random.default_rng(seed)
    return {c: rng.integers(0, 255, (64, 64, 3), dtype=np.uint8) for c in ("head", "wrist_left", "wrist_right")}


def _head(seed=0) -> DiTActionHead:
    torch.manual_seed(seed)
    head = DiTActionHead(
        ActionHeadConfig(width=32, depth=2, num_heads=4, chunk_size=6, time_embed_dim=16), context_dim=24
    )
    # leave the adaLN-Zero init so the output depends on its inputs
    for p in head.parameters():
        torch.nn.init.normal_(p, std=0.2)
    return head.eval()


def test_head_starts_at_zero_velocity():
    torch.manual_seed(0)
    head = DiTActionHead(ActionHeadConfig(width=32, depth=2, num_heads=4, chunk_size=6, time_embed_dim=16), 24)
    ctx = head.project_context(torch.randn(2, 7, 24))
    v = head(torch.randn(2, 6, 14), torch.rand(2), torch.randn(2, 14), ctx, torch.ones(2, 7, dtype=torch.bool))
    assert v.shape == (2, 6, 14) and torch.count_nonzero(v) == 0


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 1000), st.integers(1, 12))
def test_context_positions_let_the_head_tell_where_a_token_is(seed, n_pos):
    cfg = dict(width=32, depth=2, num_heads=4, chunk_size=6, time_embed_dim=16)
    torch.manual_seed(seed)
    plain = DiTActionHead(ActionHeadConfig(**cfg), context_dim=24)
    for p in plain.parameters():
        torch.nn.init.normal_(p, std=0.2)
    posed = DiTActionHead(ActionHeadConfig(**cfg, context_positions=n_pos), context_dim=24)
    missing, unexpected = posed.load_state_dict(plain.state_dict(), strict=False)
    assert missing == ["context_position"] and not unexpected
    x, tau, s = torch.randn(1, 6, 14), torch.tensor([0.4]), torch.randn(1, 14)
    feats, mask = torch.randn(1, 7, 24), torch.ones(1, 7, dtype=torch.bool)
    swapped = feats[:, [1, 0, 2, 3, 4, 5, 6]]  # the same tokens, the first two trading places
    with torch.no_grad():
        # zero-initialised: a warm start computes exactly the old function, which cannot tell order
        base = posed(x, tau, s, posed.project_context(feats), mask)
        torch.testing.assert_close(base, plain(x, tau, s, plain.project_context(feats), mask))
        torch.testing.assert_close(base, posed(x, tau, s, posed.project_context(swapped), mask))
        torch.nn.init.normal_(posed.context_position, std=1.0)
        moved = posed(x, tau, s, posed.project_context(feats), mask)
        assert not torch.allclose(moved, posed(x, tau, s, posed.project_context(swapped), mask))
        # more tokens than positions: the rest pass through unchanged, nothing fails
        long = torch.randn(1, n_pos + 5, 24)
        assert posed.project_context(long).shape == (1, n_pos + 5, 32)


def test_head_conditions_on_tau_state_and_context_but_not_on_masked_tokens():
    head = _head()
    x, tau, s = torch.randn(1, 6, 14), torch.tensor([0.3]), torch.randn(1, 14)
    feats = torch.randn(1, 7, 24)
    mask = torch.tensor([[True] * 5 + [False] * 2])
    with torch.no_grad():
        base = head(x, tau, s, head.project_context(feats), mask)
        assert not torch.allclose(base, head(x, torch.tensor([0.7]), s, head.project_context(feats), mask))
        assert not torch.allclose(base, head(x, tau, s + 1, head.project_context(feats), mask))
        changed = feats.clone()
        changed[0, 1] += 1  # a real token
        assert not torch.allclose(base, head(x, tau, s, head.project_context(changed), mask))
        padded = feats.clone()
        padded[0, 5:] = 100.0  # padding: must not matter
        torch.testing.assert_close(base, head(x, tau, s, head.project_context(padded), mask))
    with pytest.raises(ValueError, match="chunk of 5 steps"):
        head(x[:, :5], tau, s, head.project_context(feats), mask)


@settings(max_examples=30, deadline=None)
@given(arrays(np.float64, (5, 14), elements=st.floats(-3, 3)), st.sampled_from(["mean_std", "quantile"]))
def test_normalisation_round_trips_and_maps_grippers_to_unit_range(x, kind):
    rng = np.random.default_rng(0)
    data = rng.normal(size=(50, 14))
    data[:, list(GRIPPER_INDICES)] = rng.uniform(0, 100, size=(50, 2))
    n = Normalizer.fit(data, data, kind)
    x = x.copy()
    x[:, list(GRIPPER_INDICES)] = np.clip(x[:, list(GRIPPER_INDICES)] * 30 + 50, 0, 100)
    np.testing.assert_allclose(n.unnormalize_action(n.normalize_action(x)), x, atol=1e-9)
    g = n.normalize_action(np.array([[0.0] * 14, [100.0] * 14]))[:, list(GRIPPER_INDICES)]
    np.testing.assert_allclose(g, [[-1, -1], [1, 1]])
    out = n.unnormalize_action(np.full((1, 14), 5.0))
    assert np.all(out[0, list(GRIPPER_INDICES)] == 100.0)  # grippers clipped to the vendor range
    again = Normalizer.from_json(n.to_json())
    np.testing.assert_array_equal(again.action_scale, n.action_scale)
    t = torch.as_tensor(x, dtype=torch.float64)
    np.testing.assert_allclose(n.normalize_action(t).numpy(), n.normalize_action(x))


def test_normaliser_rejects_bad_shapes():
    with pytest.raises(ValueError, match="fit needs"):
        Normalizer.fit(np.zeros((4, 7)), np.zeros((4, 7)))


@pytest.fixture(scope="module")
def policy():
    torch.manual_seed(0)
    p = AtomVLAPolicy.build(get_policy_config("tiny"))
    for prm in p.head.parameters():  # an untrained head outputs 0; give it something to say
        torch.nn.init.normal_(prm, std=0.05)
    rng = np.random.default_rng(1)
    data = home_position() + rng.normal(scale=0.2, size=(40, 14))
    p.normalizer = Normalizer.fit(data, data)
    return p.eval()


def test_predict_chunk_in_robot_units_and_reproducible(policy):
    a = policy.predict_chunk(_images(), home_position(), INSTR, SUB, seed=7)
    assert a.shape == (10, 14) and a.dtype == np.float64
    g = a[:, list(GRIPPER_INDICES)]
    assert np.all((g >= 0) & (g <= 100))
    np.testing.assert_array_equal(a, policy.predict_chunk(_images(), home_position(), INSTR, SUB, seed=7))
    assert not np.allclose(a, policy.predict_chunk(_images(), home_position(), INSTR, SUB, seed=8))
    # K matters
    assert not np.allclose(a, policy.predict_chunk(_images(), home_position(), INSTR, SUB, seed=7, num_steps=4))


def test_noise_scale_shrinks_the_spread_of_chunks_and_zero_is_deterministic(policy):
    def spread(scale):
        chunks = np.stack(
            [policy.predict_chunk(_images(), home_position(), INSTR, SUB, seed=s, noise_scale=scale) for s in range(6)]
        )
        return float(chunks.std(axis=0).mean()), chunks

    s1, c1 = spread(1.0)
    s_half, _ = spread(0.5)
    s0, c0 = spread(0.0)
    assert s1 > s_half > 0.0
    assert s0 < 1e-12  # a^(0) = 0: the same chunk whatever the seed
    np.testing.assert_array_equal(c0[0], c0[-1])
    # scale 1 (the default) draws exactly the chunks of the unscaled sampler
    np.testing.assert_array_equal(c1[0], policy.predict_chunk(_images(), home_position(), INSTR, SUB, seed=0))


def test_num_samples_averages_that_many_draws_of_one_observation(policy):
    k = 4
    avg = policy.predict_chunk(_images(), home_position(), INSTR, SUB, seed=5, num_samples=k)
    # by hand: the same K noise draws, each sampled alone, averaged in normalised units
    gen = torch.Generator().manual_seed(5)
    noise = torch.randn((k, 10, 14), generator=gen)
    with torch.no_grad():
        ctx = policy.encode_observations([_images()], home_position()[None], [INSTR], [SUB])
        draws = torch.stack([policy.sample(ctx, noise=noise[i : i + 1]).actions[0] for i in range(k)])
    by_hand = policy.normalizer.unnormalize_action(draws.mean(dim=0).double().numpy())
    np.testing.assert_allclose(avg, by_hand, atol=1e-5)
    single = policy.normalizer.unnormalize_action(draws.double().numpy())
    assert not np.allclose(avg, single[0], atol=1e-4)  # it is not just the first draw
    # the average varies less across seeds than one draw does
    one = np.stack([policy.predict_chunk(_images(), home_position(), INSTR, SUB, seed=s) for s in range(6)])
    many = np.stack(
        [policy.predict_chunk(_images(), home_position(), INSTR, SUB, seed=s, num_samples=8) for s in range(6)]
    )
    assert many.std(axis=0).mean() < 0.7 * one.std(axis=0).mean()
    # 1 is the single-draw sampler exactly; < 1 is refused
    np.testing.assert_array_equal(
        policy.predict_chunk(_images(), home_position(), INSTR, SUB, seed=5, num_samples=1),
        policy.predict_chunk(_images(), home_position(), INSTR, SUB, seed=5),
    )
    with pytest.raises(ValueError, match="num_samples"):
        policy.predict_chunk(_images(), home_position(), INSTR, SUB, seed=5, num_samples=0)


def test_batched_prediction_matches_single(policy):
    imgs = [_images(0), _images(1)]
    states = np.stack([home_position(), home_position() + 0.1])
    batch = policy.predict_chunks(imgs, states, [INSTR, INSTR + " now"], [SUB, ""], seed=3)
    assert batch.shape == (2, 10, 14)
    gen = torch.Generator().manual_seed(3)
    noise = torch.randn((2, 10, 14), generator=gen)
    for i in range(2):
        with torch.no_grad():
            ctx = policy.encode_observations([imgs[i]], states[i : i + 1], [[INSTR, INSTR + " now"][i]], [[SUB, ""][i]])
            one = policy.sample(ctx, noise=noise[i : i + 1]).actions
        np.testing.assert_allclose(policy.normalizer.unnormalize_action(one.double().numpy())[0], batch[i], atol=1e-5)


def test_cached_context_runs_only_the_head(policy):
    """GRPO's use: encode once, then K candidates from the head alone, optionally with the chain."""
    with torch.no_grad():
        ctx = policy.encode_observations([_images()], home_position()[None], [INSTR], [SUB])
    calls = []
    hook = policy.backbone.register_forward_hook(lambda *a: calls.append(1))
    try:
        with torch.no_grad():
            out = policy.sample(
                ctx.repeat(5), num_steps=4, generator=torch.Generator().manual_seed(0), return_chain=True
            )
    finally:
        hook.remove()
    assert calls == [] and out.actions.shape == (5, 10, 14) and out.chain.shape == (5, 5, 10, 14)
    assert not torch.allclose(out.actions[0], out.actions[1])  # different noise per candidate
    torch.testing.assert_close(out.chain[:, -1], out.actions)


def test_repeated_diffusion_loss_uses_one_backbone_pass(policy):
    inputs = policy.prepare_inputs([_images(), _images(1)], [INSTR] * 2, [SUB] * 2)
    calls = []
    hook = policy.backbone.register_forward_hook(lambda *a: calls.append(1))
    try:
        loss = policy(inputs, torch.zeros(2, 14), torch.randn(2, 10, 14), torch.randn(2, 3, 10, 14), torch.rand(2, 3))
    finally:
        hook.remove()
    assert calls == [1] and loss.ndim == 0 and loss > 0
    loss.backward()
    assert policy.backbone.vlm.language_model.layers[0].mlp.up_proj.weight.grad is not None
    policy.zero_grad(set_to_none=True)


def test_frozen_backbone_gets_no_gradient():
    p = AtomVLAPolicy.build(get_policy_config("tiny").replace(**{"backbone.trainable": False}))
    p.train()
    assert not p.backbone.vlm.training  # kept in eval mode
    inputs = p.prepare_inputs([_images()], [INSTR], [SUB])
    loss = p(inputs, torch.zeros(1, 14), torch.randn(1, 10, 14), torch.randn(1, 2, 10, 14), torch.rand(1, 2))
    loss.backward()
    assert all(prm.grad is None for prm in p.backbone.parameters())
    assert p.head.action_out.weight.grad is not None

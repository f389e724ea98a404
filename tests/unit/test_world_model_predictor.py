"""The V-JEPA 2-AC style predictor: token blocks, block-causal attention, rollout."""

from __future__ import annotations

import pytest
import torch

from atomvla_core.world_model.config import PredictorConfig
from atomvla_core.world_model.predictor import ActionConditionedPredictor, block_causal_mask

P, D = 4, 8
CFG = PredictorConfig(depth=2, width=32, heads=4, mlp_ratio=2.0, horizon=6, num_blocks=3)


@pytest.fixture
def predictor() -> ActionConditionedPredictor:
    torch.manual_seed(0)
    m = ActionConditionedPredictor(CFG, latent_dim=D, tokens_per_frame=P)
    torch.nn.init.normal_(m.out.weight, std=0.1)  # leave the zero init, so outputs depend on the inputs
    return m.eval()


def _inputs(B: int = 2):
    g = torch.Generator().manual_seed(1)
    return (
        torch.randn(B, CFG.num_blocks, P, D, generator=g),
        torch.randn(B, CFG.num_blocks, 2 * 14, generator=g),
        torch.randn(B, CFG.num_blocks, 14, generator=g),
    )


def test_mask_is_block_causal():
    m = block_causal_mask(3, 2)
    expect = torch.tensor(
        [
            [1, 1, 0, 0, 0, 0],
            [1, 1, 0, 0, 0, 0],
            [1, 1, 1, 1, 0, 0],
            [1, 1, 1, 1, 0, 0],
            [1, 1, 1, 1, 1, 1],
            [1, 1, 1, 1, 1, 1],
        ],
        dtype=torch.bool,
    )
    assert torch.equal(m, expect)


def test_no_information_flows_backwards_in_time(predictor):
    frames, actions, states = _inputs()
    with torch.no_grad():
        base = predictor(frames, actions, states)
        a2 = actions.clone()
        a2[:, 2] += 5.0  # change only the last block's action
        changed = predictor(frames, a2, states)
        f2 = frames.clone()
        f2[:, 0] += 1.0  # change the first block's frame
        later = predictor(f2, actions, states)
    assert torch.allclose(base[:, :2], changed[:, :2], atol=1e-6)  # blocks 0, 1 cannot see block 2
    assert (base[:, 2] - changed[:, 2]).abs().max() > 1e-3
    assert (base[:, 1:] - later[:, 1:]).abs().max() > 1e-3  # later blocks do see earlier ones


def test_split_chunk_blocks_and_state_tokens(predictor):
    state = torch.arange(14.0)[None]
    chunk = torch.arange(6 * 14.0).view(1, 6, 14)
    actions, states = predictor.split_chunk(state, chunk)
    assert actions.shape == (1, 3, 28) and torch.equal(actions[0, 1], chunk[0, 2:4].reshape(-1))
    # block 0: s_t; block j > 0: a_{t+jg-1}, the target the previous block ended on
    assert torch.equal(states[0], torch.stack([state[0], chunk[0, 1], chunk[0, 3]]))
    with pytest.raises(ValueError, match="--horizon 5"):
        predictor.split_chunk(state, chunk[:, :5])


def test_rollout_feeds_back_its_own_predictions(predictor):
    frames, actions, states = _inputs()
    with torch.no_grad():
        roll = predictor.rollout(frames[:, 0], actions, states)
        fed = torch.cat([frames[:, :1], roll[:, :-1]], dim=1)
        tf = predictor(fed, actions, states)
    assert roll.shape == (2, 3, P, D)
    assert torch.allclose(roll, tf, atol=1e-5)


def test_untrained_predictor_predicts_no_change():
    m = ActionConditionedPredictor(CFG, latent_dim=D, tokens_per_frame=P)
    z0 = torch.randn(3, P, D)
    out = m.predict_end(z0, torch.randn(3, 14), torch.randn(3, 6, 14))
    assert torch.equal(out, z0)  # zero-initialised residual output = the copy baseline


def test_rollout_can_reuse_the_teacher_forced_first_block(predictor):
    frames, actions, states = _inputs()
    with torch.no_grad():
        tf = predictor(frames, actions, states)
        assert torch.allclose(
            predictor.rollout(frames[:, 0], actions, states, first=tf[:, 0]),
            predictor.rollout(frames[:, 0], actions, states),
            atol=1e-6,
        )

"""Delta actions: the head predicts arm targets relative to s_t; the runtime adds the measured s_t
back, the grippers stay absolute; training targets and the normaliser use the same convention."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from atomvla_core.model.action_space import from_model_actions, to_model_actions
from atomvla_core.model.config import PolicyConfig, get_policy_config
from atomvla_core.model.flow import SampleResult
from atomvla_core.model.policy import AtomVLAPolicy
from atomvla_core.robot import ARM_INDICES, GRIPPER_INDICES
from atomvla_core.train.samples import EpisodeSampleDataset
from atomvla_core.train.synthetic import synthetic_episodes

ARM, GRIP = list(ARM_INDICES), list(GRIPPER_INDICES)
finite = st.floats(-5, 5, allow_nan=False)


@settings(max_examples=50, deadline=None)
@given(chunk=arrays(np.float64, (3, 10, 14), elements=finite), state=arrays(np.float64, (3, 14), elements=finite))
def test_delta_round_trip_and_grippers_stay_absolute(chunk, state):
    d = to_model_actions(chunk, state, "delta")
    np.testing.assert_allclose(d[..., ARM], chunk[..., ARM] - state[:, None, ARM], atol=1e-12)
    np.testing.assert_array_equal(d[..., GRIP], chunk[..., GRIP])
    np.testing.assert_allclose(from_model_actions(d, state, "delta"), chunk, atol=1e-9)
    assert to_model_actions(chunk, state, "absolute") is chunk
    t = to_model_actions(torch.as_tensor(chunk), torch.as_tensor(state), "delta")
    np.testing.assert_allclose(t.numpy(), d, atol=1e-12)


def test_dataset_targets_and_normaliser_statistics_are_deltas():
    eps = synthetic_episodes(2, length=12)
    ds = EpisodeSampleDataset(eps, 10, ("head",), action_mode="delta")
    s = ds[5]
    ep = eps[0]
    np.testing.assert_allclose(s.actions[:, ARM], ep.action_chunk(5, 10)[:, ARM] - ep.state[5, ARM])
    np.testing.assert_allclose(s.actions[:, GRIP], ep.action_chunk(5, 10)[:, GRIP])
    states, actions = ds.states_and_actions()
    assert actions.shape == (sum(len(e) for e in eps) * 10, 14)  # every chunk step of every frame
    assert np.abs(actions[:, ARM]).mean() < np.abs(np.concatenate([e.action for e in eps])[:, ARM]).mean()


def test_a_delta_policy_returns_absolute_targets_around_the_measured_state(monkeypatch):
    torch.manual_seed(0)
    policy = AtomVLAPolicy.build(get_policy_config("tiny").replace(action_mode="delta"))
    zeros = torch.zeros(2, policy.chunk_size, 14)
    monkeypatch.setattr(policy, "sample", lambda ctx, **kw: SampleResult(zeros[: len(ctx)]))
    states = np.stack([np.linspace(-1, 1, 14), np.linspace(1, -1, 14)])
    states[:, GRIP] = [30.0, 80.0]
    imgs = [{c: np.zeros((64, 64, 3), np.uint8) for c in policy.config.backbone.cameras}] * 2
    out = policy.predict_chunks(imgs, states, ["x", "x"], ["", ""])
    offset = policy.normalizer.unnormalize_action(np.zeros((1, 14)))[0]  # what a zero head output means
    expected = np.broadcast_to(states[:, None, ARM] + offset[ARM], out[..., ARM].shape)
    np.testing.assert_allclose(out[..., ARM], expected, atol=1e-6)
    np.testing.assert_allclose(out[..., GRIP], np.broadcast_to(offset[GRIP], out[..., GRIP].shape), atol=1e-6)


def test_action_mode_is_validated_and_old_configs_are_absolute():
    d = get_policy_config("tiny").to_dict()
    del d["action_mode"]
    assert PolicyConfig.from_dict(d).action_mode == "absolute"
    with pytest.raises(ValueError, match="action_mode"):
        get_policy_config("tiny").replace(action_mode="velocity")

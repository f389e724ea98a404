"""The privileged baseline: expert data from the sim without rendering, flow-matching training of
the DiT head on ground-truth tokens, a pickle-free checkpoint that reloads to identical chunks."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from atomvla_core.eval.errors import EvalInputError
from atomvla_core.model.privileged import FEATURE_NAMES, PrivilegedModelConfig, PrivilegedPolicy
from atomvla_core.train.privileged import PrivilegedTrainConfig, generate_expert_data, train_privileged
from atomvla_core.model.config import ActionHeadConfig

SMALL = PrivilegedModelConfig(
    head=ActionHeadConfig(width=32, depth=1, num_heads=2, chunk_size=10, time_embed_dim=32), token_width=32, num_steps=4
)


@pytest.fixture(autouse=True)
def one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def data():
    return generate_expert_data([0, 1], progress=False)


def test_expert_data_has_ground_truth_features_and_chunks(data):
    assert data.seeds == [0, 1] and data.failed_seeds == []
    assert data.features.shape == (len(data), len(FEATURE_NAMES)) and data.state.shape == data.action.shape == (
        len(data),
        14,
    )
    f = data.features
    np.testing.assert_allclose(f[:, 3] ** 2 + f[:, 4] ** 2, 1.0)  # sin/cos of 4 yaw
    assert set(np.unique(f[:, 8] + f[:, 9])) == {1.0}  # exactly one arm
    assert f[-1, 2] < f[:, 2].max() - 0.05  # the cube was lifted, then put down (in the bowl)
    last = np.flatnonzero(data.episode_index == 0)[-1]
    idx = data.chunk_indices(np.array([0, last]), 10)
    np.testing.assert_array_equal(idx[0], np.arange(10))
    np.testing.assert_array_equal(idx[1], np.full(10, last))  # past the end: the last target is held
    assert data.training_data()["seeds"] == [0, 1]


ARM_DIMS = [0, 1, 2, 3, 4, 5, 7, 8, 9, 10, 11, 12]


def _chunk_error(policy, data, features) -> float:
    """Mean |chunk - the expert's chunk| over the arm joints (rad), at every 5th frame."""
    rows = np.arange(0, len(data), 5)
    idx = data.chunk_indices(rows, 10)
    errors = [
        np.abs(policy.predict_chunk({}, data.state[r], seed=0, features=features[r]) - data.action[ix])[:, ARM_DIMS]
        for r, ix in zip(rows, idx, strict=True)
    ]
    return float(np.mean(errors))


def _swapped(data):
    """Each frame's features replaced by the other episode's at the same frame index."""
    out = data.features.copy()
    n = len(data.seeds)
    for e in range(n):
        rows = np.flatnonzero(data.episode_index == e)
        src = np.flatnonzero(data.episode_index == (e + 1) % n)
        out[rows] = data.features[src[np.minimum(np.arange(len(rows)), len(src) - 1)]]
    return out


def test_training_reduces_the_loss_and_the_checkpoint_round_trips(tmp_path, data):
    from atomvla_core.eval.policies import sim_policy
    from atomvla_core.eval.sim_eval import SimEvalConfig
    from atomvla_core.model.checkpoint import PickleRefusedError, read_training_data

    res = train_privileged(
        data,
        tmp_path / "priv",
        PrivilegedTrainConfig(steps=200, batch_size=32, log_every=25, warmup_steps=20),
        SMALL,
        progress=False,
    )
    assert np.mean(res.losses[-2:]) < 0.6 * res.losses[0], res.losses
    # The loss alone is met by a head that ignores the object tokens (the state says most of where
    # an episode is). The trained head must follow them: given the other episode's object poses
    # at the same frames, its chunks miss the expert's by far more than with their own (measured:
    # 0.05 rad with its own, 0.14-0.19 rad with the other's, 0.09-0.11 rad with zeros).
    own, other = _chunk_error(res.policy, data, data.features), _chunk_error(res.policy, data, _swapped(data))
    assert other > 2 * own, (own, other)
    loaded = PrivilegedPolicy.load(tmp_path / "priv")
    f, q = data.features[40], data.state[40]
    a = res.policy.predict_chunk({}, q, seed=3, features=f)
    np.testing.assert_array_equal(a, loaded.predict_chunk({}, q, seed=3, features=f))
    assert a.shape == (10, 14) and np.all(np.isfinite(a))
    assert read_training_data(tmp_path / "priv")["seeds"] == [0, 1]
    # eval sim checks the privileged checkpoint's seeds like a VLA's
    with pytest.raises(EvalInputError, match="--allow-train-seeds"):
        sim_policy("privileged", tmp_path / "priv", SimEvalConfig(seed=0, episodes=3))
    pol, label, _ = sim_policy("privileged", tmp_path / "priv", SimEvalConfig(seed=1000, episodes=3))
    assert label.startswith("privileged:") and pol.chunk_size == 10
    (tmp_path / "priv/extra.pkl").write_bytes(b"\x80\x04N.")
    with pytest.raises(PickleRefusedError):
        PrivilegedPolicy.load(tmp_path / "priv")

"""The subgoal reward: b(t), E_sub, E_goal, D, r and their normalisation."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from atomvla_core.data.episode import Episode
from atomvla_core.subtasks.schema import Subtask
from atomvla_core.world_model import (
    JointNormalization,
    LatentWorldModel,
    RewardWeights,
    SubgoalReward,
    get_world_model_config,
    reward_terms,
    state_targets,
    subgoal_frame,
)


def _episode(T: int = 10, subtasks=((0, 3), (4, 6), (7, 9))) -> Episode:
    return Episode(
        instruction="put the red cube into the bowl",
        fps=10.0,
        timestamps=np.arange(T) / 10.0,
        state=np.zeros((T, 14)),
        action=np.arange(T)[:, None] * np.ones((1, 14)),
        subtasks=[Subtask(f"s{i}", a, b) for i, (a, b) in enumerate(subtasks)],
    )


def test_subgoal_frame_from_annotations():
    ep = _episode()
    assert [subgoal_frame(ep, t) for t in range(10)] == [4, 4, 4, 4, 7, 7, 7, 9, 9, 9]
    assert subgoal_frame(_episode(subtasks=()), 2) == 9  # unannotated: the goal frame
    with pytest.raises(IndexError):
        subgoal_frame(ep, 10)


def test_state_targets_pick_the_right_frames():
    ep = _episode()
    lat = torch.arange(10.0)[:, None, None].expand(10, 3, 2).clone()
    tg = state_targets(ep, lat, 5, horizon=4)
    assert (float(tg.z_t[0, 0]), float(tg.z_sub[0, 0]), float(tg.z_goal[0, 0])) == (5.0, 7.0, 9.0)
    assert torch.equal(tg.expert[:, 0], torch.tensor([5.0, 6.0, 7.0, 8.0]))
    assert torch.equal(state_targets(ep, lat, 8, horizon=4).expert[:, 0], torch.tensor([8.0, 9.0, 9.0, 9.0]))
    with pytest.raises(ValueError, match="latents cover 9 frames"):
        state_targets(ep, lat[:9], 0, 4)


def test_formula_and_weights():
    std = torch.full((14,), 2.0)
    z_hat = torch.ones(3, 5, 4)
    z_hat[1] = 0.0
    z_sub, z_goal = torch.zeros(5, 4), torch.full((5, 4), 3.0)
    expert = torch.zeros(6, 14)
    chunks = torch.zeros(3, 6, 14)
    chunks[2] = 1.0  # 1 raw unit = 0.5 normalised units on every element
    t = reward_terms(z_hat, z_sub, z_goal, chunks, expert, std)
    assert torch.allclose(t.e_sub, torch.tensor([1.0, 0.0, 1.0]))
    assert torch.allclose(t.e_goal, torch.tensor([2.0, 3.0, 2.0]))
    assert torch.allclose(t.deviation, torch.tensor([0.0, 0.0, 0.5]))
    expect = -(0.3 * t.e_sub + 0.4 * t.e_goal + 0.3 * t.deviation)
    assert torch.allclose(t.reward, expect)
    w = RewardWeights(lambda_sub=1.0, lambda_goal=0.0, alpha=2.0)
    assert torch.allclose(
        reward_terms(z_hat, z_sub, z_goal, chunks, expert, std, w).reward, torch.tensor([-1.0, 0.0, -2.0])
    )
    with pytest.raises(ValueError, match="alpha"):
        RewardWeights(alpha=-1)


def test_terms_are_means_so_scales_do_not_grow_with_size():
    g = torch.Generator().manual_seed(0)
    z_hat, z_sub = torch.randn(2, 16, 8, generator=g), torch.randn(16, 8, generator=g)
    chunks, expert = torch.randn(2, 10, 14, generator=g), torch.zeros(10, 14)
    small = reward_terms(z_hat, z_sub, z_sub, chunks, expert, torch.ones(14))
    big = reward_terms(
        z_hat.repeat(1, 4, 1),
        z_sub.repeat(4, 1),
        z_sub.repeat(4, 1),
        chunks.repeat(1, 3, 1),
        expert.repeat(3, 1),
        torch.ones(14),
    )
    assert torch.allclose(small.reward, big.reward, atol=1e-6)
    # unit-scale latents of unrelated frames (E ~ 2/sqrt(pi)) and a 1-std deviation (D ~ 0.8) are comparable
    assert 0.8 < float(small.e_sub.mean()) < 1.5 and 0.5 < float(small.deviation.mean()) < 1.1


def test_batched_scoring_matches_one_state_at_a_time():
    from atomvla_core.world_model.synthetic import synthetic_episodes

    eps = synthetic_episodes(2, seed=0, frames=16, cameras=("head",))
    norm = JointNormalization.fit(eps[0].state, eps[0].action)
    wm = LatentWorldModel(get_world_model_config("tiny"), norm).eval()
    torch.nn.init.normal_(wm.predictor.out.weight, std=0.05)  # an action-dependent predictor
    targets = [state_targets(ep, wm.encoder.encode_episode(ep), t, wm.horizon) for ep, t in ((eps[0], 2), (eps[1], 9))]
    g = torch.Generator().manual_seed(0)
    chunks = torch.stack([tg.expert + torch.randn(5, 10, 14, generator=g) * 0.3 for tg in targets])
    reward = SubgoalReward(wm)
    both = reward.score(targets, chunks)
    for i, tg in enumerate(targets):
        one = reward.score_one(tg, chunks[i])
        assert torch.allclose(both.reward[i], one.reward, atol=1e-5)
        z_hat = wm.predict_end(tg.z_t, tg.state, chunks[i])
        manual = reward_terms(z_hat, tg.z_sub, tg.z_goal, chunks[i], tg.expert, wm.norm.std)
        assert torch.allclose(one.reward, manual.reward, atol=1e-5)
    assert both.reward.shape == (2, 5) and float(both.reward.std()) > 0

"""SFT data: synthetic task, episode -> sample mapping, step-deterministic sharding and noise."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from atomvla_core.robot.spec import LEFT_ARM, LEFT_GRIPPER, load_joint_limits
from atomvla_core.train.distributed import DistInfo
from atomvla_core.train.samples import EpisodeSampleDataset
from atomvla_core.train.sft import StepBatchSampler, step_noise
from atomvla_core.train.synthetic import synthetic_episode, synthetic_episodes


def test_synthetic_actions_depend_on_the_text_and_on_the_image():
    red = synthetic_episode(3, target="red", length=16)
    blue = synthetic_episode(3, target="blue", length=16)  # same layout, other cube named
    assert red.instruction == "put the red cube into the bowl" and blue.instruction != red.instruction
    np.testing.assert_array_equal(red.images["head"][0], blue.images["head"][0])  # same first view
    assert np.abs(red.action[:, LEFT_ARM] - blue.action[:, LEFT_ARM]).max() > 0.1  # ... different motion
    other = synthetic_episode(4, target="red", length=16)  # same text, other layout
    assert not np.array_equal(other.images["head"][0], red.images["head"][0])
    assert np.abs(other.action[:, LEFT_ARM] - red.action[:, LEFT_ARM]).max() > 0.1


def test_synthetic_episode_is_a_valid_pick_and_place():
    ep = synthetic_episode(0, length=20)
    lim = load_joint_limits()
    assert np.all(lim.within(ep.state)) and np.all(lim.within(ep.action))
    assert [s.instruction for s in ep.subtasks] == ["Pick up the red cube", "Place the red cube into the bowl"]
    assert ep.subtask_at(0).startswith("Pick up") and ep.subtask_at(19).startswith("Place")
    g = ep.action[:, LEFT_GRIPPER]
    assert g[0] == 100 and g.min() == 0 and g[-1] == 100  # open, close to grasp, open to release
    np.testing.assert_array_equal(ep.state[1:], ep.action[:-1])  # the arm follows its commands
    again = synthetic_episodes(2, length=20)
    np.testing.assert_array_equal(again[0].images["wrist_left"], ep.images["wrist_left"])  # deterministic


def test_samples_cover_every_frame_with_held_chunks():
    eps = synthetic_episodes(2, length=12)
    ds = EpisodeSampleDataset(eps, chunk_size=5, cameras=("head", "wrist_left"))
    assert len(ds) == 24
    s = ds[12 + 10]  # episode 1, frame 10: the chunk runs past the end and holds the last action
    np.testing.assert_array_equal(s.actions[:2], eps[1].action[10:12])
    np.testing.assert_array_equal(s.actions[2:], np.repeat(eps[1].action[-1:], 3, axis=0))
    np.testing.assert_array_equal(s.state, eps[1].state[10])
    assert sorted(s.images) == ["head", "wrist_left"] and s.subtask == eps[1].subtask_at(10)
    with pytest.raises(ValueError, match=r"lacks cameras \['chest'\]"):
        EpisodeSampleDataset(eps, 5, ("head", "chest"))


def test_shards_of_two_ranks_make_up_the_single_process_batch():
    one = list(StepBatchSampler(30, 4, DistInfo(), seed=5, start=0, end=12))
    r0 = list(StepBatchSampler(30, 2, DistInfo(rank=0, world_size=2), seed=5, start=0, end=12))
    r1 = list(StepBatchSampler(30, 2, DistInfo(rank=1, world_size=2), seed=5, start=0, end=12))
    for k in range(12):
        merged = [None] * 4
        merged[0::2], merged[1::2] = r0[k], r1[k]
        assert merged == one[k]
        assert not set(r0[k]) & set(r1[k])
    # an epoch (7 steps of 4 from 30 samples) visits distinct samples; the next epoch reshuffles
    first_epoch = [i for b in one[:7] for i in b]
    assert len(set(first_epoch)) == 28 and one[7] != one[0]
    # resuming mid-run yields the same batches
    assert list(StepBatchSampler(30, 4, DistInfo(), seed=5, start=9, end=12)) == one[9:]
    with pytest.raises(ValueError, match="fewer than one global batch"):
        StepBatchSampler(3, 2, DistInfo(rank=0, world_size=2), 0, 0, 1)


def test_noise_shares_match_the_single_process_draw():
    full_eps, full_tau = step_noise(1, 7, 4, 3, 10, 14, DistInfo())
    e0, t0 = step_noise(1, 7, 4, 3, 10, 14, DistInfo(rank=0, world_size=2))
    e1, t1 = step_noise(1, 7, 4, 3, 10, 14, DistInfo(rank=1, world_size=2))
    assert torch.equal(torch.stack([e0, e1], 1).reshape(4, 3, 10, 14), full_eps)
    assert torch.equal(torch.stack([t0, t1], 1).reshape(4, 3), full_tau)
    assert not torch.equal(step_noise(1, 8, 4, 3, 10, 14, DistInfo())[0], full_eps)
    assert float(full_tau.min()) >= 0 and float(full_tau.max()) < 1

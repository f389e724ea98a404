"""Embodiments (robot/embodiment.py): the R1 Lite's 14 joints and LIBERO's Panda through episodes,
LeRobot datasets, normalisation, policy configs, a trained checkpoint and the policy server."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from atomvla_core.data.episode import Episode
from atomvla_core.data.lerobot import read_dataset, write_dataset
from atomvla_core.model.config import get_policy_config
from atomvla_core.model.normalization import Normalizer
from atomvla_core.robot.embodiment import LIBERO_PANDA, R1_LITE, get_embodiment
from atomvla_core.subtasks.schema import Subtask


def panda_episode(T: int = 12, seed: int = 0, size: int = 32) -> Episode:
    rng = np.random.default_rng(seed)
    action = rng.uniform(-1, 1, (T, 7))
    action[:, 6] = np.where(np.arange(T) >= T // 2, 1.0, -1.0)
    return Episode(
        instruction="pick up the ketchup and place it in the basket",
        fps=20.0,
        timestamps=np.arange(T) / 20.0,
        state=rng.normal(0, 0.1, (T, 8)) + np.r_[0.0, 0.0, 1.0, 3.1, 0, 0, 0.04, -0.04],
        action=action,
        images={
            "image": rng.integers(0, 255, (T, size, size, 3), dtype=np.uint8),
            "wrist_image": rng.integers(0, 255, (T, size, size, 3), dtype=np.uint8),
        },
        subtasks=[
            Subtask("pick up the ketchup", 0, T // 2 - 1),
            Subtask("place the ketchup in the basket", T // 2, T - 1),
        ],
        success=True,
        meta={"provenance": {"source": "libero_expert", "task": "ketchup", "seed": seed, "perturbation": None}},
        embodiment=LIBERO_PANDA.name,
    )


def test_the_registry_knows_both_and_refuses_others():
    assert (R1_LITE.state_dim, R1_LITE.action_dim) == (14, 14)
    assert (LIBERO_PANDA.state_dim, LIBERO_PANDA.action_dim) == (8, 7)
    with pytest.raises(ValueError, match="unknown embodiment 'ur5'"):
        get_embodiment("ur5")


def test_an_episode_checks_its_arrays_against_its_embodiment():
    ep = panda_episode()
    assert ep.state.shape == (12, 8)
    with pytest.raises(ValueError, match="libero_panda has 8-D state and 7-D actions"):
        Episode("x", 20.0, np.zeros(3), np.zeros((3, 14)), np.zeros((3, 14)), embodiment=LIBERO_PANDA.name)
    with pytest.raises(ValueError, match="galaxea_r1_lite has 14-D state"):
        Episode("x", 20.0, np.zeros(3), np.zeros((3, 8)), np.zeros((3, 7)))


def test_a_panda_dataset_round_trips_with_its_embodiment(tmp_path):
    eps = [panda_episode(seed=s) for s in range(2)]
    write_dataset(tmp_path / "ds", eps)
    info = json.loads((tmp_path / "ds" / "meta" / "info.json").read_text())
    assert info["robot_type"] == "libero_panda"
    assert info["features"]["observation.state"]["shape"] == [8]
    assert info["features"]["action"]["names"] == list(LIBERO_PANDA.action_names)
    back = read_dataset(tmp_path / "ds")
    assert [e.embodiment for e in back] == ["libero_panda"] * 2
    np.testing.assert_allclose(back[1].action, eps[1].action, atol=1e-6)
    np.testing.assert_allclose(back[1].state, eps[1].state, atol=1e-6)
    assert [s.instruction for s in back[0].subtasks] == [s.instruction for s in eps[0].subtasks]
    assert set(back[0].images) == {"image", "wrist_image"}


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.floats(-50, 50))
def test_panda_normalisation_fixes_the_gripper_range_and_clips_it(seed, out_of_range):
    rng = np.random.default_rng(seed)
    states = rng.normal(0.5, 0.2, (40, 8))
    actions = rng.uniform(-0.5, 0.5, (40, 7))
    actions[:, 6] = -1.0  # a gripper that never closed still maps -1..1 to -1..1
    n = Normalizer.fit(states, actions, embodiment="libero_panda")
    assert n.action_offset[6] == 0.0 and n.action_scale[6] == 1.0
    np.testing.assert_allclose(n.state_offset, states.mean(0))  # every state dim is fitted (no fixed range)
    a = np.zeros(7)
    a[6] = out_of_range
    assert -1.0 <= n.unnormalize_action(a)[6] <= 1.0
    again = Normalizer.from_json(json.loads(json.dumps(n.to_json())))
    assert again.embodiment == "libero_panda"
    np.testing.assert_array_equal(again.action_scale, n.action_scale)


def test_normalisation_files_without_an_embodiment_are_the_r1_lites():
    data = np.random.default_rng(0).normal(size=(20, 14))
    d = Normalizer.fit(data, data).to_json()
    d.pop("embodiment")
    n = Normalizer.from_json(d)
    assert n.embodiment == "galaxea_r1_lite" and n.action_scale.shape == (14,)
    d["embodiment"] = "libero_panda"
    with pytest.raises(ValueError, match="expected 8 values for libero_panda"):
        Normalizer.from_json(d)


def test_policy_configs_check_the_embodiment():
    cfg = get_policy_config("libero")
    assert cfg.embodiment == "libero_panda" and cfg.backbone.cameras == ("image", "wrist_image")
    with pytest.raises(ValueError, match="no dims relative to the state"):
        cfg.replace(action_mode="delta")
    with pytest.raises(ValueError, match="do not fit the embodiment galaxea_r1_lite"):
        get_policy_config("demo").replace(**{"head.action_dim": 7, "head.state_dim": 8})
    with pytest.raises(ValueError, match="do not fit the embodiment libero_panda"):
        cfg.replace(**{"head.action_dim": 14})


@pytest.mark.slow
def test_a_panda_checkpoint_trains_serves_and_answers_7d_actions(tmp_path):
    from atomvla_core.model.checkpoint import load_policy
    from atomvla_core.serve.protocol import pack, unpack
    from atomvla_core.serve.server import checkpoint_server
    from atomvla_core.train.sft import SFTConfig, train_sft

    eps = [panda_episode(T=16, seed=s, size=128) for s in range(2)]
    write_dataset(tmp_path / "ds", eps)
    episodes = list(read_dataset(tmp_path / "ds"))
    with pytest.raises(ValueError, match="episodes are for libero_panda, the policy config for galaxea_r1_lite"):
        train_sft(get_policy_config("demo"), episodes, tmp_path / "wrong", SFTConfig(steps=1, batch_size=2))
    train_sft(get_policy_config("libero"), episodes, tmp_path / "ck", SFTConfig(steps=2, batch_size=2))
    policy = load_policy(tmp_path / "ck")
    assert policy.normalizer.embodiment == "libero_panda"
    server = checkpoint_server(tmp_path / "ck", port=0)
    meta = server.metadata
    assert (meta["state_dim"], meta["action_dim"], meta["embodiment"]) == (8, 7, "libero_panda")
    assert meta["image_keys"] == ["observation/image", "observation/wrist_image"]
    req = {
        "observation/image": eps[0].images["image"][0],
        "observation/wrist_image": eps[0].images["wrist_image"][0],
        "observation/state": eps[0].state[0],
        "prompt": eps[0].instruction,
        "subtask": "pick up the ketchup",
    }
    reply = unpack(server.answer(pack(req)))
    actions = np.asarray(reply["actions"])
    assert actions.shape == (8, 7) and np.all(np.abs(actions[:, 6]) <= 1.0)
    bad = server.answer(pack({**req, "observation/state": np.zeros(14)}))
    assert isinstance(bad, str) and "takes 8 values" in bad

"""Training the world model on synthetic episodes: it learns the action effects, the reward ranks
the expert chunk above perturbed ones, and the checkpoint round-trips without pickle."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from atomvla_core.train.world_model import WorldModelTrainConfig, train_world_model
from atomvla_core.world_model import JointNormalization, LatentWorldModel, get_world_model_config
from atomvla_core.world_model.diagnostics import ranking_accuracy
from atomvla_core.world_model.synthetic import synthetic_episodes

pytestmark = pytest.mark.slow

# Chance is 0.5 (ties count half). Measured with this setup: 0.776 (seed 0); 0.822 and 0.740 with
# the data and training seeded 1 and 2. 128 held-out states x 8 perturbed chunks = 1024 pairs.
RANKING_BOUND = 0.65


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """Tiny tensors: intra-op threads only add synchronisation (and fight other processes)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("wm") / "wm"
    episodes = synthetic_episodes(48, seed=0, frames=30, cameras=("head",))
    cfg = WorldModelTrainConfig(steps=250, batch_size=64, lr=3e-3, warmup_steps=20, progress=False, seed=0)
    wm, final = train_world_model(get_world_model_config("tiny"), episodes, cfg, out)
    return wm, final, out, episodes


def test_learns_action_effects_and_ranks_the_expert_chunk_first(trained):
    wm, final, _, episodes = trained
    assert final["val_episodes"] == 7 and final["train_episodes"] == 41
    # the rollout's z_hat_{t+N} is much closer to J(O_{t+N}) than "nothing changes"
    assert final["val_l1_final"] < 0.8 * final["val_l1_copy_baseline"], final
    assert final["ranking_acc_latent"] >= RANKING_BOUND, final
    assert final["ranking_acc"] >= final["ranking_acc_latent"] and final["ranking_acc"] > 0.95
    # Control: the untrained predictor (= copy baseline) cannot tell chunks apart.
    untrained = LatentWorldModel(wm.config, wm.norm, encoder=wm.encoder).eval()
    lat = [wm.encoder.encode_episode(ep) for ep in episodes[:7]]
    assert ranking_accuracy(untrained, episodes[:7], lat, n_states=64)["ranking_acc_latent"] == 0.5


def test_checkpoint_round_trip_and_metrics(trained):
    wm, final, out, episodes = trained
    names = {p.name for p in out.iterdir()}
    assert {"config.json", "model.safetensors", "encoder.safetensors", "normalization.json", "metrics.jsonl"} <= names
    assert not any(n.endswith((".pt", ".pth", ".bin", ".pkl")) for n in names)
    doc = json.loads((out / "config.json").read_text())
    assert (
        doc["format"] == "atomvla-world-model"
        and doc["train"]["diagnostics"]["ranking_acc_latent"] == final["ranking_acc_latent"]
    )
    recs = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    steps = [r for r in recs if "loss" in r]
    assert len(steps) == 26 and {"l1_teacher_forcing", "l1_rollout", "grad_norm", "lr"} <= steps[0].keys()
    assert steps[-1]["l1_rollout"] < steps[0]["l1_rollout"]
    assert recs[-1]["final"] is True

    loaded = LatentWorldModel.load(out)
    ep = episodes[0]
    z = loaded.encoder.encode_episode(ep)
    assert torch.equal(z, wm.encoder.encode_episode(ep))  # the random tiny encoder travels with the predictor
    chunk = torch.as_tensor(ep.action_chunk(3, 10), dtype=torch.float32)[None]
    state = torch.as_tensor(ep.state[3], dtype=torch.float32)
    with torch.no_grad():
        assert torch.allclose(loaded.predict_end(z[3], state, chunk), wm.predict_end(z[3], state, chunk), atol=1e-6)

    (out / "stray.pt").write_bytes(b"\x80\x04")
    (out / "model.safetensors").rename(out / "model.moved")
    with pytest.raises(FileNotFoundError, match="pickle files are refused"):
        LatentWorldModel.load(out)
    (out / "model.moved").rename(out / "model.safetensors")
    (out / "stray.pt").unlink()


def test_normalisation_floors_joints_that_never_move():
    st = np.zeros((20, 14))
    st[:, 0] = np.linspace(-1, 1, 20)
    norm = JointNormalization.fit(st, st)
    assert norm.std[0] == pytest.approx(st[:, 0].std())
    assert np.all(norm.std[1:] > 0)  # 1 % of each joint's range, not 0


def test_an_interrupted_run_resumes_to_the_uninterrupted_weights(tmp_path, monkeypatch):
    import atomvla_core.train.world_model as wmt
    from safetensors.torch import load_file

    episodes = synthetic_episodes(6, seed=0, frames=12, cameras=("head",))
    cfg = WorldModelTrainConfig(
        steps=12, batch_size=8, warmup_steps=2, save_every=4, progress=False, seed=0, ranking_states=8
    )
    wm_cfg = get_world_model_config("tiny")
    train_world_model(wm_cfg, episodes, cfg, tmp_path / "straight")

    real, calls = wmt.world_model_losses, []

    def dies_at_step_9(*a, **kw):
        calls.append(1)
        if len(calls) == 10:
            raise KeyboardInterrupt  # killed during step 9 (the last checkpoint: step 8)
        return real(*a, **kw)

    monkeypatch.setattr(wmt, "world_model_losses", dies_at_step_9)
    with pytest.raises(KeyboardInterrupt):
        train_world_model(wm_cfg, episodes, cfg, tmp_path / "cut")
    monkeypatch.setattr(wmt, "world_model_losses", real)
    state = json.loads((tmp_path / "cut" / "train_state" / "trainer_state.json").read_text())
    assert state["step"] == 8
    with pytest.raises(FileNotFoundError, match="--save-every"):
        train_world_model(wm_cfg, episodes, cfg, tmp_path / "nothing", resume=True)
    train_world_model(wm_cfg, episodes, cfg, tmp_path / "cut", resume=True)
    a, b = load_file(tmp_path / "straight" / "model.safetensors"), load_file(tmp_path / "cut" / "model.safetensors")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    steps = [json.loads(ln).get("step") for ln in (tmp_path / "cut" / "metrics.jsonl").read_text().splitlines()]
    straight = [json.loads(ln).get("step") for ln in (tmp_path / "straight" / "metrics.jsonl").read_text().splitlines()]
    assert steps == straight

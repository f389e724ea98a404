"""The frozen V-JEPA2 encoder J and its per-episode latent cache."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from atomvla_core.world_model.config import get_world_model_config
from atomvla_core.world_model.encoder import LatentCache, LatentEncoder, episode_key
from atomvla_core.world_model.synthetic import synthetic_episodes

TINY = get_world_model_config("tiny").encoder


@pytest.fixture(scope="module")
def encoder() -> LatentEncoder:
    return LatentEncoder(TINY)


@pytest.fixture(scope="module")
def episode():
    return synthetic_episodes(1, seed=3, frames=12)[0]


def test_tokens_shape_and_layer_norm(encoder, episode):
    imgs = episode.images["head"][:5]  # 64 px
    z = encoder.encode_images(imgs)
    assert z.shape == (5, (64 // 16) ** 2, TINY.hidden_size)
    # layer-normalised per token (no affine): mean 0, variance 1 over the channels
    assert torch.allclose(z.mean(-1), torch.zeros(5, 16), atol=2e-3)
    assert torch.allclose(z.var(-1, unbiased=False), torch.ones(5, 16), atol=5e-3)
    # a larger image is resized to the crop first: same token grid
    big = np.repeat(np.repeat(imgs, 3, axis=1), 2, axis=2)  # 192 x 128
    assert encoder.encode_images(big).shape == z.shape


def test_single_frame_is_repeated_into_one_tubelet(encoder, episode):
    img = episode.images["head"][:2]
    x = encoder.preprocess(img)
    assert x.shape == (2, 2, 3, 64, 64) and torch.equal(x[:, 0], x[:, 1])
    with torch.no_grad():
        h = encoder.vjepa2(pixel_values_videos=x, skip_predictor=True).last_hidden_state
    ref = torch.nn.functional.layer_norm(h, (h.shape[-1],)).half().float()
    assert torch.equal(encoder.encode_images(img), ref)


def test_frozen_no_grad_and_stays_eval(encoder, episode):
    assert not any(p.requires_grad for p in encoder.parameters())
    encoder.train()
    assert not encoder.training and not encoder.vjepa2.training
    assert not encoder.encode_images(episode.images["head"][:1]).requires_grad


def test_different_images_give_different_latents(encoder, episode):
    z = encoder.encode_episode(episode)
    assert z.shape[0] == len(episode)
    assert (z[0] - z[-1]).abs().mean() > 0.05  # the arm moved between the first and last frame


def test_multi_camera_concatenates_tokens(episode):
    enc2 = LatentEncoder(dataclasses.replace(TINY, cameras=("head", "wrist_left")))
    z = enc2.encode_episode(episode)
    one = LatentEncoder(TINY)
    assert z.shape == (len(episode), 32, TINY.hidden_size)
    assert torch.equal(z[:, :16], one.encode_episode(episode))
    with pytest.raises(KeyError, match="missing \\['wrist_right'\\]"):
        LatentEncoder(dataclasses.replace(TINY, cameras=("wrist_right",))).encode_views(
            {"head": episode.images["head"]}
        )


def test_memory_and_file_cache(tmp_path, encoder, episode):
    cache = LatentCache(encoder, tmp_path)
    z1 = cache.get(episode)
    assert (cache.misses, cache.hits) == (1, 0)
    assert cache.get(episode) is z1 and cache.hits == 1
    files = list(tmp_path.rglob("*.npy"))
    assert len(files) == 1 and files[0].parent.name == encoder.fingerprint()
    # a fresh cache (new process) maps the file instead of encoding: identical values, file-backed
    fresh = LatentCache(LatentEncoder(TINY), tmp_path)
    z2 = fresh.get(episode)
    assert fresh.misses == 0 and fresh.hits == 1 and torch.equal(z1, z2)
    assert z2.dtype == torch.float16 and z2.untyped_storage().nbytes() == files[0].stat().st_size - _npy_header(
        files[0]
    )
    z2[0] += 1  # copy-on-write: the cache file is never changed by a consumer
    assert torch.equal(LatentCache(LatentEncoder(TINY), tmp_path).get(episode), z1)
    # a damaged entry is encoded again, not read (replaced, as writers do: truncating a file in
    # place under a live memory map would fault its readers)
    bad = files[0].with_name("bad.tmp")
    bad.write_bytes(b"not a numpy file")
    bad.replace(files[0])
    broken = LatentCache(LatentEncoder(TINY), tmp_path)
    assert torch.equal(broken.get(episode), z1) and broken.misses == 1
    # changed pixels -> another key; another encoder (seed) -> another fingerprint directory
    other = dataclasses.replace(episode, images={"head": episode.images["head"][::-1].copy()})
    assert episode_key(other, ("head",)) != episode_key(episode, ("head",))
    enc_b = LatentEncoder(dataclasses.replace(TINY, init_seed=1))
    assert enc_b.fingerprint() != encoder.fingerprint()
    LatentCache(enc_b, tmp_path).get(episode)
    assert len(list(tmp_path.rglob("*.npy"))) == 2


def _npy_header(path) -> int:
    import numpy as np

    with open(path, "rb") as f:
        np.lib.format.read_magic(f)
        np.lib.format.read_array_header_1_0(f)
        return f.tell()


def test_loads_from_a_local_pretrained_directory(tmp_path, encoder, episode):
    encoder.vjepa2.save_pretrained(tmp_path / "vjepa2", safe_serialization=True)
    loaded = LatentEncoder(dataclasses.replace(TINY, pretrained_dir=str(tmp_path / "vjepa2"), hidden_size=999))
    assert loaded.latent_dim == TINY.hidden_size  # architecture read from the directory, not the config
    img = episode.images["head"][:3]
    assert torch.equal(loaded.encode_images(img), encoder.encode_images(img))
    with pytest.raises(FileNotFoundError, match="no config.json"):
        LatentEncoder(dataclasses.replace(TINY, pretrained_dir=str(tmp_path / "missing")))

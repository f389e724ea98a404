"""The SFT frame cache (train/datasets.py): a dataset's decoded, resized frames are stored once,
keyed by its content, and a second load maps them instead of decoding the videos again."""

from __future__ import annotations

import numpy as np
import pytest

from atomvla_core.data.lerobot import write_dataset
from atomvla_core.train import datasets
from atomvla_core.train.datasets import cache_root, dataset_fingerprint, load_dataset_episodes
from atomvla_core.train.synthetic import synthetic_episodes


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("ATOMVLA_CACHE", str(tmp_path / "cache"))
    return cache_root()


def test_the_second_load_maps_the_cached_frames_instead_of_decoding(tmp_path, cache, monkeypatch):
    write_dataset(tmp_path / "ds", synthetic_episodes(3, length=9))
    cams = ("head", "wrist_left")
    first = load_dataset_episodes(tmp_path / "ds", cams, image_size=(24, 32), progress=False)
    assert len([p for p in cache.iterdir() if p.is_dir()]) == 1
    decoded = []
    real = datasets._resize_frames
    monkeypatch.setattr(datasets, "_resize_frames", lambda *a: decoded.append(1) or real(*a))
    second = load_dataset_episodes(tmp_path / "ds", cams, image_size=(24, 32), progress=False)
    assert not decoded, "the cached dataset was decoded again"
    assert [len(e) for e in second] == [len(e) for e in first] == [9, 9, 9]
    for a, b in zip(first, second, strict=True):
        assert isinstance(b.images["head"], np.memmap) or isinstance(b.images["head"].base, np.memmap)
        for c in cams:
            np.testing.assert_array_equal(a.images[c], b.images[c])
        np.testing.assert_array_equal(a.state, b.state)
        assert a.subtasks == b.subtasks and a.instruction == b.instruction
    # other cameras, another size, or bypassing it: decoded again (and a new cache entry)
    load_dataset_episodes(tmp_path / "ds", ("head",), image_size=(24, 32), progress=False)
    assert decoded and len([p for p in cache.iterdir() if p.is_dir()]) == 2
    n = len(decoded)
    load_dataset_episodes(tmp_path / "ds", cams, image_size=(24, 32), progress=False, cache=False)
    assert len(decoded) > n


def test_the_key_is_the_dataset_content(tmp_path, cache):
    write_dataset(tmp_path / "ds", synthetic_episodes(2, length=8))
    key = dataset_fingerprint(tmp_path / "ds")
    assert dataset_fingerprint(tmp_path / "ds") == key
    (tmp_path / "ds" / "meta" / "info.json").write_text((tmp_path / "ds" / "meta" / "info.json").read_text() + " ")
    assert dataset_fingerprint(tmp_path / "ds") != key


def test_a_broken_cache_is_rebuilt_and_an_unusable_folder_falls_back_to_memory(tmp_path, cache, monkeypatch):
    write_dataset(tmp_path / "ds", synthetic_episodes(2, length=8))
    first = load_dataset_episodes(tmp_path / "ds", ("head",), image_size=(24, 32), progress=False)
    (entry,) = [p for p in cache.iterdir() if p.is_dir()]
    (entry / "index.json").write_text("{}")  # no lengths: not a KeyError, a rebuild
    again = load_dataset_episodes(tmp_path / "ds", ("head",), image_size=(24, 32), progress=False)
    np.testing.assert_array_equal(first[1].images["head"], again[1].images["head"])
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("ATOMVLA_CACHE", str(blocker))
    with pytest.warns(UserWarning, match="frame cache .* unusable"):
        mem = load_dataset_episodes(tmp_path / "ds", ("head",), image_size=(24, 32), progress=False)
    np.testing.assert_array_equal(first[1].images["head"], mem[1].images["head"])


def test_the_cache_is_built_one_episode_at_a_time(tmp_path, cache, monkeypatch):
    """Memory of the first load: one decoded episode at a time, written into the memory map (not
    the whole dataset, then a concatenated copy of it)."""
    write_dataset(tmp_path / "ds", synthetic_episodes(3, length=9))
    live = []
    real = datasets._resize_frames

    def spy(frames, hw):
        out = real(frames, hw)
        live.append(out)
        return out

    monkeypatch.setattr(datasets, "_resize_frames", spy)
    concat = np.concatenate

    def no_frame_copies(arrays, *a, **k):
        if any(np.ndim(x) >= 3 for x in arrays):
            pytest.fail("concatenated the decoded frames")
        return concat(arrays, *a, **k)

    monkeypatch.setattr(np, "concatenate", no_frame_copies)
    eps = load_dataset_episodes(tmp_path / "ds", ("head",), image_size=(24, 32), progress=False)
    assert len(live) == 3 and all(
        isinstance(e.images["head"].base, np.memmap) or isinstance(e.images["head"], np.memmap) for e in eps
    )

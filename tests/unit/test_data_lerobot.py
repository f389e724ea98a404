"""LeRobot v3 export -> reader round trip, the v3 layout, and subtask sidecars."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from atomvla_core.data.export import export_dataset, load_subtasks
from atomvla_core.data.extract import ExtractionConfig, extract_episode
from atomvla_core.data.lerobot import DatasetError, read_dataset, write_dataset
from atomvla_core.data.synthetic import Defects, decode_frame_index, write_synthetic_episode
from atomvla_core.robot import JOINT_NAMES
from atomvla_core.subtasks.schema import Subtask

SMALL = dict(duration_s=2.0, camera_hz=30.0, joint_hz=200.0, image_size=(64, 48))
CODEC_TOLERANCE = 6.0  # mean |pixel difference| (0..255) allowed after h264 yuv420p crf 18


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    src = tmp_path_factory.mktemp("episodes")
    write_synthetic_episode(src / "ep_000.mcap", **SMALL, seed=1)
    write_synthetic_episode(src / "ep_001.mcap", **SMALL, seed=2, instruction="put the green cube into the bowl")
    write_synthetic_episode(src / "ep_002.mcap", **SMALL, seed=3, outcome="failure")
    write_synthetic_episode(src / "ep_003.mcap", **SMALL, defects=Defects(omit_topics=("/hdas/feedback_arm_left",)))
    T = len(extract_episode(src / "ep_000.mcap"))
    (src / "ep_000.subtasks.json").write_text(
        json.dumps(
            {
                "tasks": [
                    {"instruction": "Pick up red cube", "start_frame": 0, "end_frame": 11},
                    {"instruction": "Place red cube into bowl", "start_frame": 12, "end_frame": T - 1},
                ],
                "num_frames": T,
            }
        )
    )
    out = tmp_path_factory.mktemp("ds") / "dataset"
    report = export_dataset(src, out, progress=False)
    return src, out, report


def test_export_report(exported):
    src, out, report = exported
    assert report.exported == ["ep_000.mcap", "ep_001.mcap"]
    skipped = dict(report.skipped)
    assert "outcome=failure" in skipped["ep_002.mcap"] and "feedback_arm_left" in skipped["ep_003.mcap"]
    assert report.with_subtasks == 1
    assert any("ep_001.mcap: no subtask annotation" in n for n in report.notes)


def test_round_trip_equals_the_extracted_episodes(exported):
    src, out, _ = exported
    ds = read_dataset(out)
    assert len(ds) == 2 and ds.cameras == ["head", "wrist_left", "wrist_right"]
    for i, name in enumerate(["ep_000.mcap", "ep_001.mcap"]):
        ref = extract_episode(src / name)
        ep = ds[i]
        assert ep.instruction == ref.instruction and ep.success is True and ep.fps == 15.0
        np.testing.assert_array_equal(ep.state, ref.state)  # float32 both sides: exact
        np.testing.assert_array_equal(ep.action, ref.action)
        np.testing.assert_allclose(ep.timestamps, ref.timestamps, atol=1e-6)
        for cam in ds.cameras:
            assert ep.images[cam].shape == ref.images[cam].shape
            err = np.abs(ep.images[cam].astype(np.int16) - ref.images[cam]).mean()
            assert err < CODEC_TOLERANCE, (name, cam, err)
            # the same frames, in the same order (indices survive compression)
            got = [decode_frame_index(f) for f in ep.images[cam]]
            want = [decode_frame_index(f) for f in ref.images[cam]]
            assert got == want
    ep0 = ds[0]
    assert ep0.subtasks == [Subtask("Pick up red cube", 0, 11), Subtask("Place red cube into bowl", 12, len(ep0) - 1)]
    assert ep0.subtask_at(5) == "Pick up red cube" and ep0.subtask_index(len(ep0) - 1) == 1
    assert ds[1].subtasks == [] and ds[-1].instruction == "put the green cube into the bowl"


def test_v3_layout(exported):
    _, out, _ = exported
    info = json.loads((out / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 15 and info["total_episodes"] == 2
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    f = info["features"]
    assert f["observation.state"]["names"] == list(JOINT_NAMES) and f["action"]["shape"] == [14]
    assert f["observation.images.head"]["dtype"] == "video" and f["observation.images.head"]["shape"] == [48, 64, 3]
    assert f["observation.images.head"]["info"]["video.codec"] == "h264"
    for p in (
        "meta/stats.json",
        "meta/tasks.parquet",
        "meta/subtasks.parquet",
        "meta/episodes/chunk-000/file-000.parquet",
        "data/chunk-000/file-000.parquet",
        "videos/observation.images.wrist_right/chunk-000/file-000.mp4",
    ):
        assert (out / p).is_file(), p
    # several episodes per video file, placed back to back by from/to timestamps
    eps = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    key = "videos/observation.images.head"
    assert eps[0][f"{key}/file_index"] == eps[1][f"{key}/file_index"] == 0
    assert eps[0][f"{key}/from_timestamp"] == 0.0
    assert eps[1][f"{key}/from_timestamp"] == pytest.approx(eps[0]["length"] / 15.0)
    assert eps[1]["dataset_from_index"] == eps[0]["dataset_to_index"] == eps[0]["length"]
    data = pq.read_table(out / "data/chunk-000/file-000.parquet").to_pydict()
    assert data["index"] == list(range(info["total_frames"]))
    sub = data["subtask_index"][: eps[0]["length"]]
    assert sub[0] == sub[11] != sub[12] and set(data["subtask_index"][eps[0]["length"] :]) == {-1}
    tasks = pq.read_table(out / "meta/tasks.parquet").to_pydict()
    assert tasks["task"] == ["put the red cube into the bowl", "put the green cube into the bowl"] and tasks[
        "task_index"
    ] == [0, 1]
    stats = json.loads((out / "meta/stats.json").read_text())
    assert stats["observation.state"]["count"] == [info["total_frames"]] and len(stats["action"]["mean"]) == 14
    assert np.array(stats["observation.images.head"]["mean"]).shape == (3, 1, 1)


def test_reader_without_images_and_camera_subset(exported):
    _, out, _ = exported
    ds = read_dataset(out, load_images=False)
    assert ds[0].images == {} and ds[0].state.shape[1] == 14
    assert set(read_dataset(out, cameras=["head"])[1].images) == {"head"}
    with pytest.raises(DatasetError, match="no camera"):
        read_dataset(out, cameras=["top"])
    with pytest.raises(IndexError):
        ds[5]


def test_sidecar_rules(tmp_path):
    mcap = tmp_path / "e.mcap"
    assert load_subtasks(mcap, 30, 15.0) == ([], "no subtask annotation (exported without subtasks)")
    side = tmp_path / "e.subtasks.json"
    side.write_text(
        json.dumps(
            {
                "tasks": [
                    {"instruction": "Pick up cup", "start_frame": 0, "end_frame": 9},
                    {"instruction": "Place cup on plate", "start_frame": 12, "end_frame": 29},
                ]
            }
        )
    )
    subs, problem = load_subtasks(mcap, 30, 15.0)
    assert subs == [] and "rejected" in problem and "starts at 12" in problem
    # annotated at 30 Hz (60 frames), exported at 15 Hz: boundaries rescale
    side.write_text(
        json.dumps(
            {
                "fps": 30.0,
                "tasks": [
                    {"instruction": "Pick up cup", "start_frame": 0, "end_frame": 19},
                    {"instruction": "Place cup on plate", "start_frame": 20, "end_frame": 59},
                ],
            }
        )
    )
    subs, problem = load_subtasks(mcap, 30, 15.0)
    assert problem is None and subs == [Subtask("Pick up cup", 0, 9), Subtask("Place cup on plate", 10, 29)]
    side.write_text("{not json")
    assert "unreadable" in load_subtasks(mcap, 30, 15.0)[1]


def test_write_dataset_refuses_to_overwrite_and_odd_sizes(tmp_path, exported):
    src, out, _ = exported
    with pytest.raises(DatasetError, match="not empty"):
        export_dataset(src, out, progress=False)
    ep = extract_episode(src / "ep_000.mcap", ExtractionConfig(image_size=(63, 48), cameras=("head",)))
    with pytest.raises(DatasetError, match="odd side"):
        write_dataset(tmp_path / "odd", [ep])
    with pytest.raises(DatasetError, match="no meta/info.json"):
        read_dataset(tmp_path)


def test_lazy_frames_decode_the_same_pixels_one_at_a_time_in_any_order(exported):
    _, out, _ = exported
    eager, lazy = read_dataset(out), read_dataset(out, load_images="lazy")
    rng = np.random.default_rng(0)
    for i in range(len(eager)):  # episode 1 starts mid-file: its from_timestamp offset is exercised
        for cam in eager.cameras:
            want, frames = eager[i].images[cam], lazy[i].images[cam]
            assert frames.shape == want.shape and len(frames) == len(want)
            for t in rng.permutation(len(want)):  # random access, like a shuffled sampler
                np.testing.assert_array_equal(frames[t], want[t])
            np.testing.assert_array_equal(frames[-1], want[-1])
            with pytest.raises(IndexError):
                frames[len(want)]
    small = read_dataset(out, cameras=["head"], load_images="lazy", size=(24, 32))[0].images["head"]
    assert small[3].shape == (24, 32, 3) and small.shape == (len(small), 24, 32, 3)


def test_lazy_frames_decode_in_dataloader_workers(exported):
    """--stream: spawned DataLoader workers (as SFT starts them: a fork of a process with ffmpeg
    threads can deadlock) open their own containers and return the eager samples."""
    import torch

    from atomvla_core.train.samples import EpisodeSampleDataset

    _, out, _ = exported
    eager = EpisodeSampleDataset(list(read_dataset(out, cameras=["head"])), 4, ["head"])
    lazy = EpisodeSampleDataset(list(read_dataset(out, cameras=["head"], load_images="lazy")), 4, ["head"])
    idx = list(np.random.default_rng(1).permutation(len(eager))[:12])
    loader = torch.utils.data.DataLoader(
        torch.utils.data.Subset(lazy, idx), batch_size=None, num_workers=2, prefetch_factor=2,
        multiprocessing_context="spawn",
    )  # fmt: skip
    for i, sample in zip(idx, loader, strict=True):
        np.testing.assert_array_equal(sample.images["head"], eager[i].images["head"])
        np.testing.assert_array_equal(sample.state, eager[i].state)

"""MCAP episode files: rosbag2-compatible content, crash-bounded chunks, damaged-file reading, recovery."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from atomvla_core.data import cdr
from atomvla_core.data.bag_tools import bag_info, recover_bag
from atomvla_core.data.mcap_reader import BagError, BagReader, TruncatedBagWarning
from atomvla_core.data.mcap_writer import ChunkPolicy, EpisodeMetadata, McapEpisodeWriter
from atomvla_core.data.qos import VENDOR_QOS, parse_qos_profiles
from atomvla_core.data.recording_topics import recording_topics
from atomvla_core.data.synthetic import write_synthetic_episode

NS = 1_000_000_000


@pytest.fixture(scope="module")
def episode(tmp_path_factory) -> Path:
    return write_synthetic_episode(
        tmp_path_factory.mktemp("mcap") / "ep.mcap", duration_s=2.0, camera_hz=30, joint_hz=200
    ).path


def _rosbags_view(path: Path) -> dict[str, tuple[str, int, list]]:
    from rosbags.highlevel import AnyReader

    out = {}
    with AnyReader([path]) as reader:
        for c in reader.connections:
            out[c.topic] = (c.msgtype, c.msgcount, c.ext.offered_qos_profiles)
        n = 0
        for con, _t, raw in reader.messages():
            reader.deserialize(raw, con.msgtype)  # every message decodes with rosbags' own CDR reader
            n += 1
    return out, n


def test_file_reads_the_same_in_rosbags(episode):
    ours = BagReader(episode)
    assert ours.indexed and ours.damage is None and ours.profile == "ros2"
    counts = {ch.topic: ours.message_counts[cid] for cid, ch in ours.channels.items()}
    theirs, n = _rosbags_view(episode)
    assert {t: (v[0], v[1]) for t, v in theirs.items()} == {
        ch.topic: (ch.type_name, counts[ch.topic]) for ch in ours.channels.values()
    }
    assert n == sum(counts.values()) > 1000
    assert {t.topic for t in recording_topics()} == set(theirs)
    for topic, (_type, _n, qos) in theirs.items():
        assert qos, f"{topic}: rosbags found no offered_qos_profiles"
    cam = theirs["/hdas/camera_head/left_raw/image_raw_color/compressed"][2][0]
    assert (cam.reliability.name, cam.durability.name, cam.depth) == ("BEST_EFFORT", "VOLATILE", 1)


def test_rosbag2_record_and_episode_metadata(episode):
    r = BagReader(episode)
    rec = r.metadata("rosbag2")
    assert rec is not None and rec["ROS_DISTRO"] == "jazzy"
    meta = yaml.safe_load(rec["serialized_metadata"])
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["relative_file_paths"] == [episode.name]
    per_topic = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    counts = {ch.topic: r.message_counts[cid] for cid, ch in r.channels.items()}
    assert per_topic == counts and meta["message_count"] == sum(counts.values())
    for t in meta["topics_with_message_count"]:
        tm = t["topic_metadata"]
        assert tm["serialization_format"] == "cdr" and tm["type_description_hash"].startswith("RIHS01_")
        assert isinstance(tm["offered_qos_profiles"], list) and tm["offered_qos_profiles"][0]["history"] == "keep_last"
    for ch in r.channels.values():  # the channel copy is the YAML string rosbag2 writes
        assert parse_qos_profiles(ch.metadata["offered_qos_profiles"])[0].reliability in ("best_effort", "reliable")
        assert ch.metadata["topic_type_hash"].startswith("RIHS01_")
    ep = r.metadata("atomvla")
    assert ep["instruction"] == "put the red cube into the bowl" and ep["outcome"] == "success"
    assert meta["custom_data"]["instruction"] == ep["instruction"]


def _chunk_spans(path: Path) -> list[float]:
    return [(c.end_ns - c.start_ns) / NS for c in BagReader(path).chunks]


def test_time_limit_bounds_every_chunk(tmp_path):
    """Slow streams: bytes alone would make multi-second chunks; the time limit closes them."""
    p = tmp_path / "slow.mcap"
    with McapEpisodeWriter(p, chunking=ChunkPolicy(chunk_bytes=64 * 1024 * 1024, max_chunk_duration_s=0.25)) as w:
        w.add_topic("/hdas/feedback_arm_left", "sensor_msgs/msg/JointState", VENDOR_QOS)
        for i in range(1000):  # 5 s at 200 Hz, ~100 kB total
            t = NS + i * 5_000_000
            w.write("/hdas/feedback_arm_left", cdr.encode_joint_state(t, np.zeros(6)), t)
    spans = _chunk_spans(p)
    assert len(spans) >= 19 and max(spans) < 0.25
    # A stream that stops: flush_if_stale writes the open chunk without a new message.
    q = tmp_path / "idle.mcap"
    w = McapEpisodeWriter(q, chunking=ChunkPolicy(max_chunk_duration_s=0.5))
    w.add_topic("/x", "std_msgs/msg/String")
    w.write("/x", cdr.encode_string("a"), NS)
    assert not w.flush_if_stale(NS + 100_000_000)
    size = q.stat().st_size
    assert w.flush_if_stale(NS + 600_000_000) and q.stat().st_size > size
    w.close()


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.integers(-150, 150), min_size=20, max_size=200))
def test_time_limit_holds_when_log_times_arrive_out_of_order(tmp_path, jitter_ms):
    """Receive stamps of callbacks that ran late are not in order across topics: a message earlier
    than the chunk's first must not stretch the chunk past the limit either (the recorder's
    SIGKILL loss bound is one chunk)."""
    p = tmp_path / "jitter.mcap"
    p.unlink(missing_ok=True)
    times = [NS + i * 20_000_000 + j * 1_000_000 for i, j in enumerate(jitter_ms)]  # 50 Hz +- 150 ms
    with McapEpisodeWriter(p, chunking=ChunkPolicy(chunk_bytes=64 * 1024 * 1024, max_chunk_duration_s=0.3)) as w:
        w.add_topic("/x", "std_msgs/msg/String")
        for t in times:
            w.write("/x", cdr.encode_string("a"), t)
    spans = _chunk_spans(p)
    assert max(spans) < 0.3
    assert len(spans) >= (max(times) - min(times)) / NS / 0.3  # the case was exercised: several chunks
    assert sum(1 for _ in BagReader(p).iter_messages()) == len(times)  # nothing dropped


def test_byte_limit_bounds_chunks_and_data_reaches_the_os_per_chunk(tmp_path):
    p = tmp_path / "big.mcap"
    w = McapEpisodeWriter(p, chunking=ChunkPolicy(chunk_bytes=256 * 1024, max_chunk_duration_s=10.0))
    w.add_topic("/cam", "sensor_msgs/msg/CompressedImage")
    jpeg = b"\xff\xd8" + bytes(60_000) + b"\xff\xd9"
    sizes = []
    for i in range(40):
        w.write("/cam", cdr.encode_compressed_image(i, jpeg), NS + i * 33_000_000)
        sizes.append(p.stat().st_size)
    # without close(): the file already holds every finished chunk (unbuffered sink)
    grew = [i for i in range(1, 40) if sizes[i] > sizes[i - 1]]
    assert len(grew) >= 8
    w.close()
    r = BagReader(p)
    assert all(c.length < 256 * 1024 + 70_000 for c in r.chunks)


def test_truncated_file_reads_every_complete_chunk_with_a_warning(episode, tmp_path):
    data = episode.read_bytes()
    full = BagReader(episode)
    cut = full.chunks[3].offset + full.chunks[3].length // 2  # inside the 4th chunk
    t = tmp_path / "cut.mcap"
    t.write_bytes(data[:cut])
    with pytest.warns(TruncatedBagWarning, match="3 complete chunk"):
        r = BagReader(t)
    assert not r.indexed and r.damage.truncated and len(r.chunks) == 3
    assert r.damage.lost_chunk_time_ns == (full.chunks[3].start_ns, full.chunks[3].end_ns)
    got = sum(1 for _ in r.iter_messages())
    expected = sum(1 for m in full.iter_messages(end_ns=full.chunks[3].start_ns))
    assert got == expected > 0
    assert r.metadata("atomvla")["outcome"] == "in_progress"  # written at start, before any chunk


def test_recover_writes_a_valid_file_and_reports_the_loss(episode, tmp_path):
    full = BagReader(episode)
    total = sum(full.message_counts.values())
    t = tmp_path / "killed.mcap"
    t.write_bytes(episode.read_bytes()[: full.chunks[-2].offset + 40])
    rep = recover_bag(t)
    assert rep.output == tmp_path / "killed.recovered.mcap"
    assert rep.lost_time_s is not None and rep.lost_time_s <= 0.5
    # everything except the interrupted chunk and the one after it
    lost_max = sum(1 for m in full.iter_messages(start_ns=full.chunks[-2].start_ns))
    assert rep.total_messages == total - lost_max
    r = BagReader(rep.output)
    assert r.indexed and r.damage is None
    assert r.metadata("atomvla")["recovered"] == "true" and r.metadata("atomvla")["outcome"] == "unknown"
    theirs, n = _rosbags_view(rep.output)
    assert n == rep.total_messages and all(v[2] for v in theirs.values())
    assert any("lost" in line for line in rep.lines())
    with pytest.raises(BagError, match="exists"):
        recover_bag(t)


def test_corrupt_chunk_is_skipped_and_reported(episode, tmp_path):
    full = BagReader(episode)
    data = bytearray(episode.read_bytes())
    c = full.chunks[2]
    data[c.offset + c.length - 100] ^= 0xFF  # flip a byte inside the chunk's records: CRC mismatch
    p = tmp_path / "flipped.mcap"
    p.write_bytes(bytes(data))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = BagReader(p)
        n = sum(1 for _ in r.iter_messages())
    assert any("CRC" in str(w.message) for w in caught)
    assert r.damage is not None and len(r.damage.corrupt_chunks) == 1
    in_chunk = sum(1 for m in full.iter_messages() if c.start_ns <= m.log_time_ns <= c.end_ns)
    assert n >= sum(full.message_counts.values()) - in_chunk


def test_corrupt_first_chunk_of_a_truncated_file_costs_only_that_chunk(episode, tmp_path):
    """Schemas/channels are also written outside chunks, so later chunks stay decodable."""
    full = BagReader(episode)
    data = bytearray(episode.read_bytes()[: full.chunks[-1].offset])  # no summary: sequential read
    c = full.chunks[0]
    data[c.offset + c.length - 50] ^= 0xFF
    p = tmp_path / "first.mcap"
    p.write_bytes(bytes(data))
    with pytest.warns(TruncatedBagWarning):
        r = BagReader(p)
    got = sum(1 for _ in r.iter_messages())
    want = sum(1 for m in full.iter_messages() if c.end_ns < m.log_time_ns < full.chunks[-1].start_ns)
    assert len(r.damage.corrupt_chunks) == 1 and r.damage.unknown_channel_messages == 0
    assert got == want > 0
    assert len(r.topics()) == 12


def test_not_an_mcap_file(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(b"PK\x03\x04 definitely a zip")
    with pytest.raises(BagError, match="not an MCAP file"):
        BagReader(p)
    with pytest.raises(BagError, match="no such file"):
        BagReader(tmp_path / "missing.mcap")


def test_bag_info_counts_rates_and_metadata(episode):
    info = bag_info(episode)
    assert info.indexed and info.has_rosbag2_record and info.channels_with_qos == len(info.topics) == 12
    by = {t.topic: t for t in info.topics}
    assert by["/hdas/feedback_arm_left"].count == 400 and by["/hdas/feedback_arm_left"].rate_hz == pytest.approx(
        200, rel=0.01
    )
    assert by["/hdas/camera_head/left_raw/image_raw_color/compressed"].rate_hz == pytest.approx(30, rel=0.05)
    assert info.metadata["atomvla"]["outcome"] == "success" and 1.9 < info.duration_s < 2.1


def test_writer_refuses_unknown_topics_and_bad_names(tmp_path):
    with pytest.raises(ValueError, match=".mcap"):
        McapEpisodeWriter(tmp_path / "ep.bag")
    w = McapEpisodeWriter(tmp_path / "ep.mcap", EpisodeMetadata(instruction="x"))
    with pytest.raises(KeyError, match="add_topic"):
        w.write("/nope", b"\x00\x01\x00\x00", 1)
    w.add_topic("/s", "std_msgs/msg/String")
    w.write_message("/s", {"data": "generic encoder"}, NS)  # mcap_ros2 encoder path
    w.close(outcome="failure", operator_notes="dropped the cube")
    r = BagReader(w.path)
    m = next(r.iter_messages())
    assert r.decode(m) == "generic encoder"
    assert r.metadata("atomvla")["operator_notes"] == "dropped the cube"

"""Replay schedule of `atomvla bag play` (ROS-free): order, due times, rate, topic filter, loop, /clock."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from atomvla_core.data import cdr
from atomvla_core.data.mcap_reader import BagReader
from atomvla_core.data.mcap_writer import ChunkPolicy, McapEpisodeWriter
from atomvla_core.data.qos import QosProfile
from atomvla_core.eval.errors import EvalInputError
from atomvla_core.eval.playback import PlaybackConfig, PlaybackSchedule, with_clock

NS = 1_000_000_000
T0 = 1_700_000_000 * NS


@pytest.fixture
def bag(tmp_path: Path) -> tuple[Path, np.ndarray, list[str]]:
    """60 messages on two topics, irregular spacing, written so that chunks overlap in time
    (the 'late' topic is written one chunk behind), i.e. file order != log-time order."""
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.002, 0.05, 60))
    t -= t[0]
    topics = ["/a" if i % 3 else "/b" for i in range(60)]
    path = tmp_path / "p.mcap"
    order = sorted(range(60), key=lambda i: t[i] + (0.3 if topics[i] == "/b" else 0.0))
    with McapEpisodeWriter(path, chunking=ChunkPolicy(chunk_bytes=1024, max_chunk_duration_s=0.2)) as w:
        w.add_topic("/a", "sensor_msgs/msg/JointState", QosProfile(depth=50))
        w.add_topic("/b", "std_msgs/msg/String", QosProfile(reliability="best_effort", depth=1))
        for i in order:
            ns = T0 + int(t[i] * NS)
            w.write(
                topics[i],
                cdr.encode_joint_state(ns, [float(i)]) if topics[i] == "/a" else cdr.encode_string(str(i)),
                ns,
            )
    return path, t, topics


def _index(item) -> int:
    return (
        int(cdr.decode_joint_state(item.data).position[0]) if item.topic == "/a" else int(cdr.decode_string(item.data))
    )


def test_every_message_in_log_time_order_at_its_recorded_offset(bag):
    path, t, topics = bag
    raw = [m.log_time_ns for m in BagReader(path).iter_messages()]
    assert raw != sorted(raw)  # the file itself is not in log-time order
    items = list(PlaybackSchedule(path, PlaybackConfig(window_s=0.25)))
    assert [_index(i) for i in items] == list(range(60))
    np.testing.assert_allclose([i.due_s for i in items], t, atol=1e-9)
    assert [i.topic for i in items] == topics
    assert {i.loop for i in items} == {0}


def test_rate_offset_and_topic_filter(bag):
    path, t, topics = bag
    fast = list(PlaybackSchedule(path, PlaybackConfig(rate=2.0)))
    np.testing.assert_allclose([i.due_s for i in fast], t / 2.0, atol=1e-9)
    only_b = list(PlaybackSchedule(path, PlaybackConfig(topics=("/b",))))
    assert [_index(i) for i in only_b] == [k for k in range(60) if topics[k] == "/b"]
    late = list(PlaybackSchedule(path, PlaybackConfig(start_offset_s=0.5)))
    keep = t >= 0.5 - 1e-9
    assert [_index(i) for i in late] == list(np.flatnonzero(keep))
    np.testing.assert_allclose([i.due_s for i in late], t[keep] - 0.5, atol=1e-6)
    with pytest.raises(EvalInputError, match="/nope"):
        PlaybackSchedule(path, PlaybackConfig(topics=("/nope",)))
    with pytest.raises(EvalInputError, match="rate"):
        PlaybackConfig(rate=0.0)


def test_loop_repeats_with_the_bag_period(bag):
    path, t, _ = bag
    sched = PlaybackSchedule(path, PlaybackConfig(loop=True, rate=4.0))
    items = list(itertools.islice(sched, 150))
    period = (t[-1] - t[0]) / 4.0
    assert sched.loop_period_s == pytest.approx(period, abs=1e-6)
    assert [i.loop for i in items] == [0] * 60 + [1] * 60 + [2] * 30
    np.testing.assert_allclose([i.due_s for i in items[60:120]], t / 4.0 + period, atol=1e-6)
    assert sched.bag_time_at(period + 0.01) == sched.bag_time_at(0.01)  # the clock restarts with the loop


def test_clock_ticks_are_interleaved_and_carry_bag_time(bag):
    path, t, _ = bag
    sched = PlaybackSchedule(path, PlaybackConfig(rate=2.0))
    seq = list(with_clock(sched, hz=50.0))
    dues = [d for d, _ in seq]
    assert dues == sorted(dues)
    ticks = [d for d, it in seq if it is None]
    assert len([it for _, it in seq if it is not None]) == 60
    np.testing.assert_allclose(np.diff(ticks), 0.02, atol=1e-9)
    assert ticks[-1] >= t[-1] / 2.0  # the last tick covers the end of the bag
    # bag time advances at `rate` x wall time from the first message's log time
    assert sched.bag_time_at(0.0) == T0
    assert sched.bag_time_at(0.1) == T0 + int(0.2 * NS)
    assert sched.bag_time_at(1e6) == sched.end_ns  # clamped at the end (no loop)


def test_damaged_bag_plays_its_readable_part(bag, tmp_path):
    path, t, _ = bag
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    sched = PlaybackSchedule(cut)
    assert sched.damage and "interrupted" in sched.damage
    items = list(sched)
    assert 0 < len(items) < 60
    idx = [_index(i) for i in items]
    assert idx == sorted(idx)
    (tmp_path / "junk.mcap").write_bytes(b"\x00" * 100)
    with pytest.raises(EvalInputError, match="not an MCAP"):
        PlaybackSchedule(tmp_path / "junk.mcap")

"""The recorder's core (no ROS): episodes, bounded queue with counted drops, latched replay, status."""

from __future__ import annotations

import threading

import pytest

from atomvla_core.data import cdr
from atomvla_core.data.mcap_reader import BagReader
from atomvla_core.data.mcap_writer import EpisodeMetadata
from atomvla_core.data.recorder import EpisodeRecorder, RecorderConfig
from atomvla_core.data.recording_topics import INSTRUCTION, feedback_arm, recording_topics

NS = 1_000_000_000


class FakeClock:
    def __init__(self) -> None:
        self.t = 10 * NS

    def __call__(self) -> int:
        return self.t


@pytest.fixture
def rec(tmp_path):
    clock = FakeClock()
    r = EpisodeRecorder(RecorderConfig(tmp_path / "eps", queue_size=64), recording_topics(), clock_ns=clock)
    r.clock = clock  # type: ignore[attr-defined]
    yield r
    r.close()


def _js(i: int) -> bytes:
    return cdr.encode_joint_state(NS + i, [float(i)] * 6)


def test_episode_files_counts_and_latched_instruction(rec):
    rec.on_message(INSTRUCTION, cdr.encode_string("stack the cups"), NS)  # before start: latched
    ok, msg = rec.start(EpisodeMetadata(operator="ana"))
    assert ok and "recording" in msg and rec.recording
    assert not rec.start(EpisodeMetadata())[0]  # already recording
    for i in range(30):
        rec.on_message(feedback_arm("left"), _js(i), NS + i * 1000, NS + i * 1000, seq=i + 1)
    ok, msg = rec.stop("success", operator_notes="clean run")
    assert ok and "31 messages" in msg and not rec.recording
    path = sorted((rec.config.out_dir).glob("*.mcap"))[0]
    r = BagReader(path)
    counts = {ch.topic: r.message_counts.get(cid, 0) for cid, ch in r.channels.items()}
    assert counts[feedback_arm("left")] == 30 and counts[INSTRUCTION] == 1
    meta = r.metadata("atomvla")
    assert (
        meta["instruction"] == "stack the cups"
        and meta["outcome"] == "success"
        and meta["operator_notes"] == "clean run"
    )
    assert meta["operator"] == "ana"
    assert not rec.stop("success")[0] and not rec.discard()[0]  # nothing to stop


def test_full_queue_drops_are_counted_never_blocking(tmp_path):
    gate = threading.Event()
    r = EpisodeRecorder(RecorderConfig(tmp_path, queue_size=8), recording_topics())
    r.start(EpisodeMetadata(instruction="x"))
    # block the writer thread so the queue fills up
    real_write = r._writer.write  # type: ignore[union-attr]

    def slow_write(*a, **k):
        gate.wait(5)
        return real_write(*a, **k)

    r._writer.write = slow_write  # type: ignore[union-attr,method-assign]
    for i in range(50):
        r.on_message(feedback_arm("right"), _js(i), NS + i)
    c = r.counters[feedback_arm("right")]
    assert c.drops >= 50 - 8 - 1 and c.episode + c.drops == 50
    assert r.status().drops == c.drops
    gate.set()
    ok, _ = r.stop("failure")
    assert ok
    r.close()
    written = BagReader(next(tmp_path.glob("*.mcap"))).message_counts
    assert sum(written.values()) == c.episode


def test_sequence_gaps_discard_and_status(rec):
    rec.start(EpisodeMetadata(instruction="x"))
    for seq in (1, 2, 5, 6, 10):  # 2 + 3 missing at the publisher
        rec.on_message(feedback_arm("left"), _js(seq), NS + seq, seq=seq)
    st = rec.status()
    assert st.state == "recording" and st.topics[feedback_arm("left")].seq_gaps == 5
    rec.clock.t += 2 * NS
    assert rec.status().elapsed_s == pytest.approx(2.0)
    ok, msg = rec.discard()
    assert ok and "discarded" in msg and not list(rec.config.out_dir.glob("*.mcap"))


def test_rates_follow_the_injected_clock(rec):
    rec.status()
    for i in range(100):
        rec.on_message(feedback_arm("left"), _js(i), NS)
    rec.clock.t += NS // 2
    assert rec.status().topics[feedback_arm("left")].rate_hz == pytest.approx(200.0)


def test_close_saves_an_open_episode_as_unknown(tmp_path):
    r = EpisodeRecorder(RecorderConfig(tmp_path), recording_topics())
    r.start(EpisodeMetadata(instruction="x"))
    r.on_message(feedback_arm("left"), _js(0), NS)
    r.close()
    meta = BagReader(next(tmp_path.glob("*.mcap"))).metadata("atomvla")
    assert meta["outcome"] == "unknown"


def test_unwritable_output_is_reported_not_raised(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    r = EpisodeRecorder(RecorderConfig(blocker / "sub"), recording_topics())
    ok, msg = r.start(EpisodeMetadata(instruction="x"))
    assert not ok and "cannot start an episode" in msg and r.status().state == "error"
    r.close()

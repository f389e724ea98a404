"""Invariants: CDR round trips against rclpy, QoS YAML round trips, and a cut anywhere in a file
loses at most the chunk being written."""

from __future__ import annotations

from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from atomvla_core.data import cdr
from atomvla_core.data.bag_tools import recover_bag
from atomvla_core.data.mcap_reader import BagReader
from atomvla_core.data.mcap_writer import ChunkPolicy
from atomvla_core.data.qos import Duration, QosProfile, dump_qos_profiles, parse_qos_profiles
from atomvla_core.data.synthetic import write_synthetic_episode

names = st.lists(st.text(st.characters(codec="utf-8", exclude_characters="\x00"), max_size=12), max_size=4)
floats = st.lists(st.floats(allow_nan=False, width=64), max_size=8)


@settings(max_examples=60, deadline=None)
@given(
    stamp=st.integers(0, 2**31 * 10**9 - 1),
    frame=st.text(st.characters(codec="utf-8", exclude_characters="\x00"), max_size=10),
    name=names,
    pos=floats,
    vel=floats,
    eff=floats,
)
def test_joint_state_matches_rclpy(stamp, frame, name, pos, vel, eff):
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState

    data = cdr.encode_joint_state(stamp, pos, vel, eff, name, frame)
    m = deserialize_message(data, JointState)
    assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == stamp
    assert (m.header.frame_id, list(m.name), list(m.position), list(m.velocity), list(m.effort)) == (
        frame,
        name,
        pos,
        vel,
        eff,
    )
    back = cdr.decode_joint_state(serialize_message(m))
    assert back.stamp_ns == stamp and back.name == name and back.frame_id == frame
    assert list(back.position) == pos and list(back.velocity) == vel and list(back.effort) == eff


durations = st.builds(Duration, st.integers(0, 2**33), st.integers(0, 999_999_999))


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.builds(
            QosProfile,
            reliability=st.sampled_from(["reliable", "best_effort", "system_default"]),
            history=st.sampled_from(["keep_last", "keep_all", "unknown"]),
            depth=st.integers(0, 1000),
            durability=st.sampled_from(["volatile", "transient_local"]),
            deadline=durations,
            lifespan=durations,
            liveliness=st.sampled_from(["automatic", "manual_by_topic"]),
            liveliness_lease_duration=durations,
            avoid_ros_namespace_conventions=st.booleans(),
        ),
        max_size=3,
    )
)
def test_qos_yaml_round_trip(profiles):
    text = dump_qos_profiles(profiles)
    assert parse_qos_profiles(text) == profiles
    if profiles:  # rosbags reads the same string (its own parser)
        from rosbags.rosbag2.metadata import parse_qos

        q = parse_qos(text)
        assert [x.depth for x in q] == [p.depth for p in profiles]


_FILE: list[Path] = []


def _episode(tmp: Path) -> Path:
    if not _FILE:
        _FILE.append(
            write_synthetic_episode(
                tmp / "p.mcap",
                duration_s=2.0,
                camera_hz=30,
                joint_hz=200,
                image_size=(32, 24),
                chunking=ChunkPolicy(chunk_bytes=32 * 1024, max_chunk_duration_s=0.2),
            ).path
        )
    return _FILE[0]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(frac=st.floats(0.02, 1.0))
def test_cut_anywhere_loses_at_most_the_open_chunk(tmp_path_factory, frac):
    src = _episode(tmp_path_factory.mktemp("prop"))
    full = BagReader(src)
    msgs = list(full.iter_messages())
    data = src.read_bytes()
    cut = max(40, int(len(data) * frac))
    out = tmp_path_factory.mktemp("cut")
    p = out / "cut.mcap"
    p.write_bytes(data[:cut])
    rep = recover_bag(p, out / "fixed.mcap")
    complete = [c for c in full.chunks if c.offset + c.length <= cut]
    expected = sum(1 for m in msgs if any(c.start_ns <= m.log_time_ns <= c.end_ns for c in complete))
    assert rep.total_messages == expected
    # every chunk the cut left whole is kept, and each chunk spans < 0.2 s: a crash loses at most
    # the chunk being written (plus nothing that was already on disk)
    assert all((c.end_ns - c.start_ns) / 1e9 < 0.2 for c in full.chunks)
    assert len(rep.messages_recovered) == 0 or rep.chunks_recovered == len(complete)
    r = BagReader(rep.output)
    assert r.indexed and sum(r.message_counts.values()) == rep.total_messages

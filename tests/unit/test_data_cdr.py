"""CDR codecs and ros2msg schemas agree with rclpy / the installed ROS, without rclpy in core."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import CompressedImage, JointState
from std_msgs.msg import Bool, String

from atomvla_core.data import cdr
from atomvla_core.data.message_definitions import BUNDLED_TYPES, DELIMITER, build_definition, get_definition, share_dirs


def test_joint_state_round_trips_both_ways_with_rclpy():
    data = cdr.encode_joint_state(12_000_000_345, [1.0, -2.5, 3.25], velocity=[4.0], name=["a", "bcd"], frame_id="base")
    m = deserialize_message(data, JointState)
    assert (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id) == (12, 345, "base")
    assert (
        list(m.name) == ["a", "bcd"]
        and list(m.position) == [1.0, -2.5, 3.25]
        and list(m.velocity) == [4.0]
        and list(m.effort) == []
    )

    ref = JointState()
    ref.header.stamp.sec, ref.header.stamp.nanosec = 7, 999_999_999
    ref.header.frame_id = "xyz"
    ref.position = [0.5] * 6
    ref.effort = [1.0, 2.0]
    js = cdr.decode_joint_state(serialize_message(ref))
    assert js.stamp_ns == 7_999_999_999 and js.frame_id == "xyz" and js.name == []
    np.testing.assert_array_equal(js.position, [0.5] * 6)
    np.testing.assert_array_equal(js.effort, [1.0, 2.0])
    assert len(js.velocity) == 0


def test_compressed_image_string_bool_round_trip_with_rclpy():
    jpeg = bytes(range(256)) * 3
    m = deserialize_message(cdr.encode_compressed_image(5_000_000_001, jpeg, "jpeg", "cam"), CompressedImage)
    assert m.header.stamp.nanosec == 1 and m.format == "jpeg" and bytes(m.data) == jpeg and m.header.frame_id == "cam"
    ref = CompressedImage(format="rgb8; jpeg compressed bgr8", data=jpeg)
    ci = cdr.decode_compressed_image(serialize_message(ref))
    assert ci.format == ref.format and bytes(ci.data) == jpeg
    assert deserialize_message(cdr.encode_string("héllo"), String).data == "héllo"
    assert cdr.decode_string(serialize_message(String(data="put the cube"))) == "put the cube"
    assert deserialize_message(cdr.encode_bool(True), Bool).data is True
    assert cdr.decode_bool(serialize_message(Bool(data=False))) is False


def test_truncated_and_foreign_bytes_raise_cdr_error():
    data = cdr.encode_joint_state(1, [1.0] * 6)
    with pytest.raises(cdr.CdrError):
        cdr.decode_joint_state(data[:-8])
    with pytest.raises(cdr.CdrError):
        cdr.decode_joint_state(b"\x01\x00\x00\x00" + data[4:])  # big-endian / other encapsulation
    with pytest.raises(cdr.CdrError):
        cdr.decode_compressed_image(cdr.encode_compressed_image(1, b"x" * 100)[:-50])


def test_bundled_schemas_equal_what_the_installed_ros_gives():
    assert share_dirs(), "the venv has no share/ dir with ROS .msg files"
    for t in BUNDLED_TYPES:
        bundled = get_definition(t)
        fresh = build_definition(t)
        assert bundled.text == fresh.text, t
        assert bundled.type_hash == fresh.type_hash and bundled.type_hash.startswith("RIHS01_"), t


def test_schema_text_follows_rosbag2_concatenation():
    text = get_definition("trajectory_msgs/msg/JointTrajectory").text
    parts = text.split("\n" + DELIMITER)
    headers = [p.splitlines()[0] for p in parts[1:]]
    # depth first, each dependency once, dependencies of one file in sorted order
    assert headers == [
        "MSG: std_msgs/Header",
        "MSG: builtin_interfaces/Time",
        "MSG: trajectory_msgs/JointTrajectoryPoint",
        "MSG: builtin_interfaces/Duration",
    ]
    assert parts[0] == (share_dirs()[0] / "trajectory_msgs/msg/JointTrajectory.msg").read_text()
    # both independent parsers accept it
    from mcap_ros2._dynamic import generate_dynamic
    from rosbags.typesys import get_types_from_msg

    assert "trajectory_msgs/msg/JointTrajectory" in generate_dynamic("trajectory_msgs/msg/JointTrajectory", text)
    assert "trajectory_msgs/msg/JointTrajectory" in get_types_from_msg(text, "trajectory_msgs/msg/JointTrajectory")


def test_unknown_type_gives_an_actionable_error():
    with pytest.raises(LookupError, match="no .msg file for nosuch_msgs/msg/Thing"):
        get_definition("nosuch_msgs/msg/Thing")
    with pytest.raises(LookupError, match="not a ROS message type name"):
        get_definition("JointState")


def test_core_data_never_imports_rclpy():
    code = (
        "import sys; import atomvla_core.data.mcap_writer, atomvla_core.data.mcap_reader, atomvla_core.data.extract, "
        "atomvla_core.data.lerobot, atomvla_core.data.bag_tools, atomvla_core.data.export, atomvla_core.data.recorder; "
        "bad = [m for m in sys.modules if m.startswith(('rclpy', 'rosidl'))]; print(bad); sys.exit(1 if bad else 0)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr

"""Bags written and read by the `rosbags` library: the reference the tests and benchmarks/eval.py
compare our MCAP I/O against.

    copy_with_rosbags("ep.mcap", "ep_rosbags/")   # rosbag2 folder: ep_rosbags/ep_rosbags.mcap + metadata.yaml

The copy holds the same messages (same CDR bytes, log times, topics, types, offered QoS) but is
written by rosbags' rosbag2 writer (MCAP storage, metadata version 9), so whatever differs between
evaluating the two files is our reader's problem. A `<bag>.subtasks.json` sidecar is copied along.
"""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

from atomvla_core.data.mcap_reader import BagReader, TruncatedBagWarning
from atomvla_core.data.qos import dump_qos_profiles
from atomvla_core.subtasks.annotate import sidecar_path


def copy_with_rosbags(src: str | Path, dst_dir: str | Path, overwrite: bool = False) -> Path:
    """Rewrite `src` with rosbags' writer into the rosbag2 folder `dst_dir`; returns the .mcap path."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.metadata import parse_qos
    from rosbags.typesys import Stores, get_typestore

    dst_dir = Path(dst_dir)
    if dst_dir.exists():
        if not overwrite:
            raise FileExistsError(f"{dst_dir} exists")
        shutil.rmtree(dst_dir)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TruncatedBagWarning)
        reader = BagReader(src, warn=False)
    store = get_typestore(Stores.ROS2_JAZZY)
    with Writer(dst_dir, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {}
        for cid, ch in sorted(reader.channels.items()):
            qos = parse_qos(dump_qos_profiles(ch.qos)) if ch.qos else []
            conns[cid] = w.add_connection(ch.topic, ch.type_name, typestore=store, offered_qos_profiles=qos)
        for m in reader.iter_messages():
            w.write(conns[m.channel.id], m.log_time_ns, m.data)
    out = next(dst_dir.glob("*.mcap"))
    side = sidecar_path(src)
    if side.is_file():
        shutil.copyfile(side, sidecar_path(out))
    return out


def read_with_rosbags(path: str | Path, deserialize: bool = True) -> int:
    """Read every message of a bag (a rosbag2 folder or a bare .mcap) with rosbags' AnyReader (deserialising each
    with its typestore when asked); returns the message count. The benchmark baseline."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    n = 0
    with AnyReader([Path(path)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        for conn, _t, raw in r.messages():
            if deserialize:
                r.deserialize(raw, conn.msgtype)
            n += 1
    return n

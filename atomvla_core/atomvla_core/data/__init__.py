"""Demonstration data: MCAP episodes without ROS, extraction to `Episode`, LeRobot v3 datasets.

Public API (imported lazily, so `import atomvla_core.data.episode` stays light):
    McapEpisodeWriter, EpisodeMetadata, ChunkPolicy      mcap_writer   write one episode file
    BagReader                                            mcap_reader   read (indexed, or sequential if damaged)
    bag_info, render_bag_info, recover_bag               bag_tools     `atomvla bag info|recover`
    extract_episode, plan_episode, ExtractionConfig      extract       MCAP -> Episode at the policy rate
    read_dataset, write_dataset, LeRobotDatasetWriter    lerobot       LeRobot v3 datasets
    export_dataset                                       export        `atomvla dataset export`
    encode_joint_state, encode_compressed_image, ...     cdr           ROS-free CDR codecs
"""

from __future__ import annotations

import importlib

from .episode import CAMERA_NAMES, Episode

_WHERE = {
    "McapEpisodeWriter": "mcap_writer",
    "EpisodeMetadata": "mcap_writer",
    "ChunkPolicy": "mcap_writer",
    "BagReader": "mcap_reader",
    "BagError": "mcap_reader",
    "bag_info": "bag_tools",
    "render_bag_info": "bag_tools",
    "recover_bag": "bag_tools",
    "extract_episode": "extract",
    "plan_episode": "extract",
    "ExtractionConfig": "extract",
    "ExtractionError": "extract",
    "read_dataset": "lerobot",
    "write_dataset": "lerobot",
    "LeRobotDatasetWriter": "lerobot",
    "export_dataset": "export",
    "QosProfile": "qos",
    "VENDOR_QOS": "qos",
    "recording_topics": "recording_topics",
}

__all__ = ["CAMERA_NAMES", "Episode", *_WHERE]


def __getattr__(name: str):
    mod = _WHERE.get(name)
    if mod is None:
        raise AttributeError(f"module 'atomvla_core.data' has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{mod}"), name)

"""Live and recorded views of the stack in Foxglove (foxglove-sdk WebSocket server), ROS-free."""

from .foxglove_bridge import URDF_URI, VizBridge, layout_path, urdf_asset_handler
from .mcap_replay import replay_mcap

__all__ = ["URDF_URI", "VizBridge", "layout_path", "replay_mcap", "urdf_asset_handler"]

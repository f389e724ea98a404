"""Action-chunk streaming: ChunkStreamer (Ruckig), SafetyEnvelope, watchdog, tracking guard."""

from .chunk import ActionChunk, ChunkReference  # noqa: F401
from .envelope import KinematicLimits, SafetyConfig, SafetyEnvelope, stopping_velocity  # noqa: F401
from .errors import ChunkRejected, RejectReason  # noqa: F401
from .follower import RuckigFollower  # noqa: F401
from .stopping import stop_span  # noqa: F401
from .guard import TrackingGuard  # noqa: F401
from .metrics import count_violations, finite_differences, limit_ratios  # noqa: F401
from .streamer import ChunkStreamer, StreamerConfig, StreamerState, StreamerStatus  # noqa: F401
from .timing import CycleTiming  # noqa: F401
from .watchdog import ChunkWatchdog  # noqa: F401

# the public names (mypy's strict no-implicit-reexport on this package)
__all__ = [
    "ActionChunk",
    "ChunkReference",
    "KinematicLimits",
    "SafetyConfig",
    "SafetyEnvelope",
    "stopping_velocity",
    "ChunkRejected",
    "RejectReason",
    "RuckigFollower",
    "stop_span",
    "TrackingGuard",
    "count_violations",
    "finite_differences",
    "limit_ratios",
    "ChunkStreamer",
    "StreamerConfig",
    "StreamerState",
    "StreamerStatus",
    "CycleTiming",
    "ChunkWatchdog",
]

"""Why a chunk was refused: one reason per check, so /diagnostics can count them separately."""

from __future__ import annotations

from enum import StrEnum


class RejectReason(StrEnum):
    JOINT_NAMES = "joint_names"  # names missing, extra or not in JOINT_NAMES order
    SHAPE = "shape"  # positions are not N x 14, or times do not match the rows
    EMPTY = "empty"  # no points
    NON_FINITE = "non_finite"  # NaN/inf in positions, stamp or times
    TIMING = "timing"  # time_from_start negative or not strictly increasing
    OUT_OF_ORDER = "out_of_order"  # stamp older than the chunk in use
    DUPLICATE_STAMP = "duplicate_stamp"  # same stamp as the chunk in use
    STALE = "stale"  # the whole chunk ended more than chunk_timeout ago
    FUTURE_STAMP = "future_stamp"  # stamp further ahead than max_future (clock mismatch)
    OUT_OF_RANGE = "out_of_range"  # a target outside the joint limits
    STEP_VELOCITY = "step_velocity"  # step-to-step speed beyond k x max_velocity (arm joints)
    JUMP = "jump"  # first target used is too far from the current command (arm joints)
    LATCHED = "latched"  # e-stop or tracking fault latched: chunks are refused until reset


class ChunkRejected(ValueError):
    """A chunk refused as a whole; `reason` says which check, the message says what to fix."""

    def __init__(self, reason: RejectReason, message: str) -> None:
        super().__init__(f"chunk rejected ({reason.value}): {message}")
        self.reason = reason

"""Where the time of a sim evaluation goes (benchmarks/eval_throughput.py prints the split)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class Timing:
    """Wall seconds per part of the loop (benchmarks/eval_throughput.py prints the split)."""

    physics: float = 0.0
    rendering: float = 0.0
    inference: float = 0.0
    bookkeeping: float = 0.0  # streamer, subtask monitor, traces, resets

    def add(self, other: "Timing") -> None:
        for k in ("physics", "rendering", "inference", "bookkeeping"):
            setattr(self, k, getattr(self, k) + getattr(other, k))

    def as_dict(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in ("physics", "rendering", "inference", "bookkeeping")}

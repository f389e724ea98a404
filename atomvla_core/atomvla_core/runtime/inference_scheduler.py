"""When to start the next policy inference so a new chunk arrives before the current one runs out.

A chunk computed from the observation at t_obs covers t_obs + i * dt for i in 0..N-1; it reaches
the streamer only at t_obs + latency, so its first steps are already in the past. The next
inference must therefore start no later than

    t_start = t_end - latency_estimate - margin,    t_end = t_obs + (N - 1) * dt

and, to keep chunks fresh, no earlier than `min_steps_between` steps after the previous start
(the "execution horizon"). The latency estimate is the maximum (a configurable quantile) of the
recent measured latencies: starting early only costs freshness, starting late starves the robot,
so the estimate is conservative and forgets a spike after `latency_window` inferences.
Time is passed in (seconds, any monotonic clock), so tests drive it with a synthetic clock.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class SchedulerConfig:
    horizon: int = 10  # N steps per chunk
    dt: float = 1.0 / 15.0  # step period of the chunk [s]
    min_steps_between: int = 3  # never start inferences more often than this many steps
    margin: float = 0.03  # extra time kept in hand for transport and the streamer [s]
    latency_quantile: float = 1.0
    latency_window: int = 30
    initial_latency: float = 0.2  # used until the first measurement [s]

    def __post_init__(self) -> None:
        if self.horizon < 1 or self.dt <= 0:
            raise ValueError(f"horizon must be >= 1 and dt > 0, got {self.horizon}, {self.dt}")
        if not 1 <= self.min_steps_between <= self.horizon:
            raise ValueError(f"min_steps_between must be in 1..horizon ({self.horizon}), got {self.min_steps_between}")


@dataclass
class InferenceScheduler:
    config: SchedulerConfig = field(default_factory=SchedulerConfig)

    def __post_init__(self) -> None:
        self._latencies: deque[float] = deque(maxlen=self.config.latency_window)
        self._busy_since: float | None = None
        self._last_start: float | None = None
        self._chunk_end: float | None = None  # time of the last step of the newest chunk
        self._estimate: float | None = None  # latency_estimate() of the current _latencies (asked every cycle)
        self.starvations = 0  # chunks that arrived after the previous one had run out
        self.chunks = 0

    # -- state
    @property
    def busy(self) -> bool:
        return self._busy_since is not None

    def latency_estimate(self) -> float:
        if not self._latencies:
            return self.config.initial_latency
        if self._estimate is None:
            self._estimate = float(np.quantile(np.asarray(self._latencies), self.config.latency_quantile))
        return self._estimate

    def latency_stats(self) -> dict[str, float]:
        if not self._latencies:
            return {"count": 0}
        a = np.asarray(self._latencies)
        return {
            "count": len(a),
            "p50": float(np.median(a)),
            "p90": float(np.quantile(a, 0.9)),
            "max": float(a.max()),
            "estimate": self.latency_estimate(),
        }

    def next_start_time(self) -> float:
        """Latest time the next inference may start (-inf: start now)."""
        if self._chunk_end is None:
            return float("-inf")
        return self._chunk_end - self.latency_estimate() - self.config.margin

    def reset(self) -> None:
        """A new episode: forget the chunk timeline (start the next inference at once). The latency
        measurements stay (same model, same machine), and so does an inference in flight: its
        finished() call is still expected, so the worker is never given two at a time."""
        self._last_start = None
        self._chunk_end = None

    # -- decisions
    def should_start(self, now: float, lead: float = 0.0) -> bool:
        """Start an inference now? `lead` >= 0 allows starting up to that long before the deadline:
        a caller whose camera frames arrive every T seconds passes lead=T when a new frame has just
        arrived, so the inference runs on a fresh frame instead of waiting for the deadline and
        using one up to T old (a chunk that lands early costs nothing)."""
        if lead < 0:
            raise ValueError(f"lead must be >= 0, got {lead}")
        if self.busy:
            return False
        if (
            self._last_start is not None
            and now - self._last_start < self.config.min_steps_between * self.config.dt - 1e-9
        ):
            return False
        return now >= self.next_start_time() - lead

    def started(self, now: float) -> None:
        self._busy_since = now
        self._last_start = now

    def finished(self, now: float, obs_stamp: float | None) -> None:
        """An inference started at `started()` has produced a chunk for the observation at obs_stamp
        (None: it failed and produced nothing)."""
        if self._busy_since is None:
            raise RuntimeError("finished() without started()")
        self._latencies.append(max(0.0, now - self._busy_since))
        self._estimate = None
        self._busy_since = None
        if obs_stamp is None:
            return
        if self._chunk_end is not None and now > self._chunk_end:
            self.starvations += 1
        self.chunks += 1
        self._chunk_end = obs_stamp + (self.config.horizon - 1) * self.config.dt

"""InferenceScheduler on a synthetic clock: no starvation when latency fits, recovery after a spike."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from atomvla_core.runtime.inference_scheduler import InferenceScheduler, SchedulerConfig


def simulate(latencies: list[float], cfg: SchedulerConfig, tick: float = 0.005) -> InferenceScheduler:
    """Run the scheduler against a worker with the given latency per inference."""
    s = InferenceScheduler(cfg)
    now, i, done_at, obs = 0.0, 0, None, None
    while i < len(latencies) or s.busy:
        if s.busy and now >= done_at:
            s.finished(now, obs)
        if not s.busy and i < len(latencies) and s.should_start(now):
            s.started(now)
            obs, done_at = now, now + latencies[i]  # observation taken at start
            i += 1
        now = round(now + tick, 9)
    return s


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.01, 0.28), min_size=5, max_size=25), st.floats(0.01, 0.28))
def test_no_starvation_when_latency_stays_within_what_was_seen(raw, initial):
    # Latencies never exceed the largest one seen so far (or the initial estimate): the scheduler
    # cannot foresee a new maximum, but must never starve on one it has measured. With one worker
    # the next inference cannot start before the previous one ends, so a chunk must cover two
    # latencies: max(L, min_steps_between * dt) + L <= (N - 1) * dt - margin, i.e. L <= 0.29 s for
    # a 10-step chunk at 15 Hz with a 0.02 s margin.
    lat: list[float] = []
    for x in raw:
        lat.append(min(x, max(lat) if lat else initial))
    cfg = SchedulerConfig(horizon=10, dt=1 / 15, min_steps_between=3, margin=0.02, initial_latency=initial)
    s = simulate(lat, cfg)
    assert s.starvations == 0
    assert s.chunks == len(lat)


def test_spike_beyond_the_chunk_starves_once_then_recovers():
    cfg = SchedulerConfig(horizon=10, dt=1 / 15, min_steps_between=3, margin=0.02, initial_latency=0.1)
    lat = [0.05] * 10 + [1.0] + [0.05] * 40
    s = simulate(lat, cfg)
    # The 1 s inference arrives after its predecessor ran out, and its own chunk (from a 1 s old
    # observation) is already exhausted when it lands, so the next one counts too; then no more.
    assert s.starvations == 2
    assert s.chunks == len(lat)
    assert s.latency_stats()["max"] == pytest.approx(0.05, abs=0.01)  # the spike left the window


def test_rate_is_bounded_by_min_steps_between():
    cfg = SchedulerConfig(horizon=10, dt=0.1, min_steps_between=5, margin=0.0)
    s = InferenceScheduler(cfg)
    assert s.should_start(0.0)
    s.started(0.0)
    s.finished(0.01, 0.0)
    assert not s.should_start(0.2)  # 2 steps later: too early, and the chunk runs to 0.9
    assert not s.should_start(0.49)
    # latency estimate 0.01 -> latest start 0.89; min spacing allows from 0.5, but not needed before 0.89
    assert not s.should_start(0.6)
    assert s.should_start(0.89)


def test_failed_inference_does_not_advance_the_chunk():
    s = InferenceScheduler(SchedulerConfig())
    s.started(0.0)
    s.finished(0.1, None)
    assert s.chunks == 0 and s.should_start(1.0)
    with pytest.raises(RuntimeError):
        s.finished(1.0, 1.0)


def test_config_rejects_nonsense():
    with pytest.raises(ValueError, match="min_steps_between"):
        SchedulerConfig(horizon=4, min_steps_between=5)


def test_reset_starts_a_new_timeline_but_keeps_latency_and_the_inference_in_flight():
    s = InferenceScheduler(SchedulerConfig(horizon=10, dt=0.1, min_steps_between=3))
    s.started(0.0)
    s.finished(0.2, 0.0)
    assert not s.should_start(0.25)  # the chunk still covers the present
    s.started(0.5)
    s.reset()
    assert s.busy and not s.should_start(0.51)  # one worker: wait for the one in flight
    s.finished(0.7, None)  # its chunk was dropped (previous episode)
    assert s.should_start(0.71)  # no timeline, no min-steps wait: start at once
    assert s.latency_estimate() == pytest.approx(0.2)


def simulate_frames(
    latencies: list[float], cfg: SchedulerConfig, frame_period: float, phase: float, lead: bool, tick: float = 0.005
) -> tuple[InferenceScheduler, list[tuple[float, bool]]]:
    """As simulate(), with camera frames every frame_period (first at `phase`): each inference uses
    the newest frame (the chunk is stamped with the frame's time). lead: pass lead=frame_period
    when a frame arrived since the previous tick (what policy_node does). Returns the scheduler and
    (frame age at start, started before the deadline) per inference."""
    s = InferenceScheduler(cfg)
    now, i, done_at, obs, seen = 0.0, 0, None, None, None
    starts: list[tuple[float, bool]] = []
    while i < len(latencies) or s.busy:
        newest = phase + frame_period * ((now - phase) // frame_period) if now >= phase else None
        if s.busy and now >= done_at:
            s.finished(now, obs)
        fresh = newest is not None and newest != seen
        seen = newest
        if not s.busy and i < len(latencies) and newest is not None:
            if s.should_start(now, lead=frame_period if (lead and fresh) else 0.0):
                starts.append((now - newest, not s.should_start(now)))
                s.started(now)
                obs, done_at = newest, now + latencies[i]
                i += 1
        now = round(now + tick, 9)
    return s, starts


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(0.01, 0.2), min_size=5, max_size=25),
    st.floats(1 / 30, 1 / 10),
    st.floats(0.0, 0.1),
)
def test_starting_on_a_fresh_frame_uses_it_and_never_starves(raw, period, phase):
    # Latencies within what was seen (as above), so neither variant may starve; a chunk must now
    # also cover the frame's age: L + frame_period + L <= (N - 1) * dt - margin.
    lat: list[float] = []
    for x in raw:
        lat.append(min(x, max(lat) if lat else 0.2))
    cfg = SchedulerConfig(horizon=10, dt=1 / 15, min_steps_between=3, margin=0.02, initial_latency=0.2)
    tick = 0.005
    s_lead, starts_lead = simulate_frames(lat, cfg, period, phase, lead=True, tick=tick)
    s_plain, starts_plain = simulate_frames(lat, cfg, period, phase, lead=False, tick=tick)
    assert s_lead.chunks == s_plain.chunks == len(lat)
    assert s_lead.starvations == 0 and s_plain.starvations == 0
    early = [age for age, before_deadline in starts_lead if before_deadline]
    # the case is exercised: with frames every <= 100 ms one always arrives within a frame period
    # of a deadline (300 derandomised draws: never none), so the lead starts some inference early
    assert early, "no inference started before its deadline: the lead was never used"
    assert all(age <= tick + 1e-9 for age in early), "a start before the deadline must use the frame just arrived"
    assert not any(before for _, before in starts_plain)


def test_fresh_frame_start_cuts_the_frame_age():
    # 15 Hz camera, 15 Hz chunk steps, 50 ms inference: at the deadline the newest frame is on
    # average half a frame old; starting on the frame that arrives within a frame of the deadline
    # uses it at once.
    cfg = SchedulerConfig(horizon=10, dt=1 / 15, min_steps_between=3, margin=0.02, initial_latency=0.05)
    lat = [0.05] * 40
    _, plain = simulate_frames(lat, cfg, 1 / 15, 0.013, lead=False)
    _, lead = simulate_frames(lat, cfg, 1 / 15, 0.013, lead=True)
    mean = lambda xs: sum(a for a, _ in xs) / len(xs)  # noqa: E731
    assert mean(plain) > 0.02
    assert mean(lead[1:]) <= 0.005 + 1e-9  # the first start has no deadline to lead
    with pytest.raises(ValueError, match="lead"):
        InferenceScheduler(cfg).should_start(0.0, lead=-0.1)

"""ChunkStreamer invariants on a synthetic clock, for any sequence of chunks hypothesis can build.

Whatever arrives (smooth, random, NaN, huge jumps, out-of-order or duplicate stamps, empty, late,
future, wrong shape, targets on the limits, e-stops, a robot that does not follow), the command
stream sampled at the control period:
  - stays inside the envelope's position limits (joint limits minus the margin), within POS_TOL;
  - has finite-difference velocity, acceleration and jerk within the configured limits times
    (1 + REL_TOL): the scaled limits while no e-stop happened, the full limits otherwise.
Tolerances are numeric round-off only: REL_TOL = 1e-6 of the limit, POS_TOL = 1e-9 rad.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from atomvla_core.control import (
    ActionChunk,
    ChunkRejected,
    ChunkStreamer,
    SafetyConfig,
    StreamerConfig,
    finite_differences,
)
from atomvla_core.robot import ARM_INDICES, JOINT_NAMES, home_position, load_joint_limits

REL_TOL = 1e-6
POS_TOL = 1e-9
DT = 0.01
LIM = load_joint_limits()
N_DOF = len(JOINT_NAMES)
ARM = np.array(ARM_INDICES)

CHUNK_KINDS = (
    "smooth",
    "smooth",
    "smooth",
    "random",
    "edge",
    "nan",
    "inf",
    "huge",
    "empty",
    "shape",
    "names",
    "out_of_order",
    "duplicate",
    "late",
    "future",
    "single",
    "reverse",
)


def make_chunk(
    kind: str,
    rng: np.random.Generator,
    now: float,
    command: np.ndarray,
    last_stamp: float | None,
    latency: float | None = None,
) -> ActionChunk:
    n = int(rng.integers(2, 17))
    dt = float(rng.choice([1 / 15, 1 / 30, 0.1]))
    # Inference latency: the first steps are already in the past when the chunk arrives.
    stamp = now - (float(rng.uniform(0.0, 0.25)) if latency is None else latency)
    # A random walk from the current command at up to ~1.5x the velocity limit, inside the limits.
    steps = rng.normal(size=(n, N_DOF)) * LIM.max_velocity * dt * float(rng.uniform(0.1, 1.5))
    q = np.clip(command + np.cumsum(steps, axis=0), LIM.lower, LIM.upper)
    if kind == "random":  # anywhere in the joint range
        q = rng.uniform(LIM.lower, LIM.upper, size=(n, N_DOF))
    elif kind == "edge":  # straight at a joint limit, as fast as allowed
        side = np.where(rng.random(N_DOF) < 0.5, LIM.lower, LIM.upper)
        q = command + (side - command) * np.linspace(0.5, 1.0, n)[:, None]
    elif kind == "reverse":  # full-speed reversal against the current motion
        q = command + np.outer(np.linspace(0, 1, n), rng.choice([-1, 1], N_DOF) * LIM.max_velocity * n * dt)
        q = np.clip(q, LIM.lower, LIM.upper)
    elif kind == "single":
        q = q[:1]
    elif kind == "nan":
        q[rng.integers(n), rng.integers(N_DOF)] = np.nan
    elif kind == "inf":
        q[rng.integers(n), rng.integers(N_DOF)] = -np.inf
    elif kind == "huge":
        q = q + rng.choice([-1e6, 1e3, 10.0])
    elif kind == "empty":
        q = np.zeros((0, N_DOF))
    elif kind == "shape":
        q = q[:, :13]
    elif kind == "out_of_order" and last_stamp is not None:
        stamp = last_stamp - float(rng.uniform(1e-3, 0.5))
    elif kind == "duplicate" and last_stamp is not None:
        stamp = last_stamp
    elif kind == "late":
        stamp = now - 5.0
    elif kind == "future":
        stamp = now + 3.0
    names = JOINT_NAMES if kind != "names" else tuple(reversed(JOINT_NAMES))
    return ActionChunk.uniform(q, stamp, dt, names)


events = st.lists(
    st.tuples(
        st.integers(0, 399),  # cycle at which it happens
        st.sampled_from(CHUNK_KINDS + ("estop", "reset", "bad_feedback")),
    ),
    min_size=1,
    max_size=30,
)


def run(seed: int, evs: list[tuple[int, str]], cfg: StreamerConfig, start: np.ndarray, cycles: int = 400):
    rng = np.random.default_rng(seed)
    s = ChunkStreamer(start, 0.0, cfg)
    by_cycle: dict[int, list[str]] = {}
    for k, kind in evs:
        by_cycle.setdefault(k, []).append(kind)
    cmds, estopped, last_stamp, bad_fb = [s.command], False, None, False
    for k in range(1, cycles):
        now = k * DT
        for kind in by_cycle.get(k, []):
            if kind == "estop":
                s.estop(now)
                estopped = True
            elif kind == "reset":
                s.reset(now)
            elif kind == "bad_feedback":
                bad_fb = not bad_fb
            else:
                chunk = make_chunk(kind, rng, now, s.command, last_stamp)
                try:
                    s.submit(chunk, now)
                    last_stamp = chunk.stamp
                except ChunkRejected:
                    pass
        fb = s.command + (0.5 if bad_fb else 0.0)  # a robot that lags far behind trips the guard
        cmds.append(s.step(now, feedback=fb))
    return s, np.array(cmds), estopped


def check_invariants(s: ChunkStreamer, cmds: np.ndarray, estopped: bool, start: np.ndarray) -> None:
    env = s.envelope
    lo, hi = np.minimum(env.lower, start), np.maximum(env.upper, start)
    assert np.all(np.isfinite(cmds))
    assert np.all(cmds >= lo - POS_TOL), f"below limit by {np.max(lo - cmds):.3g}"
    assert np.all(cmds <= hi + POS_TOL), f"above limit by {np.max(cmds - hi):.3g}"
    lim = env.stopping if estopped else env.following
    v, a, j = finite_differences(cmds, DT)
    for name, d, m in (
        ("velocity", v, lim.max_velocity),
        ("acceleration", a, lim.max_acceleration),
        ("jerk", j, lim.max_jerk),
    ):
        ratio = np.max(np.abs(d) / m)
        assert ratio <= 1 + REL_TOL, f"finite-difference {name} at {ratio:.6f} x its limit"
    assert s.status().planner.get("hard_clips", 0) == 0


def start_pose(rng: np.random.Generator, env_lower: np.ndarray, env_upper: np.ndarray) -> np.ndarray:
    return rng.uniform(env_lower, env_upper)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), evs=events, scale=st.sampled_from([1.0, 0.6]))
def test_any_chunk_sequence_keeps_limits(seed, evs, scale):
    cfg = StreamerConfig(safety=SafetyConfig(limit_scale=scale))
    s0 = ChunkStreamer(home_position(), 0.0, cfg)
    start = start_pose(np.random.default_rng(seed + 1), s0.envelope.lower, s0.envelope.upper)
    s, cmds, estopped = run(seed, evs, cfg, start)
    check_invariants(s, cmds, estopped, start)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), evs=events)
def test_limits_hold_even_when_the_plausibility_checks_let_everything_through(seed, evs):
    # Jump and step-velocity checks off: arbitrary in-range targets reach Ruckig, so only the
    # planner's own guarantees (stop check, target clipping, result handling) keep the limits.
    cfg = StreamerConfig(
        safety=SafetyConfig(max_jump=1e3, max_step_velocity_factor=1e6, tracking_error_threshold=0.0),
        lookahead=0.03,
    )
    s0 = ChunkStreamer(home_position(), 0.0, cfg)
    start = start_pose(np.random.default_rng(seed + 2), s0.envelope.lower, s0.envelope.upper)
    s, cmds, estopped = run(seed, evs, cfg, start)
    check_invariants(s, cmds, estopped, start)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), switches=st.lists(st.integers(5, 195), min_size=1, max_size=8, unique=True))
def test_chunk_switches_mid_motion_keep_velocity_and_acceleration_continuous(seed, switches):
    # Chunks that disagree with each other (each a fresh random walk from the command) replace
    # one another mid-motion; the velocity and acceleration of the command never step by more
    # than one cycle of the acceleration / jerk limit allows.
    cfg = StreamerConfig(safety=SafetyConfig(max_jump=1e3, max_step_velocity_factor=1e6))
    rng = np.random.default_rng(seed)
    s = ChunkStreamer(home_position(), 0.0, cfg)
    cmds = [s.command]
    for k in range(1, 200):
        now = k * DT
        if k == 1 or k in switches:
            kind = "reverse" if rng.random() < 0.5 else "smooth"
            s.submit(make_chunk(kind, rng, now, s.command, None, latency=0.1), now)
        cmds.append(s.step(now))
        if k in switches:
            assert s.state == "following"
    v, a, _ = finite_differences(np.array(cmds), DT)
    lim = s.envelope.following
    assert np.max(np.abs(np.diff(v, axis=0)) / (lim.max_acceleration * DT)) <= 1 + REL_TOL
    assert np.max(np.abs(np.diff(a, axis=0)) / (lim.max_jerk * DT)) <= 1 + REL_TOL

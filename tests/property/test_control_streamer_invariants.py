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

from dataclasses import dataclass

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
from atomvla_core.robot import ARM_INDICES, GRIPPER_INDICES, JOINT_NAMES, home_position, load_joint_limits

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
    "fast",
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
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
    n: int | None = None,
    dt: float | None = None,
) -> ActionChunk:
    """bounds: the envelope's (lower, upper), where "edge" chunks end exactly (default: the joint limits).
    n, dt: the chunk's length and step (default: drawn)."""
    n = int(rng.integers(2, 17)) if n is None else n
    dt = float(rng.choice([1 / 15, 1 / 30, 0.1])) if dt is None else dt
    # Inference latency: the first steps are already in the past when the chunk arrives.
    stamp = now - (float(rng.uniform(0.0, 0.25)) if latency is None else latency)
    # A random walk from the current command, inside the limits: "smooth" within the velocity
    # limit (a plausible policy), "fast" up to 1.5x it (the step-velocity check may refuse it).
    speed = float(rng.uniform(0.1, 1.5 if kind == "fast" else 0.7))
    steps = rng.normal(size=(n, N_DOF)) * LIM.max_velocity * dt * speed / 2.0
    lo, hi = bounds if bounds is not None else (LIM.lower, LIM.upper)
    q = np.clip(command + np.cumsum(steps, axis=0), lo, hi)
    if kind == "random":  # anywhere in the joint range
        q = rng.uniform(LIM.lower, LIM.upper, size=(n, N_DOF))
    elif (
        kind == "edge"
    ):  # towards the envelope's edge at 0.4x the velocity limit; joints that get there sit exactly on it
        side = np.where(command - lo < hi - command, lo, hi)
        travel = np.sign(side - command) * 0.4 * LIM.max_velocity * dt * np.arange(n)[:, None]
        q = np.clip(command + travel, lo, hi)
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


DISRUPTIONS = ("estop", "reset", "bad_feedback")
QUIET_CYCLES = 50  # no e-stop or lagging robot before this cycle: every run first shows real motion
HEARTBEAT = 25  # a plausible chunk every HEARTBEAT cycles, like a policy that keeps up

events = st.lists(
    st.one_of(
        st.tuples(st.integers(0, 399), st.sampled_from(CHUNK_KINDS)),  # cycle at which it happens, what
        st.tuples(st.integers(QUIET_CYCLES, 399), st.sampled_from(DISRUPTIONS)),
    ),
    min_size=1,
    max_size=30,
)


@dataclass
class Run:
    streamer: ChunkStreamer
    cmds: np.ndarray  # (cycles, 14): cmds[k] is the command of cycle k (time k * DT)
    estop_cycles: np.ndarray  # (cycles,) bool: an e-stop is latched (from the e-stop to the reset that released it)
    submitted: int
    accepted: int
    accepted_quiet: int  # chunks accepted before QUIET_CYCLES


def run(seed: int, evs: list[tuple[int, str]], cfg: StreamerConfig, start: np.ndarray, cycles: int = 400) -> Run:
    rng = np.random.default_rng(seed)
    s = ChunkStreamer(start, 0.0, cfg)
    bounds = (s.envelope.lower, s.envelope.upper)
    by_cycle: dict[int, list[str]] = {k: ["smooth"] for k in range(0, cycles, HEARTBEAT)}
    for k, kind in evs:
        by_cycle.setdefault(k, []).append(kind)
    cmds, latched, last_stamp, bad_fb = [], [], None, False
    estopped = False
    submitted = accepted = accepted_quiet = 0
    for k in range(cycles):  # events at cycle 0 happen before its step, like any other cycle
        now = k * DT
        for kind in by_cycle.get(k, []):
            if kind == "estop":
                s.estop(now)
                estopped = True
            elif kind == "reset":
                ok, _ = s.reset(now)
                estopped = estopped and not ok
            elif kind == "bad_feedback":
                bad_fb = not bad_fb
            else:
                chunk = make_chunk(kind, rng, now, s.command, last_stamp, bounds=bounds)
                submitted += 1
                try:
                    s.submit(chunk, now)
                    last_stamp = chunk.stamp
                    accepted += 1
                    accepted_quiet += k < QUIET_CYCLES
                except ChunkRejected:
                    pass
        latched.append(estopped)
        fb = s.command + (0.5 if bad_fb else 0.0)  # a robot that lags far behind trips the guard
        cmds.append(s.step(now, feedback=fb))
    return Run(s, np.array(cmds), np.array(latched), submitted, accepted, accepted_quiet)


def _window_touches(flags: np.ndarray, order: int) -> np.ndarray:
    """For each order-th finite difference (over cycles i..i+order): does its window touch a flagged cycle?"""
    n = len(flags) - order
    return np.array([flags[i : i + order + 1].any() for i in range(n)])


def check_invariants(r: Run, start: np.ndarray) -> None:
    s, cmds = r.streamer, r.cmds
    env = s.envelope
    lo, hi = np.minimum(env.lower, start), np.maximum(env.upper, start)
    assert np.all(np.isfinite(cmds))
    assert np.all(cmds >= lo - POS_TOL), f"below limit by {np.max(lo - cmds):.3g}"
    assert np.all(cmds <= hi + POS_TOL), f"above limit by {np.max(cmds - hi):.3g}"
    # the scaled (following) limits hold everywhere except where an e-stop is latched: there the
    # full (stopping) limits, per segment, not for the whole run once one e-stop happened
    v, a, j = finite_differences(cmds, DT)
    for order, (name, d) in enumerate((("velocity", v), ("acceleration", a), ("jerk", j)), start=1):
        stop = _window_touches(r.estop_cycles, order)
        attr = ("max_velocity", "max_acceleration", "max_jerk")[order - 1]
        m = np.where(stop[:, None], getattr(env.stopping, attr), getattr(env.following, attr))
        ratios = np.abs(d) / m
        arm, grip = np.max(ratios[:, ARM]), np.max(ratios[:, list(GRIPPER_INDICES)])
        assert arm <= 1 + REL_TOL, f"finite-difference {name} of an arm joint at {arm:.6f} x its limit"
        assert grip <= 1 + REL_TOL, f"finite-difference {name} of a gripper at {grip:.6f} x its limit"
    assert s.status().planner.get("hard_clips", 0) == 0


def check_exercised(r: Run) -> None:
    """Not vacuous: chunks were accepted and the robot moved before any disruption could happen."""
    quiet = r.cmds[:QUIET_CYCLES]
    moving = np.abs(np.diff(quiet, axis=0)).max(axis=1) > 1e-6
    assert r.accepted_quiet >= 1, f"no chunk accepted in the first {QUIET_CYCLES} cycles"
    assert moving.mean() >= 0.5, f"the command moved on only {moving.mean():.0%} of the first {QUIET_CYCLES} cycles"
    assert r.accepted >= 2, f"{r.accepted} of {r.submitted} chunks accepted"


def start_pose(rng: np.random.Generator, env_lower: np.ndarray, env_upper: np.ndarray) -> np.ndarray:
    return rng.uniform(env_lower, env_upper)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), evs=events, scale=st.sampled_from([1.0, 0.6]))
def test_any_chunk_sequence_keeps_limits(seed, evs, scale):
    cfg = StreamerConfig(safety=SafetyConfig(limit_scale=scale))
    s0 = ChunkStreamer(home_position(), 0.0, cfg)
    start = start_pose(np.random.default_rng(seed + 1), s0.envelope.lower, s0.envelope.upper)
    r = run(seed, evs, cfg, start)
    check_exercised(r)
    check_invariants(r, start)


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
    r = run(seed, evs, cfg, start)
    check_exercised(r)
    check_invariants(r, start)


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


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), scale=st.sampled_from([1.0, 0.6]))
def test_chunks_ending_exactly_on_the_margin_are_followed_onto_it_and_not_past_it(seed, scale):
    cfg = StreamerConfig(safety=SafetyConfig(limit_scale=scale))
    rng = np.random.default_rng(seed)
    s = ChunkStreamer(home_position(), 0.0, cfg)
    lo, hi = s.envelope.lower, s.envelope.upper
    cmds, accepted = [], 0
    for k in range(600):
        now = k * DT
        if k % 10 == 0:
            try:
                s.submit(make_chunk("edge", rng, now, s.command, None, latency=0.0, bounds=(lo, hi)), now)
                accepted += 1
            except ChunkRejected as e:
                raise AssertionError(f"a chunk onto the margin was refused: {e}") from None
        cmds.append(s.step(now, feedback=s.command))
    # Drawn chunks can be as short as 33 ms, so the last ones may end a few 1e-5 rad short of the
    # margin (the streamer holds at a chunk's end); a final 1.5 s chunk settles every joint on it.
    s.submit(make_chunk("edge", rng, 6.0, s.command, None, latency=0.0, bounds=(lo, hi), n=16, dt=0.1), 6.0)
    for k in range(600, 800):
        cmds.append(s.step(k * DT, feedback=s.command))
    cmds = np.array(cmds)
    on_edge = (np.abs(cmds[-1] - lo) <= 1e-6) | (np.abs(cmds[-1] - hi) <= 1e-6)
    assert accepted == 60 and on_edge[ARM].all(), f"{on_edge[ARM].sum()} of {ARM.size} arm joints reached the margin"
    assert np.all(cmds >= lo - POS_TOL) and np.all(cmds <= hi + POS_TOL)


def test_gripper_velocity_stays_within_the_scaled_limit_in_the_found_case():
    """Regression: hypothesis found Ruckig ending a step at 90.05 of a gripper's 90 units/s (the
    finite difference 0.12 % over) at seed 400, limit_scale 0.6; the follower now refuses such a
    step (a jerk-limited stop step instead)."""
    cfg = StreamerConfig(safety=SafetyConfig(limit_scale=0.6))
    s0 = ChunkStreamer(home_position(), 0.0, cfg)
    start = start_pose(np.random.default_rng(401), s0.envelope.lower, s0.envelope.upper)
    r = run(400, [(50, "reset")], cfg, start)
    check_exercised(r)
    v, _, _ = finite_differences(r.cmds, DT)
    ratio = np.max(
        np.abs(v[:, list(GRIPPER_INDICES)]) / r.streamer.envelope.following.max_velocity[list(GRIPPER_INDICES)]
    )
    assert ratio <= 1 + REL_TOL, f"gripper velocity at {ratio:.6f} x the scaled limit"

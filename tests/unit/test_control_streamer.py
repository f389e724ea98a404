"""ChunkStreamer behaviour on a synthetic clock: hold, follow, switch, watchdog, e-stop, faults."""

from __future__ import annotations

import numpy as np
import pytest
from ruckig import Result, RuckigError

from atomvla_core.control import (
    ActionChunk,
    ChunkRejected,
    ChunkStreamer,
    RejectReason,
    SafetyConfig,
    StreamerConfig,
    StreamerState,
    finite_differences,
)
from atomvla_core.robot import ARM_INDICES, LEFT_GRIPPER, RIGHT_GRIPPER, home_position, load_joint_limits

DT = 0.01
REL_TOL = 1e-6
LIM = load_joint_limits()
ARM = np.array(ARM_INDICES)


def ramp(start: np.ndarray, delta: np.ndarray, stamp: float, n: int = 10, dt: float = 1 / 15) -> ActionChunk:
    """Chunk moving linearly from `start` by `delta` over its n steps."""
    return ActionChunk.uniform(start + np.outer(np.linspace(0, 1, n), delta), stamp, dt)


class Sim:
    """Drive a streamer cycle by cycle and keep the command stream."""

    def __init__(self, streamer: ChunkStreamer) -> None:
        self.s = streamer
        self.k = 0
        self.cmds = [streamer.command]

    @property
    def now(self) -> float:
        return self.k * DT

    def run(self, seconds: float, feedback=None) -> np.ndarray:
        for _ in range(int(round(seconds / DT))):
            self.k += 1
            fb = feedback(self.s.command) if feedback else None
            self.cmds.append(self.s.step(self.now, feedback=fb))
        return np.array(self.cmds)

    def assert_within_limits(self, limits=None) -> None:
        lim = limits or self.s.envelope.following
        v, a, j = finite_differences(np.array(self.cmds), DT)
        assert np.max(np.abs(v) / lim.max_velocity) <= 1 + REL_TOL
        assert np.max(np.abs(a) / lim.max_acceleration) <= 1 + REL_TOL
        assert np.max(np.abs(j) / lim.max_jerk) <= 1 + REL_TOL
        c = np.array(self.cmds)
        assert np.all(c >= self.s.envelope.lower - 1e-9) and np.all(c <= self.s.envelope.upper + 1e-9)


def delta_arm(x: float) -> np.ndarray:
    d = np.zeros(14)
    d[ARM] = x
    return d


def test_holds_the_measured_position_until_a_chunk_arrives():
    q0 = home_position() + delta_arm(0.01)
    sim = Sim(ChunkStreamer(q0, 0.0))
    cmds = sim.run(1.0)
    assert sim.s.state == StreamerState.HOLDING
    np.testing.assert_array_equal(cmds, np.tile(q0, (len(cmds), 1)))


def test_follows_a_chunk_to_its_last_target():
    # coast = 0: the old end of a chunk, at rest on its last step (grippers always stop there).
    q0 = home_position()
    sim = Sim(ChunkStreamer(q0, 0.0, StreamerConfig(coast=0.0)))
    target_delta = delta_arm(0.2)
    target_delta[LEFT_GRIPPER] = -60.0
    sim.s.submit(ramp(q0, target_delta, stamp=0.0), 0.0)  # ends at 0.6 s
    sim.run(0.75)
    assert sim.s.state == StreamerState.FOLLOWING  # converging on the last step, inside chunk_timeout
    sim.run(0.75)
    assert sim.s.state == StreamerState.STOPPED_BY_WATCHDOG  # nothing new for 0.2 s: hold there
    np.testing.assert_allclose(sim.s.command, q0 + target_delta, atol=1e-6)
    sim.assert_within_limits()


def test_chunk_end_carries_the_motion_on_then_comes_to_rest():
    # Default: past its last step the arm keeps the chunk's end velocity, fading to rest over
    # `coast` s (v_end * coast / 2 further on); the gripper stops on its last step.
    q0 = home_position()
    sim = Sim(ChunkStreamer(q0, 0.0))
    target_delta = delta_arm(0.2)
    target_delta[LEFT_GRIPPER] = -60.0
    sim.s.submit(ramp(q0, target_delta, stamp=0.0), 0.0)  # 0.2 rad over 0.6 s: 1/3 rad/s
    sim.run(0.6)
    assert np.all(sim.s.velocity[ARM] > 0.3)  # still at the chunk's speed on its last step
    sim.run(0.9)
    assert sim.s.state == StreamerState.STOPPED_BY_WATCHDOG
    assert np.all(np.abs(sim.s.velocity) < 1e-9)
    coast = sim.s.config.coast
    expect = q0 + target_delta + delta_arm(0.2 / 0.6 * coast / 2)
    expect[LEFT_GRIPPER] = q0[LEFT_GRIPPER] - 60.0
    np.testing.assert_allclose(sim.s.command, expect, atol=2e-3)
    assert sim.s.command[LEFT_GRIPPER] == pytest.approx(expect[LEFT_GRIPPER], abs=1e-6)
    sim.assert_within_limits()


def test_tracks_a_feasible_chunk_closely_and_skips_steps_already_past():
    # The chunk was computed 0.2 s ago (its first 3 steps are in the past): the command goes
    # straight to where the chunk is now, it does not replay the old steps.
    q0 = home_position()
    sim = Sim(ChunkStreamer(q0, 0.0))
    sim.run(0.3)
    stamp = sim.now - 0.2
    chunk = ActionChunk.uniform(q0 + np.outer(np.arange(30) * 0.02, delta_arm(1.0)), stamp, 1 / 15)
    sim.s.submit(chunk, sim.now)
    errs = []
    for _ in range(70):
        sim.run(DT)
        ref = sim.s.reference.sample(sim.now)[0]
        errs.append(np.max(np.abs(sim.s.command - ref)))
    moves = np.diff(np.array(sim.cmds)[-71:, 0])
    assert np.all(moves >= -1e-12), "never moves back towards the chunk's past steps"
    # Starting 0.06 rad behind a 0.3 rad/s chunk, from rest: catching up without overshoot.
    assert max(errs) < 0.1 and errs[-1] < 2e-3
    peak = int(np.argmax(errs))
    assert np.all(np.diff(errs[peak:]) <= 1e-9)
    sim.assert_within_limits()


@pytest.mark.parametrize("lookahead", [0.1, 0.15, 0.2])
def test_command_settles_on_the_time_indexed_reference_for_any_lookahead(lookahead):
    # Ruckig aims at the chunk's state `lookahead` ahead, due at that time: on a feasible
    # constant-speed chunk the command ends up exactly on the reference, neither ahead nor behind.
    q0 = home_position()
    sim = Sim(ChunkStreamer(q0, 0.0, StreamerConfig(lookahead=lookahead)))
    chunk = ActionChunk.uniform(q0 + np.outer(np.arange(30) * 0.02, delta_arm(1.0)), 0.0, 1 / 15)
    sim.s.submit(chunk, 0.0)
    sim.run(1.5)
    ref = sim.s.reference.sample(sim.now)[0]
    np.testing.assert_allclose(sim.s.command, ref, atol=1e-4)
    v, _, _ = finite_differences(np.array(sim.cmds), DT)
    assert np.all(v[:, ARM] >= -1e-9), "never moves backwards to gain run-up"


def test_chunk_switch_mid_motion_is_continuous_in_velocity_and_acceleration():
    q0 = home_position()
    sim = Sim(ChunkStreamer(q0, 0.0))
    fast = delta_arm(0.6)  # 0.6 rad in 0.6 s: 1 rad/s, inside every arm limit
    sim.s.submit(ramp(q0, fast, 0.0), 0.0)
    sim.run(0.3)
    v_before = sim.s.velocity
    assert np.all(v_before[ARM] > 0.5)
    # The next chunk disagrees completely: it reverses at full speed from where we are.
    sim.s.submit(ramp(sim.s.command, -fast, sim.now - 0.05), sim.now)
    k_switch = len(sim.cmds) - 1
    sim.run(1.5)
    c = np.array(sim.cmds)
    v, a, j = finite_differences(c, DT)
    lim = sim.s.envelope.following
    around = slice(k_switch - 5, k_switch + 5)
    assert np.all(np.abs(np.diff(v[around], axis=0)) <= lim.max_acceleration * DT * (1 + REL_TOL))
    assert np.all(np.abs(np.diff(a[around], axis=0)) <= lim.max_jerk * DT * (1 + REL_TOL))
    sim.assert_within_limits()
    assert np.all(sim.s.velocity[ARM] <= 1e-9)  # it did turn round


def test_watchdog_stops_mid_motion_holds_and_resumes_on_a_new_chunk():
    q0 = home_position()
    cfg = StreamerConfig(chunk_timeout=0.1, coast=0.0, safety=SafetyConfig(max_jump=2.0, max_step_velocity_factor=100))
    sim = Sim(ChunkStreamer(q0, 0.0, cfg))
    far = delta_arm(1.0)
    sim.s.submit(ActionChunk.uniform((q0 + far)[None], 0.0, 1 / 15), 0.0)  # one far step: takes ~1 s
    sim.run(0.1)
    assert sim.s.state == StreamerState.FOLLOWING
    sim.run(0.02)
    assert sim.s.state == StreamerState.STOPPED_BY_WATCHDOG
    assert np.any(np.abs(sim.s.velocity) > 0.1)  # it was still moving when the watchdog fired
    sim.run(1.0)
    held = sim.s.command
    assert np.all(np.abs(sim.s.velocity) < 1e-9) and np.all(np.abs(sim.s.acceleration) < 1e-9)
    assert np.all(np.abs(held - q0)[ARM] < 0.9)  # stopped short of the abandoned target
    before = len(sim.cmds)
    sim.run(0.5)
    np.testing.assert_array_equal(np.array(sim.cmds[before:]), np.tile(held, (len(sim.cmds) - before, 1)))
    sim.assert_within_limits()
    # A new chunk: following again, towards the new targets.
    sim.s.submit(ramp(held, delta_arm(-0.1), sim.now), sim.now)
    sim.run(0.3)
    assert sim.s.state == StreamerState.FOLLOWING
    sim.run(0.7)
    np.testing.assert_allclose(sim.s.command, held + delta_arm(-0.1), atol=1e-6)
    sim.assert_within_limits()


def test_estop_latches_holds_and_only_reset_releases():
    q0 = home_position()
    sim = Sim(ChunkStreamer(q0, 0.0, StreamerConfig(coast=0.0)))  # lands on the last step
    sim.s.submit(ramp(q0, delta_arm(0.6), 0.0), 0.0)
    sim.run(0.3)
    sim.s.estop(sim.now)
    assert sim.s.state == StreamerState.ESTOPPED
    ok, msg = sim.s.reset(sim.now)
    assert not ok and "decelerating" in msg  # refused while still moving
    sim.run(0.5)  # 1 rad/s at 5 rad/s^2 and 50 rad/s^3: stopped in < 0.35 s
    assert np.all(np.abs(sim.s.velocity) < 1e-9)
    held = sim.s.command
    with pytest.raises(ChunkRejected) as e:
        sim.s.submit(ramp(held, delta_arm(0.1), sim.now), sim.now)
    assert e.value.reason == RejectReason.LATCHED
    n = len(sim.cmds)
    sim.run(1.0)
    np.testing.assert_array_equal(np.array(sim.cmds[n:]), np.tile(held, (len(sim.cmds) - n, 1)))
    assert sim.s.state == StreamerState.ESTOPPED
    sim.assert_within_limits(sim.s.envelope.stopping)
    ok, msg = sim.s.reset(sim.now)
    assert ok, msg
    assert sim.s.state == StreamerState.HOLDING
    sim.run(0.2)
    np.testing.assert_array_equal(sim.s.command, held)  # reset alone does not move anything
    sim.s.submit(ramp(held, delta_arm(0.1), sim.now), sim.now)
    sim.run(0.3)
    assert sim.s.state == StreamerState.FOLLOWING
    assert sim.s.reset(sim.now) == (False, "nothing to reset: state is following")
    sim.run(0.7)
    np.testing.assert_allclose(sim.s.command, held + delta_arm(0.1), atol=1e-6)
    assert sim.s.status().estops == 1


def test_estop_stops_faster_than_the_watchdog_with_scaled_limits():
    q0 = home_position()
    stops = {}
    for how in ("estop", "watchdog"):
        cfg = StreamerConfig(chunk_timeout=0.01, safety=SafetyConfig(limit_scale=0.5))
        sim = Sim(ChunkStreamer(q0, 0.0, cfg))
        sim.s.submit(ramp(q0, delta_arm(0.3), 0.0, n=20), 0.0)  # 0.3 rad over 1.27 s
        sim.run(0.5)
        if how == "estop":
            sim.s.estop(sim.now)
        else:
            sim.s._ref.times[-1] = sim.now - 0.02  # the chunk "ended": the watchdog fires next cycle
            sim.s._watchdog.feed(sim.now - 0.02)
        k = 0
        while np.any(np.abs(sim.s.velocity) > 1e-9):
            sim.run(DT)
            k += 1
        stops[how] = k
    assert stops["estop"] < stops["watchdog"]


def test_tracking_fault_stops_latches_and_resets():
    q0 = home_position()
    cfg = StreamerConfig(safety=SafetyConfig(tracking_error_threshold=0.1, tracking_error_cycles=5))
    sim = Sim(ChunkStreamer(q0, 0.0, cfg))
    sim.s.submit(ramp(q0, delta_arm(0.3), 0.0, n=20), 0.0)
    sim.run(0.3, feedback=lambda c: c + 0.05)  # lagging but within the threshold
    assert sim.s.state == StreamerState.FOLLOWING
    blocked = sim.s.command.copy()  # the arm hits something and stays here
    sim.run(0.8, feedback=lambda c: np.where(np.arange(14) == 1, blocked, c))
    assert sim.s.state == StreamerState.TRACKING_FAULT
    assert sim.s.status().tracking_faults == 1
    assert sim.s.status().worst_tracking_error > 0.1
    with pytest.raises(ChunkRejected):
        sim.s.submit(ramp(sim.s.command, delta_arm(0.1), sim.now), sim.now)
    sim.run(0.5)
    assert np.all(np.abs(sim.s.velocity) < 1e-9)
    sim.assert_within_limits()
    ok, _ = sim.s.reset(sim.now)
    assert ok and sim.s.state == StreamerState.HOLDING


def test_tracking_guard_ignores_grippers_short_spikes_and_nan_feedback():
    q0 = home_position()
    cfg = StreamerConfig(safety=SafetyConfig(tracking_error_threshold=0.1, tracking_error_cycles=5))
    sim = Sim(ChunkStreamer(q0, 0.0, cfg))

    def fb(c):
        f = c.copy()
        f[LEFT_GRIPPER] = c[LEFT_GRIPPER] + 50  # a grasped object keeps the fingers apart
        if sim.k % 5 == 0:
            f[0] += 1.0  # one bad cycle in five never reaches 5 in a row
        if sim.k % 7 == 0:
            f[3] = np.nan
        return f

    sim.run(1.0, feedback=fb)
    assert sim.s.state == StreamerState.HOLDING


def test_gripper_binarised_and_rate_limited():
    q0 = home_position()
    cfg = StreamerConfig(gripper_binarize_threshold=50.0)
    sim = Sim(ChunkStreamer(q0, 0.0, cfg))
    g = np.full((10, 14), q0)
    g[:, LEFT_GRIPPER], g[:, RIGHT_GRIPPER] = 45.0, 55.0
    sim.s.submit(ActionChunk.uniform(g, 0.0, 1 / 15), 0.0)
    sim.run(1.0)
    assert sim.s.command[LEFT_GRIPPER] == pytest.approx(0.0, abs=1e-6)
    assert sim.s.command[RIGHT_GRIPPER] == pytest.approx(100.0, abs=1e-6)
    v, _, _ = finite_differences(np.array(sim.cmds), DT)
    assert np.max(np.abs(v[:, LEFT_GRIPPER])) <= LIM.max_velocity[LEFT_GRIPPER] * (1 + REL_TOL)
    # 100 -> 0 at 150 units/s takes more than 0.66 s: the gripper really was rate limited.
    assert sim.cmds[60][LEFT_GRIPPER] > 0.5


class _FailingPlanner:
    def __init__(self, result):
        self.result = result

    def update(self, inp, out):
        if self.result is None:
            raise RuckigError("synthetic failure")
        return self.result


@pytest.mark.parametrize(
    "result",
    [
        Result.Error,
        Result.ErrorInvalidInput,
        Result.ErrorPositionalLimits,
        Result.ErrorExecutionTimeCalculation,
        Result.ErrorSynchronizationCalculation,
        None,
    ],
    ids=lambda r: getattr(r, "name", "RuckigError"),
)
def test_every_ruckig_failure_falls_back_to_a_limit_safe_stop(result):
    q0 = home_position()
    sim = Sim(ChunkStreamer(q0, 0.0, StreamerConfig(coast=0.0)))
    sim.s.submit(ramp(q0, delta_arm(0.6), 0.0, n=20), 0.0)
    sim.run(0.3)
    follower = sim.s._follower
    real = [jt.otg for jt in follower._joints]
    for jt in follower._joints:
        jt.otg = _FailingPlanner(result)
    sim.run(0.5)
    assert np.all(np.abs(sim.s.velocity) < 1e-9)  # failed planning -> braked to a stop
    name = getattr(result, "name", "exception")
    assert follower.counters[f"ruckig_{name}"] == 50 * len(follower._joints)  # every joint re-planned, every cycle
    for jt, otg in zip(follower._joints, real, strict=True):
        jt.otg = otg
    sim.s.submit(ramp(sim.s.command, delta_arm(0.1), sim.now), sim.now)
    sim.run(1.0)
    np.testing.assert_allclose(sim.s.command, sim.cmds[80] + delta_arm(0.1), atol=1e-6)
    sim.assert_within_limits()


def test_start_outside_the_margin_never_moves_further_out():
    q0 = home_position()
    lim = LIM
    q0[1] = lim.lower[1] + 0.01  # inside the joint limits but inside the 0.05 rad margin
    sim = Sim(ChunkStreamer(q0, 0.0))
    sim.run(0.5)
    np.testing.assert_array_equal(sim.s.command, q0)
    # A chunk asking to go to the joint limit: clipped to the margin, i.e. the joint moves inwards.
    target = q0.copy()
    target[1] = lim.lower[1]
    sim.s.submit(ActionChunk.uniform(np.stack([q0, target]), sim.now, 0.1), sim.now)
    sim.run(1.0)
    c = np.array(sim.cmds)
    assert np.all(c[:, 1] >= q0[1] - 1e-12)
    assert sim.s.command[1] == pytest.approx(sim.s.envelope.lower[1], abs=1e-6)
    assert sim.s.status().margin_clipped_chunks == 1


def test_rejected_chunk_leaves_the_current_plan_running():
    q0 = home_position()
    sim = Sim(ChunkStreamer(q0, 0.0, StreamerConfig(coast=0.0)))
    good = ramp(q0, delta_arm(0.2), 0.0)
    sim.s.submit(good, 0.0)
    sim.run(0.2)
    bad = np.array(good.positions)
    bad[3, 2] = np.nan
    with pytest.raises(ChunkRejected):
        sim.s.submit(ActionChunk.uniform(bad, sim.now, 1 / 15), sim.now)
    sim.run(1.0)
    np.testing.assert_allclose(sim.s.command, q0 + delta_arm(0.2), atol=1e-6)
    st = sim.s.status()
    assert st.rejections == {"non_finite": 1} and st.accepted == 1
    d = st.as_dict()
    assert d["rejected.non_finite"] == 1 and d["rejected_total"] == 1 and d["state"] == "stopped_by_watchdog"


def test_jittery_cycles_advance_by_the_measured_time_and_keep_wall_time_limits():
    # A loaded computer runs the 100 Hz timer with +-40 % jitter and a 0.1 s stall: the command
    # still keeps up with the time-indexed chunk and never moves faster than the limits allow
    # over the actual interval between two commands (a stall is not made up in one jump).
    rng = np.random.default_rng(3)
    q0 = home_position()
    s = ChunkStreamer(q0, 0.0)
    chunk = ActionChunk.uniform(q0 + np.outer(np.arange(40) * 0.02, delta_arm(1.0)), 0.0, 1 / 15)
    s.submit(chunk, 0.0)
    now, stamps, cmds = 0.0, [0.0], [s.command]
    while now < 2.0:
        now += 0.1 if abs(now - 1.0) < 0.005 else DT * rng.uniform(0.6, 1.4)
        stamps.append(now)
        cmds.append(s.step(now))
    t, c = np.array(stamps), np.array(cmds)
    speed = np.abs(np.diff(c, axis=0)) / np.minimum(np.diff(t), 2 * DT)[:, None]
    assert np.all(speed <= LIM.max_velocity * (1 + REL_TOL))
    ref = s.reference.sample(now)[0]
    assert np.max(np.abs(s.command - ref)) < 1e-3  # no lag builds up from slow or irregular cycles


def test_trajectory_arrays_reads_any_joint_trajectory_and_pads_ragged_rows():
    from types import SimpleNamespace as NS

    from atomvla_core.control.chunk import trajectory_arrays

    def point(pos, t):
        return NS(positions=pos, time_from_start=NS(sec=int(t), nanosec=int(round((t - int(t)) * 1e9))))

    msg = NS(
        joint_names=["a", "b"],
        header=NS(stamp=NS(sec=12, nanosec=500_000_000)),
        points=[point([1.0, 2.0], 0.0), point([3.0], 0.1)],  # the second row is short
    )
    pos, stamp, tfs, names = trajectory_arrays(msg)
    assert stamp == 12.5 and names == ["a", "b"] and tfs.tolist() == [0.0, 0.1]
    assert pos[0].tolist() == [1.0, 2.0] and pos[1, 0] == 3.0 and np.isnan(pos[1, 1])

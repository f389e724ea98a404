"""ChunkStreamer tracking (issue 14 part 1): chunk ends carry the motion on, chunk switches blend,
and the command follows the intended motion about as closely as linear interpolation, within
the limits. Synthetic clock only."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from atomvla_core.control import ActionChunk, ChunkReference, ChunkStreamer, finite_differences
from atomvla_core.control.reference import ChunkBlend, SmoothReference
from atomvla_core.robot import ARM_INDICES, home_position, load_joint_limits

DT = 0.01
POLICY_DT = 1 / 15
ARM = np.array(ARM_INDICES)
LIM = load_joint_limits()
REL_TOL = 1e-6


def within_limits(cmds: np.ndarray, s: ChunkStreamer) -> None:
    lim = s.envelope.following
    v, a, j = finite_differences(cmds, DT)
    assert np.max(np.abs(v) / lim.max_velocity) <= 1 + REL_TOL
    assert np.max(np.abs(a) / lim.max_acceleration) <= 1 + REL_TOL
    assert np.max(np.abs(j) / lim.max_jerk) <= 1 + REL_TOL


def drive(intended, arrivals, latency: float, seconds: float, q0: np.ndarray):
    """Chunks of 10 steps sampled from intended(t) at 15 Hz, stamped `latency` before arrival."""
    s = ChunkStreamer(q0, 0.0)
    times = np.arange(1, int(round(seconds / DT))) * DT
    arrivals = list(arrivals)
    cmds, vel, lin, newest = [s.command], [s.velocity], [q0], None
    for now in times:
        while arrivals and arrivals[0] <= now + 1e-9:
            stamp = arrivals.pop(0) - latency
            newest = ActionChunk.uniform(intended(stamp + np.arange(10) * POLICY_DT), stamp, POLICY_DT)
            s.submit(newest, now)
        cmds.append(s.step(now))
        vel.append(s.velocity)
        ts = newest.stamp + newest.times_from_start
        lin.append(np.array([np.interp(now, ts, newest.positions[:, j]) for j in range(14)]))
    t = np.concatenate([[0.0], times])
    return s, t, np.array(cmds), np.array(vel), np.array(lin)


def test_late_chunks_on_a_constant_velocity_ramp_do_not_stop_the_arm():
    # 0.5 rad/s ramp; a chunk every 0.55 s with 0.1 s latency: each chunk ends 0.05 s before
    # the next arrives, and the 0.15 s lookahead runs past its end for 0.2 s of every 0.55 s.
    # The old streamer braked towards each chunk's last step (speed down to ~0) and surged;
    # now it slows to ~0.75x (the coast fades the end velocity, the blend takes that over).
    q0 = home_position()
    speed = 0.5
    towards_middle = np.sign(0.5 * (LIM.lower + LIM.upper) - q0)  # 2 s at 0.5 rad/s stays in range
    dirs = np.where(np.isin(np.arange(14), ARM), np.where(towards_middle == 0, 1.0, towards_middle), 0.0)

    def intended(t):
        return q0 + np.outer(np.asarray(t), speed * dirs)

    s, t, cmds, vel, _ = drive(intended, np.arange(0.0, 2.5, 0.55), 0.1, 2.5, intended(-0.1)[0])
    settled = t >= 1.0
    ratio = vel[settled][:, ARM] * dirs[ARM] / speed
    assert ratio.min() > 0.6, f"commanded speed fell to {ratio.min():.2f}x the ramp's at a chunk end"
    assert ratio.max() < 1.4, f"commanded speed surged to {ratio.max():.2f}x the ramp's"
    err = cmds[settled][:, ARM] - intended(t[settled])[:, ARM]
    assert np.sqrt(np.mean(err**2)) < 1e-2
    within_limits(cmds, s)
    assert s.status().watchdog_stops == 0


def test_consistent_chunks_track_the_intended_motion_as_well_as_linear_interpolation():
    # Chunks are exact samples of a smooth motion (a new one every 0.2 s, 0.1 s latency): the
    # command must be no further from the motion than linear interpolation between the chunk's
    # steps (1.5x allowed), and stay within every limit.
    q0 = home_position()
    rng = np.random.default_rng(4)
    f = rng.uniform(0.15, 0.4, 14)
    amp = 0.2 * LIM.max_velocity / (2 * np.pi * f)
    amp[~np.isin(np.arange(14), ARM)] = 0.0
    ph = rng.uniform(0, 2 * np.pi, 14)

    def intended(t):
        t = np.atleast_1d(np.asarray(t, dtype=float))[:, None]
        return q0 + amp * np.sin(2 * np.pi * f * t + ph)

    s, t, cmds, _, lin = drive(intended, np.arange(0.0, 5.0, 0.2), 0.1, 5.0, intended(-0.1)[0])
    settled = t >= 1.0
    truth = intended(t[settled])[:, ARM]
    rms = np.sqrt(np.mean((cmds[settled][:, ARM] - truth) ** 2))
    rms_linear = np.sqrt(np.mean((lin[settled][:, ARM] - truth) ** 2))
    assert rms <= 1.5 * rms_linear, (rms, rms_linear)
    within_limits(cmds, s)
    assert s.status().planner.get("fine_steps", 0) > 0  # the fine tracker did the following


def test_disagreeing_chunk_is_blended_in_not_stepped_to():
    # Two constant-velocity chunks 0.02 rad apart: the command moves across over the blend
    # (C2, within the limits), not in one cycle's worth of jerk.
    q0 = home_position()
    d = np.where(np.isin(np.arange(14), ARM), 0.3, 0.0)
    s = ChunkStreamer(q0, 0.0)
    s.submit(ActionChunk.uniform(q0 + np.outer(np.arange(20) * POLICY_DT, d), 0.0, POLICY_DT), 0.0)
    cmds = [s.command]
    for k in range(1, 61):
        cmds.append(s.step(k * DT))
    now = 0.6
    off = np.where(np.isin(np.arange(14), ARM), 0.02, 0.0)
    stamp = now - 0.1
    s.submit(ActionChunk.uniform(q0 + off + np.outer(stamp + np.arange(20) * POLICY_DT, d), stamp, POLICY_DT), now)
    for k in range(61, 160):
        cmds.append(s.step(k * DT))
    c = np.array(cmds)
    t = np.arange(len(c)) * DT
    err_new = c[:, ARM] - (q0 + off + np.outer(t, d))[:, ARM]
    assert np.all(np.abs(err_new[62]) > 0.015)  # right after the switch: still near the old chunk
    assert np.all(np.abs(err_new[-1]) < 1e-4)  # after the blend: on the new one
    within_limits(c, s)


@settings(max_examples=40, deadline=None)
@given(dp=st.floats(-1, 1), dv=st.floats(-2, 2), da=st.floats(-5, 5), T=st.floats(0.05, 1.0))
def test_blend_offset_starts_at_the_difference_and_ends_at_rest(dp, dv, da, T):
    b = ChunkBlend(1.0, T, (np.array([dp]), np.array([dv]), np.array([da])))
    p, v, a = b.offset(1.0)
    np.testing.assert_allclose([p[0], v[0], a[0]], [dp, dv, da], atol=1e-9)
    p, v, a = b.offset(1.0 + T)
    np.testing.assert_allclose([p[0], v[0], a[0]], [0, 0, 0], atol=1e-9)
    assert b.done(1.0 + T)
    e = 1e-7 * T
    for x in (0.1, 0.5, 0.9):
        t = 1.0 + x * T
        p0, v0, _ = b.offset(t)
        p1, v1, _ = b.offset(t + e)
        assert abs((p1 - p0)[0] / e - v0[0]) <= 1e-4 * (1 + abs(dp) / T + abs(dv) + abs(da) * T)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 40), coast=st.sampled_from([0.0, 0.1, 0.2]))
def test_reference_is_continuous_at_the_chunk_end_and_rests_where_the_coast_says(seed, n, coast):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * POLICY_DT
    q = home_position() + np.cumsum(rng.normal(0, 0.02, (n, 14)), axis=0)
    smooth = np.isin(np.arange(14), ARM)
    r = SmoothReference(ChunkReference(q, t + 3.0, 3.0), smooth, coast)
    end = 3.0 + t[-1]
    before, after = r.state(end - 1e-9), r.state(end + 1e-9)
    for x, y in zip(before, after, strict=True):
        if coast > 0:
            np.testing.assert_allclose(x[smooth], y[smooth], atol=1e-5)
    p, v, a = r.state(end + coast + 1e-6)
    np.testing.assert_allclose(p, r.rest, atol=1e-12)
    assert np.all(v == 0) and np.all(a == 0)
    np.testing.assert_allclose(r.rest[~smooth], q[-1, ~smooth])  # grippers stop on their last step

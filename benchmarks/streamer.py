"""ChunkStreamer against the usual ways of executing action chunks, on the same chunks (prints, never asserts).

    .venv/bin/python benchmarks/streamer.py [--quick] [--duration 20] [--seeds 3] [--seed 0] [--plot PNG]

Scenario: a smooth intended motion of both arms (within ~30 % of the velocity limits) and
gripper open/close events; the policy emits 10-step chunks at 15 Hz, computed from observations
0.1 s old, a new one every 0.2 s. Two variants per seed: "disagreeing" chunks each carry their
own offset (0.01 rad sd) and per-step noise (0.003 rad sd), as real policies' chunks do;
"consistent" chunks are exact samples of the intended motion. A third, "late", has consistent
chunks that arrive every 0.5 s with 0.15 s latency (the eval's scheduler): the lookahead runs past
the chunk in use and the next chunk comes after its end. Control runs at 100 Hz for 20 s of
synthetic time; every method sees the same chunks at the same cycles (--quick: one seed, 6 s).

  streamer   : atomvla_core.control.ChunkStreamer, default config (Ruckig, envelope, watchdog)
  zoh        : step through the newest chunk's targets at the policy rate, hold each one
  linear     : linear interpolation between the newest chunk's steps at the control rate
               (openpi- and LeRobot-style clients); holds the last step past the chunk's end
  slew       : linear, then the per-cycle velocity and acceleration clamped to the limits
  ensemble   : ACT-style temporal ensembling: at each cycle the weighted mean of every arrived
               chunk covering the present (linear in each), weights exp(-0.01 i), i = 0 oldest

Printed per scenario: medians over the seeds of the RMS error against the intended motion (arm in
rad, grippers in gripper units), of the peak velocity / acceleration / jerk of the command as a
multiple of the limit (finite differences at 100 Hz), and of the limit-violating cycles; the
streamer's ratios to each baseline; the streamer's per-cycle compute time. The plot (PNG, path
printed) shows arm RMS error against peak arm jerk, one point per method and scenario.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from atomvla_core.control import ActionChunk, ChunkRejected, ChunkStreamer, count_violations, finite_differences
from atomvla_core.robot import ARM_INDICES, GRIPPER_INDICES, home_position, load_joint_limits

DT = 0.01
POLICY_DT = 1 / 15
HORIZON = 10
SCENARIOS = {  # name: (noisy chunks, latency s, a new chunk every s)
    "consistent": (False, 0.1, 0.2),
    "disagreeing": (True, 0.1, 0.2),
    "late": (False, 0.15, 0.5),
}
METHODS = ("streamer", "zoh", "linear", "slew", "ensemble")
BASELINES = METHODS[1:]
ARM, GRIP = list(ARM_INDICES), list(GRIPPER_INDICES)


def intended(t: np.ndarray, rng: np.random.Generator, lim) -> np.ndarray:
    """Smooth 14-D motion: per arm joint a sum of two sines around home, grippers open/close."""
    q = np.tile(home_position(), (len(t), 1))
    for j in ARM_INDICES:
        for _ in range(2):
            f = rng.uniform(0.1, 0.4)  # Hz
            amp = 0.3 * lim.max_velocity[j] / (2 * np.pi * f) / 2  # two terms: <= 60 % of v_max together
            q[:, j] += amp * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    for g in GRIPPER_INDICES:
        q[:, g] = np.where((t % 8.0) < 4.0, 100.0, 0.0)  # open 4 s, closed 4 s
    return np.clip(q, lim.lower + 0.06, lim.upper - 0.06)


def make_chunks(duration: float, seed: int, noisy: bool, latency: float, every: float):
    rng = np.random.default_rng(seed)
    lim = load_joint_limits()
    chunks = []
    for arrival in np.arange(0.0, duration, every):
        stamp = arrival - latency
        ts = stamp + np.arange(HORIZON) * POLICY_DT
        q = intended(ts, np.random.default_rng(seed + 1), lim)
        if noisy:
            offset = rng.normal(0, 0.01, 14)  # this chunk's own opinion (rad)
            q[:, ARM] += offset[ARM] + rng.normal(0, 0.003, (HORIZON, 12))
        chunks.append((float(arrival), ActionChunk.uniform(np.clip(q, lim.lower, lim.upper), stamp, POLICY_DT)))
    return chunks, lim


def linear_at(chunk: ActionChunk, t: float) -> np.ndarray:
    ts = chunk.stamp + chunk.times_from_start
    return np.array([np.interp(t, ts, chunk.positions[:, j]) for j in range(14)])


class Slew:
    """Linear interpolation, then |v| <= V and |a| <= A per cycle (no jerk limit)."""

    def __init__(self, q0: np.ndarray, lim) -> None:
        self.p, self.v, self.lim = q0.copy(), np.zeros(14), lim

    def step(self, target: np.ndarray) -> np.ndarray:
        V, A = self.lim.max_velocity, self.lim.max_acceleration
        want = np.clip((target - self.p) / DT, -V, V)
        self.v = np.clip(want, self.v - A * DT, self.v + A * DT)
        self.p = self.p + self.v * DT
        return self.p.copy()


def ensemble_at(arrived: list[ActionChunk], t: float, k: float = 0.01) -> np.ndarray | None:
    live = [c for c in arrived if c.stamp <= t <= c.end_time]
    if not live:
        return None
    w = np.exp(-k * np.arange(len(live)))  # ACT: w_i = exp(-k i), i = 0 the oldest
    return np.sum([wi * linear_at(c, t) for wi, c in zip(w, live, strict=True)], axis=0) / w.sum()


def run(duration: float, seed: int, scenario: str) -> tuple[dict[str, dict[str, float]], np.ndarray, dict]:
    noisy, latency, every = SCENARIOS[scenario]
    chunks, lim = make_chunks(duration, seed, noisy, latency, every)
    n = int(round(duration / DT))
    times = np.arange(n) * DT
    start = intended(np.array([-latency]), np.random.default_rng(seed + 1), lim)[0]
    truth = intended(times, np.random.default_rng(seed + 1), lim)

    streamer = ChunkStreamer(start, 0.0)
    slew = Slew(start, lim)
    out = {m: [] for m in METHODS}
    compute = []
    k_chunk, newest, arrived = 0, None, []
    last = {"linear": start.copy(), "ensemble": start.copy()}
    for now in times:
        while k_chunk < len(chunks) and chunks[k_chunk][0] <= now + 1e-9:
            newest = chunks[k_chunk][1]
            arrived.append(newest)
            try:
                streamer.submit(newest, now)
            except ChunkRejected:
                pass  # counted in the streamer's status (printed)
            k_chunk += 1
        t0 = time.thread_time()
        out["streamer"].append(streamer.step(now))
        compute.append(time.thread_time() - t0)
        if newest is not None:
            i = int(np.clip(np.floor((now - newest.stamp) / POLICY_DT + 1e-9), 0, HORIZON - 1))
            out["zoh"].append(newest.positions[i].copy())
            last["linear"] = linear_at(newest, now)
            e = ensemble_at(arrived[-HORIZON:], now)
            if e is not None:
                last["ensemble"] = e
        else:
            out["zoh"].append(start.copy())
        out["linear"].append(last["linear"])
        out["slew"].append(slew.step(last["linear"]))
        out["ensemble"].append(last["ensemble"].copy())

    env = streamer.envelope
    skip = int(1.0 / DT)  # the first second: every method starts from rest onto a moving motion
    res = {}
    for m in METHODS:
        q = np.array(out[m])
        v, a, j = finite_differences(q, DT)
        r = {}
        for part, idx in (("arm", ARM), ("grip", GRIP)):
            r[f"{part} RMS"] = float(np.sqrt(np.mean((q[skip:, idx] - truth[skip:, idx]) ** 2)))
            for name, d, limit in (("v", v, lim.max_velocity), ("a", a, lim.max_acceleration), ("j", j, lim.max_jerk)):
                r[f"{part} peak {name}/lim"] = float(np.max(np.abs(d[:, idx]) / limit[idx]))
        r["violations"] = count_violations(q, DT, env.stopping, lim.lower, lim.upper)
        res[m] = r
    st = streamer.status()
    info = {
        "chunks": len(chunks),
        "accepted": st.accepted,
        "rejected": sum(st.rejections.values()),
        "watchdog_stops": st.watchdog_stops,
        "planner": dict(st.planner),
    }
    return res, np.array(compute) * 1e6, info


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=20.0, help="synthetic seconds per run")
    ap.add_argument("--seeds", type=int, default=3, help="seeds per scenario (medians are over them)")
    ap.add_argument("--seed", type=int, default=0, help="first seed")
    ap.add_argument("--quick", action="store_true", help="one seed, 6 s per run")
    ap.add_argument(
        "--plot",
        type=Path,
        default=None,
        help="PNG of arm RMS error against peak arm jerk (default out/bench/streamer_tracking_vs_jerk.png,"
        " --quick: ..._quick.png)",
    )
    args = ap.parse_args()
    if args.plot is None:
        args.plot = Path(f"out/bench/streamer_tracking_vs_jerk{'_quick' if args.quick else ''}.png")
    seeds = [args.seed] if args.quick else list(range(args.seed, args.seed + args.seeds))
    duration = 6.0 if args.quick else args.duration

    medians: dict[str, dict[str, dict[str, float]]] = {}
    for scenario in SCENARIOS:
        runs, cpu, infos = [], [], []
        for seed in seeds:
            r, c, info = run(duration, seed, scenario)
            runs.append(r)
            cpu.append(c)
            infos.append(info)
        med = {m: {k: float(np.median([r[m][k] for r in runs])) for k in runs[0][m]} for m in METHODS}
        medians[scenario] = med
        noisy, latency, every = SCENARIOS[scenario]
        c = np.concatenate(cpu)
        print(
            f"\n== {scenario} chunks: {len(seeds)} seed(s) x {duration:g} s at {1 / DT:g} Hz, {infos[0]['chunks']} chunks per run "
            f"({HORIZON} steps at {1 / POLICY_DT:g} Hz, latency {latency} s, every {every} s), 14 DoF; medians over seeds"
        )
        keys = list(med["streamer"])
        print(f"{'method':10s} " + " ".join(f"{k:>15s}" for k in keys))
        for m in METHODS:
            print(f"{m:10s} " + " ".join(f"{med[m][k]:15.4g}" for k in keys))
        print(
            "streamer / baseline:   "
            + "   ".join(
                f"{b}: arm RMS {med['streamer']['arm RMS'] / med[b]['arm RMS']:.3g}x, grip RMS "
                f"{med['streamer']['grip RMS'] / med[b]['grip RMS']:.3g}x, arm jerk "
                f"{med['streamer']['arm peak j/lim'] / med[b]['arm peak j/lim']:.3g}x"
                for b in BASELINES
            )
        )
        print(
            f"streamer: per-cycle thread CPU p50 {np.percentile(c, 50):.0f} us, p99 {np.percentile(c, 99):.0f} us; "
            f"accepted {[i['accepted'] for i in infos]}, rejected {[i['rejected'] for i in infos]}, "
            f"watchdog stops {[i['watchdog_stops'] for i in infos]}, planner {infos[0]['planner'] or {}}"
        )

    print(
        "\n== goal (issue 14): arm RMS vs intended <= 1.5x linear (consistent), <= 1.0x linear (disagreeing), 0 violations"
    )
    for scenario in ("consistent", "disagreeing", "late"):
        med = medians[scenario]
        ratio = med["streamer"]["arm RMS"] / med["linear"]["arm RMS"]
        print(
            f"{scenario:12s} streamer/linear arm RMS {ratio:.3f}x; streamer violations {med['streamer']['violations']:g}, "
            f"peak v/a/j over limit {med['streamer']['arm peak v/lim']:.3f}/{med['streamer']['arm peak a/lim']:.3f}/"
            f"{med['streamer']['arm peak j/lim']:.3f}"
        )
    plot(medians, args.plot)


def plot(medians, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    markers = {"consistent": "o", "disagreeing": "s", "late": "^"}
    colors = dict(zip(METHODS, ("C3", "C0", "C1", "C2", "C4"), strict=True))
    for scenario, med in medians.items():
        for m in METHODS:
            x, y = med[m]["arm peak j/lim"], med[m]["arm RMS"]
            ax.scatter(
                x,
                y,
                marker=markers[scenario],
                color=colors[m],
                s=60,
                label=f"{m}" if scenario == "consistent" else None,
            )
            ax.annotate(f"{m} ({scenario[:4]})", (x, y), fontsize=7, xytext=(4, 3), textcoords="offset points")
    ax.axvline(1.0, color="k", lw=0.8, ls="--")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("peak arm jerk / jerk limit (finite differences, 100 Hz)")
    ax.set_ylabel("arm RMS error vs intended motion (rad)")
    ax.set_title("Chunk execution: tracking vs smoothness (o consistent, s disagreeing, ^ late)")
    ax.legend(fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"\nplot: {path.resolve()}")


if __name__ == "__main__":
    main()

"""PNG plots of the evaluation reports (matplotlib, Agg backend: no display needed).

Every function draws one figure into `path` and returns it. Arms are in rad, grippers in the
vendor unit 0..100, so they never share an axis.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from atomvla_core.robot import ARM_INDICES, GRIPPER_INDICES, JOINT_NAMES, LEFT_GRIPPER, RIGHT_GRIPPER

DPI = 100


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    _plt().close(fig)
    return path


def _short(name: str) -> str:
    return name.replace("_arm_joint", " j").replace("_gripper", " gripper")


def joint_tracks(
    path: Path,
    times_s: np.ndarray,
    recorded: np.ndarray,
    measured: np.ndarray | None,
    chunk_frames: np.ndarray,
    chunks: np.ndarray,
    dt: float,
    title: str,
    max_chunks: int = 60,
) -> Path:
    """14 panels (left arm + gripper | right arm + gripper): recorded command, measured state and
    the predicted chunks (every k-th, so the plot stays readable), each drawn over its horizon."""
    plt = _plt()
    from matplotlib.collections import LineCollection

    fig, axes = plt.subplots(7, 2, figsize=(13, 14), sharex=True)
    step = max(1, int(np.ceil(len(chunks) / max_chunks)))
    shown = np.arange(0, len(chunks), step)
    N = chunks.shape[1] if len(chunks) else 0
    t_chunks = times_s[chunk_frames[shown]][:, None] + np.arange(N)[None, :] * dt  # (K', N)
    for col, base in enumerate((0, 7)):
        for row in range(7):
            j = base + row
            ax = axes[row, col]
            if measured is not None:
                ax.plot(times_s, measured[:, j], color="0.7", lw=2.6, label="measured state")
            ax.plot(times_s, recorded[:, j], color="black", lw=1.4, label="recorded command")
            if len(shown):
                # One artist for all chunks (hundreds of Line2D make the figure slow to draw).
                segs = np.stack([t_chunks, chunks[shown, :, j]], axis=-1)
                ax.add_collection(
                    LineCollection(segs, colors="tab:orange", linewidths=0.9, alpha=0.7, label="predicted chunks")
                )
                ax.scatter(t_chunks[:, 0], chunks[shown, 0, j], s=4, color="tab:orange", zorder=3)
            ax.set_ylabel(_short(JOINT_NAMES[j]) + (" [0..100]" if j in GRIPPER_INDICES else " [rad]"), fontsize=8)
            if j in GRIPPER_INDICES:
                ax.set_ylim(-8, 108)
            ax.ticklabel_format(useOffset=False, axis="y")
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper left", fontsize=7, ncol=3)
    for col in range(2):
        axes[-1, col].set_xlabel("time [s]")
    fig.suptitle(
        f"{title}\npredicted chunks ({len(shown)} of {len(chunks)} shown, dot = step 0) vs recorded commands",
        fontsize=11,
    )
    fig.subplots_adjust(left=0.07, right=0.98, top=0.94, bottom=0.04, hspace=0.12, wspace=0.18)
    return _save(fig, path)


def error_vs_horizon(path: Path, mae: np.ndarray, rmse: np.ndarray, dt: float, title: str) -> Path:
    """Arm joints (rad) and grippers (0..100): MAE per joint against horizon step, mean and RMSE bold."""
    plt = _plt()
    N = mae.shape[0]
    steps = np.arange(N)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.5))
    cmap = plt.get_cmap("tab20")
    for n, j in enumerate(ARM_INDICES):
        a1.plot(steps, mae[:, j], lw=0.9, color=cmap(n), alpha=0.8, label=_short(JOINT_NAMES[j]))
    with np.errstate(invalid="ignore"):
        a1.plot(
            steps, np.nanmean(mae[:, list(ARM_INDICES)], axis=1), color="black", lw=2.5, label="MAE, all arm joints"
        )
        a1.plot(
            steps,
            np.sqrt(np.nanmean(rmse[:, list(ARM_INDICES)] ** 2, axis=1)),
            color="black",
            lw=2,
            ls="--",
            label="RMSE, all arm joints",
        )
    a1.set_title("arm joints")
    a1.set_ylabel("error [rad]")
    a1.legend(fontsize=6.5, ncol=2)
    for j, c in ((LEFT_GRIPPER, "tab:blue"), (RIGHT_GRIPPER, "tab:red")):
        a2.plot(steps, mae[:, j], color=c, lw=2, label=f"{_short(JOINT_NAMES[j])} MAE")
        a2.plot(steps, rmse[:, j], color=c, lw=1.5, ls="--", label=f"{_short(JOINT_NAMES[j])} RMSE")
    a2.set_title("grippers")
    a2.set_ylabel("error [0..100]")
    a2.legend(fontsize=7)
    for ax in (a1, a2):
        ax.set_xlabel(f"horizon step (x {dt * 1e3:.0f} ms)")
        ax.set_xticks(steps)
        ax.grid(alpha=0.3)
        ax.set_ylim(bottom=0)
    fig.suptitle(f"{title}: error of predicted step i vs the recorded command at t + i", fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


def _bars(ax, index: np.ndarray, steps: Sequence[str], times_s: np.ndarray, y: float, dt: float) -> None:
    colors = _plt().get_cmap("Set2")
    k = 0
    T = len(index)
    while k < T:
        e = k
        while e + 1 < T and index[e + 1] == index[k]:
            e += 1
        i = int(index[k])
        if i >= 0:
            x0, w = times_s[k], times_s[e] - times_s[k] + dt
            ax.broken_barh([(x0, w)], (y - 0.35, 0.7), color=colors(i % 8), edgecolor="black", lw=0.5)
            label = f"{i + 1}. {steps[i]}" if i < len(steps) else str(i + 1)
            ax.text(x0 + w / 2, y, label, ha="center", va="center", fontsize=7.5, clip_on=True)
        k = e + 1


def subtask_timeline(
    path: Path,
    times_s: np.ndarray,
    annotated,
    monitor,
    grippers: np.ndarray,
    dt: float,
    title: str,
    thresholds: Sequence[tuple[float, str]] = (),
) -> Path:
    """Rows: annotated subtasks, what the monitor's logic says; below: the gripper signals it uses
    (with the monitor's closed/open thresholds)."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(12, 4.8), sharex=True, gridspec_kw={"height_ratios": [1.2, 1]})
    rows = [(tl, name) for tl, name in ((annotated, "annotated"), (monitor, "monitor logic")) if tl is not None]
    for n, (tl, _) in enumerate(rows):
        _bars(a1, tl.index, tl.steps, times_s, len(rows) - 1 - n, dt)
    if monitor is not None:
        for ev in monitor.events:
            a1.axvline(ev["time_s"], color="tab:red", lw=0.8, ls=":")
    a1.set_yticks(range(len(rows)))
    a1.set_yticklabels([name for _, name in reversed(rows)])
    a1.set_ylim(-0.6, max(len(rows), 1) - 0.4)
    if not rows:
        a1.text(0.5, 0.5, "no annotation and no subtask plan", transform=a1.transAxes, ha="center")
    a1.set_title(f"{title}: subtask timeline (dotted: monitor advances)", fontsize=11)
    a2.plot(times_s, grippers[:, 0], color="tab:blue", label="left gripper (measured)")
    a2.plot(times_s, grippers[:, 1], color="tab:red", label="right gripper (measured)")
    if thresholds:
        for v, name in thresholds:
            a2.axhline(v, color="0.5", lw=0.8, ls="--")
            a2.text(times_s[0], v, f" {name} {v:g}", fontsize=6.5, color="0.4", va="bottom")
    a2.set_ylabel("0..100")
    a2.set_xlabel("time [s]")
    a2.legend(fontsize=7, loc="lower right")
    a2.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def latency_histogram(path: Path, latencies_ms: Sequence[float], title: str, budget_ms: float | None = None) -> Path:
    plt = _plt()
    a = np.asarray(latencies_ms, float)
    fig, ax = plt.subplots(figsize=(7, 3.8))
    if a.size:
        ax.hist(a, bins=min(30, max(5, a.size // 3)), color="tab:blue", alpha=0.8)
        for q, ls in ((0.5, "-"), (0.9, "--")):
            v = float(np.quantile(a, q))
            ax.axvline(v, color="black", ls=ls, lw=1.2, label=f"p{int(q * 100)} = {v:.1f} ms")
    else:
        ax.text(0.5, 0.5, "no measurements", transform=ax.transAxes, ha="center")
    if budget_ms is not None:
        ax.axvline(budget_ms, color="tab:red", lw=1.2, label=f"one policy step = {budget_ms:.0f} ms")
    ax.set_xlabel("predict_chunk wall time [ms]")
    ax.set_ylabel("calls")
    ax.set_title(f"{title}: inference latency ({a.size} calls, warm-up excluded)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def success_rates(path: Path, rows: Sequence[dict], title: str) -> Path:
    """rows: {"perturbation", "successes", "episodes", "rate", "ci95": [lo, hi]} -> bars with Wilson intervals."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(max(5, 1.4 * len(rows) + 2), 4))
    x = np.arange(len(rows))
    rate = np.array([r["rate"] for r in rows]) * 100
    lo = np.array([r["ci95"][0] for r in rows]) * 100
    hi = np.array([r["ci95"][1] for r in rows]) * 100
    ax.bar(x, rate, color="tab:green", alpha=0.8)
    ax.errorbar(x, rate, yerr=[rate - lo, hi - rate], fmt="none", ecolor="black", capsize=6, lw=1.3)
    for i, r in enumerate(rows):
        ax.text(i, hi[i] + 2, f"{r['successes']}/{r['episodes']}", ha="center", fontsize=9)
    ax.set_xticks(x)
    ax.set_xticklabels([r["perturbation"] for r in rows])
    ax.set_ylim(0, 110)
    ax.set_ylabel("success rate [%]")
    ax.set_title(f"{title}: closed-loop success, 95 % Wilson interval", fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def sim_episode_tracks(
    path: Path, times_s: np.ndarray, command: np.ndarray, measured: np.ndarray, chunk_times: Sequence[float], title: str
) -> Path:
    """Commands the streamer sent and the measured joints of one closed-loop episode."""
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(12, 6), sharex=True)
    for col, (arm, g, side) in enumerate(((range(0, 6), LEFT_GRIPPER, "left"), (range(7, 13), RIGHT_GRIPPER, "right"))):
        ax = axes[0, col]
        cmap = plt.get_cmap("tab10")
        for n, j in enumerate(arm):
            ax.plot(times_s, command[:, j], color=cmap(n), lw=1.2, label=f"j{n + 1}")
            ax.plot(times_s, measured[:, j], color=cmap(n), lw=0.8, ls="--")
        ax.set_title(f"{side} arm: command (solid) vs measured (dashed)", fontsize=9)
        ax.set_ylabel("rad")
        ax.legend(fontsize=7, ncol=6, loc="upper left")
        axg = axes[1, col]
        axg.plot(times_s, command[:, g], color="black", lw=1.2, label="command")
        axg.plot(times_s, measured[:, g], color="tab:orange", lw=1.0, ls="--", label="measured")
        if len(chunk_times):
            axg.plot(chunk_times, np.full(len(chunk_times), -2.0), "|", color="tab:green", ms=9, label="chunk accepted")
        axg.set_ylim(-8, 108)
        axg.set_ylabel(f"{side} gripper [0..100]")
        axg.set_xlabel("sim time [s]")
        axg.legend(fontsize=7, loc="center right")
        for a in (ax, axg):
            a.ticklabel_format(useOffset=False, axis="y")
            a.grid(alpha=0.3)
    fig.suptitle(f"{title}: the streamer's commands and the measured joints", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def image_strip(path: Path, images: Sequence[np.ndarray], labels: Sequence[str], title: str) -> Path:
    plt = _plt()
    n = max(1, len(images))
    cols = min(n, 5)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(2.8 * cols, 2.0 * rows + 0.6), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, img, lab in zip(
        axes.ravel(), images, labels, strict=False
    ):  # strict=False: the grid has >= len(images) axes; the rest stay blank
        ax.imshow(img)
        ax.set_title(lab, fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)

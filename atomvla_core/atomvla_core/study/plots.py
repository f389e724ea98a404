"""The study report's figures (PNG, matplotlib Agg): success per task, row and setting with Wilson
intervals; GRPO's reward, KL and each reward term's within-group spread over training; the
reward-vs-sim scatter of `study reward-check`. Each function draws one figure and returns its path.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from atomvla_core.eval.plots import _plt, _save


def success_by_task(path: Path, cells: Sequence, rows: Sequence[str], tasks: Sequence[str], seed_range: str) -> Path:
    """Grouped bars, one panel per setting (standard, ge): success of every row on every task, with
    the cell's Wilson 95 % interval as the error bar. Cells missing are left out (no bar)."""
    plt = _plt()
    index = {(c.row, c.task, c.setting): c for c in cells if c.range == seed_range}
    settings = [s for s in ("standard", "ge") if any(k[2] == s for k in index)]
    fig, axes = plt.subplots(1, max(1, len(settings)), figsize=(5.5 * max(1, len(settings)), 3.8), squeeze=False)
    width = 0.8 / max(1, len(rows))
    x = np.arange(len(tasks))
    for ax, setting in zip(axes[0], settings, strict=False):
        for j, row in enumerate(rows):
            got = [(i, index[(row, t, setting)]) for i, t in enumerate(tasks) if (row, t, setting) in index]
            if not got:
                continue
            xs = np.array([x[i] + (j - (len(rows) - 1) / 2) * width for i, _ in got])
            rate = np.array([c.successes / c.n for _, c in got])
            lo = np.array([c.wilson95[0] for _, c in got])
            hi = np.array([c.wilson95[1] for _, c in got])
            ax.bar(xs, 100 * rate, width, label=row)
            ax.errorbar(xs, 100 * rate, yerr=100 * np.vstack([rate - lo, hi - rate]), fmt="none", ecolor="k", lw=0.8)
        ax.set_xticks(x, list(tasks), rotation=20, ha="right", fontsize=8)
        ax.set_ylim(0, 100)
        ax.set_ylabel("success (%)")
        ax.set_title(f"{setting} ({seed_range} seeds)", fontsize=10)
        ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def grpo_curves(path: Path, runs: Mapping[str, Sequence[dict]]) -> Path:
    """Per GRPO row (metrics.jsonl records): mean reward, KL to the SFT head, and each reward term's
    within-group spread (what its weight acts on), against the update step."""
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.6))
    for row, recs in runs.items():
        steps = [r["step"] for r in recs]
        axes[0].plot(steps, [r["reward_mean"] for r in recs], label=row)
        axes[1].plot(steps, [r["kl"] for r in recs], label=row)
        for term, style in (("e_sub", "-"), ("e_goal", "--"), ("deviation", ":")):
            key = f"{term}_group_std"
            if recs and key in recs[0]:
                axes[2].plot(steps, [r[key] for r in recs], style, label=f"{row} {term}")
    for ax, title in zip(axes, ("mean reward", "KL to the SFT head", "terms' within-group std"), strict=True):
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("GRPO update")
        ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def reward_vs_sim(path: Path, report: Mapping, scorer: str = "reward") -> Path:
    """Each candidate of a `study reward-check` report: its score (`scorer`, centred within its
    state, since GRPO only compares a state's own candidates) against the sim's progress toward the
    subgoal (centred likewise); the title carries the mean Spearman and its interval."""
    plt = _plt()
    states = report["states"]
    if not states or scorer not in states[0]["scores"]:
        scorer = "deviation"  # a report without a world model: the -D ranking
    fig, ax = plt.subplots(figsize=(5, 4))
    for s in states:
        sc, pr = np.asarray(s["scores"][scorer], float), np.asarray(s["progress"], float)
        ax.scatter(sc - sc.mean(), pr - pr.mean(), s=10, alpha=0.6)
    summ = report["summary"]["progress"].get(scorer, {})
    ci = summ.get("ci95") or [float("nan"), float("nan")]
    ax.set_xlabel(f"{scorer} score (centred per state)")
    ax.set_ylabel("sim progress to the subgoal, m (centred)")
    mean = summ.get("mean")
    ax.set_title(
        f"{report.get('task', '')}: Spearman {mean if mean is None else f'{mean:+.2f}'} "
        f"[{ci[0]:+.2f}, {ci[1]:+.2f}], {len(states)} states",
        fontsize=9,
    )
    fig.tight_layout()
    return _save(fig, path)


__all__ = ["grpo_curves", "reward_vs_sim", "success_by_task"]

"""Paired comparison of two closed-loop evaluations on the same episodes (`atomvla eval compare`).

Two policies (or one policy under two settings) evaluated on the same seeds and perturbations
face the same layouts, so their outcomes pair up episode by episode. The exact McNemar test uses
only the discordant pairs: under "no difference" each is equally likely to favour either side,
so the two-sided p-value is the binomial tail of min(b, c) of b + c at 1/2. An unpaired test on
the two rates would throw that pairing away and need far more episodes for the same power.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from .errors import EvalInputError
from .metrics import wilson_interval

Outcomes = dict[tuple[str, int], bool]  # (perturbation, seed) -> success


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value for b pairs won only by A and c won only by B."""
    if b < 0 or c < 0:
        raise ValueError(f"discordant counts must be >= 0, got {b}, {c}")
    n = b + c
    if n == 0:
        return 1.0
    k = min(b, c)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


def load_outcomes(run_dir: str | Path) -> Outcomes:
    """(perturbation, seed) -> success from an eval report folder (its metrics.json)."""
    path = Path(run_dir)
    if path.is_dir():
        path = path / "metrics.json"
    if not path.is_file():
        raise EvalInputError(f"{path} not found: pass a folder written by `atomvla eval sim/ros --out`")
    try:
        doc = json.loads(path.read_text())
        episodes = doc["episodes"]
        return {(str(e["perturbation"]), int(e["seed"])): bool(e["success"]) for e in episodes}
    except (ValueError, KeyError, TypeError) as exc:
        raise EvalInputError(f"{path}: not an evaluation's metrics.json ({exc})") from exc


@dataclass(frozen=True)
class PairedRow:
    """One perturbation (or 'all') of a paired comparison."""

    name: str
    pairs: int
    a_successes: int
    b_successes: int
    only_a: int  # pairs A succeeded and B failed
    only_b: int

    @property
    def p_value(self) -> float:
        return mcnemar_exact(self.only_a, self.only_b)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "pairs": self.pairs,
            "a": {"successes": self.a_successes, "ci95": list(wilson_interval(self.a_successes, self.pairs))},
            "b": {"successes": self.b_successes, "ci95": list(wilson_interval(self.b_successes, self.pairs))},
            "only_a": self.only_a,
            "only_b": self.only_b,
            "p_mcnemar": self.p_value,
        }


def _row(name: str, pairs: list[tuple[bool, bool]]) -> PairedRow:
    return PairedRow(
        name=name,
        pairs=len(pairs),
        a_successes=sum(a for a, _ in pairs),
        b_successes=sum(b for _, b in pairs),
        only_a=sum(a and not b for a, b in pairs),
        only_b=sum(b and not a for a, b in pairs),
    )


def compare_outcomes(a: Outcomes, b: Outcomes, pooled: tuple[str, ...] = ()) -> tuple[list[PairedRow], int]:
    """Rows per perturbation on the episodes both runs hold, then 'all' (and 'pooled' over the
    perturbations named in pooled, e.g. the GE set), and how many episodes only one run held."""
    common = sorted(set(a) & set(b))
    if not common:
        raise EvalInputError(
            "the two evaluations share no (perturbation, seed) episode: evaluate both on the same "
            "--seed/--episodes/--perturbation"
        )
    names = sorted({p for p, _ in common})
    rows = [_row(n, [(a[k], b[k]) for k in common if k[0] == n]) for n in names]
    if len(names) > 1:
        rows.append(_row("all", [(a[k], b[k]) for k in common]))
    chosen = [n for n in pooled if n in names]
    if len(chosen) > 1:
        rows.append(_row("+".join(chosen), [(a[k], b[k]) for k in common if k[0] in chosen]))
    return rows, len(set(a) ^ set(b))


def format_rows(rows: list[PairedRow], label_a: str, label_b: str) -> str:
    def cell(s: int, n: int) -> str:
        lo, hi = wilson_interval(s, n)
        return f"{s}/{n} = {100 * s / n:.0f} % ({100 * lo:.1f}-{100 * hi:.1f} %)"

    head = f"| perturbation | {label_a} | {label_b} | only {label_a} / only {label_b} | McNemar p |"
    lines = [head, "|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r.name} | {cell(r.a_successes, r.pairs)} | {cell(r.b_successes, r.pairs)} | "
            f"{r.only_a} / {r.only_b} | {r.p_value:.3g} |"
        )
    return "\n".join(lines)

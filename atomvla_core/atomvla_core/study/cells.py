"""Result cells: one record per (row, task, setting) of a results table, and the tables made from them.

A cell (the study's results/*/cells.json format, issue 27; keyed by row, task, setting and seed range):
    {"row": "stage6", "checkpoint": "checkpoints/demo", "task": "cube_to_bowl", "setting": "height",
     "seeds": [5000, ...], "outcomes": [0, 1, ...], "n": 20, "successes": 10, "wilson95": [0.299, 0.701],
     "source": "runs/.../metrics.json", "range": "test"}
setting: standard (the unperturbed task) / position / distractor / height / paraphrase, another
named setting (an instruction wording), or `ge`: the four perturbations in equal shares on the same
seeds. A ge cell lists each seed once per perturbation (seeds and outcomes in the same order).

Intervals and tests respect that pairing. Episodes of one setting are independent layouts: Wilson
95 % and, between two rows on the same seeds, the exact McNemar test. A ge cell's four episodes of
one seed share its layout, so pooling them as 4n independent trials understates the uncertainty:
its interval is a percentile bootstrap over seeds (the seed is the resampled unit) and the paired
test between two rows an exact sign-flip permutation test on the per-seed differences (Monte Carlo
beyond 2^20 sign patterns, with a fixed seed).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from atomvla_core.eval.compare import mcnemar_exact
from atomvla_core.eval.errors import EvalInputError
from atomvla_core.eval.metrics import wilson_interval

GE_PERTURBATIONS = ("position", "distractor", "height", "paraphrase")
SETTING_OF = {"none": "standard"}  # eval sim's perturbation name -> the table's setting
BOOTSTRAP_DRAWS = 20_000
EXACT_FLIPS_UP_TO = 20  # seeds with a nonzero difference; beyond it the permutation test samples


@dataclass
class Cell:
    row: str
    checkpoint: str
    task: str
    setting: str
    seeds: list[int]
    outcomes: list[int]
    n: int = 0
    successes: int = 0
    wilson95: list[float] = field(default_factory=list)
    source: str = ""
    range: str = ""  # development / test, from the seeds

    def __post_init__(self) -> None:
        if len(self.seeds) != len(self.outcomes):
            raise EvalInputError(f"cell {self.key}: {len(self.seeds)} seeds but {len(self.outcomes)} outcomes")
        if any(o not in (0, 1) for o in self.outcomes):
            raise EvalInputError(f"cell {self.key}: outcomes must be 0/1")
        self.n, self.successes = len(self.outcomes), int(sum(self.outcomes))
        self.wilson95 = [round(x, 4) for x in wilson_interval(self.successes, self.n)]
        if not self.range:
            self.range = seed_range(self.seeds)

    @property
    def key(self) -> tuple[str, str, str, str]:
        return (self.row, self.task, self.setting, self.range)

    def per_seed(self) -> dict[int, list[int]]:
        out: dict[int, list[int]] = {}
        for s, o in zip(self.seeds, self.outcomes, strict=True):
            out.setdefault(int(s), []).append(int(o))
        return out

    def interval95(self) -> tuple[float, float]:
        """Wilson for one setting; the seed bootstrap where seeds repeat (a ge cell)."""
        return units_interval(self.per_seed())


def seed_range(seeds: Iterable[int]) -> str:
    from atomvla_core.seeds import DEV_SEEDS, TEST_SEEDS

    s = set(int(x) for x in seeds)
    if s and all(x in TEST_SEEDS for x in s):
        return "test"
    if s and all(x in DEV_SEEDS for x in s):
        return "development"
    return "mixed"


def seed_bootstrap(per_seed: dict[int, list[int]], draws: int = BOOTSTRAP_DRAWS, seed: int = 0) -> tuple[float, float]:
    """95 % percentile interval of the success rate, resampling whole seeds (each with all its episodes)."""
    groups = list(per_seed.values())
    k = len(groups)
    sums = np.array([sum(g) for g in groups], dtype=np.float64)
    sizes = np.array([len(g) for g in groups], dtype=np.float64)
    idx = np.random.default_rng(seed).integers(0, k, size=(draws, k))
    rates = sums[idx].sum(1) / sizes[idx].sum(1)
    lo, hi = np.quantile(rates, [0.025, 0.975])
    return float(lo), float(hi)


def cells_from_metrics(
    path: str | Path, row: str, checkpoint: str | None = None, setting: str | None = None, ge: bool = True
) -> list[Cell]:
    """The cells of one `eval sim` report: one per perturbation (`setting` renames a lone one, e.g.
    a test wording), plus the ge cell when all four GE perturbations ran on the same seeds."""
    p = Path(path)
    if p.is_dir():
        p = p / "metrics.json"
    try:
        doc = json.loads(p.read_text())
        episodes = doc["episodes"]
        task = str(doc.get("config", {}).get("task", ""))
        ckpt = checkpoint or str(doc.get("checkpoint", ""))
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise EvalInputError(f"{p}: not an eval report's metrics.json ({e})") from None
    by: dict[str, list[tuple[int, int]]] = {}
    for ep in episodes:
        by.setdefault(str(ep["perturbation"]), []).append((int(ep["seed"]), int(bool(ep["success"]))))
    if setting is not None and len(by) != 1:
        raise EvalInputError(f"{p}: --setting names one setting, the report has {sorted(by)}")
    cells = []
    for pert, rows in by.items():
        rows.sort()
        name = setting or SETTING_OF.get(pert, pert)
        cells.append(Cell(row, ckpt, task, name, [s for s, _ in rows], [o for _, o in rows], source=str(path)))
    if ge and all(q in by for q in GE_PERTURBATIONS):
        seeds = [sorted(s for s, _ in by[q]) for q in GE_PERTURBATIONS]
        if all(s == seeds[0] for s in seeds):
            rows = [r for q in GE_PERTURBATIONS for r in sorted(by[q])]
            cells.append(Cell(row, ckpt, task, "ge", [s for s, _ in rows], [o for _, o in rows], source=str(path)))
    return cells


def combine(cells: Sequence[Cell], setting: str, row: str | None = None) -> Cell:
    """Several cells (e.g. one per test wording, on the same seeds) as one, clustered by seed."""
    if not cells:
        raise EvalInputError("nothing to combine")
    first = cells[0]
    seeds = [s for c in cells for s in c.seeds]
    outcomes = [o for c in cells for o in c.outcomes]
    src = ",".join(c.source for c in cells)
    return Cell(row or first.row, first.checkpoint, first.task, setting, seeds, outcomes, source=src)


def load_cells(path: str | Path) -> list[Cell]:
    p = Path(path)
    if not p.is_file():
        return []
    return [Cell(**{k: v for k, v in d.items() if k in Cell.__dataclass_fields__}) for d in json.loads(p.read_text())]


def save_cells(path: str | Path, cells: Sequence[Cell]) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    # one cell a line: diffs of the file show which cells changed
    Path(path).write_text("[\n" + ",\n".join(json.dumps(asdict(c)) for c in cells) + "\n]\n")


def merge_cells(old: Sequence[Cell], new: Sequence[Cell]) -> list[Cell]:
    """`new` replaces cells of the same (row, task, setting, seed range); order: first appearance."""
    out = {c.key: c for c in old}
    for c in new:
        out[c.key] = c
    return list(out.values())


# ---------------------------------------------------------------- paired tests
@dataclass(frozen=True)
class Paired:
    only_a: int  # seeds (or seed x setting episodes) won by A alone
    only_b: int
    p: float
    method: str  # "mcnemar" | "sign-flip"


def paired_test(a: Cell, b: Cell) -> Paired:
    """A against B on the seeds they share (both cells of one setting, or both ge)."""
    return paired_units(a.per_seed(), b.per_seed(), f"{a.key} and {b.key}")


def paired_units(pa: dict, pb: dict, what: str = "the two rows") -> Paired:
    """A against B on the units (layouts: a seed, or a (task, seed) pair) they share: the exact McNemar
    test where each unit is one episode, else the sign-flip test on the per-unit differences."""
    common = sorted(set(pa) & set(pb))
    if not common:
        raise EvalInputError(f"{what} share no seeds: they cannot be paired")
    if any(len(pa[s]) != len(pb[s]) for s in common):
        raise EvalInputError(f"{what} have different episodes per seed")
    only_a = sum(int(x and not y) for s in common for x, y in zip(pa[s], pb[s], strict=True))
    only_b = sum(int(y and not x) for s in common for x, y in zip(pa[s], pb[s], strict=True))
    if all(len(pa[s]) == 1 for s in common):
        return Paired(only_a, only_b, mcnemar_exact(only_a, only_b), "mcnemar")
    diffs = np.array([sum(pb[s]) - sum(pa[s]) for s in common], dtype=np.int64)
    return Paired(only_a, only_b, sign_flip_p(diffs), "sign-flip")


def units_interval(per_unit: dict) -> tuple[float, float]:
    """Wilson where each unit is one episode; the bootstrap over units where they repeat."""
    if all(len(v) == 1 for v in per_unit.values()):
        return wilson_interval(sum(v[0] for v in per_unit.values()), len(per_unit))
    return seed_bootstrap(per_unit)


def pool_tasks(cells: Sequence[Cell]) -> dict[tuple[str, int], list[int]]:
    """One row's cells of one setting over several tasks, keyed by layout (task, seed): seed 5000 of
    two tasks is two different scenes, so two units."""
    out: dict[tuple[str, int], list[int]] = {}
    for c in cells:
        if any(c.task == t for t, _ in out):
            raise EvalInputError(f"pool_tasks: two cells of task {c.task}")
        out.update({(c.task, s): o for s, o in c.per_seed().items()})
    return out


def sign_flip_p(diffs: np.ndarray, draws: int = 200_000, seed: int = 0) -> float:
    """Two-sided p of |sum(d)| under random signs of each seed's difference (exact when few)."""
    d = np.asarray(diffs, dtype=np.int64)
    d = d[d != 0]
    if len(d) == 0:
        return 1.0
    obs = abs(int(d.sum()))
    if len(d) <= EXACT_FLIPS_UP_TO:
        signs = ((np.arange(2 ** len(d))[:, None] >> np.arange(len(d))) & 1) * 2 - 1
        totals = np.abs(signs @ d)
        return float(np.mean(totals >= obs))
    signs = np.random.default_rng(seed).choice(np.array([-1, 1]), size=(draws, len(d)))
    return float((np.sum(np.abs(signs @ d) >= obs) + 1) / (draws + 1))


# ---------------------------------------------------------------- tables
def _pct(x: float) -> str:
    return f"{100 * x:.1f}".rstrip("0").rstrip(".")


def cell_text(c: Cell, bold: bool = False, interval: bool = True) -> str:
    rate = c.successes / c.n if c.n else 0.0
    lo, hi = c.interval95()
    text = f"{c.successes}/{c.n} = {_pct(rate)} %" + (f" ({_pct(lo)}-{_pct(hi)} %)" if interval else "")
    return f"**{text}**" if bold else text


def _p(p: float) -> str:
    if p >= 0.995:
        return "1"
    if p < 1e-3:
        return f"{p:.1e}"
    return f"{p:.2g}" if p < 0.1 else f"{p:.2f}"


def comparison_table(
    cells: Sequence[Cell],
    task: str,
    rows: tuple[str, str],
    settings: Sequence[str],
    title: str,
    labels: dict[str, str],
    seed_range: str = "test",
) -> str:
    """Two rows side by side per setting, paired: the settings down, A and B across, then the test."""
    index = {c.key: c for c in cells}
    a, b = rows
    head = f"| {title} | {labels.get(a, a)} | {labels.get(b, b)} | only A / only B | p (test) |"
    out = [head, "|---|---|---|---|---|"]
    for s in settings:
        ca, cb = index.get((a, task, s, seed_range)), index.get((b, task, s, seed_range))
        if ca is None or cb is None:
            raise EvalInputError(f"no cell for {(a if ca is None else b, task, s, seed_range)}")
        t = paired_test(ca, cb)
        name = {"standard": "none (ST)", "ge": "GE (equal shares, seed-clustered)"}.get(s, s)
        out.append(
            f"| {name} | {cell_text(ca, interval=False)} | {cell_text(cb, bold=True)} | {t.only_a} / {t.only_b} | "
            f"{_p(t.p)} ({t.method}) |"
        )
    return "\n".join(out)


def ungrouped_p_value(a: Cell, b: Cell) -> float:
    """McNemar on every episode as if independent (what the clustered test replaces; for the note)."""
    pa, pb = a.per_seed(), b.per_seed()
    pairs = [(x, y) for s in sorted(set(pa) & set(pb)) for x, y in zip(pa[s], pb[s], strict=True)]
    return mcnemar_exact(sum(int(x and not y) for x, y in pairs), sum(int(y and not x) for x, y in pairs))


def _rate_text(per_unit: dict, interval: bool = True) -> str:
    k = sum(sum(v) for v in per_unit.values())
    n = sum(len(v) for v in per_unit.values())
    lo, hi = units_interval(per_unit)
    return f"{k}/{n} = {_pct(k / n if n else 0.0)} %" + (f" ({_pct(lo)}-{_pct(hi)} %)" if interval else "")


def study_table(
    cells: Sequence[Cell],
    rows: Sequence[str],
    tasks: Sequence[str],
    setting: str,
    seed_range: str = "test",
    labels: dict[str, str] | None = None,
    paper: dict[str, str] | None = None,
) -> str:
    """Rows down, tasks across, then all tasks pooled (each (task, seed) layout a unit) and, where
    given, the paper's figure for the row. A task not measured yet shows "-" (and so does the pool);
    a row with no cell at all is left out."""
    index = {c.key: c for c in cells}
    labels = labels or {}
    head = "| row | " + " | ".join(tasks) + " | all tasks |" + (" paper |" if paper else "")
    out = [head, "|---|" + "---|" * (len(tasks) + 1 + bool(paper))]
    for row in rows:
        mine = [index.get((row, t, setting, seed_range)) for t in tasks]
        if all(c is None for c in mine):
            continue
        line = f"| {labels.get(row, row)} | " + " | ".join(
            "-" if c is None else cell_text(c, interval=False) for c in mine
        )
        have = [c for c in mine if c is not None]
        pooled = _rate_text(pool_tasks(have)) if len(have) == len(tasks) else "-"
        line += f" | {pooled} |" + (f" {paper.get(row, '')} |" if paper else "")
        out.append(line)
    if len(out) == 2:
        raise EvalInputError(f"no row of {list(rows)} has a {setting} cell on the {seed_range} range")
    return "\n".join(out)


def claims_table(
    cells: Sequence[Cell],
    pairs: Sequence[tuple[str, str, str]],
    tasks: Sequence[str],
    settings: Sequence[str] = ("standard", "ge"),
    seed_range: str = "test",
) -> str:
    """Each claim's pair (claim, A, B), paired over all tasks pooled: per setting B's rate against A's,
    the layouts won by A alone / B alone and the exact test. A pair without every cell is left out
    (with none left, a sentence that says so)."""
    index = {c.key: c for c in cells}
    out = ["| claim (A -> B) | setting | A | B | only A / only B | p (test) |", "|---|---|---|---|---|---|"]
    for claim, a, b in pairs:
        for s in settings:
            ca = [index[k] for k in ((a, t, s, seed_range) for t in tasks) if k in index]
            cb = [index[k] for k in ((b, t, s, seed_range) for t in tasks) if k in index]
            if len(ca) < len(tasks) or len(cb) < len(tasks):
                continue
            pa, pb = pool_tasks(ca), pool_tasks(cb)
            t = paired_units(pa, pb, f"{a} and {b} ({s})")
            name = {"standard": "ST", "ge": "GE"}.get(s, s)
            out.append(
                f"| {claim} | {name} | {_rate_text(pa, False)} | {_rate_text(pb, False)} | "
                f"{t.only_a} / {t.only_b} | {_p(t.p)} ({t.method}) |"
            )
    if len(out) == 2:
        return f"No claim's pair has both rows measured on every task on the {seed_range} range yet."
    return "\n".join(out)

"""LIBERO results from the harness's episode records (main interpreter): success per task and per
suite with Wilson 95 % intervals, the LIBERO-PRO table in the paper's layout, an HTML report."""

from __future__ import annotations

import html
import json
from collections import defaultdict
from pathlib import Path

from atomvla_core.eval.metrics import wilson_interval

from .protocol import PRO_BASES, PRO_SUFFIXES


def _rate(successes: int, n: int) -> dict:
    lo, hi = wilson_interval(successes, n)
    return {"successes": successes, "trials": n, "rate": successes / n if n else None, "wilson95": [lo, hi]}


def summarise(episodes: list[dict]) -> dict:
    """{suite: {"overall": rate, "tasks": {task_id: rate + name and instruction}, "mean_steps": ...}}."""
    by_suite: dict[str, list[dict]] = defaultdict(list)
    for e in episodes:
        by_suite[e["suite"]].append(e)
    out: dict = {}
    for suite, eps in sorted(by_suite.items()):
        tasks: dict[int, list[dict]] = defaultdict(list)
        for e in eps:
            tasks[int(e["task_id"])].append(e)
        wall = sum(e["wall_s"] for e in eps)
        out[suite] = {
            "overall": _rate(sum(e["success"] for e in eps), len(eps)),
            "tasks": {
                k: {
                    **_rate(sum(e["success"] for e in v), len(v)),
                    "task": v[0]["task"],
                    "instruction": v[0]["instruction"],
                }
                for k, v in sorted(tasks.items())
            },
            "episodes_per_hour": 3600.0 * len(eps) / wall if wall > 0 else None,
            "mean_steps": sum(e["steps"] for e in eps) / len(eps),
            "render_share_of_steps": sum(e["render_steps"] for e in eps) / max(sum(e["steps"] + 10 for e in eps), 1),
        }
    return out


def pro_table(summary: dict) -> list[dict]:
    """Rows of the paper's LIBERO-PRO table: one per base suite present, columns Obj / Pos / Sem /
    Task (the _object / _swap / _lan / _task suites) and the base suite's own rate; None where a
    suite was not run."""
    rows = []
    for base in PRO_BASES:
        cols = {col: summary.get(base + suffix, {}).get("overall") for suffix, col in PRO_SUFFIXES.items()}
        if summary.get(base) is None and not any(cols.values()):
            continue
        rows.append({"suite": base, "original": summary.get(base, {}).get("overall"), **cols})
    return rows


def _pct(r: dict | None) -> str:
    if not r or not r["trials"]:
        return "–"
    lo, hi = r["wilson95"]
    return f"{r['successes']}/{r['trials']} = {100 * r['rate']:.1f} % ({100 * lo:.1f}-{100 * hi:.1f})"


def markdown_table(results: list[tuple[str, dict]]) -> str:
    """The LIBERO table of docs/results.md from result documents (`results/libero/*.json`, each an
    `eval libero` / `eval libero-pro` metrics.json): one row per (result, base suite), the base
    suite's own rate and its four PRO variants in the paper's columns; "not run" where a variant
    was not evaluated."""
    cols = list(PRO_SUFFIXES.values())
    lines = [
        "| result | policy | suite | original | " + " | ".join(cols) + " |",
        "|---|---|---|---|" + "---|" * len(cols),
    ]
    for name, doc in results:
        policy = str(doc.get("run", {}).get("policy", "?"))
        for row in doc.get("pro_table") or pro_table(doc.get("suites", {})):
            cells = [_md_pct(row.get("original"))] + [_md_pct(row.get(c)) for c in cols]
            lines.append(f"| `{name}` | `{policy}` | {row['suite']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _md_pct(r: dict | None) -> str:
    if not r or not r["trials"]:
        return "not run"
    lo, hi = r["wilson95"]
    return f"{r['successes']}/{r['trials']} = {100 * r['rate']:.0f} % ({100 * lo:.1f}-{100 * hi:.1f} %)"


def text_report(summary: dict) -> str:
    lines = []
    for suite, s in summary.items():
        lines.append(f"{suite}: {_pct(s['overall'])}  [{s['episodes_per_hour'] or 0:.0f} episodes/h]")
        for k, t in s["tasks"].items():
            lines.append(f"  task {k:2d} {_pct(t):<34} {t['instruction']}")
    rows = pro_table(summary)
    if any(r[c] for r in rows for c in PRO_SUFFIXES.values()):
        lines.append("LIBERO-PRO (success, Wilson 95 %):")
        lines.append(f"  {'suite':<16}{'original':<30}" + "".join(f"{c:<30}" for c in PRO_SUFFIXES.values()))
        for r in rows:
            lines.append(
                f"  {r['suite']:<16}{_pct(r['original']):<30}"
                + "".join(f"{_pct(r[c]):<30}" for c in PRO_SUFFIXES.values())
            )
    return "\n".join(lines)


def write_report(out: Path, episodes: list[dict], run: dict) -> dict:
    """metrics.json (summary, PRO table, run settings, every episode: the record results/libero/
    keeps) and index.html in OUT; returns the summary."""
    summary = summarise(episodes)
    metrics = {"run": run, "suites": summary, "pro_table": pro_table(summary), "episodes": episodes}
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1) + "\n")
    esc = html.escape
    parts = [
        "<!doctype html><meta charset=utf-8><title>LIBERO evaluation</title>",
        "<style>body{font-family:sans-serif;margin:2em}td,th{padding:2px 10px;text-align:left}</style>",
        f"<h1>LIBERO evaluation</h1><p>{esc(json.dumps(run.get('protocol', {})))}</p>",
        f"<p>policy: {esc(str(run.get('policy', '')))}</p>",
    ]
    for suite, s in summary.items():
        parts.append(
            f"<h2>{esc(suite)}: {esc(_pct(s['overall']))}</h2><table><tr><th>task</th><th>success</th><th>instruction</th></tr>"
        )
        for k, t in s["tasks"].items():
            parts.append(f"<tr><td>{k}</td><td>{esc(_pct(t))}</td><td>{esc(t['instruction'])}</td></tr>")
        parts.append("</table>")
    rows = pro_table(summary)
    if any(r[c] for r in rows for c in PRO_SUFFIXES.values()):
        head = "".join(f"<th>{c}</th>" for c in ("suite", "original", *PRO_SUFFIXES.values()))
        parts.append(f"<h2>LIBERO-PRO</h2><table><tr>{head}</tr>")
        for r in rows:
            cells = "".join(f"<td>{esc(_pct(r[c]))}</td>" for c in ("original", *PRO_SUFFIXES.values()))
            parts.append(f"<tr><td>{esc(r['suite'])}</td>{cells}</tr>")
        parts.append("</table>")
    videos = [e["video"] for e in episodes if e.get("video")]
    if videos:
        parts.append("<h2>Videos</h2>")
        parts += [f'<p>{esc(v)}<br><video src="{esc(v)}" controls width=256></video></p>' for v in videos]
    (out / "index.html").write_text("\n".join(parts) + "\n")
    return summary

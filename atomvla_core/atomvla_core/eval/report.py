"""Evaluation reports: REPORT_DIR/metrics.json + REPORT_DIR/index.html + REPORT_DIR/plots/*.png.

The HTML is self-contained apart from the PNGs beside it (no scripts, no external assets), so a
report folder can be copied, archived or opened from a file share.
"""

from __future__ import annotations

import datetime as _dt
import html
import json
import math
import re
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from atomvla_core.robot import GRIPPER_INDICES, JOINT_NAMES, LEFT_GRIPPER, RIGHT_GRIPPER

from . import plots

CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:24px auto;max-width:1280px;color:#222;padding:0 16px}
h1{font-size:1.6em;margin-bottom:4px} h2{margin-top:32px;border-bottom:1px solid #ddd;padding-bottom:4px}
h3{margin-top:22px} .meta{color:#666;font-size:.9em}
table{border-collapse:collapse;margin:10px 0;font-size:.9em} th,td{border:1px solid #ddd;padding:4px 9px;text-align:left}
th{background:#f4f4f4} td.num{text-align:right;font-variant-numeric:tabular-nums}
.warn{background:#fff6e0;border-left:4px solid #f0a000;padding:8px 12px;margin:10px 0}
.bad{background:#fdecec;border-left:4px solid #d33;padding:8px 12px;margin:10px 0}
.ok{background:#eef8ee;border-left:4px solid #3a3;padding:8px 12px;margin:10px 0}
img{max-width:100%;border:1px solid #eee;margin:6px 0} .cards{display:flex;flex-wrap:wrap;gap:12px}
.card{border:1px solid #ddd;border-radius:6px;padding:10px 14px;min-width:170px}
.card .v{font-size:1.5em;font-weight:600} .card .l{color:#666;font-size:.85em}
code{background:#f4f4f4;padding:1px 4px;border-radius:3px}
"""


def _e(x: Any) -> str:
    return html.escape(str(x))


def _fmt(x: Any, digits: int = 4, unit: str = "") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    if isinstance(x, float):
        return f"{x:.{digits}g}{unit}"
    return f"{x}{unit}"


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:.1f} %"


def _table(header: Iterable[str], rows: Iterable[Iterable[Any]]) -> str:
    h = "".join(f"<th>{_e(c)}</th>" for c in header)
    body = []
    for r in rows:
        cells = []
        for c in r:
            num = isinstance(c, (int, float)) or (
                isinstance(c, str) and re.fullmatch(r"[-+0-9.e ]+(%| ms| rad| s|°)?", c or "x")
            )
            cells.append(f"<td class='num'>{_e(c)}</td>" if num else f"<td>{_e(c)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><tr>{h}</tr>{''.join(body)}</table>"


def _card(value: str, label: str) -> str:
    return f"<div class='card'><div class='v'>{_e(value)}</div><div class='l'>{_e(label)}</div></div>"


def _foxglove(mcaps: list[Path], note: str = "") -> str:
    """How to watch these episodes in Foxglove: a link to each MCAP and to the committed layout."""
    from atomvla_core.viz.foxglove_bridge import layout_path

    layout = layout_path()
    items = "".join(
        f"<li><a href='{_e(Path(m).resolve().as_uri())}'>{_e(Path(m).name)}</a>: <code>atomvla viz {_e(m)}</code></li>"
        for m in mcaps
    )
    return (
        "<h2>Watch in Foxglove</h2><div class='meta'>"
        + (f"<ul>{items}</ul>" if items else _e(note))
        + f"Then open <code>ws://127.0.0.1:8765</code> in Foxglove and import the layout "
        f"<a href='{_e(layout.as_uri())}'>{_e(layout.name)}</a> (docs/foxglove/README.md).</div>"
    )


def _img(rel: str, alt: str) -> str:
    return f"<img src='{_e(rel)}' alt='{_e(alt)}'>"


def _page(title: str, body: str) -> str:
    return (
        f"<!doctype html><html><head><meta charset='utf-8'><title>{_e(title)}</title>"
        f"<style>{CSS}</style></head><body>{body}</body></html>\n"
    )


def _json_default(o: Any):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o) if np.isfinite(o) else None
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _clean(o: Any) -> Any:
    """NaN/inf -> None so metrics.json is strict JSON."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    return o


def prepare_report_dir(out: str | Path, overwrite: bool, resumable: bool = False) -> Path:
    """Create the report folder `out`; refuse (EvalInputError) to replace a report already there
    unless `overwrite` or (`resumable`: eval sim) the folder holds an episode store, whose episodes
    are then reused, extended with new seeds and reported again; and a path that is a file."""
    from .errors import EvalInputError

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise EvalInputError(f"--out {out} exists and is not a directory")
    resumable = resumable and (out / "episodes" / "run.json").is_file()  # the store refuses other settings
    if (out / "metrics.json").exists() and not overwrite and not resumable:
        raise EvalInputError(
            f"--out {out} already holds a report (metrics.json); pass --overwrite or choose another folder"
        )
    out.mkdir(parents=True, exist_ok=True)
    return out


def write_json(path: Path, doc: dict) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(
        json.dumps(_clean(json.loads(json.dumps(doc, default=_json_default))), indent=1, allow_nan=False) + "\n"
    )
    tmp.replace(path)
    return path


def _gripper_thresholds() -> list[tuple[float, str]]:
    from atomvla_core.subtasks.progress import ProgressConfig

    c = ProgressConfig()
    return [(c.gripper_closed_below, "monitor: closed below"), (c.gripper_open_above, "open above")]


def _slug(i: int, p: Path) -> str:
    return f"bag{i:02d}_" + re.sub(r"[^A-Za-z0-9_.-]+", "_", p.stem)[:40]


def _now() -> str:
    return _dt.datetime.now().astimezone().isoformat(timespec="seconds")


# ---------------------------------------------------------------- eval bag
def write_bag_report(result, out: str | Path) -> Path:
    """metrics.json, plots and index.html for a BagEvalResult; returns the index.html path."""
    out = Path(out)
    (out / "plots").mkdir(parents=True, exist_ok=True)
    doc = result.metrics()
    doc["created"] = _now()
    write_json(out / "metrics.json", doc)
    ov = doc["overall"]
    dt = 1.0 / result.config.fps

    err = result.combined_errors()
    plots.error_vs_horizon(out / "plots/error_vs_horizon.png", err.mae(), err.rmse(), dt, "all bags")
    lat_ms = [x * 1e3 for b in result.bags for x in b.latencies_s]
    plots.latency_histogram(out / "plots/latency.png", lat_ms, "all bags", budget_ms=dt * 1e3)

    he, ga, sm, la, st = ov["horizon_errors"], ov["gripper_agreement"], ov["smoothness"], ov["latency"], ov["subtasks"]
    parts = [
        "<h1>Offline evaluation on recorded bags</h1>",
        f"<div class='meta'>checkpoint <code>{_e(result.checkpoint or '-')}</code> · {ov['bags']} bag(s), "
        f"{ov['frames']} frames, {ov['chunks']} chunks of {ov['horizon']} steps at {result.config.fps:g} Hz · {_e(doc['created'])}</div>",
    ]
    for f, why in result.failures:
        parts.append(f"<div class='bad'><b>not evaluated:</b> {_e(f)}: {_e(why)}</div>")
    for b in result.bags:
        if b.damage:
            parts.append(f"<div class='warn'><b>{_e(b.path.name)}</b>: {_e(b.damage.line())}</div>")
    parts.append(
        "<div class='cards'>"
        + "".join(
            [
                _card(
                    _fmt(he["arm_mae_rad"], 3, " rad"),
                    f"arm MAE ({_fmt(np.degrees(he['arm_mae_rad']) if he['arm_mae_rad'] is not None else None, 3, '°')})",
                ),
                _card(_fmt(he["arm_rmse_rad"], 3, " rad"), "arm RMSE"),
                _card(_fmt(he["gripper_mae"], 3), "gripper MAE [0..100]"),
                _card(_pct(ga["overall"]), f"gripper open/closed agreement (≥ {ga['threshold']:g})"),
                _card(_fmt(sm["arm_jump_rad"]["mean"], 3, " rad"), "arm jump at chunk switch (mean)"),
                _card(_fmt(sm["arm_jump_to_step_ratio"], 3), "switch jump / in-chunk step"),
                _card(_fmt(la["p50_ms"], 3, " ms"), f"latency p50 (p90 {_fmt(la['p90_ms'], 3, ' ms')})"),
                _card(_pct(st["frame_agreement"]), "subtask: monitor agrees with annotation"),
            ]
        )
        + "</div>"
    )
    parts.append(_foxglove([b.path for b in result.bags]))
    parts.append("<h2>Error against horizon step</h2>")
    parts.append(_img("plots/error_vs_horizon.png", "error vs horizon"))
    N = ov["horizon"]
    parts.append(
        _table(
            ["step", "time", "arm MAE [rad]", "arm RMSE [rad]", "gripper MAE", "gripper agreement", "targets"],
            [
                [
                    i,
                    f"{i * dt * 1e3:.0f} ms",
                    _fmt(he["arm_mae_rad_per_step"][i]),
                    _fmt(he["arm_rmse_rad_per_step"][i]),
                    _fmt(he["gripper_mae_per_step"][i]),
                    _pct(ga["per_step"][i]),
                    he["targets_per_step"][i],
                ]
                for i in range(N)
            ],
        )
    )
    parts.append("<h3>Per joint (all steps)</h3>")
    parts.append(
        _table(
            ["joint", "MAE", "RMSE", "unit", "mean jump at switch"],
            [
                [
                    n,
                    _fmt(he["per_joint"][n]["mae"]),
                    _fmt(he["per_joint"][n]["rmse"]),
                    "0..100" if j in GRIPPER_INDICES else "rad",
                    _fmt(sm["per_joint_mean_jump"][n]),
                ]
                for j, n in enumerate(JOINT_NAMES)
            ],
        )
    )
    parts.append("<h2>Smoothness at chunk boundaries</h2>")
    parts.append(
        f"<p>Consecutive chunks predicted <i>s</i> = {result.config.stride} frame(s) apart (--stride): <b>jump</b> = |first step of the new chunk − "
        "the old chunk's step s| (what the robot sees at the switch); <b>overlap</b> = mean discrepancy over the steps both "
        "cover; <b>in-chunk step</b> = the chunk's own step size, for scale. At run time the policy node switches "
        "chunks every few steps; evaluate with --stride 3 to see that switch.</p>"
    )
    parts.append(
        _table(
            ["quantity", "mean", "p90", "max"],
            [
                [name, _fmt(sm[key]["mean"]), _fmt(sm[key]["p90"]), _fmt(sm[key]["max"])]
                for name, key in (
                    ("arm jump [rad]", "arm_jump_rad"),
                    ("arm jump, worst joint [rad]", "arm_jump_worst_joint_rad"),
                    ("arm overlap discrepancy [rad]", "arm_overlap_discrepancy_rad"),
                    ("arm in-chunk step [rad]", "arm_within_chunk_step_rad"),
                    ("gripper jump [0..100]", "gripper_jump"),
                    ("gripper overlap discrepancy", "gripper_overlap_discrepancy"),
                )
            ],
        )
    )
    parts.append("<h2>Inference latency</h2>")
    parts.append(_img("plots/latency.png", "latency histogram"))
    parts.append(
        _table(
            ["calls", "p50", "p90", "mean", "max", "warm-up call(s)"],
            [
                [
                    la["count"],
                    _fmt(la["p50_ms"], 4, " ms"),
                    _fmt(la["p90_ms"], 4, " ms"),
                    _fmt(la["mean_ms"], 4, " ms"),
                    _fmt(la["max_ms"], 4, " ms"),
                    ", ".join(f"{w:.0f} ms" for w in la["warmup_ms"]) or "–",
                ]
            ],
        )
    )

    parts.append("<h2>Bags</h2>")
    parts.append(
        _table(
            [
                "bag",
                "frames",
                "chunks",
                "arm MAE [rad]",
                "gripper agreement",
                "switch jump [rad]",
                "subtask agreement",
                "policy subtask",
                "status",
            ],
            [
                [
                    b.path.name,
                    b.frames,
                    len(b.chunks),
                    _fmt(m["horizon_errors"]["arm_mae_rad"]),
                    _pct(m["gripper_agreement"]["overall"]),
                    _fmt(m["smoothness"]["arm_jump_rad"]["mean"]),
                    _pct((m["subtasks"]["agreement"] or {}).get("frame_agreement")),
                    m["subtasks"]["policy_input"],
                    "damaged" if b.damage else ("notes" if b.notes else "ok"),
                ]
                for b, m in zip(result.bags, doc["bags"], strict=True)
            ],
        )
    )
    for i, (b, m) in enumerate(zip(result.bags, doc["bags"], strict=True)):
        slug = _slug(i, b.path)
        plots.joint_tracks(
            out / f"plots/{slug}_tracks.png", b.times_s, b.action, b.state, b.chunk_frames, b.chunks, dt, b.path.name
        )
        plots.error_vs_horizon(out / f"plots/{slug}_error.png", b.errors.mae(), b.errors.rmse(), dt, b.path.name)
        plots.subtask_timeline(
            out / f"plots/{slug}_subtasks.png",
            b.times_s,
            b.annotated,
            b.monitor,
            b.state[:, [LEFT_GRIPPER, RIGHT_GRIPPER]],
            dt,
            b.path.name,
            _gripper_thresholds(),
        )
        parts.append(f"<h3 id='{slug}'>{_e(b.path.name)}</h3>")
        parts.append(
            f"<div class='meta'>{_e(b.path)} · “{_e(b.instruction)}” · {b.frames} frames ({b.frames / b.fps:.1f} s) · "
            f"policy subtask input: {_e(m['subtasks']['policy_input'])}</div>"
        )
        for n in b.notes:
            parts.append(f"<div class='warn'>{_e(n)}</div>")
        counters = m["extraction"].get("counters") or {}
        if counters:
            parts.append(
                "<details><summary>extraction counters</summary>"
                + _table(["counter", "value"], sorted(counters.items()))
                + "</details>"
            )
        parts.append(_img(f"plots/{slug}_tracks.png", "joint tracks"))
        parts.append(_img(f"plots/{slug}_error.png", "error vs horizon"))
        parts.append(_img(f"plots/{slug}_subtasks.png", "subtask timeline"))
        ag = m["subtasks"]["agreement"]
        if ag:
            parts.append(
                _table(
                    ["boundary into subtask", "annotated at", "monitor offset"],
                    [
                        [
                            x["subtask"] + 1,
                            f"{x['annotated_s']:.2f} s",
                            "missed" if x["offset_s"] is None else f"{x['offset_s']:+.2f} s",
                        ]
                        for x in ag["boundaries"]
                    ],
                )
            )
        if b.monitor is not None and b.monitor.events:
            parts.append(
                _table(
                    ["monitor advance at", "from subtask", "reason"],
                    [[f"{e['time_s']:.2f} s", e["from"] + 1, e["reason"]] for e in b.monitor.events],
                )
            )
    parts.append("<p class='meta'>All numbers are in <code>metrics.json</code> beside this page.</p>")
    (out / "index.html").write_text(_page("AtomVLA bag evaluation", "\n".join(parts)))
    return out / "index.html"


# ---------------------------------------------------------------- eval sim
def write_sim_report(result, out: str | Path) -> Path:
    """metrics.json, plots and index.html for a SimEvalResult; returns the index.html path."""
    out = Path(out)
    (out / "plots").mkdir(parents=True, exist_ok=True)
    doc = result.metrics()
    doc["created"] = _now()
    write_json(out / "metrics.json", doc)
    rows = doc["per_perturbation"]
    plots.success_rates(out / "plots/success.png", rows, result.config.task)
    lat_ms = [x * 1e3 for e in result.episodes for x in e.latencies_s]
    plots.latency_histogram(
        out / "plots/latency.png", lat_ms, "closed loop", budget_ms=1e3 / result.config.policy_rate_hz
    )
    imgs = [
        (e.final_image, f"{e.perturbation} seed {e.seed}: {'success' if e.success else e.end_reason}")
        for e in result.episodes
        if e.final_image is not None
    ][:15]
    if imgs:
        plots.image_strip(
            out / "plots/final_frames.png",
            [i for i, _ in imgs],
            [l for _, l in imgs],
            "head camera at the end of each episode",
        )
    ov = doc["overall"]
    parts = [
        "<h1>Closed-loop evaluation in simulation</h1>",
        f"<div class='meta'>checkpoint <code>{_e(result.checkpoint or '-')}</code> · task <code>{_e(result.config.task)}</code> · "
        f"{ov['episodes']} episode(s), max {result.config.max_duration_s:g} s each · policy {result.config.policy_rate_hz:g} Hz, "
        f"streamer {1 / result.config.control_period_s:g} Hz (ChunkStreamer, sim clock) · inference delay "
        f"{'measured' if result.config.inference_delay_s is None else f'{result.config.inference_delay_s:g} s fixed'} · {_e(doc['created'])}</div>",
    ]
    parts.append(
        "<div class='cards'>"
        + "".join(
            [
                _card(
                    f"{_pct(r['rate'])}",
                    f"{r['perturbation']}: {r['successes']}/{r['episodes']}, 95 % CI {_pct(r['ci95'][0])}–{_pct(r['ci95'][1])}",
                )
                for r in rows
            ]
            + [
                _card(
                    _fmt(ov["latency"]["p50_ms"], 3, " ms"),
                    f"latency p50 (p90 {_fmt(ov['latency']['p90_ms'], 3, ' ms')})",
                )
            ]
        )
        + "</div>"
    )
    mcaps = [Path(m) for m in getattr(result, "recordings", [])]
    parts.append(
        _foxglove(
            mcaps,
            "This in-process evaluation records no MCAP; `atomvla run sim --seed S --record DIR` records one "
            "episode through the ROS graph, `atomvla viz` shows a running stack live. ",
        )
    )
    rej = ov["rejections"]
    if rej:
        parts.append(
            "<div class='warn'>The streamer rejected chunks: "
            + _e(", ".join(f"{k} ×{v}" for k, v in sorted(rej.items())))
            + ". Rejected chunks are not executed (the robot keeps the previous plan or holds).</div>"
        )
    parts.extend(f"<div class='warn'>{_e(w)}</div>" for w in doc.get("warnings", []))  # e.g. trained-on seeds
    parts.append("<h2>Success rate per perturbation</h2>")
    parts.append(_img("plots/success.png", "success rates"))
    parts.append(
        _table(
            ["perturbation", "episodes", "successes", "rate", "95 % Wilson interval", "mean time to success"],
            [
                [
                    r["perturbation"],
                    r["episodes"],
                    r["successes"],
                    _pct(r["rate"]),
                    f"{_pct(r['ci95'][0])} – {_pct(r['ci95'][1])}",
                    _fmt(r["mean_time_to_success_s"], 3, " s"),
                ]
                for r in rows
            ],
        )
    )
    parts.append("<h2>Episodes</h2>")
    parts.append(
        _table(
            [
                "perturbation",
                "seed",
                "instruction",
                "outcome",
                "sim time",
                "inferences",
                "chunks accepted",
                "rejected",
                "final subtask",
                "object to target",
            ],
            [
                [
                    e["perturbation"],
                    e["seed"],
                    e["instruction"],
                    "success" if e["success"] else e["end_reason"],
                    f"{e['duration_s']:.2f} s",
                    e["inferences"],
                    e["chunks_accepted"],
                    sum(e["rejections"].values()),
                    e["final_subtask"],
                    "-" if e.get("object_to_target_m") is None else f"{e['object_to_target_m'] * 100:.1f} cm",
                ]
                for e in doc["episodes"]
            ],
        )
    )
    if imgs:
        parts.append(_img("plots/final_frames.png", "final frames"))
    for i, e in enumerate(result.episodes[:6]):
        name = f"plots/episode{i:02d}_tracks.png"
        plots.sim_episode_tracks(
            out / name,
            e.trace_times_s,
            e.trace_command,
            e.trace_measured,
            e.chunk_times_s,
            f"{e.perturbation} seed {e.seed}: {'success' if e.success else e.end_reason}",
        )
        parts.append(f"<h3>{_e(e.perturbation)} seed {e.seed}</h3>")
        for n in e.notes:
            parts.append(f"<div class='warn'>{_e(n)}</div>")
        parts.append(_img(name, "episode tracks"))
    parts.append("<h2>Inference latency</h2>")
    parts.append(_img("plots/latency.png", "latency"))
    parts.append("<p class='meta'>All numbers are in <code>metrics.json</code> beside this page.</p>")
    (out / "index.html").write_text(_page("AtomVLA sim evaluation", "\n".join(parts)))
    return out / "index.html"

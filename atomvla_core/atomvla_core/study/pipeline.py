"""`atomvla study run`: the study of issue 27 as a resumable pipeline (configs/study.yaml).

    cfg = load_study_config("configs/study.yaml")
    run_study(cfg, "runs/study", rows=["R2", "R3"])

Steps, in order, each the project's own command in a subprocess (its output in OUT/logs/<step>.log):
    collect/<task>/<variation>  `atomvla sim collect` into OUT/demos (seeds below 1000, disjoint
                                blocks per variation; resumes episode by episode)
    export                      `atomvla dataset export` of all the demos -> OUT/dataset
    export/<WxH>                the same demos at the peer's image_size -> OUT/dataset_<WxH> (peer rows)
    train/<row>                 `atomvla train sft` with the shared budget + the row's options
                                -> OUT/rows/<row> (resumes from its last --save-every checkpoint);
                                a peer row (R0, `peer: lerobot_act`): `lerobot-train` in LeRobot's venv
                                with the config's `peer:` budget (study/peer.py; resumes likewise)
    world_model/h<N>            `atomvla train world-model` on the same dataset, one per chunk size N
                                a GRPO row starts from -> OUT/world_model/h<N> (resumes)
    grpo/<row>                  `atomvla train grpo` from the row's `grpo_from` SFT row against that
                                world model (or, `reward: sim`, the sim itself), the shared GRPO budget
                                + the row's reward weights (resumes)
    reward_check/h<N>/<task>    `atomvla study reward-check` of that world model on development seeds
                                (the config's `reward_check:`; with a world-model GRPO row)
    eval/<row>/<task>/<st|ge>   `atomvla eval sim` on the same seeds for every row -> OUT/eval/...; a peer
                                row's checkpoint served for it (`atomvla study serve-eval`)
    cells, report               OUT/cells.json (results/study format) and OUT/report.md
A finished step leaves OUT/steps/<step>.json (its command, the seconds it took) and is never redone;
a finished step whose command the config now changes is an error, not a silent redo: remove its
record (or use a new OUT) to redo it. Only the steps the chosen rows and tasks need run.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from atomvla_core.eval.errors import EvalInputError

from .peer import (
    DEFAULT_PYTHON,
    PEER_KEYS,
    PEERS,
    PeerError,
    checkpoint_of,
    is_lerobot_train,
    lerobot_train_argv,
    peer_python,
    resume_lerobot_train,
)

GE = ("position", "distractor", "height", "paraphrase")
# (A, B) of each claim's paired test (issue 27 section 3), A the row the claim says B beats
CLAIM_PAIRS = (
    ("R1", "R2"),  # the instruction
    ("R2", "R3"),  # claim 1: the subtask
    ("R3", "R4"),  # claim 2: world-model GRPO
    ("R5", "R4"),  # the reward ablation: E_sub + D against all three
    ("R6", "R4"),  # E_goal + D against all three
    ("R4", "R7"),  # the sim's own reward: what a perfect world model would give
    ("R0", "R4"),  # the peer, what a user would pick instead
    ("R3", "R3_chunk4"),  # claim 4: chunk 4 against the study's 10
    ("R3_chunk16", "R3_chunk4"),
    ("R3_chunk32", "R3_chunk4"),
)
TRAIN_KEYS = {  # study.yaml `train:` / row keys -> `train sft` flags
    "config": "--config",
    "steps": "--steps",
    "batch_size": "--batch-size",
    "lr": "--lr",
    "schedule": "--schedule",
    "warmup": "--warmup",
    "state_noise": "--state-noise",
    "state_dropout": "--state-dropout",
    "object_loss": "--object-loss",
    "save_every": "--save-every",
    "input_mode": "--input-mode",
    "chunk_size": "--chunk-size",
}
WM_KEYS = {  # study.yaml `world_model:` -> `train world-model` flags
    "config": "--config",
    "steps": "--steps",
    "batch_size": "--batch-size",
    "lr": "--lr",
    "num_blocks": "--num-blocks",
    "seed": "--seed",
    "save_every": "--save-every",
}
GRPO_KEYS = {  # study.yaml `grpo:` / GRPO row keys -> `train grpo` flags
    k: "--" + k.replace("_", "-")
    for k in (
        "steps",
        "states_per_step",
        "candidates",
        "noise_level",
        "kl_weight",
        "lr",
        "flow_steps",
        "state_stride",
        "lambda_sub",
        "lambda_goal",
        "alpha",
        "seed",
        "save_every",
        "reward",
    )
}


class StudyError(EvalInputError):
    """A study config or output folder that cannot be run as it is; the message says why."""


@dataclass(frozen=True)
class EvalSpec:
    seed: int = 5000  # the test range: each final row once
    dev_seed: int = 1000  # the development range (--range development): where variants are compared
    st_episodes: int = 50
    ge_seeds: int = 13
    inference_delay: str = "0.05"
    envs: int = 8
    workers: int = 2
    max_duration: float | None = None  # None: each task's own


@dataclass(frozen=True)
class StudyConfig:
    tasks: tuple[str, ...]
    demos: dict[str, int]  # variation -> episodes per task
    rows: dict[str, dict[str, Any]]
    train: dict[str, Any] = field(default_factory=dict)
    eval: EvalSpec = EvalSpec()
    world_model: dict[str, Any] = field(default_factory=dict)  # `train world-model` options (GRPO rows)
    peer: dict[str, Any] = field(default_factory=dict)  # the peer row's `lerobot-train` budget (study/peer.py)
    grpo: dict[str, Any] = field(default_factory=dict)  # `train grpo` options shared by the GRPO rows
    reward_check: dict[str, Any] = field(default_factory=dict)  # episodes, seed (development), k
    demo_seed: int = 0
    image_size: str = "320x180"
    cameras: tuple[str, ...] = ("head",)
    source: str = ""

    def __post_init__(self) -> None:
        from atomvla_core.seeds import DEV_SEEDS, TEST_SEEDS, TRAIN_SEEDS
        from atomvla_core.sim import get_perturbation, get_task

        try:
            for t in self.tasks:
                get_task(t)
            for v in self.demos:
                get_perturbation(v)
        except ValueError as e:
            raise StudyError(f"{self.source}: {e}") from None
        if not self.tasks or not self.demos or not self.rows:
            raise StudyError(f"{self.source}: give tasks, demos.per_task and rows")
        if any(int(n) < 1 for n in self.demos.values()):
            raise StudyError(f"{self.source}: demos.per_task: every count must be >= 1")
        last = self.demo_seed + sum(self.demos.values()) - 1
        if self.demo_seed not in TRAIN_SEEDS or last not in TRAIN_SEEDS:
            raise StudyError(
                f"{self.source}: demo seeds {self.demo_seed}..{last} leave the training range "
                f"{TRAIN_SEEDS.start}..{TRAIN_SEEDS.stop - 1}"
            )
        for row, opts in self.rows.items():
            if "peer" in opts:
                bad = sorted(set(opts) - {"peer"})
                known = ["peer"]
                if opts["peer"] not in PEERS:
                    raise StudyError(f"{self.source}: row {row}: peer {opts['peer']!r}: known peers {sorted(PEERS)}")
            elif "grpo_from" in opts:
                bad = sorted(set(opts) - set(GRPO_KEYS) - {"grpo_from"})
                known = sorted(GRPO_KEYS) + ["grpo_from"]
                init = opts["grpo_from"]
                if init not in self.rows or self.is_grpo(init) or self.is_peer(init):
                    sft = [r for r in self.rows if not self.is_grpo(r) and not self.is_peer(r)]
                    raise StudyError(f"{self.source}: row {row}: grpo_from {init!r} must be an SFT row: one of {sft}")
                if opts.get("reward", "world-model") not in ("world-model", "sim"):
                    raise StudyError(f"{self.source}: row {row}: reward {opts['reward']!r}: use world-model or sim")
                if not self.world_model and not self.sim_reward(row):
                    raise StudyError(f"{self.source}: row {row} is a GRPO row: give a world_model: section")
            else:
                bad = sorted(set(opts) - set(TRAIN_KEYS))
                known = sorted(TRAIN_KEYS)
            if bad:
                raise StudyError(f"{self.source}: row {row}: unknown options {bad}; known: {known}")
        for section, keys, extra in (
            ("train", TRAIN_KEYS, {"nproc"}),
            ("world_model", WM_KEYS, set()),
            ("grpo", GRPO_KEYS, {"nproc"}),
            ("peer", dict.fromkeys(PEER_KEYS), {"image_size"}),
        ):
            bad = sorted(set(getattr(self, section)) - set(keys) - extra)
            if bad:
                raise StudyError(
                    f"{self.source}: {section}: unknown options {bad}; known: {sorted(keys) + sorted(extra)}"
                )
        rc = self.reward_check
        bad = sorted(set(rc) - {"episodes", "seed", "k"})
        if bad:
            raise StudyError(f"{self.source}: reward_check: unknown options {bad}; known: ['episodes', 'k', 'seed']")
        if rc:
            first, n = int(rc.get("seed", 2000)), int(rc.get("episodes", 10))
            if n < 1 or first not in DEV_SEEDS or first + n - 1 not in DEV_SEEDS:
                raise StudyError(f"{self.source}: reward_check: seeds {first}..{first + n - 1} must lie in 1000-4999")
        ev = self.eval
        if ev.st_episodes < 1 or ev.ge_seeds < 0:
            raise StudyError(f"{self.source}: eval: st_episodes must be >= 1 and ge_seeds >= 0")
        n = max(ev.st_episodes, ev.ge_seeds)
        if ev.seed not in TEST_SEEDS or ev.seed + n - 1 not in TEST_SEEDS:
            raise StudyError(
                f"{self.source}: eval.seed: {ev.seed}..{ev.seed + n - 1} must lie in the test range 5000-5999"
            )
        if ev.dev_seed not in DEV_SEEDS or ev.dev_seed + n - 1 not in DEV_SEEDS:
            raise StudyError(
                f"{self.source}: eval.dev_seed: {ev.dev_seed}..{ev.dev_seed + n - 1} must lie in 1000-4999"
            )

    def is_grpo(self, row: str) -> bool:
        return "grpo_from" in self.rows.get(row, {})

    def is_peer(self, row: str) -> bool:
        """A peer row (R0): another project's policy, trained by its own trainer (study/peer.py)."""
        return "peer" in self.rows.get(row, {})

    def peer_dataset(self, out: Path) -> Path:
        """The dataset a peer row trains on: the study's, or its copy at the peer's image_size."""
        size = self.peer.get("image_size")
        return out / (f"dataset_{size}" if size else "dataset")

    def sim_reward(self, row: str) -> bool:
        """A GRPO row scored by the sim itself (R7) rather than by the world model."""
        return self.is_grpo(row) and {**self.grpo, **self.rows[row]}.get("reward", "world-model") == "sim"

    def chunk_size(self, row: str) -> int:
        """The chunk size N of an SFT row's policy (a GRPO row: its SFT row's)."""
        from atomvla_core.model.config import get_policy_config

        opts = self.rows[self.rows[row]["grpo_from"]] if self.is_grpo(row) else self.rows[row]
        n = opts.get("chunk_size", self.train.get("chunk_size"))
        if n is None:
            n = get_policy_config(str(self.train.get("config", "demo"))).head.chunk_size
        return int(n)


def load_study_config(path: str | Path) -> StudyConfig:
    import yaml

    p = Path(path)
    try:
        doc = yaml.safe_load(p.read_text()) or {}
    except (OSError, yaml.YAMLError) as e:
        raise StudyError(f"{p}: cannot read the study config ({e})") from None
    try:
        demos = doc.get("demos") or {}
        ev = doc.get("eval") or {}
        return StudyConfig(
            tasks=tuple(doc.get("tasks") or ()),
            demos={str(k): int(v) for k, v in (demos.get("per_task") or {}).items()},
            rows={str(k): dict(v or {}) for k, v in (doc.get("rows") or {}).items()},
            train=dict(doc.get("train") or {}),
            world_model=dict(doc.get("world_model") or {}),
            grpo=dict(doc.get("grpo") or {}),
            peer=dict(doc.get("peer") or {}),
            reward_check=dict(doc.get("reward_check") or {}),
            eval=EvalSpec(**ev),
            demo_seed=int(demos.get("seed", 0)),
            image_size=str(demos.get("image_size", "320x180")),
            cameras=tuple(demos.get("cameras") or ("head",)),
            source=str(p),
        )
    except (TypeError, ValueError, AttributeError) as e:
        raise StudyError(f"{p}: {e}") from None


@dataclass
class Step:
    name: str
    argv: list[str] | None  # a command to run, or None for an in-process step (fn)
    fn: Callable[[], None] | None = None
    key: str = ""  # what makes the step what it is (its command); a change is refused once done

    def __post_init__(self) -> None:
        if not self.key:
            self.key = " ".join(self.argv or [self.name])


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "atomvla_core.cli", *args]


def _launch(args: list[str], nproc: int) -> list[str]:
    """`atomvla ARGS`, under torchrun (DDP over gloo) with nproc > 1."""
    if nproc <= 1:
        return _cli(*args)
    argv = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", str(nproc)]
    return [*argv, "-m", "atomvla_core.cli", *args]


def plan_steps(cfg: StudyConfig, out: Path, rows: list[str], tasks: list[str], seed_range: str = "test") -> list[Step]:
    steps: list[Step] = []
    for t in cfg.tasks:  # every task's demos: each row trains on all of them
        seed = cfg.demo_seed
        for variation, n in cfg.demos.items():
            args = [
                "sim",
                "collect",
                "--task",
                t,
                "--episodes",
                str(n),
                "--seed",
                str(seed),
                "--out",
                str(out / "demos"),
            ]
            args += ["--perturbation", variation, "--image-size", cfg.image_size, "--cameras", ",".join(cfg.cameras)]
            steps.append(Step(f"collect/{t}/{variation}", _cli(*args)))
            seed += n
    export = ["dataset", "export", str(out / "demos"), "--out", str(out / "dataset"), "--overwrite"]
    steps.append(Step("export", _cli(*export, "--cameras", ",".join(cfg.cameras))))
    peers = [r for r in rows if cfg.is_peer(r)]
    if peers and cfg.peer.get("image_size"):  # the peer reads what our policy reads, not the 320x180 demos
        size = str(cfg.peer["image_size"])
        args = ["dataset", "export", str(out / "demos"), "--out", str(cfg.peer_dataset(out)), "--overwrite"]
        steps.append(Step(f"export/{size}", _cli(*args, "--cameras", ",".join(cfg.cameras), "--image-size", size)))
    nproc = int(cfg.train.get("nproc", 1))
    sft_rows: list[str] = []  # the SFT rows the chosen rows need: a GRPO row's SFT row first
    for row in rows:
        for r in ([cfg.rows[row]["grpo_from"]] if cfg.is_grpo(row) else []) + [row]:
            if not cfg.is_grpo(r) and not cfg.is_peer(r) and r not in sft_rows:
                sft_rows.append(r)
    for row in sft_rows:
        opts = {**{k: v for k, v in cfg.train.items() if k != "nproc"}, **cfg.rows[row]}
        if "batch_size" in opts:
            opts["batch_size"] = max(1, int(opts["batch_size"]) // nproc)  # per process: the global batch stays
        args = ["train", "sft", "--dataset", str(out / "dataset"), "--out", str(out / "rows" / row)]
        for k, v in opts.items():
            args += [TRAIN_KEYS[k], str(v)]
        steps.append(Step(f"train/{row}", _launch(args, nproc), key=" ".join(args)))  # the process count is not the row
    grpo_rows = [r for r in rows if cfg.is_grpo(r)]
    latents = str(out / "latents")  # V-JEPA2 encodings, shared (keyed by the encoder's fingerprint)
    for n in sorted({cfg.chunk_size(r) for r in grpo_rows if not cfg.sim_reward(r)}):
        args = ["train", "world-model", "--dataset", str(out / "dataset"), "--out", str(out / "world_model" / f"h{n}")]
        args += ["--horizon", str(n), "--cameras", ",".join(cfg.cameras), "--cache-dir", latents]
        for k, v in cfg.world_model.items():
            args += [WM_KEYS[k], str(v)]
        steps.append(Step(f"world_model/h{n}", _cli(*args)))
        rc = cfg.reward_check
        for t in tasks if rc else ():
            args = ["study", "reward-check", "--task", t, "--world-model", str(out / "world_model" / f"h{n}")]
            args += ["--episodes", str(rc.get("episodes", 10)), "--seed", str(rc.get("seed", 2000))]
            args += ["--k", str(rc.get("k", 8)), "--out", str(out / "reward_check" / f"h{n}" / f"{t}.json")]
            steps.append(Step(f"reward_check/h{n}/{t}", _cli(*args)))
    gproc = int(cfg.grpo.get("nproc", 1))
    for row in grpo_rows:
        opts = {**{k: v for k, v in cfg.grpo.items() if k != "nproc"}, **cfg.rows[row]}
        init = opts.pop("grpo_from")
        args = ["train", "grpo", "--init", str(out / "rows" / init), "--dataset", str(out / "dataset")]
        if not cfg.sim_reward(row):
            args += ["--world-model", str(out / "world_model" / f"h{cfg.chunk_size(row)}"), "--latent-cache", latents]
        args += ["--out", str(out / "rows" / row)]
        for k, v in opts.items():
            args += [GRPO_KEYS[k], str(v)]
        steps.append(Step(f"grpo/{row}", _launch(args, gproc), key=" ".join(args)))
    for row in peers:  # after our own rows: R2, R3, R4 first (issue 27)
        argv = lerobot_train_argv(cfg.peer, cfg.rows[row]["peer"], cfg.peer_dataset(out), out / "rows" / row)
        steps.append(Step(f"train/{row}", argv, key=" ".join(argv[1:])))  # not the interpreter's path
    e = cfg.eval
    seed = e.seed if seed_range == "test" else e.dev_seed
    for row in rows:
        for t in tasks:
            for setting, episodes, perts in (("st", e.st_episodes, "none"), ("ge", e.ge_seeds, ",".join(GE))):
                if episodes < 1:
                    continue
                folder = out / "eval" / seed_range / row / t / setting
                args = ["--task", t, "--seed", str(seed)]
                args += [
                    "--episodes",
                    str(episodes),
                    "--perturbation",
                    perts,
                    "--out",
                    str(folder),
                ]
                args += ["--inference-delay", e.inference_delay, "--envs", str(e.envs), "--workers", str(e.workers)]
                if e.max_duration is not None:
                    args += ["--max-duration", str(e.max_duration)]
                if cfg.is_peer(row):  # served from the peer's own venv for the evaluation's length
                    py = str(cfg.peer.get("python", DEFAULT_PYTHON))
                    ckpt = checkpoint_of(out / "rows" / row)
                    args = ["study", "serve-eval", "--python", py, "--checkpoint", str(ckpt), "--", *args]
                else:
                    args = ["eval", "sim", "--checkpoint", str(out / "rows" / row), *args]
                steps.append(Step(f"eval/{seed_range}/{row}/{t}/{setting}", _cli(*args), key=" ".join(args)))
    return steps


def _record_path(out: Path, step: Step) -> Path:
    return out / "steps" / f"{step.name.replace('/', '__')}.json"


def _digest(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()[:16]


def step_state(out: Path, step: Step) -> str:
    """'done', 'changed' (done with another command) or 'todo'."""
    p = _record_path(out, step)
    if not p.is_file():
        return "todo"
    return "done" if json.loads(p.read_text()).get("digest") == _digest(step.key) else "changed"


def _train_argv(argv: list[str]) -> list[str]:
    """An interrupted training continues from its last save (--resume; SFT takes the model options from
    the saved run). Without a saved state an SFT folder is an unfinished start (--overwrite); the
    world model and GRPO simply start again."""
    from atomvla_core.model.checkpoint import TRAIN_STATE_DIR

    saved = (Path(argv[argv.index("--out") + 1]) / TRAIN_STATE_DIR).is_dir()
    if "sft" not in argv:
        return [*argv, "--resume"] if saved else list(argv)
    if not saved:
        return [*argv, "--overwrite"]
    kept: list[str] = []
    skip = False
    for a in argv:
        if skip:
            skip = False
        elif a in ("--input-mode", "--chunk-size"):
            skip = True
        else:
            kept.append(a)
    return [*kept, "--resume"]


def _run_step(out: Path, step: Step, echo: Callable[[str], None]) -> None:
    log = out / "logs" / f"{step.name.replace('/', '__')}.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    if step.argv is not None:
        argv = list(step.argv)
        if is_lerobot_train(argv):
            try:
                peer_python({"python": argv[0]})
            except PeerError as e:
                raise StudyError(f"step {step.name}: {e}") from None
            argv = resume_lerobot_train(argv)
        elif step.name.split("/")[0] in ("train", "world_model", "grpo"):
            argv = _train_argv(argv)
        env = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}
        with open(log, "a") as f:
            f.write(f"\n$ {' '.join(argv)}\n")
            f.flush()
            rc = subprocess.run(argv, stdout=f, stderr=subprocess.STDOUT, env=env).returncode
        if rc != 0:
            tail = log.read_text().splitlines()[-15:]
            raise StudyError(f"step {step.name} failed (exit {rc}); its log {log} ends:\n" + "\n".join(tail))
    else:
        assert step.fn is not None
        step.fn()
    rec = {"step": step.name, "key": step.key, "digest": _digest(step.key), "seconds": round(time.time() - t0, 1)}
    p = _record_path(out, step)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(rec, indent=1) + "\n")
    echo(f"[study] {step.name}: done in {rec['seconds']:.0f} s")


def collect_cells(out: Path, rows: list[str], tasks: list[str]) -> list:
    """Cells of every finished eval report (standard, each GE perturbation, and ge) under OUT/eval,
    both seed ranges."""
    from atomvla_core.study.cells import cells_from_metrics, merge_cells

    cells: list = []
    for row in rows:
        for t in tasks:
            for setting, rng in ((s, r) for r in ("development", "test") for s in ("st", "ge")):
                m = out / "eval" / rng / row / t / setting / "metrics.json"
                if m.is_file():
                    ckpt = out / "rows" / row
                    ckpt = checkpoint_of(ckpt) if (ckpt / "checkpoints").is_dir() else ckpt  # a peer's
                    cells = merge_cells(cells, cells_from_metrics(m, row, checkpoint=str(ckpt)))
    return cells


def _figures(out: Path, cells: list, rows: list[str], tasks: list[str], cfg: StudyConfig) -> list[str]:
    """The report's figures (study/plots.py) from what is there: cells, GRPO metrics, reward checks."""
    from atomvla_core.study import plots

    fig = out / "figures"
    lines: list[str] = []
    for rng in ("development", "test"):
        if any(c.range == rng for c in cells):
            p = plots.success_by_task(fig / f"success_{rng}.png", cells, rows, tasks, rng)
            lines += [f"![success per task, {rng} seeds]({p.relative_to(out)})", ""]
    runs = {}
    for row in rows:
        m = out / "rows" / row / "metrics.jsonl"
        if cfg.is_grpo(row) and m.is_file():
            runs[row] = [json.loads(x) for x in m.read_text().splitlines() if x.strip()]
    if runs:
        p = plots.grpo_curves(fig / "grpo.png", runs)
        lines += ["## GRPO", "", f"![GRPO reward, KL and term spreads]({p.relative_to(out)})", ""]
    checks = sorted((out / "reward_check").glob("h*/*.json"))
    if checks:
        from atomvla_core.study.reward_check import markdown_table

        reports = [(f"{c.parent.name} / {c.stem}", json.loads(c.read_text())) for c in checks]
        lines += ["## The reward against the sim (study reward-check)", ""]
        lines += ["Mean Spearman over states (95 % bootstrap interval) of each scorer with the sim's progress:", ""]
        lines += [markdown_table(reports), ""]
        for c, (_, rep) in zip(checks, reports, strict=True):
            p = plots.reward_vs_sim(fig / f"reward_vs_sim_{c.parent.name}_{c.stem}.png", rep)
            lines.append(f"![reward vs sim, {c.stem}]({p.relative_to(out)})")
        lines.append("")
    return lines


def write_report(cfg: StudyConfig, out: Path, rows: list[str], tasks: list[str]) -> Path:
    from atomvla_core.study.cells import claims_table, save_cells, study_table

    cells = collect_cells(out, rows, tasks)
    save_cells(out / "cells.json", cells)
    index = {(c.row, c.task, c.setting, c.range): c for c in cells}
    seconds = {}
    for p in (out / "steps").glob("*.json"):
        r = json.loads(p.read_text())
        seconds[r["step"]] = float(r["seconds"])
    lines = [
        f"# Study report ({cfg.source or 'config'})",
        "",
        f"Demos: {sum(cfg.demos.values())} per task ({', '.join(f'{v} {k}' for k, v in cfg.demos.items())}), "
        f"seeds {cfg.demo_seed}..{cfg.demo_seed + sum(cfg.demos.values()) - 1}; training budget, the same for "
        f"every row: {', '.join(f'{k} {v}' for k, v in cfg.train.items())}."
        + (
            f" The peer row's (lerobot-train): {', '.join(f'{k} {v}' for k, v in cfg.peer.items() if k != 'python')}."
            if any(cfg.is_peer(r) for r in rows)
            else ""
        ),
        f"Evaluation: {cfg.eval.st_episodes} standard layouts and {cfg.eval.ge_seeds} per GE perturbation, from "
        f"seed {cfg.eval.seed} (test) or {cfg.eval.dev_seed} (development); fixed inference delay "
        f"{cfg.eval.inference_delay} s. Compare variants on the development range; the test range "
        "evaluates each final row once.",
        "",
    ]
    for rng in ("development", "test"):
        for setting in ("standard", *GE, "ge"):
            if any(k[2] == setting and k[3] == rng for k in index):
                lines += [f"## {rng}: {setting}", "", study_table(cells, rows, tasks, setting, rng), ""]
        pairs = [(f"{a} -> {b}", a, b) for a, b in CLAIM_PAIRS if a in rows and b in rows]
        if any(c.range == rng for c in cells):
            table = claims_table(cells, pairs, tasks, ("standard", "ge"), rng)
            lines += [f"## {rng}: the claims' pairs, all tasks pooled", "", table, ""]
    lines += _figures(out, cells, rows, tasks, cfg)
    lines += ["## Wall time per step (s, on this machine)", "", "| step | s |", "|---|---|"]
    lines += [f"| {k} | {v:.0f} |" for k, v in sorted(seconds.items())]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def run_study(
    cfg: StudyConfig,
    out: str | Path,
    rows: list[str] | None = None,
    tasks: list[str] | None = None,
    dry_run: bool = False,
    echo: Callable[[str], None] = print,
    jobs: int = 2,
    seed_range: str = "test",
    only: list[str] | None = None,
) -> list[tuple[str, str]]:
    """Run what is not done yet (see the module docstring). Returns (step, state before) in order."""
    out = Path(out)
    rows = list(rows or cfg.rows)
    tasks = list(tasks or cfg.tasks)
    unknown = [r for r in rows if r not in cfg.rows]
    if unknown:
        raise StudyError(f"rows {unknown} are not in {cfg.source}; its rows: {list(cfg.rows)}")
    unknown = [t for t in tasks if t not in cfg.tasks]
    if unknown:
        raise StudyError(f"tasks {unknown} are not in {cfg.source}; its tasks: {list(cfg.tasks)}")
    if seed_range not in ("development", "test"):
        raise StudyError(f"--range {seed_range!r}: use development or test")
    steps = plan_steps(cfg, out, rows, tasks, seed_range)
    peers = [r for r in rows if cfg.is_peer(r)]
    if peers and not dry_run and (not only or {"train", "eval"} & set(only)):
        try:  # before anything runs: a missing venv would stop the run at the peer's first step
            peer_python(cfg.peer)
        except PeerError as e:
            raise StudyError(f"rows {peers}: {e}; or leave them out (--rows)") from None
    steps.append(
        Step("report", None, fn=lambda: echo(f"[study] report: {write_report(cfg, out, rows, tasks)}"), key="report")
    )
    if only:
        kinds = ("collect", "export", "train", "world_model", "reward_check", "grpo", "eval", "report")
        bad = [k for k in only if k not in kinds]
        if bad:
            raise StudyError(f"--only {bad}: choose among {list(kinds)}")
        steps = [s for s in steps if s.name.split("/")[0] in only]
    states = [(s.name, "todo" if s.name == "report" else step_state(out, s)) for s in steps]
    changed = [n for n, st in states if st == "changed"]
    if changed:
        raise StudyError(
            f"{out}: finished steps whose command the config now changes: {changed}; remove their records in "
            f"{out / 'steps'} to redo them, or use a new --out"
        )
    todo = []
    for s, (_, state) in zip(steps, states, strict=True):
        if state == "done":
            echo(f"[study] {s.name}: done before, skipped")
        elif dry_run:
            echo(f"[study] {s.name}: would run {' '.join(s.argv) if s.argv else '(in process)'}")
        else:
            todo.append(s)
    # the collections are independent (disjoint seeds, one file per episode): `jobs` at a time
    collect = [s for s in todo if s.name.startswith("collect/")]
    if collect:
        from concurrent.futures import ThreadPoolExecutor

        echo(f"[study] collecting: {len(collect)} steps, {jobs} at a time")
        with ThreadPoolExecutor(max(1, jobs)) as pool:
            for f in [pool.submit(_run_step, out, s, echo) for s in collect]:
                f.result()
    for s in todo:
        if s not in collect:
            echo(f"[study] {s.name}: running")
            _run_step(out, s, echo)
    return states


__all__ = ["EvalSpec", "Step", "StudyConfig", "StudyError", "load_study_config", "plan_steps", "run_study"]

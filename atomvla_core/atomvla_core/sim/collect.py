"""`atomvla sim collect`: scripted-expert demonstrations, one MCAP per episode, like teleop recordings.

    summary = collect_demos("cube_to_bowl", episodes=20, out="demos/", seed=0)
    summary.render()

Episode i uses seed S+i: the task's seeded layout (cube/bowl position, which arm) comes from
SimRobot.reset(task, seed, perturbation); PickPlaceExpert plans on the settled object poses and the
measured joint state. The expert runs against the sim in-process (no ROS graph: deterministic and
fast), and everything it records is what the real robot's topics would carry
(sim/demo_recording.py), on the sim clock (500 Hz physics):
  - joint feedback at `feedback_rate_hz` (default 100 Hz),
  - the three cameras as JPEG at the expert's rate (15 Hz), rendered at `image_size`,
  - the commands at the expert's rate (15 Hz, one step target per frame, as the expert streams
    them; the sim's tracker slews between targets like the vendor's), stamped with the frame's
    camera stamp, so extract_episode's frame k holds camera frame k and action a_k = target k,
  - /atomvla/instruction once at the start.
Header stamps = log times = start wall time + sim time (a recording of real time, played 1:1).

After the plan the last target is held for `settle_s`, then the sim's success predicate gives the
outcome. The ground-truth subtasks (expert.py: "Pick up" = approach..lift, "Place" = move..retreat,
the hold joins the last one) go to `<episode>.subtasks.json` (annotator "scripted_expert") in the
frame indices of extract_episode at the expert rate, with the expert's phases beside them; the
objects are named as the (possibly paraphrased) instruction names them.
A planning failure (IK) records `planning_hold_s` of the robot standing still, outcome failure;
with only_success (default) failed episodes are not kept, only reported.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from atomvla_core.data.mcap_writer import EpisodeMetadata
from atomvla_core.sim.perturbations import get_perturbation
from atomvla_core.subtasks.annotate import sidecar_path
from atomvla_core.subtasks.schema import Annotation, Subtask

SCRIPTED_EXPERT = "scripted_expert"
NS = 1_000_000_000


@dataclass(frozen=True)
class CollectConfig:
    perturbation: str = "none"
    rate_hz: float = 15.0  # expert rate = camera rate = command rate = extraction fps
    feedback_rate_hz: float = 100.0  # joint feedback, sim time
    image_size: tuple[int, int] = (320, 180)  # (width, height) of every camera
    cameras: tuple[str, ...] = ("head", "wrist_left", "wrist_right")
    jpeg_quality: int = 85
    settle_s: float = 1.0  # hold of the last target before the success check
    planning_hold_s: float = 1.0  # what a planning failure records
    only_success: bool = True
    overwrite: bool = False
    # Aim the grasp off the cube: the expert plans on the cube's pose shifted by up to
    # grasp_jitter_m in the table plane and turned by up to grasp_jitter_deg about the vertical
    # (uniform, drawn from the episode's seed), so the fingers catch it off-centre or across an
    # edge and stop wider than on a square grasp (measured 39-41 square, up to ~56 across an edge),
    # then lift as usual. A learned policy's grasps land like that; demos with only square grasps
    # taught it to wait for the square reading before lifting. 0: the exact pose (the episode name
    # is then <task>_seed<S>; jittered ones are <task>_seed<S>_jitter, so both fit one folder).
    grasp_jitter_m: float = 0.0
    grasp_jitter_deg: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.grasp_jitter_m <= 0.03:
            raise ValueError(f"grasp_jitter_m={self.grasp_jitter_m}: use 0..0.03 m (a 4 cm cube)")
        if not 0.0 <= self.grasp_jitter_deg <= 45.0:
            raise ValueError(f"grasp_jitter_deg={self.grasp_jitter_deg}: use 0..45 deg (the grasp repeats every 90)")
        if not 1.0 <= self.rate_hz <= 100.0:
            raise ValueError(f"rate_hz={self.rate_hz}: use 1..100 Hz")
        if not self.rate_hz <= self.feedback_rate_hz <= 500.0:
            raise ValueError(
                f"feedback_rate_hz={self.feedback_rate_hz}: use {self.rate_hz:g}..500 Hz (at most the physics rate)"
            )
        w, h = self.image_size
        if not (16 <= w <= 4096 and 16 <= h <= 4096):
            raise ValueError(f"image_size {w}x{h}: each side must be 16..4096 px")
        if "head" not in self.cameras:
            raise ValueError(f"cameras={self.cameras}: the head camera is required (extraction syncs to it)")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality={self.jpeg_quality}: use 1..100")
        if self.settle_s < 0 or self.planning_hold_s <= 0:
            raise ValueError("settle_s must be >= 0 and planning_hold_s > 0")


@dataclass
class EpisodeResult:
    name: str
    seed: int
    arm: str
    outcome: str  # success | failure
    reason: str = ""  # why it failed
    frames: int = 0
    duration_s: float = 0.0  # sim (= recorded) time
    wall_s: float = 0.0
    bytes: int = 0
    kept: bool = False
    path: Path | None = None
    subtasks: tuple[Subtask, ...] = ()
    notes: list[str] = field(default_factory=list)


@dataclass
class CollectSummary:
    task: str
    out: Path
    results: list[EpisodeResult] = field(default_factory=list)

    @property
    def successes(self) -> int:
        return sum(r.outcome == "success" for r in self.results)

    @property
    def kept(self) -> list[EpisodeResult]:
        return [r for r in self.results if r.kept]

    def totals(self) -> dict[str, float]:
        kept = self.kept
        n = max(len(self.results), 1)
        return {
            "episodes": len(self.results),
            "successes": self.successes,
            "kept": len(kept),
            "frames": sum(r.frames for r in kept),
            "recorded_s": sum(r.duration_s for r in kept),
            "megabytes": sum(r.bytes for r in kept) / 1e6,
            "wall_s_per_episode": sum(r.wall_s for r in self.results) / n,
        }

    def render(self, console=None) -> None:
        from rich import box
        from rich.console import Console
        from rich.table import Table

        console = console or Console()
        t = Table(title=f"atomvla sim collect {self.task} -> {self.out}", box=box.SIMPLE_HEAD)
        for col in ("episode", "arm", "outcome", "frames", "rec s", "wall s", "MB"):
            t.add_column(col, no_wrap=True, justify="left" if col in ("episode", "arm", "outcome") else "right")
        for r in self.results:
            outcome = r.outcome if r.kept else f"{r.outcome} (not kept)"
            t.add_row(
                r.name,
                r.arm,
                outcome,
                str(r.frames),
                f"{r.duration_s:.1f}",
                f"{r.wall_s:.1f}",
                f"{r.bytes / 1e6:.2f}" if r.kept else "-",
            )
        console.print(t)
        for r in self.results:
            if r.reason:
                console.print(f"{r.name}: {r.outcome}: {r.reason}", soft_wrap=True, markup=False, highlight=False)
            for n in r.notes:
                console.print(f"{r.name}: note: {n}", soft_wrap=True, markup=False, highlight=False)
        s = self.totals()
        console.print(
            f"{s['episodes']} episodes, {s['successes']} successes ({100 * s['successes'] / max(s['episodes'], 1):.0f}%), "
            f"{s['kept']} kept: {s['frames']} frames, {s['recorded_s']:.1f} s recorded, {s['megabytes']:.1f} MB, "
            f"{s['wall_s_per_episode']:.1f} s wall per episode",
            markup=False,
            highlight=False,
        )


def episode_name(task: str, seed: int, jittered: bool = False) -> str:
    return f"{task}_seed{seed:04d}" + ("_jitter" if jittered else "")


def grasp_aim(object_pose: np.ndarray, seed: int, jitter_m: float, jitter_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """The 4x4 pose the expert plans its grasp on: the object's, shifted and turned by the
    episode's seeded jitter (CollectConfig.grasp_jitter_*), and the (dx, dy, dyaw_rad) applied."""
    aim = np.array(object_pose, dtype=float)
    if jitter_m <= 0 and jitter_deg <= 0:
        return aim, np.zeros(3)
    rng = np.random.default_rng([seed, 0x6A17])  # its own stream: the layout's draws stay as they are
    r, phi = jitter_m * math.sqrt(rng.uniform()), rng.uniform(0, 2 * math.pi)  # uniform in the disc
    dyaw = math.radians(rng.uniform(-jitter_deg, jitter_deg))
    c, s = math.cos(dyaw), math.sin(dyaw)
    aim[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ aim[:3, :3]
    aim[:2, 3] += (r * math.cos(phi), r * math.sin(phi))
    return aim, np.array([r * math.cos(phi), r * math.sin(phi), dyaw])


def _steps_at(rate_hz: float, timestep: float):
    """Physics step of event k of a periodic schedule (the first step at or after k / rate)."""
    per = 1.0 / (rate_hz * timestep)
    return lambda k: int(math.ceil(k * per - 1e-6))


def ground_truth_subtasks(
    plan_subtasks: tuple[Subtask, ...], num_frames: int, instruction: str, canonical: bool = False
) -> tuple[tuple[Subtask, ...], list[str]]:
    """The expert's segmentation stretched to `num_frames`, its objects named as the instruction
    names them (a paraphrase says "red block": method.md wants the instruction's names), else as
    the layout describes them. canonical: always the layout's names, the task's standardised
    vocabulary (the training wordings' demos: the runtime planner maps any wording onto the trained
    plans, so their subtasks must be those plans, not one plan per wording). Returns (subtasks,
    problems left after the best naming)."""
    from atomvla_core.subtasks.instruction import InstructionParseError, instruction_steps
    from atomvla_core.subtasks.validate import check_invariants
    from atomvla_core.subtasks.vocabulary import PICK, PLACE

    frames = [(s.start_frame, s.end_frame) for s in plan_subtasks]
    frames[-1] = (frames[-1][0], num_frames - 1)
    candidates = []
    try:
        if canonical:
            raise InstructionParseError("canonical names")
        steps = instruction_steps(instruction)
        if [st.verb for st in steps] == [PICK, PLACE] and len(plan_subtasks) == 2:
            candidates.append([st.text() for st in steps])
    except InstructionParseError:
        pass
    candidates.append([s.instruction for s in plan_subtasks])
    for names in candidates:  # the last one (the layout's names) is kept even if it does not validate
        subs = tuple(Subtask(n, a, b) for n, (a, b) in zip(names, frames, strict=True))
        problems = check_invariants(subs, num_frames, instruction)
        if not problems:
            break
    return subs, problems


class DemoCollector:
    """One SimRobot + one expert kinematics, reused over episodes."""

    def __init__(self, task: str, config: CollectConfig = CollectConfig()) -> None:
        from atomvla_core.robot.kinematics import R1LiteKinematics
        from atomvla_core.sim import CameraConfig, RenderConfig, SimConfig, SimRobot, get_perturbation, get_task

        self.task = get_task(task)  # ValueError with the known names
        get_perturbation(config.perturbation)
        self.config = config
        w, h = config.image_size
        render = RenderConfig(cameras={c: CameraConfig(w, h) for c in config.cameras})
        self.sim = SimRobot(SimConfig(render=render))
        self.kin = R1LiteKinematics()

    def close(self) -> None:
        self.sim.close()

    def collect_episode(self, seed: int, out_dir: Path, start_time_ns: int | None = None) -> EpisodeResult:
        from atomvla_core.sim.demo_recording import VendorTopicRecorder
        from atomvla_core.sim.expert import PlanningError

        cfg, sim, task = self.config, self.sim, self.task
        wall0 = time.perf_counter()
        jittered = cfg.grasp_jitter_m > 0 or cfg.grasp_jitter_deg > 0
        name = episode_name(task.name, seed, jittered)
        path = Path(out_dir) / f"{name}.mcap"
        obs = sim.reset(task.name, seed, cfg.perturbation, render=False)
        lay = sim.layout
        obj = lay.object(task.moved_object)
        expert = task.make_expert(self.kin, rate_hz=cfg.rate_hz)
        poses = sim.object_poses()
        inputs, jitter = list(task.expert_poses(poses)), np.zeros(3)
        i = task.grasp_aim_index()
        if jittered and i is not None:  # (a drawer's handle is not jittered)
            inputs[i], jitter = grasp_aim(inputs[i], seed, cfg.grasp_jitter_m, cfg.grasp_jitter_deg)
        reason = ""
        try:
            plan = expert.plan(obs.joint_position, lay.arm, *inputs, torso=sim.torso_position())
            targets = np.asarray(plan.targets)
            n_plan = len(targets)
            n_frames = n_plan + int(round(cfg.settle_s * cfg.rate_hz))
        except PlanningError as e:
            plan, reason = None, f"planning failed: {e}"
            targets = obs.joint_position[None].copy()
            n_plan, n_frames = 1, max(2, int(round(cfg.planning_hold_s * cfg.rate_hz)))

        meta = EpisodeMetadata(
            instruction=lay.instruction,
            operator_notes=f"scripted expert seed {seed}",
            source=SCRIPTED_EXPERT,
            operator=SCRIPTED_EXPERT,
            extra={
                "sim_task": task.name,
                "sim_seed": str(seed),
                "sim_perturbation": lay.perturbation,
                "sim_arm": lay.arm,
                "expert_rate_hz": f"{cfg.rate_hz:g}",
                "feedback_rate_hz": f"{cfg.feedback_rate_hz:g}",
                "command_rate_hz": f"{cfg.rate_hz:g}",
                "sim_layout": json.dumps(lay.to_dict()),
                **(
                    {"expert_grasp_jitter": json.dumps({"dx_m": jitter[0], "dy_m": jitter[1], "dyaw_rad": jitter[2]})}
                    if jittered
                    else {}
                ),
            },
        )
        rec = VendorTopicRecorder(path, meta, cfg.cameras, cfg.jpeg_quality)
        dt = sim.config.timestep
        dt_ns = int(round(dt * NS))
        t0 = int(start_time_ns if start_time_ns is not None else time.time_ns())
        frame_step, fb_step = _steps_at(cfg.rate_hz, dt), _steps_at(cfg.feedback_rate_hz, dt)
        last_frame_step = frame_step(n_frames - 1)
        lift_end = plan.phase("lift").end_frame if plan is not None and "lift" in plan.phase_names else -1
        cube_z0 = float(poses[obj.name][2])
        lifted: bool | None = None
        try:
            rec.instruction(lay.instruction, t0)
            step = k = j = 0
            fb_last = -1
            # Feedback runs until it covers the last camera frame: extraction ends at the first stream to end.
            while k < n_frames or fb_last < last_frame_step:
                nxt = min(fb_step(j), frame_step(k) if k < n_frames else math.inf)
                if nxt > step:
                    sim.advance(int(nxt - step))
                    step = int(nxt)
                t_ns = t0 + step * dt_ns
                if fb_step(j) == step:
                    rec.feedback(t_ns, sim.joint_position(), sim.joint_velocity(), sim.joint_effort())
                    fb_last, j = step, j + 1
                if k < n_frames and frame_step(k) == step:
                    rec.camera_frames(t_ns, sim.render(list(cfg.cameras)))
                    q = targets[min(k, n_plan - 1)]
                    rec.commands(t_ns, q)
                    sim.set_targets(q)
                    if k == lift_end:
                        lifted = float(sim.object_poses()[obj.name][2]) > cube_z0 + 0.5 * expert.cfg.lift_height
                    k += 1
            success = plan is not None and sim.is_success()
            if plan is not None and not success:
                reason = (
                    f"the {obj.description} was not lifted (grasp missed or slipped)"
                    if lifted is False
                    else task.describe_failure(sim.model, sim.data, sim.index)
                )
        except BaseException:
            rec.abort()
            raise
        outcome = "success" if success else "failure"
        keep = success or not cfg.only_success
        subtasks: tuple[Subtask, ...] = ()
        notes: list[str] = []
        if plan is not None:
            canonical = get_perturbation(lay.perturbation).pool == "train"
            subtasks, problems = ground_truth_subtasks(plan.subtasks, n_frames, lay.instruction, canonical)
            if problems:  # kept (the boundaries are right), but the annotation validator would refuse the names
                notes.append(
                    f"ground-truth subtasks do not validate against '{lay.instruction}': {'; '.join(problems)}"
                )
        result = EpisodeResult(
            name, seed, lay.arm, outcome, reason, n_frames, n_frames / cfg.rate_hz, subtasks=subtasks, notes=notes
        )
        if keep:
            notes = meta.operator_notes + (f"; {reason}" if reason else "")
            rec.close(outcome, notes, **({"failure_reason": reason} if reason else {}))
            if subtasks:
                self._write_sidecar(path, plan, subtasks, n_frames, lay.instruction, outcome, notes)
            result.kept, result.path, result.bytes = True, path, path.stat().st_size
        else:
            rec.abort()
        result.wall_s = time.perf_counter() - wall0
        return result

    def _write_sidecar(
        self,
        path: Path,
        plan,
        subtasks: tuple[Subtask, ...],
        n_frames: int,
        instruction: str,
        outcome: str,
        notes: list[str],
    ) -> None:
        ann = Annotation(subtasks, SCRIPTED_EXPERT)
        doc = ann.to_sidecar(
            num_frames=n_frames,
            fps=float(self.config.rate_hz),
            instruction=instruction,
            source=path.name,
            outcome=outcome,
            notes=notes,
            phases=[{"name": p.name, "start_frame": p.start_frame, "end_frame": p.end_frame} for p in plan.phases],
        )
        side = sidecar_path(path)
        tmp = side.with_name(side.name + ".tmp")
        tmp.write_text(json.dumps(doc, indent=2) + "\n")
        os.replace(tmp, side)


def collect_demos(
    task: str,
    episodes: int,
    out: str | Path,
    seed: int = 0,
    config: CollectConfig = CollectConfig(),
    progress: bool = True,
    start_time_ns: int | None = None,
) -> CollectSummary:
    """Episodes seed..seed+episodes-1 of `task` into `out` (see the module docstring)."""
    if episodes < 1:
        raise ValueError(f"episodes={episodes}: collect at least 1")
    if seed < 0:
        raise ValueError(f"seed={seed}: must be >= 0")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a directory")
    seeds = list(range(seed, seed + episodes))
    collector = DemoCollector(task, config)  # checks the task and perturbation names first
    task = collector.task.name
    jittered = config.grasp_jitter_m > 0 or config.grasp_jitter_deg > 0
    out.mkdir(parents=True, exist_ok=True)
    log = CollectLog(out)
    done = {} if config.overwrite else log.finished(task, jittered, config)
    if not config.overwrite:  # an episode of these names made with other settings is not replaced silently
        other = log.other_settings(task, jittered, config, [s for s in seeds if s not in done])
        if other:
            collector.close()
            raise ValueError(
                f"{out} already holds {len(other)} of these episodes collected with other settings "
                f"({other[0]}); pick another --out or --seed, or pass --overwrite"
            )
    todo = [s for s in seeds if s not in done]
    if not config.overwrite:  # a complete episode file no log line covers is someone's data, not a killed run's
        foreign = [p.name for p in (out / f"{episode_name(task, s, jittered)}.mcap" for s in todo) if _complete_mcap(p)]
        if foreign:
            collector.close()
            raise ValueError(
                f"{out} already holds {len(foreign)} complete episode file(s) that {CollectLog.NAME} does not list "
                f"({foreign[0]}): pick another --out or --seed, or pass --overwrite to replace them"
            )
    summary = CollectSummary(collector.task.name, out)
    from tqdm import tqdm

    if len(todo) < len(seeds) and progress:
        tqdm.write(
            f"collect: {len(seeds) - len(todo)} of the {len(seeds)} episodes are already in {out}; collecting the rest"
        )
    bar = tqdm(seeds, desc=f"collect {task}", unit="ep", disable=not progress, initial=0)
    try:
        for s in bar:
            if s in done:
                summary.results.append(done[s])
                continue
            # an old file (--overwrite), or one a killed run left half-written, must not survive
            old = out / f"{episode_name(task, s, jittered)}.mcap"
            old.unlink(missing_ok=True)
            sidecar_path(old).unlink(missing_ok=True)
            res = collector.collect_episode(s, out, start_time_ns)
            log.append(res, task, jittered, config)
            summary.results.append(res)
            bar.set_postfix(success=f"{summary.successes}/{len(summary.results)}")
    finally:
        collector.close()
    return summary


def _complete_mcap(path: Path) -> bool:
    """A finished MCAP ends with the format's magic; a killed writer's file does not."""
    try:
        with open(path, "rb") as f:
            f.seek(-8, os.SEEK_END)
            return f.read(8) == b"\x89MCAP0\r\n"
    except OSError:  # missing, or shorter than the magic
        return False


class CollectLog:
    """collect_log.jsonl in the output folder: one line per finished episode (kept or not), written
    after its files are complete, so running the same `sim collect` again resumes where it stopped:
    logged episodes are taken as they are, any other (a file a killed run left half-written) is
    collected again. Collectors on disjoint seeds may share a folder (each line is one append)."""

    NAME = "collect_log.jsonl"

    def __init__(self, out: Path) -> None:
        self.path = Path(out) / self.NAME

    @staticmethod
    def _settings(task: str, jittered: bool, config: "CollectConfig") -> dict:
        return {
            "task": task,
            "perturbation": config.perturbation,
            "jittered": jittered,
            "grasp_jitter_m": config.grasp_jitter_m,
            "grasp_jitter_deg": config.grasp_jitter_deg,
            "image_size": list(config.image_size),
            "only_success": config.only_success,
            "cameras": list(config.cameras),
            "rate_hz": config.rate_hz,
            "feedback_rate_hz": config.feedback_rate_hz,
            "jpeg_quality": config.jpeg_quality,
            "settle_s": config.settle_s,
            "planning_hold_s": config.planning_hold_s,
        }

    @staticmethod
    def _same(line: dict, want: dict) -> bool:
        # a line written before a setting was recorded is not compared on it
        return all(line[k] == v for k, v in want.items() if k in line)

    def append(self, res: EpisodeResult, task: str, jittered: bool, config: "CollectConfig") -> None:
        doc = {
            **self._settings(task, jittered, config),
            "name": res.name,
            "seed": res.seed,
            "arm": res.arm,
            "outcome": res.outcome,
            "reason": res.reason,
            "frames": res.frames,
            "duration_s": res.duration_s,
            "wall_s": res.wall_s,
            "bytes": res.bytes,
            "kept": res.kept,
        }
        with open(self.path, "a") as f:
            f.write(json.dumps(doc) + "\n")

    def other_settings(self, task: str, jittered: bool, config: "CollectConfig", seeds: Sequence[int]) -> list[str]:
        """Names of episodes among `seeds` that this folder holds from a collection with other settings."""
        if not self.path.is_file():
            return []
        want, wanted = self._settings(task, jittered, config), {int(s) for s in seeds}
        out = []
        for line in self.path.read_text().splitlines():
            try:
                d = json.loads(line)
            except ValueError:
                continue
            if int(d.get("seed", -1)) in wanted and d.get("task") == task and d.get("jittered") == jittered:
                if not self._same(d, want) and (self.path.parent / f"{d['name']}.mcap").is_file():
                    out.append(d["name"])
        return out

    def finished(self, task: str, jittered: bool, config: "CollectConfig") -> dict[int, EpisodeResult]:
        """{seed: result} of the episodes this folder already holds for these settings."""
        if not self.path.is_file():
            return {}
        want = self._settings(task, jittered, config)
        out: dict[int, EpisodeResult] = {}
        for line in self.path.read_text().splitlines():
            try:
                d = json.loads(line)
            except ValueError:
                continue  # a line cut by a kill: that episode is collected again
            if not self._same(d, want):
                continue
            path = self.path.parent / f"{d['name']}.mcap"
            if d["kept"] and not path.is_file():
                continue  # its file was deleted since: collect it again
            out[int(d["seed"])] = EpisodeResult(
                d["name"],
                int(d["seed"]),
                d["arm"],
                d["outcome"],
                d["reason"],
                int(d["frames"]),
                float(d["duration_s"]),
                float(d["wall_s"]),
                int(d["bytes"]),
                bool(d["kept"]),
                path if d["kept"] else None,
            )
        return out


def collect_command(
    task: str, episodes: int, out: Path, seed: int = 0, config: CollectConfig = CollectConfig(), console=None
) -> int:
    """The CLI: collect, print the summary; exit code 1 if no episode was kept."""
    summary = collect_demos(task, episodes, out, seed, config)
    summary.render(console)
    return 0 if summary.kept else 1

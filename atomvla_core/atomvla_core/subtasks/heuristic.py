"""Offline subtask annotation from robot signals (the `atomvla annotate` default).

Gripper close/open events (hysteresis on the commanded gripper, else the measured one) mark the
grasps; each boundary is put where the arm starts moving again after the event (the end of the
arm-speed minimum the grasp or release happens in):
    Pick up the X    : frames up to the end of the grasp (arm about to lift)
    Place the X ...  : frames up to the end of the release (arm about to retreat)
The retreat after a release belongs to the next step (the approach of the next "Pick up"), and
the last step runs to the end of the episode. Names come from the instruction (instruction.py).
Open/Close/Push: approach ("Move arm to the X") up to the grasp of the handle, or, without a
gripper event, up to the longest pause in arm motion (contact), then the action itself.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Literal

import numpy as np

from atomvla_core.data.episode import Episode
from atomvla_core.robot.spec import SIDES, Side, arm_slice, gripper_index
from atomvla_core.subtasks.instruction import InstructionParseError, instruction_steps
from atomvla_core.subtasks.schema import Annotation, AnnotationError, Subtask, SubtaskValidationError
from atomvla_core.subtasks.validate import validate_subtasks
from atomvla_core.subtasks.vocabulary import CLOSE, MOVE, OPEN, PICK, PLACE, PUSH, Step

log = logging.getLogger("atomvla.subtasks.heuristic")


class HeuristicAnnotationError(AnnotationError):
    """The signals or the instruction do not allow a heuristic segmentation (reason says which)."""


@dataclass(frozen=True)
class HeuristicConfig:
    gripper_signal: Literal["auto", "action", "state"] = "auto"  # auto: commanded if it moves, else measured
    min_gripper_swing: float = 15.0  # units (0..100): less swing than this is no event
    close_level: float = 0.35  # hysteresis: closed below lo + close_level * swing ...
    open_level: float = 0.65  # ... open again above lo + open_level * swing
    debounce_frames: int = 3  # a level must hold this long to count (noise, sensor blips)
    min_grasp_s: float = 0.3  # shorter closed intervals are regrasp blips, not grasps
    smooth_s: float = 0.2  # moving-average window on joint positions before differentiating
    move_speed_frac: float = 0.15  # the arm "moves" above this fraction of its p95 joint speed
    min_move_speed: float = 0.05  # rad/s, floor of that threshold (a still arm with noise)
    min_pause_s: float = 0.15  # a motion pause (push/open contact) lasts at least this


@dataclass(frozen=True)
class Grasp:
    side: Side
    close_frame: int
    open_frame: int | None  # None: never released


def _moving_average(x: np.ndarray, w: int) -> np.ndarray:
    if w <= 1 or len(x) < 2:
        return x.astype(float)
    w = min(w, len(x))
    pad = w // 2
    xp = np.pad(x.astype(float), [(pad, w - 1 - pad)] + [(0, 0)] * (x.ndim - 1), mode="edge")
    k = np.ones(w) / w
    if x.ndim == 1:
        return np.convolve(xp, k, mode="valid")
    return np.stack([np.convolve(xp[:, j], k, mode="valid") for j in range(x.shape[1])], axis=1)


def arm_speed(q: np.ndarray, fps: float, smooth_s: float = 0.2) -> np.ndarray:
    """Joint-space speed (rad/s, 2-norm over the arm's joints) of positions q (T, n)."""
    if len(q) < 2:
        return np.zeros(len(q))
    qs = _moving_average(q, max(1, int(round(smooth_s * fps))))
    return np.linalg.norm(np.gradient(qs, axis=0), axis=1) * fps


def gripper_events(g: np.ndarray, cfg: HeuristicConfig = HeuristicConfig()) -> list[tuple[int, str]]:
    """(frame, 'close'|'open') crossings of a gripper signal (0 closed .. 100 open), with
    hysteresis relative to the signal's own range (a held object stops the fingers early)."""
    g = np.asarray(g, dtype=float)
    if len(g) == 0:
        return []
    lo, hi = np.percentile(g, 2), np.percentile(g, 98)
    swing = hi - lo
    if swing < cfg.min_gripper_swing:
        return []
    close_thr, open_thr = lo + cfg.close_level * swing, lo + cfg.open_level * swing
    state = "closed" if g[0] < (close_thr + open_thr) / 2 else "open"
    events: list[tuple[int, str]] = []
    run = 0
    for t, v in enumerate(g):
        crossing = v < close_thr if state == "open" else v > open_thr
        run = run + 1 if crossing else 0
        if run >= cfg.debounce_frames:
            start = t - run + 1
            state = "closed" if state == "open" else "open"
            events.append((start, "close" if state == "closed" else "open"))
            run = 0
    return events


def _gripper_signal(ep: Episode, side: Side, cfg: HeuristicConfig) -> np.ndarray:
    i = gripper_index(side)
    a, s = ep.action[:, i], ep.state[:, i]
    if cfg.gripper_signal == "action":
        return a
    if cfg.gripper_signal == "state":
        return s
    return a if np.ptp(a) >= cfg.min_gripper_swing else s


def find_grasps(ep: Episode, cfg: HeuristicConfig = HeuristicConfig()) -> list[Grasp]:
    """Grasps of both arms in time order (close followed by the next open, blips dropped)."""
    out: list[Grasp] = []
    min_len = max(1, int(round(cfg.min_grasp_s * ep.fps)))
    for side in SIDES:
        ev = gripper_events(_gripper_signal(ep, side, cfg), cfg)
        for k, (f, kind) in enumerate(ev):
            if kind != "close":
                continue
            o = next((f2 for f2, k2 in ev[k + 1 :] if k2 == "open"), None)
            if (o if o is not None else len(ep)) - f < min_len:
                log.debug("dropping %s gripper blip at frame %d", side, f)
                continue
            out.append(Grasp(side, f, o))
    return sorted(out, key=lambda g: g.close_frame)


class _Motion:
    """Per-arm speed and its 'moving' threshold."""

    def __init__(self, ep: Episode, cfg: HeuristicConfig) -> None:
        self.cfg = cfg
        self.fps = float(ep.fps)
        self.speed: dict[str, np.ndarray] = {}
        self.thr: dict[str, float] = {}
        for side in SIDES:
            # Commanded positions: no tracking lag, and the expert's/operator's phases are in
            # command time. The measured arm stands in when no arm commands were recorded.
            q = ep.action[:, arm_slice(side)]
            if np.ptp(q, axis=0).max(initial=0.0) < 1e-6:
                q = ep.state[:, arm_slice(side)]
            v = arm_speed(q, ep.fps, cfg.smooth_s)
            self.speed[side] = v
            self.thr[side] = max(
                cfg.min_move_speed, cfg.move_speed_frac * float(np.percentile(v, 95)) if len(v) else 0.0
            )

    def resumes_after(self, side: str, frame: int, limit: int) -> int:
        """Last frame of the pause that contains/follows `frame`: the arm moves from the next one."""
        v, thr = self.speed[side], self.thr[side]
        t = frame
        settle_limit = min(limit, frame + max(2, int(round(0.5 * self.fps))))
        while t < settle_limit and v[t] > thr:  # still decelerating into the pause
            t += 1
        if t >= settle_limit and v[min(t, len(v) - 1)] > thr:  # no pause: the event itself is the boundary
            return frame
        pause_start = t
        while t < limit and v[t] <= thr:
            t += 1
        if t >= limit:
            return max(frame, limit - 1)
        # Refine the onset: walk back from the threshold crossing to where the speed leaves the
        # pause's own noise floor (a slow lift crosses the global threshold late).
        pause = v[pause_start:t]
        low = max(0.5 * self.cfg.min_move_speed, 3.0 * float(np.median(pause)) if len(pause) else 0.0)
        while t - 1 > frame and v[t - 1] > low:
            t -= 1
        return max(frame, t - 1)

    def main_side(self) -> str:
        return max(SIDES, key=lambda s: float(self.speed[s].sum()))

    def contact_pause(self, side: str) -> int | None:
        """End of the longest pause between the first and last motion of the arm (or None)."""
        v, thr = self.speed[side], self.thr[side]
        moving = v > thr
        idx = np.flatnonzero(moving)
        if len(idx) == 0:
            return None
        first, last = idx[0], idx[-1]
        best, best_len, t = None, 0, first
        min_len = max(1, int(round(self.cfg.min_pause_s * self.fps)))
        while t <= last:
            if not moving[t]:
                s = t
                while t <= last and not moving[t]:
                    t += 1
                if t - s > best_len:
                    best, best_len = t - 1, t - s
            t += 1
        return best if best is not None and best_len >= min_len else None


class HeuristicAnnotator:
    name = "heuristic"
    model = None

    def __init__(self, config: HeuristicConfig = HeuristicConfig()) -> None:
        self.config = config

    def annotate(self, episode: Episode) -> Annotation:
        T = len(episode)
        try:
            steps = instruction_steps(episode.instruction)
        except InstructionParseError as e:
            raise HeuristicAnnotationError(f"instruction not understood ({e}); use --annotator llm") from None
        verbs = [s.verb for s in steps]
        if len(steps) == 1 and steps[0].verb in (PICK, MOVE):
            raise HeuristicAnnotationError(
                f"'{episode.instruction}' is a single atomic step ('{steps[0].text()}'); method.md needs 2-5 "
                "subtasks, so annotate it by hand or with --annotator llm"
            )
        motion = _Motion(episode, self.config)
        grasps = find_grasps(episode, self.config)
        if set(verbs) <= {PICK, PLACE}:
            bounds = self._pick_place(steps, grasps, motion, T, episode)
        elif len(steps) == 1 and steps[0].verb in (OPEN, CLOSE, PUSH):
            step = steps[0]
            steps = [Step(MOVE, f"the {step.obj}"), step]
            bounds = [self._approach_end(step, grasps, motion, T, episode)]
        else:
            raise HeuristicAnnotationError(
                f"'{episode.instruction}' mixes {', '.join(dict.fromkeys(verbs))}: the heuristic handles pick-and-place "
                "sequences and single open/close/push tasks; use --annotator llm"
            )
        subs, start = [], 0
        for step, b in zip(steps, bounds + [T - 1], strict=True):
            if b < start:
                raise HeuristicAnnotationError(f"boundaries out of order at '{step.text()}' (frame {b} < {start})")
            subs.append(Subtask(step.text(), start, int(b)))
            start = int(b) + 1
        try:
            res = validate_subtasks(subs, T, episode.instruction, repair=False)
        except SubtaskValidationError as e:
            raise HeuristicAnnotationError(f"segmentation invalid: {e.reason}") from None
        return Annotation(res.subtasks, self.name, None, ())

    def _pick_place(self, steps: list[Step], grasps: list[Grasp], motion: _Motion, T: int, ep: Episode) -> list[int]:
        for i, s in enumerate(steps):
            if s.verb == PLACE and (i == 0 or steps[i - 1].verb != PICK or steps[i - 1].obj != s.obj):
                raise HeuristicAnnotationError(f"'{s.text()}' does not follow a pick of the {s.obj}")
        n = sum(s.verb == PICK for s in steps)
        if len(grasps) < n:
            lo = {side: float(np.min(_gripper_signal(ep, side, self.config))) for side in SIDES}
            raise HeuristicAnnotationError(
                f"'{ep.instruction}' needs {n} grasp{'s' if n > 1 else ''} but {len(grasps)} gripper close event"
                f"{'s were' if len(grasps) != 1 else ' was'} found (lowest gripper value left {lo['left']:.0f}, right "
                f"{lo['right']:.0f}); a failed demo? discard it or use --annotator llm"
            )
        if len(grasps) > n:  # regrasps: keep the longest holds (the transports)
            hold = lambda g: (g.open_frame if g.open_frame is not None else T) - g.close_frame  # noqa: E731
            grasps = sorted(sorted(grasps, key=hold, reverse=True)[:n], key=lambda g: g.close_frame)
        bounds: list[int] = []
        gi = iter(grasps)
        g: Grasp | None = None
        for _k, s in enumerate(steps[:-1]):
            if s.verb == PICK:
                g = next(gi)
                limit = g.open_frame if g.open_frame is not None else T - 1
                bounds.append(motion.resumes_after(g.side, g.close_frame, limit))
            else:
                assert g is not None
                if g.open_frame is None:
                    raise HeuristicAnnotationError(
                        f"'{s.text()}': the {g.side} gripper never opens after its grasp at frame {g.close_frame}"
                    )
                nxt = next((x.close_frame for x in grasps if x.close_frame > g.open_frame), T - 1)
                bounds.append(motion.resumes_after(g.side, g.open_frame, nxt))
        return bounds

    def _approach_end(self, step: Step, grasps: list[Grasp], motion: _Motion, T: int, ep: Episode) -> int:
        if grasps:  # the handle (or object) is grasped: the approach ends with the grasp
            g = max(grasps, key=lambda g: (g.open_frame if g.open_frame is not None else T) - g.close_frame)
            return motion.resumes_after(g.side, g.close_frame, g.open_frame if g.open_frame is not None else T - 1)
        side = motion.main_side()
        pause = motion.contact_pause(side)
        if pause is None:
            raise HeuristicAnnotationError(
                f"'{ep.instruction}': no gripper event and no pause in the {side} arm's motion to split the approach "
                f"from '{step.text()}'; use --annotator llm"
            )
        return pause


def boundary_errors(
    predicted: "list[Subtask] | tuple[Subtask, ...]", truth: "list[Subtask] | tuple[Subtask, ...]"
) -> np.ndarray:
    """|predicted - true| end frame of every interior boundary (the last end is T-1 in both).
    Raises ValueError when the two segmentations have different numbers of subtasks."""
    if len(predicted) != len(truth):
        raise ValueError(f"{len(predicted)} predicted subtasks vs {len(truth)} in the ground truth")
    return np.asarray(
        [abs(p.end_frame - t.end_frame) for p, t in zip(predicted[:-1], truth[:-1], strict=True)], dtype=int
    )

"""Perturbations in the spirit of LIBERO-PRO: each edits a nominal TaskLayout in one controlled way.

- position:   the carried object and the target move 6-10 cm from their nominal places
              (into the extended reachable region, still clear of each other)
- distractor: 2-3 objects that never appear in the nominal task are put on the table
- height:     the target stands on a platform 5-10 cm high
- paraphrase: the instruction is replaced by a paraphrase (same meaning, other words)
- all:        all four at once
Each gets its own seeded random stream, so e.g. `height` and `all` raise the target identically.

Training variations (pool "train"; `sim collect --perturbation train_...` makes demos with them)
vary the same things from pools the evaluation perturbations never draw from, so a policy
trained on them is still tested on objects, heights and wordings it has not seen:
- train_distractor: 2-3 objects from TRAINING_DISTRACTORS (other shapes' sizes, other colours,
                    other names than DISTRACTOR_CATALOGUE and the task objects)
- train_distractor_wide: the same from TRAINING_DISTRACTORS_WIDE (that pool + large, saturated
                    objects in the hues it lacked)
- train_height:     the target on a platform 1.5-4 or 11-13 cm high (the height
                    perturbation's 5-10 cm are left out)
- train_paraphrase: a wording from the task's training_paraphrases (disjoint from its paraphrases)
- train_all:        the three at once
tests/unit/test_sim_variations.py checks that the pools are disjoint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from .layout import ObjectSpec, Platform, TaskLayout, far_enough


class Task(Protocol):
    """What a perturbation reads of a task (sim/tasks.py's Task has these; tasks import this
    module, not the other way round)."""

    @property
    def name(self) -> str: ...
    @property
    def moved_object(self) -> str: ...
    @property
    def target_object(self) -> str: ...
    @property
    def paraphrases(self) -> tuple[str, ...]: ...
    @property
    def training_paraphrases(self) -> tuple[str, ...]: ...


@dataclass(frozen=True)
class Perturbation:
    name: str
    description: str
    pool: str = "eval"  # "eval": what evaluation perturbs with; "train": training-time variation

    def apply(self, layout: TaskLayout, task: Task, rng: np.random.Generator) -> TaskLayout:
        return replace(self._apply(layout, task, rng), perturbation=self.name)

    def _apply(self, layout: TaskLayout, task: Task, rng: np.random.Generator) -> TaskLayout:
        return layout


@dataclass(frozen=True)
class NoPerturbation(Perturbation):
    pass


@dataclass(frozen=True)
class PositionShift(Perturbation):
    min_shift: float = 0.06
    max_shift: float = 0.10
    gap: float = 0.04

    def _apply(self, layout: TaskLayout, task: Task, rng: np.random.Generator) -> TaskLayout:
        if hasattr(task, "shift_objects"):  # a task whose objects follow their own placement rules
            return task.shift_objects(layout, rng, self)
        region = layout.workspace.region(layout.arm, extended=True)
        names = [n for n in (task.moved_object, task.target_object) if n]
        # The object moves first; where its new spot leaves the target none (a large basket in a
        # corner of the region), both are drawn again from the same stream: a layout that fits at
        # the first try is unchanged.
        for _ in range(20):
            shifted = layout
            for name in names:
                xy = self._spot(shifted, name, region, rng)
                if xy is None:
                    break
                obj = shifted.object(name)
                shifted = shifted.with_object(replace(obj, pos=(float(xy[0]), float(xy[1]), obj.pos[2])))
            else:
                return shifted
        raise RuntimeError(
            f"position perturbation: no free spot {self.min_shift}-{self.max_shift} m from {name} in {region}"
        )

    def _spot(self, layout: TaskLayout, name: str, region, rng: np.random.Generator) -> np.ndarray | None:
        obj = layout.object(name)
        others = [(o.xy, o.footprint_radius) for o in layout.objects if o.name != name]
        for _ in range(500):
            ang = rng.uniform(0, 2 * math.pi)
            d = rng.uniform(self.min_shift, self.max_shift)
            xy = obj.xy + d * np.array([math.cos(ang), math.sin(ang)])
            if region.contains(xy) and far_enough(xy, obj.footprint_radius, others, self.gap):
                return xy
        return None


# Objects that no nominal task uses (LIBERO-PRO "unseen objects"): shape, size and colour differ
# from the task objects so a policy that keys on "red cube" / "bowl" should ignore them.
DISTRACTOR_CATALOGUE: tuple[ObjectSpec, ...] = (
    ObjectSpec(
        "distractor_green_cylinder",
        "cylinder",
        "green cylinder",
        (0.025, 0.04),
        (0, 0, 0),
        0.0,
        (0.15, 0.65, 0.2, 1),
        0.08,
    ),
    ObjectSpec("distractor_yellow_ball", "sphere", "yellow ball", (0.028,), (0, 0, 0), 0.0, (0.95, 0.85, 0.1, 1), 0.05),
    ObjectSpec(
        "distractor_blue_box", "box", "blue box", (0.05, 0.03, 0.025), (0, 0, 0), 0.0, (0.15, 0.3, 0.85, 1), 0.1
    ),
    ObjectSpec(
        "distractor_purple_capsule",
        "capsule",
        "purple marker",
        (0.012, 0.05),
        (0, 0, 0),
        0.0,
        (0.55, 0.2, 0.7, 1),
        0.03,
    ),
    ObjectSpec(
        "distractor_orange_block", "box", "orange block", (0.02, 0.02, 0.04), (0, 0, 0), 0.0, (0.95, 0.5, 0.1, 1), 0.06
    ),
)


# Training distractors: no name, description, colour or shape-and-size of DISTRACTOR_CATALOGUE,
# and no red and no bowl (the task objects'), so the evaluation's distractors stay unseen.
TRAINING_DISTRACTORS: tuple[ObjectSpec, ...] = (
    ObjectSpec("train_cyan_cylinder", "cylinder", "cyan can", (0.03, 0.03), (0, 0, 0), 0.0, (0.1, 0.75, 0.8, 1), 0.08),
    ObjectSpec("train_pink_ball", "sphere", "pink sphere", (0.022,), (0, 0, 0), 0.0, (0.95, 0.55, 0.75, 1), 0.04),
    ObjectSpec(
        "train_beige_box", "box", "beige carton", (0.035, 0.045, 0.02), (0, 0, 0), 0.0, (0.85, 0.72, 0.5, 1), 0.08
    ),
    ObjectSpec("train_black_marker", "capsule", "black pen", (0.01, 0.06), (0, 0, 0), 0.0, (0.08, 0.08, 0.08, 1), 0.02),
    ObjectSpec(
        "train_brown_block", "box", "brown brick", (0.025, 0.025, 0.03), (0, 0, 0), 0.0, (0.45, 0.28, 0.12, 1), 0.06
    ),
    ObjectSpec("train_grey_can", "cylinder", "grey tin", (0.022, 0.05), (0, 0, 0), 0.0, (0.55, 0.55, 0.58, 1), 0.07),
)

# A wider training pool (issue 26, 2026-12-25): the pool above has no large object in a saturated
# colour (its biggest, the beige carton, is near the table's colour), and on development seeds
# 1100-1199 the committed policy failed 38 of the 41 episodes whose distractors included the
# evaluation's blue box, wherever on the table it stood, against 24 of 59 without it. These add
# large and saturated objects across the hues the pool lacked (navy, azure, teal, lime, magenta),
# under the same rules: no colour within 0.2 (RGB) of an evaluation distractor or a task object, no
# shared word, no shared shape-and-size (tests/unit/test_sim_variations.py); and no box in the
# blue hues (the blue ones are a drum and a globe), so the evaluation's blue box stays unseen.
TRAINING_DISTRACTORS_WIDE: tuple[ObjectSpec, ...] = TRAINING_DISTRACTORS + (
    ObjectSpec("train_navy_drum", "cylinder", "navy drum", (0.04, 0.03), (0, 0, 0), 0.0, (0.1, 0.12, 0.45, 1), 0.12),
    ObjectSpec("train_azure_globe", "sphere", "azure globe", (0.035,), (0, 0, 0), 0.0, (0.35, 0.6, 0.95, 1), 0.1),
    ObjectSpec("train_teal_tub", "cylinder", "teal tub", (0.04, 0.025), (0, 0, 0), 0.0, (0.0, 0.5, 0.45, 1), 0.1),
    ObjectSpec(
        "train_lime_sponge", "box", "lime sponge", (0.04, 0.025, 0.015), (0, 0, 0), 0.0, (0.55, 0.85, 0.15, 1), 0.03
    ),
    ObjectSpec(
        "train_magenta_jar", "cylinder", "magenta jar", (0.03, 0.035), (0, 0, 0), 0.0, (0.8, 0.1, 0.55, 1), 0.08
    ),
)


@dataclass(frozen=True)
class Distractors(Perturbation):
    count: tuple[int, int] = (2, 3)
    gap: float = 0.03
    catalogue: tuple[ObjectSpec, ...] = DISTRACTOR_CATALOGUE

    def _apply(self, layout: TaskLayout, task: Task, rng: np.random.Generator) -> TaskLayout:
        n = int(rng.integers(self.count[0], min(self.count[1], len(self.catalogue)) + 1))
        picks = rng.choice(len(self.catalogue), size=n, replace=False)
        ws = layout.workspace
        top = ws.table.height
        placed = [(o.xy, o.footprint_radius) for o in layout.objects]
        placed += [(np.array(p.centre_xy), p.radius) for p in layout.platforms]
        new = []
        for i in sorted(picks):
            proto = self.catalogue[i]
            # anywhere either arm reaches: distractors may sit on the other arm's side too
            region = ws.region("left" if rng.uniform() < 0.5 else "right", extended=True)
            for _ in range(500):
                xy = region.sample(rng)
                if far_enough(xy, proto.footprint_radius, placed, self.gap):
                    break
            else:
                continue  # table too crowded for this one: fewer distractors, never overlap
            placed.append((xy, proto.footprint_radius))
            new.append(replace(proto.moved_to(xy, top), yaw=float(rng.uniform(-math.pi, math.pi))))
        return replace(layout, objects=layout.objects + tuple(new))


@dataclass(frozen=True)
class TargetHeight(Perturbation):
    height: tuple[float, float] = (0.05, 0.10)
    pad: float = 0.02  # platform extends this far beyond the target's footprint
    # more ranges the height is drawn from (each as likely as its width); none: `height` alone
    more: tuple[tuple[float, float], ...] = ()

    @property
    def ranges(self) -> tuple[tuple[float, float], ...]:
        return (self.height, *self.more)

    def _apply(self, layout: TaskLayout, task: Task, rng: np.random.Generator) -> TaskLayout:
        target = layout.object(task.target_object)
        h = float(rng.uniform(*self.height))
        if self.more:  # a point uniform over the union of the ranges
            widths = [hi - lo for lo, hi in self.ranges]
            u = float(rng.uniform(0.0, sum(widths)))
            k = 0
            while k < len(widths) - 1 and u > widths[k]:
                u -= widths[k]
                k += 1
            h = self.ranges[k][0] + min(u, widths[k])
        platform = Platform(
            name=f"{target.name}_platform",
            centre_xy=(target.pos[0], target.pos[1]),
            radius=target.base_radius + self.pad,
            height=h,
        )
        raised = target.moved_to(target.xy, layout.workspace.table.height + h)
        return replace(layout.with_object(raised), platforms=layout.platforms + (platform,))


@dataclass(frozen=True)
class Paraphrase(Perturbation):
    def _apply(self, layout: TaskLayout, task: Task, rng: np.random.Generator) -> TaskLayout:
        wordings = task.training_paraphrases if self.pool == "train" else task.paraphrases
        if not wordings:
            raise ValueError(f"task {task.name!r} has no {'training ' if self.pool == 'train' else ''}paraphrases")
        return replace(layout, instruction=str(wordings[int(rng.integers(len(wordings)))]))


@dataclass(frozen=True)
class Combined(Perturbation):
    parts: tuple[str, ...] = ()

    def _apply(self, layout: TaskLayout, task: Task, rng: np.random.Generator) -> TaskLayout:
        # In `parts` order (position first, so the platform goes under the shifted target), each
        # part with the same stream its stand-alone version gets: same shift, same height, ...
        seed = layout.seed
        for name in self.parts:
            layout = PERTURBATIONS[name]._apply(layout, task, np.random.default_rng([seed, 1]))
        return layout


PERTURBATIONS: dict[str, Perturbation] = {
    "none": NoPerturbation("none", "the nominal task"),
    "position": PositionShift("position", "carried object and target moved 6-10 cm from their nominal places"),
    "distractor": Distractors("distractor", "2-3 unseen objects on the table"),
    "height": TargetHeight("height", "target raised on a 5-10 cm platform"),
    "paraphrase": Paraphrase("paraphrase", "instruction replaced by a paraphrase"),
    "all": Combined(
        "all",
        "position, distractor, height and paraphrase together",
        parts=("position", "height", "distractor", "paraphrase"),
    ),
    # training-time variations: pools the evaluation perturbations above never draw from
    "train_distractor": Distractors(
        "train_distractor", "2-3 training distractors on the table", "train", catalogue=TRAINING_DISTRACTORS
    ),
    "train_distractor_wide": Distractors(
        "train_distractor_wide",
        "2-3 distractors of the wider training pool on the table",
        "train",
        catalogue=TRAINING_DISTRACTORS_WIDE,
    ),
    "train_height": TargetHeight(
        "train_height", "target raised 1.5-4 or 11-13 cm", "train", height=(0.015, 0.04), more=((0.11, 0.13),)
    ),
    "train_paraphrase": Paraphrase("train_paraphrase", "instruction from the training wordings", "train"),
    "train_all": Combined(
        "train_all",
        "train_height, train_distractor and train_paraphrase together",
        "train",
        parts=("train_height", "train_distractor", "train_paraphrase"),
    ),
}


def get_perturbation(name: str) -> Perturbation:
    try:
        return PERTURBATIONS[name]
    except KeyError:
        raise ValueError(f"unknown perturbation {name!r}; choose one of {sorted(PERTURBATIONS)}") from None

"""Training-time variations draw from pools the evaluation perturbations never draw from: other
distractor objects (names, shapes and sizes, colours), other target heights, other wordings. If a
pool leaked into the other, the generalisation figures would measure memory, not generalisation."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from atomvla_core.sim.perturbations import (
    DISTRACTOR_CATALOGUE,
    PERTURBATIONS,
    TRAINING_DISTRACTORS,
    TRAINING_DISTRACTORS_WIDE,
)
from atomvla_core.sim.tasks import TASKS, make_layout
from atomvla_core.subtasks.vocabulary import normalize_text

EVAL = {k: p for k, p in PERTURBATIONS.items() if p.pool == "eval"}
TRAIN = {k: p for k, p in PERTURBATIONS.items() if p.pool == "train"}
# every task's own objects: no distractor may look like or be named like one of them
TASK_PROTOTYPES = {o.name: o for t in TASKS.values() for o in t.prototypes}
TASK_OBJECTS = set(TASK_PROTOTYPES)


def test_every_variation_is_in_one_pool():
    assert set(EVAL) == {"none", "position", "distractor", "height", "paraphrase", "all"}
    assert set(TRAIN) == {"train_distractor", "train_distractor_wide", "train_height", "train_paraphrase", "train_all"}
    assert all(p.pool in ("eval", "train") for p in PERTURBATIONS.values())


def _colour_distance(a, b) -> float:
    return float(np.linalg.norm(np.asarray(a[:3]) - np.asarray(b[:3])))


@pytest.mark.parametrize("pool", ["train", "wide"])
def test_distractor_pools_share_no_object_colour_or_shape(pool):
    ev, tr = DISTRACTOR_CATALOGUE, {"train": TRAINING_DISTRACTORS, "wide": TRAINING_DISTRACTORS_WIDE}[pool]
    assert len(tr) >= 3 and len(ev) >= 3
    assert not {o.name for o in ev} & {o.name for o in tr}
    words = lambda objs: {w for o in objs for w in o.description.split()}  # noqa: E731
    assert not words(ev) & words(tr), "a colour or noun of the evaluation distractors is in training"
    assert not {(o.kind, o.size) for o in ev} & {(o.kind, o.size) for o in tr}
    for t in tr:
        for o in (*ev, *TASK_PROTOTYPES.values()):
            assert _colour_distance(t.rgba, o.rgba) > 0.2, (t.name, o.name)
        assert not words(TASK_PROTOTYPES.values()) & set(t.description.split()), t.description
    assert {"red_cube", "bowl", "red_bowl", "white_bowl", "apple", "basket", "cabinet"} <= TASK_OBJECTS
    assert not words(TASK_PROTOTYPES.values()) & words(ev), "an evaluation distractor is named like a task object"


def _intervals_overlap(a, b) -> bool:
    return a[0] < b[1] and b[0] < a[1]


def test_height_ranges_are_disjoint():
    (ev,) = PERTURBATIONS["height"].ranges
    for r in PERTURBATIONS["train_height"].ranges:
        assert r[0] < r[1] and not _intervals_overlap(r, ev), (r, ev)


_DISTINCT = re.compile(r"[a-z]+")


def test_training_wordings_are_not_evaluation_wordings_nor_use_their_words():
    for task in TASKS.values():
        ev = {normalize_text(p) for p in task.paraphrases}
        tr = {normalize_text(p) for p in task.training_paraphrases}
        assert len(tr) >= 10 and len(tr) == len(task.training_paraphrases)
        assert not ev & tr and normalize_text(task.instruction) not in ev
        # the words the evaluation's paraphrases bring in (beyond the task's own instruction and
        # function words) appear in no training wording: the policy meets them first in evaluation
        function = {"the", "a", "it", "and", "in", "into", "to", "up", "so", "that", "you"}
        own = set(_DISTINCT.findall(task.instruction)) | function
        eval_words = {w for p in ev for w in _DISTINCT.findall(p)} - own
        train_words = {w for p in tr for w in _DISTINCT.findall(p)}
        assert eval_words and not eval_words & train_words, eval_words & train_words


def test_the_test_wordings_share_no_word_with_either_paraphrase_pool():
    function = {"the", "a", "it", "and", "in", "into", "to", "up", "so", "that", "you"}
    for task in TASKS.values():
        assert len(task.test_wordings) >= 3
        own = set(_DISTINCT.findall(task.instruction)) | function
        pools = {w for p in task.paraphrases + task.training_paraphrases for w in _DISTINCT.findall(p)}
        for wording in task.test_wordings:
            new_words = set(_DISTINCT.findall(wording)) - own
            assert new_words and not new_words & pools, (wording, new_words & pools)


def _distractors_from(lay, pool) -> None:
    """2-3 objects besides the task's, all from `pool`."""
    extra = [o for o in lay.objects if o.name not in TASK_OBJECTS]
    assert 2 <= len(extra) <= 3 and {o.name for o in extra} <= {o.name for o in pool}


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 999))
def test_training_layouts_use_training_pools_only(seed):
    lay = make_layout("cube_to_bowl", seed, "train_all")
    _distractors_from(lay, TRAINING_DISTRACTORS)
    (platform,) = lay.platforms
    assert not 0.05 <= platform.height <= 0.10
    assert any(lo <= platform.height <= hi for lo, hi in PERTURBATIONS["train_height"].ranges)
    assert normalize_text(lay.instruction) in {normalize_text(p) for p in TASKS["cube_to_bowl"].training_paraphrases}
    # the nominal layout underneath is the seed's own: the cube where the unperturbed layout has it
    nominal = make_layout("cube_to_bowl", seed, "none")
    np.testing.assert_allclose(lay.object("red_cube").pos[:2], nominal.object("red_cube").pos[:2])


@pytest.mark.parametrize("name", ["distractor", "height", "paraphrase"])
def test_evaluation_layouts_use_evaluation_pools_only(name):
    for seed in range(5000, 5020):
        lay = make_layout("cube_to_bowl", seed, name)
        assert not {o.name for o in lay.objects} & {o.name for o in TRAINING_DISTRACTORS_WIDE}
        for p in lay.platforms:
            assert 0.05 <= p.height <= 0.10
        assert normalize_text(lay.instruction) not in {
            normalize_text(p) for p in TASKS["cube_to_bowl"].training_paraphrases
        }


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 999))
def test_the_wide_training_pool_places_its_own_objects_clear_of_the_task(seed):
    lay = make_layout("cube_to_bowl", seed, "train_distractor_wide")
    _distractors_from(lay, TRAINING_DISTRACTORS_WIDE)
    for i, a in enumerate(lay.objects):
        for b in lay.objects[i + 1 :]:
            assert np.linalg.norm(a.xy - b.xy) >= a.footprint_radius + b.footprint_radius, (a.name, b.name)

"""Task registry and perturbations: layouts are deterministic, valid, and each perturbation
changes exactly what it claims to (no MuJoCo compile needed for most of these)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from atomvla_core.sim import PERTURBATIONS, TASKS, make_layout
from atomvla_core.sim.layout import far_enough
from atomvla_core.sim.perturbations import DISTRACTOR_CATALOGUE

SEEDS = range(12)


def _overlaps(layout) -> list[tuple[str, str]]:
    out = []
    circles = [(o.name, o.xy, o.footprint_radius) for o in layout.objects]
    # a platform only carries its own target: nothing else may stand on it
    circles += [(p.name, np.array(p.centre_xy), p.radius) for p in layout.platforms]
    for i, (na, a, ra) in enumerate(circles):
        for nb, b, rb in circles[i + 1 :]:
            if nb == f"{na}_platform" or na == f"{nb}_platform":
                continue
            if np.linalg.norm(a - b) < ra + rb:
                out.append((na, nb))
    return out


def test_registry_names_and_errors():
    assert "cube_to_bowl" in TASKS
    assert {"none", "position", "distractor", "height", "paraphrase"} <= set(PERTURBATIONS)
    with pytest.raises(ValueError, match="unknown sim task 'nope'.*cube_to_bowl"):
        make_layout("nope", 0)
    with pytest.raises(ValueError, match="unknown perturbation 'wind'"):
        make_layout("cube_to_bowl", 0, "wind")
    with pytest.raises(ValueError, match="non-negative integer"):
        make_layout("cube_to_bowl", -1)


@pytest.mark.parametrize("pert", sorted(PERTURBATIONS))
def test_layout_is_deterministic_in_seed(pert):
    assert make_layout("cube_to_bowl", 5, pert) == make_layout("cube_to_bowl", 5, pert)
    assert make_layout("cube_to_bowl", 5, pert) != make_layout("cube_to_bowl", 6, pert)


def test_nominal_layouts_are_reachable_and_separated():
    sides = set()
    for seed in SEEDS:
        lay = make_layout("cube_to_bowl", seed)
        cube, bowl = lay.object("red_cube"), lay.object("bowl")
        region = lay.workspace.region(lay.arm)
        assert region.contains(cube.xy) and region.contains(bowl.xy), seed
        # the arm is the side the cube is on (left = +y)
        assert (cube.pos[1] > 0) == (lay.arm == "left"), seed
        assert far_enough(cube.xy, cube.footprint_radius, [(bowl.xy, bowl.footprint_radius)], 0.05 - 1e-9)
        top = lay.workspace.table.height
        assert cube.pos[2] == pytest.approx(top + 0.02) and bowl.pos[2] == pytest.approx(top + 0.008)
        assert lay.instruction == "put the red cube into the bowl"
        sides.add(lay.arm)
    assert sides == {"left", "right"}, "seeds should exercise both arms"


@pytest.mark.parametrize("task,side", [("cube_to_bowl_left", "left"), ("cube_to_bowl_right", "right")])
def test_arm_option_fixes_the_side(task, side):
    for seed in SEEDS:
        lay = make_layout(task, seed)
        assert lay.arm == side
        assert (lay.object("red_cube").pos[1] > 0) == (side == "left")


def test_position_shifts_both_task_objects_only():
    for seed in SEEDS:
        nom, per = make_layout("cube_to_bowl", seed), make_layout("cube_to_bowl", seed, "position")
        assert per.perturbation == "position" and per.instruction == nom.instruction and per.arm == nom.arm
        for name in ("red_cube", "bowl"):
            d = np.linalg.norm(per.object(name).xy - nom.object(name).xy)
            assert 0.06 - 1e-9 <= d <= 0.10 + 1e-9, (seed, name, d)
            assert per.object(name).pos[2] == nom.object(name).pos[2]
            assert per.workspace.region(per.arm, extended=True).contains(per.object(name).xy)
        assert not _overlaps(per)


def test_distractors_are_unseen_and_clear_of_everything():
    catalogue = {o.name for o in DISTRACTOR_CATALOGUE}
    for seed in SEEDS:
        nom, per = make_layout("cube_to_bowl", seed), make_layout("cube_to_bowl", seed, "distractor")
        extra = [o for o in per.objects if o.name not in nom.object_names]
        assert 2 <= len(extra) <= 3 and {o.name for o in extra} <= catalogue
        assert per.objects[: len(nom.objects)] == nom.objects  # task objects untouched
        assert not {o.description for o in extra} & {o.description for o in nom.objects}
        assert not _overlaps(per), seed


def test_height_raises_only_the_bowl_on_a_platform():
    for seed in SEEDS:
        nom, per = make_layout("cube_to_bowl", seed), make_layout("cube_to_bowl", seed, "height")
        (plat,) = per.platforms
        rise = per.object("bowl").pos[2] - nom.object("bowl").pos[2]
        assert 0.05 <= rise <= 0.10 and rise == pytest.approx(plat.height)
        assert np.allclose(plat.centre_xy, nom.object("bowl").xy)
        assert plat.radius > per.object("bowl").footprint_radius  # bowl fully on it
        assert per.object("red_cube") == nom.object("red_cube")


def test_paraphrase_changes_only_the_words():
    seen = set()
    for seed in SEEDS:
        nom, per = make_layout("cube_to_bowl", seed), make_layout("cube_to_bowl", seed, "paraphrase")
        assert per.instruction != nom.instruction and per.instruction in TASKS["cube_to_bowl"].paraphrases
        assert per.objects == nom.objects and per.platforms == nom.platforms
        seen.add(per.instruction)
    assert len(seen) >= 3


def test_all_combines_each_part_like_its_standalone_version():
    for seed in SEEDS[:6]:
        per = make_layout("cube_to_bowl", seed, "all")
        pos = make_layout("cube_to_bowl", seed, "position")
        hgt = make_layout("cube_to_bowl", seed, "height")
        assert np.allclose(per.object("red_cube").xy, pos.object("red_cube").xy)
        assert np.allclose(per.object("bowl").xy, pos.object("bowl").xy)
        assert per.platforms[0].height == hgt.platforms[0].height
        assert np.allclose(per.platforms[0].centre_xy, pos.object("bowl").xy)  # under the shifted bowl
        assert per.instruction == make_layout("cube_to_bowl", seed, "paraphrase").instruction
        assert len(per.objects) >= 4
        assert not _overlaps(per)


def test_layout_to_dict_is_json_ready():
    import json

    d = json.loads(json.dumps(make_layout("cube_to_bowl", 2, "all").to_dict()))
    assert d["task"] == "cube_to_bowl" and d["perturbation"] == "all"
    assert [o["name"] for o in d["objects"]][:2] == ["red_cube", "bowl"]
    assert math.isfinite(d["platforms"][0]["height"])

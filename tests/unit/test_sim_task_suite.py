"""The tasks beside cube_to_bowl (issue 27): stack_bowls, fruit_into_basket, open_drawer,
drawer_tidy and hang_cup. Layouts keep each task's rules under every perturbation; each success check accepts
the goal state and rejects its near misses in real MuJoCo states; the drawer slides and stays put."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from atomvla_core.sim import PERTURBATIONS, TASKS, RenderConfig, SimConfig, SimRobot, make_layout
from atomvla_core.sim.layout import far_enough
from atomvla_core.sim.scene import cabinet_drawer_interior
from atomvla_core.sim.hang_cup import HangCupTask, peg_pose
from atomvla_core.sim.scene import mug_handle_hole
from atomvla_core.sim.tasks import DrawerTask, PickPlaceTask, pose_matrix

NEW = ["stack_bowls", "fruit_into_basket", "open_drawer", "drawer_tidy", "hang_cup"]
NO_CAMERAS = SimConfig(render=RenderConfig(cameras={}))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 5999), task=st.sampled_from(NEW), pert=st.sampled_from(sorted(PERTURBATIONS)))
def test_every_layout_keeps_the_task_rules(seed, task, pert):
    t = TASKS[task]
    lay = make_layout(task, seed, pert)
    own = {o.name for o in t.prototypes}
    assert own <= set(lay.object_names)
    shifted = pert in ("position", "all")
    if isinstance(t, PickPlaceTask):
        region = lay.workspace.region(lay.arm, extended=shifted)
        obj, tgt = lay.object(t.moved_object), lay.object(t.target_object)
        assert region.contains(obj.xy) and region.contains(tgt.xy)
        gap = 0.04 if shifted else t.min_gap
        assert far_enough(obj.xy, obj.footprint_radius, [(tgt.xy, tgt.footprint_radius)], gap - 1e-9)
    elif isinstance(t, HangCupTask):
        mug, tree = lay.object("mug"), lay.object("mug_tree")
        assert lay.workspace.region(lay.arm, extended=shifted).contains(mug.xy)
        assert far_enough(mug.xy, mug.footprint_radius, [(tree.xy, tree.footprint_radius)], 0.04 - 1e-9)
        assert (tree.pos[1] > 0) == (lay.arm == "left") or shifted
    else:
        assert isinstance(t, DrawerTask)
        cab = lay.object("cabinet")
        slack = 0.02 if shifted else 0.0
        assert t.cabinet_x[0] - slack <= cab.pos[0] <= t.cabinet_x[1] + slack
        assert (cab.pos[1] > 0) == (lay.arm == "left")
        if t.item is not None:  # beside the cabinet, on its outer side: clear of its drawer's sweep and platform
            outward = (lay.object(t.item.name).pos[1] - cab.pos[1]) * (1 if lay.arm == "left" else -1)
            assert outward >= t.item_clearance
    # anything else on the table (distractors) is clear of everything
    for o in lay.objects:
        if o.name in own:
            continue
        others = [(b.xy, b.footprint_radius) for b in lay.objects if b.name != o.name]
        others += [(np.array(p.centre_xy), p.radius) for p in lay.platforms]
        assert far_enough(o.xy, o.footprint_radius, others, 0.0), o.name
    # a platform carries the target alone
    for p in lay.platforms:
        assert p.name == f"{t.target_object}_platform"
        for o in lay.objects:
            if o.name != t.target_object:
                assert np.linalg.norm(o.xy - np.array(p.centre_xy)) >= p.radius + o.base_radius - 1e-9, o.name


@pytest.mark.parametrize("task", NEW)
def test_a_reset_starts_at_rest_and_not_done(task):
    sim = SimRobot(NO_CAMERAS)
    for seed in (1000, 1001):
        sim.reset(task, seed, render=False)
        t, d, ix = sim.task, sim.data, sim.index
        assert t.object_speed(d, ix) < 0.01
        assert not t.in_target(sim.model, d, ix) and not sim.is_success()
        if isinstance(t, DrawerTask):
            assert ix.drawer_opening(d, "cabinet") == pytest.approx(0.0, abs=1e-3)
        sim.advance(250)  # half a second more: nothing moves by itself
        assert t.object_speed(d, ix) < 0.01


def _settle(sim: SimRobot, seconds: float = 0.8) -> bool:
    sim.advance(int(round(seconds / sim.config.timestep)))
    return sim.is_success()


def _quat_tilt(angle: float) -> np.ndarray:
    return np.array([math.cos(angle / 2), math.sin(angle / 2), 0.0, 0.0])  # about x


def test_stack_bowls_needs_the_red_bowl_resting_upright_inside():
    sim = SimRobot(NO_CAMERAS)
    sim.reset("stack_bowls", 1000, render=False)
    white = sim.object_poses()["white_bowl"][:3]
    sim.set_object_pose("red_bowl", white + [0.0, 0.0, 0.008 + 0.002])
    assert _settle(sim), "nested and at rest: success"
    # near misses: leaning on the white bowl's rim; beside it on the table
    sim.reset("stack_bowls", 1000, render=False)
    sim.set_object_pose("red_bowl", white + [0.045, 0.0, 0.03], _quat_tilt(0.6))
    assert not _settle(sim) and not sim.success_monitor.achieved
    sim.reset("stack_bowls", 1000, render=False)
    sim.set_object_pose("red_bowl", white + [0.11, 0.0, 0.01])
    assert not _settle(sim) and not sim.in_target()


def test_fruit_into_basket_needs_the_apple_inside_not_on_the_rim():
    sim = SimRobot(NO_CAMERAS)
    sim.reset("fruit_into_basket", 1000, render=False)
    basket = sim.object_poses()["basket"]
    sim.set_object_pose("apple", basket[:3] + [0.0, 0.0, 0.028])
    assert _settle(sim)
    # the apple perched on a wall top: its centre inside the outline, but above the rim
    sim.reset("fruit_into_basket", 1000, render=False)
    hx, hy, wall_h, wt = sim.layout.object("basket").size
    yaw = 2 * math.atan2(basket[6], basket[3])
    on_wall = basket[:3] + np.array([-math.sin(yaw), math.cos(yaw), 0.0]) * (hy + wt / 2)
    sim.set_object_pose("apple", on_wall + [0.0, 0.0, wall_h + 0.027])
    sim.advance(5)
    assert not sim.in_target()
    # right beside the basket on the table
    sim.reset("fruit_into_basket", 1000, render=False)
    sim.set_object_pose(
        "apple", basket[:3] + np.array([-math.sin(yaw), math.cos(yaw), 0.0]) * (hy + 0.05) + [0, 0, 0.027]
    )
    assert not _settle(sim)


@pytest.mark.parametrize("opening,ok", [(0.09, True), (0.072, True), (0.06, False), (0.02, False)])
def test_open_drawer_needs_it_out_by_seven_centimetres(opening, ok):
    sim = SimRobot(NO_CAMERAS)
    sim.reset("open_drawer", 1000, render=False)
    sim.set_drawer_opening("cabinet", opening)
    assert _settle(sim) == ok
    # it stays where it was left (friction), well within a millimetre
    assert sim.index.drawer_opening(sim.data, "cabinet") == pytest.approx(opening, abs=1e-3)


def test_drawer_tidy_needs_the_cube_inside_and_the_drawer_shut():
    sim = SimRobot(NO_CAMERAS)
    sim.reset("drawer_tidy", 1000, render=False)
    spec = sim.layout.object("cabinet")
    (x0, x1), _, (z0, _) = cabinet_drawer_interior(spec)

    def cube_in_drawer(opening: float) -> None:
        sim.set_drawer_opening("cabinet", opening)
        drawer = sim.object_poses()["cabinet_drawer"]
        yaw = 2 * math.atan2(drawer[6], drawer[3])
        local = np.array([(x0 + x1) / 2 - 0.02, 0.0, z0 + 0.021])
        c, s = math.cos(yaw), math.sin(yaw)
        sim.set_object_pose(
            "red_cube", drawer[:3] + [c * local[0] - s * local[1], s * local[0] + c * local[1], local[2]]
        )

    cube_in_drawer(0.0)
    assert _settle(sim), "the cube in the shut drawer"
    sim.reset("drawer_tidy", 1000, render=False)
    cube_in_drawer(0.06)  # in the drawer, but the drawer left open
    assert not _settle(sim) and sim.index.drawer_opening(sim.data, "cabinet") > 0.05
    sim.reset("drawer_tidy", 1000, render=False)  # drawer shut, cube on top of the cabinet
    top = sim.object_poses()["cabinet"][:3] + [0.0, 0.0, spec.size[2] + 0.021]
    sim.set_object_pose("red_cube", top)
    assert not _settle(sim) and not sim.in_target()
    sim.reset("drawer_tidy", 1000, render=False)  # drawer shut, cube where it started
    assert not _settle(sim)


def test_drawer_opening_is_checked():
    sim = SimRobot(NO_CAMERAS)
    sim.reset("open_drawer", 1000, render=False)
    with pytest.raises(ValueError, match="slides 0..0.1 m"):
        sim.set_drawer_opening("cabinet", 0.2)
    with pytest.raises(KeyError, match="no cabinet 'desk'"):
        sim.set_drawer_opening("desk", 0.05)
    sim.reset("stack_bowls", 1000, render=False)
    with pytest.raises(KeyError, match="cabinets: \\[\\]"):
        sim.set_drawer_opening("cabinet", 0.05)


def test_subtask_plans_name_the_instruction_objects():
    """Each task's expert labels its stages with the vocabulary and the instruction's own nouns."""
    from atomvla_core.robot.kinematics import R1LiteKinematics
    from atomvla_core.subtasks.validate import check_invariants

    kin = R1LiteKinematics()
    sim = SimRobot(NO_CAMERAS)
    want = {
        "stack_bowls": ["Pick up the red bowl", "Place the red bowl into the white bowl"],
        "fruit_into_basket": ["Pick up the apple", "Place the apple into the basket"],
        "open_drawer": ["Move arm to the drawer handle", "Open the drawer"],
        "drawer_tidy": [
            "Open the drawer",
            "Pick up the red cube",
            "Place the red cube into the drawer",
            "Close the drawer",
        ],
        "hang_cup": ["Pick up the mug", "Place the mug on the mug tree"],
    }
    for task, names in want.items():
        obs = sim.reset(task, 1000, render=False)
        t = sim.task
        plan = t.make_expert(kin).plan(
            obs.joint_position, sim.layout.arm, *t.expert_poses(sim.object_poses()), torso=sim.torso_position()
        )
        assert [s.instruction for s in plan.subtasks] == names
        assert check_invariants(list(plan.subtasks), len(plan), sim.layout.instruction) == []


def _mug_on_peg(sim: SimRobot, along: float, sideways: float = 0.0, beyond_tip: bool = False) -> np.ndarray:
    """Teleport the mug upright with its handle's hole on the peg's axis `along` m from the root
    (past the tip when `beyond_tip`), its top bar just above the peg, shifted `sideways` m along the
    mug's x (out of the hole beyond +-1.1 cm). Returns the mug's target position."""
    t = sim.task
    tree = sim.layout.object("mug_tree")
    peg = peg_pose(pose_matrix(sim.object_poses()["mug_tree"]), tree)
    flat = peg[:3, 0] * [1, 1, 0]
    my = flat / np.linalg.norm(flat)
    mx = np.cross(my, [0.0, 0.0, 1.0])
    (x0, x1), (_, z1) = mug_handle_hole(sim.layout.object("mug"))
    s = tree.size[0] + 0.03 if beyond_tip else along
    point = peg[:3, 3] + s * peg[:3, 0]
    hole_top = np.array([(x0 + x1) / 2 + sideways, 0.0, z1 - tree.size[2] - 0.002])
    pos = point - np.column_stack([mx, my, [0, 0, 1]]) @ hole_top
    yaw = math.atan2(mx[1], mx[0])
    sim.set_object_pose("mug", pos, np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]))
    assert isinstance(t, HangCupTask)
    return pos


@pytest.mark.parametrize("seed,pert", [(1000, "none"), (1003, "height")])
def test_hang_cup_needs_the_handle_on_the_peg_and_the_mug_at_rest(seed, pert):
    sim = SimRobot(NO_CAMERAS)
    sim.reset("hang_cup", seed, pert, render=False)
    _mug_on_peg(sim, along=0.045)
    assert sim.in_target() and not sim.is_success(), "threaded, but not yet at rest for the dwell"
    # released upright it swings ~1.5 s (the expert lets go of it already hanging, and waits 2 s)
    assert _settle(sim, 6.0), "it swings, comes to rest hanging by its handle: success"
    mug_z = sim.object_poses()["mug"][2]
    assert mug_z > sim.layout.workspace.table.height + 0.03  # hanging, not standing on the table
    # near misses: the hole 2 cm beside the peg (the peg against the mug's wall, the mug falls);
    # the hole on the peg's axis line but past its tip (it falls too)
    for kwargs in ({"sideways": 0.02}, {"sideways": -0.025}, {"beyond_tip": True}):
        sim.reset("hang_cup", seed, pert, render=False)
        _mug_on_peg(sim, along=0.045, **kwargs)
        assert not sim.in_target(), kwargs
        assert not _settle(sim, 3.0), kwargs
    # the mug where it started, upright on the table beside the tree
    sim.reset("hang_cup", seed, pert, render=False)
    assert not _settle(sim, 1.0)


@settings(max_examples=40, deadline=None)
@given(along=st.floats(0.0, 0.12), sideways=st.floats(-0.03, 0.03))
def test_hang_cup_threaded_is_the_peg_through_the_hole(along, sideways):
    """The check's geometry alone (no physics step): the peg's axis crosses the handle's mid-plane
    inside the hole, and between the peg's root and tip."""
    sim = _HANG_SIM
    sim.reset("hang_cup", 1000, render=False)
    _mug_on_peg(sim, along=along, sideways=sideways)
    (x0, x1), (z0, z1) = mug_handle_hole(sim.layout.object("mug"))
    half, length = (x1 - x0) / 2, sim.layout.object("mug_tree").size[0]
    ok, dist = sim.task.threaded(sim.data, sim.index)
    # _mug_on_peg puts the peg's axis 2 mm + its radius below the hole's top
    below_centre = (z1 - z0) / 2 - sim.layout.object("mug_tree").size[2] - 0.002
    assert dist == pytest.approx(math.hypot(sideways, below_centre), abs=2e-3)
    if abs(sideways) < half - 1e-3 and 1e-3 < along < length - 1e-3:
        assert ok
    elif abs(sideways) > half + 1e-3 or along > length + 1e-3:
        assert not ok


_HANG_SIM = SimRobot(NO_CAMERAS)


def test_evaluations_default_to_the_tasks_episode_length():
    from atomvla_core.eval.ros_eval import RosEvalConfig
    from atomvla_core.eval.sim_types import SimEvalConfig

    for cls in (SimEvalConfig, RosEvalConfig):
        assert cls(task="drawer_tidy").max_duration_s == 50.0  # its expert alone takes 28-31 s
        assert cls(task="stack_bowls").max_duration_s == 30.0
        assert cls(task="drawer_tidy", max_duration_s=12.0).max_duration_s == 12.0

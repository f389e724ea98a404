"""The runtime planner maps a wording of a known task onto a plan the policy was trained on, and
says when it cannot, instead of handing the policy subtask text it has never seen."""

from __future__ import annotations

import pytest

from atomvla_core.sim.tasks import TASKS
from atomvla_core.subtasks.known_plans import NoKnownPlan, match_known_plan, names, plan_objects
from atomvla_core.subtasks.plan import PlanError, make_plan

CUBE_BOWL = ("Pick up the red cube", "Place the red cube into the bowl")
CUBE_PLATE = ("Pick up the red cube", "Place the red cube on the plate")
PICK_ONLY = ("Pick up the red cube",)


def test_plan_objects_and_synonyms():
    assert plan_objects(CUBE_BOWL) == ("red cube", "bowl")
    assert names("grab the crimson block and set it in the dish", "red cube")
    assert names("grab the crimson block and set it in the dish", "bowl")
    assert not names("put the blue cube in the bowl", "red cube")
    assert not names("put the red cube in the basket", "bowl")


@pytest.mark.parametrize(
    "wording",
    # the evaluation's paraphrases, the training ones, and wordings in neither pool
    [*TASKS["cube_to_bowl"].paraphrases, *TASKS["cube_to_bowl"].training_paraphrases]
    + [
        "would you mind getting the ruby brick into the basin",
        "the bowl needs the red cube in it",
        "red cube -> bowl",
        "Put The RED cubes in the bowl!",
        "scoop up the cherry cube and leave it in the dish",
    ],
)
def test_any_wording_of_the_task_gets_the_trained_plan(wording):
    plan = make_plan(wording, known_plans=[CUBE_BOWL, PICK_ONLY])
    assert plan.steps == CUBE_BOWL, (wording, plan)


def test_a_template_plan_with_untrained_steps_is_not_taken():
    garbled = "move the red cube so that it ends up inside the bowl"
    assert make_plan(garbled).steps[0] == "Pick up the red cube so that it ends up"  # what the templates read
    plan = make_plan(garbled, known_plans=[CUBE_BOWL])
    assert plan.steps == CUBE_BOWL and plan.source == "known plan"
    assert make_plan("put the red cube into the bowl", known_plans=[CUBE_BOWL]).source == "template"


def test_wordings_that_fit_no_trained_plan_or_several_are_refused():
    with pytest.raises(PlanError, match="none of the trained plans"):
        make_plan("put the blue cylinder into the basket", known_plans=[CUBE_BOWL])
    with pytest.raises(NoKnownPlan, match="fits 2 trained plans"):
        match_known_plan("the red cube goes to the bowl or the plate", [CUBE_BOWL, CUBE_PLATE])
    assert match_known_plan("leave the red cube on the plate", [CUBE_BOWL, CUBE_PLATE]) == CUBE_PLATE
    assert match_known_plan("lift the red cube", [CUBE_BOWL, PICK_ONLY]) == PICK_ONLY
    with pytest.raises(NoKnownPlan, match="no trained plans"):
        match_known_plan("put the red cube into the bowl", [])


def test_plan_objects_names_each_object_once():
    from atomvla_core.subtasks.known_plans import plan_objects

    plan = ("Pick up the red cube", "Place the red cube into the bowl", "Pick up the red cube")
    assert plan_objects(plan) == ("red cube", "bowl")


def test_instruction_map_hands_the_trained_wording_for_any_wording_of_a_trained_plan():
    from atomvla_core.subtasks.known_plans import InstructionMap

    m = InstructionMap([CUBE_BOWL, CUBE_PLATE], ["put the red cube into the bowl", "put the red cube on the plate"])
    task = TASKS["cube_to_bowl"]
    for wording in (*task.paraphrases, *task.test_wordings, "would you mind getting the ruby brick into the basin"):
        assert m(wording) == "put the red cube into the bowl", wording
    assert m("set the scarlet block on the platter") == "put the red cube on the plate"
    # names no trained plan, or two equally: passed on as worded
    assert m("put the blue cube in the bowl") == "put the blue cube in the bowl"
    assert m("pick up the red cube") == "pick up the red cube"
    with pytest.raises(ValueError, match="2 plans but 1 plan instructions"):
        InstructionMap([CUBE_BOWL, CUBE_PLATE], ["x"])


def test_the_demo_checkpoint_gives_its_policy_the_trained_wording():
    """load_policy reads the map from the checkpoint; a paraphrase then yields exactly the chunk of
    the trained wording, and without the map it does not (the case is exercised)."""
    import numpy as np

    from atomvla_core.model.checkpoint import load_policy
    from atomvla_core.paths import demo_checkpoint

    policy = load_policy(demo_checkpoint())
    assert policy.instruction_map is not None
    img = {"head": np.random.default_rng(0).integers(0, 255, (96, 160, 3), dtype=np.uint8)}
    q = np.linspace(-0.3, 0.3, 14)
    trained = policy.predict_chunk(img, q, "put the red cube into the bowl", "Pick up the red cube", seed=1)
    said = "shift the red cube into the bowl"  # one of Task.test_wordings
    np.testing.assert_array_equal(policy.predict_chunk(img, q, said, "Pick up the red cube", seed=1), trained)
    policy.instruction_map = None
    raw = policy.predict_chunk(img, q, said, "Pick up the red cube", seed=1)
    assert np.abs(raw - trained).max() > 1e-4


@pytest.mark.parametrize(
    "plural, singular_",
    [("cubes", "cube"), ("boxes", "box"), ("dishes", "dish"), ("glasses", "glass"), ("berries", "berry"),
     ("peaches", "peach"), ("bowls", "bowl"), ("glass", "glass"), ("bus", "bus"), ("basis", "basis"), ("is", "is")],
)  # fmt: skip
def test_singular(plural, singular_):
    from atomvla_core.subtasks.known_plans import singular

    assert singular(plural) == singular_


def test_plurals_with_es_name_their_object():
    assert names("drop the red cubes into the dishes", "bowl")  # "dishes": the bowl group's "dish"
    assert names("put the red boxes in the bowl", "red cube")  # "boxes": the cube group's "box"
    assert not names("put the red cube in the glasses", "bowl")


@pytest.mark.parametrize(
    "wording",
    [
        "take the red cube out of the bowl",
        "do not put the red cube in the bowl",
        "don't put the red cube into the bowl",
        "put the bowl on the red cube",
        "put the red cube on the plate next to the bowl",
        "put the red ball and the green cube in the bowl",
        "remove the red cube from the bowl",
    ],
)
def test_instruction_map_keeps_wordings_that_could_mean_another_task(wording):
    """The planner may still pick the plan by its objects, but the policy is not told the trained
    pick-and-place wording for these: they reach it as said."""
    from atomvla_core.subtasks.known_plans import InstructionMap

    m = InstructionMap([CUBE_BOWL], ["put the red cube into the bowl"])
    assert m(wording) == wording


STUDY_TASKS = ("cube_to_bowl", "stack_bowls", "fruit_into_basket", "open_drawer", "drawer_tidy")


@pytest.fixture(scope="module")
def trained():
    """What a policy trained on the study's five tasks records: each expert's own subtask strings."""
    from atomvla_core.robot.kinematics import R1LiteKinematics
    from atomvla_core.sim import RenderConfig, SimConfig, SimRobot, get_task

    sim, kin, plans = SimRobot(SimConfig(render=RenderConfig(cameras={}))), R1LiteKinematics(), {}
    for name in STUDY_TASKS:
        t = get_task(name)
        obs = sim.reset(name, 1000, render=False)
        plan = t.make_expert(kin).plan(obs.joint_position, sim.layout.arm, *t.expert_poses(sim.object_poses()),
                                       torso=sim.torso_position())  # fmt: skip
        plans[name] = tuple(s.instruction for s in plan.subtasks)
    sim.close()
    return plans


def test_a_reach_step_names_a_place_not_an_object_the_instruction_must_name(trained):
    assert trained["open_drawer"][0] == "Move arm to the drawer handle"
    assert plan_objects(trained["open_drawer"]) == ("drawer",)
    assert match_known_plan("open the drawer", trained.values()) == trained["open_drawer"]


@pytest.mark.parametrize("task", STUDY_TASKS)
def test_every_study_layouts_instruction_gets_its_own_tasks_plan_or_a_named_refusal(task, trained):
    """Over development layouts under every evaluation perturbation: the instruction maps onto its own
    task's trained plan among all five, unless it does not name one of that plan's objects (a
    paraphrase with a word outside SYNONYMS): then NoKnownPlan, never another task's plan."""
    from atomvla_core.sim.tasks import make_layout

    matched = refused = 0
    for pert in ("none", "position", "distractor", "height", "paraphrase"):
        for seed in range(1000, 1040):
            words = make_layout(task, seed, pert).instruction
            try:
                got = match_known_plan(words, trained.values())
            except NoKnownPlan:
                assert not all(names(words, o) for o in plan_objects(trained[task])), words
                refused += 1
                continue
            assert got == trained[task], (words, got)
            matched += 1
    assert matched >= 0.8 * (matched + refused), (matched, refused)

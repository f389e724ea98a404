"""eval sim gives a checkpoint policy the trained wording of the plan an instruction names, and
--raw-wording (trained_wording=False) the words as said, without changing the policy for later."""

from __future__ import annotations

from atomvla_core.eval.policies import load_checkpoint
from atomvla_core.eval.sim_eval import SimEvalConfig, evaluate_in_sim
from atomvla_core.paths import demo_checkpoint

SAID = "shift the red cube into the bowl"  # Task.test_wordings


def _run(policy, trained: bool):
    cfg = SimEvalConfig(
        episodes=1, seed=1000, camera_size=(160, 90), inference_delay_s=0.05, max_duration_s=0.5,
        instruction=SAID, trained_wording=trained, warmup=False,
    )  # fmt: skip
    return evaluate_in_sim(policy, cfg).episodes[0]


def test_trained_wording_is_noted_and_raw_wording_leaves_the_policy_as_it_was():
    policy = load_checkpoint(demo_checkpoint(), "cpu", 1)
    the_map = policy.instruction_map
    assert the_map is not None and the_map(SAID) == "put the red cube into the bowl"
    seen: list[str] = []
    predict = policy.predict_chunks

    def spy(images, states, instructions, subtasks=None, **kw):
        seen.extend(policy.instruction_map(t) if policy.instruction_map else t for t in instructions)
        return predict(images, states, instructions, subtasks, **kw)

    policy.predict_chunks = spy  # type: ignore[method-assign]
    raw = _run(policy, trained=False)
    assert raw.instruction == SAID and not any("trained wording" in n for n in raw.notes), raw.notes
    assert seen and set(seen) == {SAID}  # the policy was asked, with the words as said
    assert policy.instruction_map is the_map  # restored after the evaluation
    seen.clear()
    trained = _run(policy, trained=True)
    assert trained.instruction == SAID
    assert any("trained wording 'put the red cube into the bowl'" in n for n in trained.notes), trained.notes
    assert seen and set(seen) == {"put the red cube into the bowl"}

"""Gripper units: vendor 0..100 <-> finger metres, in the spec and in the MJCF actuator."""

from __future__ import annotations

import mujoco
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from robot_description import MJCF_PATH

from atomvla_core.robot.spec import FINGER_STROKE_M, finger_m_to_gripper, gripper_to_finger_m

units = st.floats(min_value=0.0, max_value=100.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(units)
def test_unit_metre_round_trip(g: float) -> None:
    m = gripper_to_finger_m(g)
    assert 0.0 <= m <= FINGER_STROKE_M
    assert finger_m_to_gripper(m) == pytest.approx(g, abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(
    st.floats(min_value=-1e3, max_value=1e3, allow_nan=False), st.floats(min_value=-1e3, max_value=1e3, allow_nan=False)
)
def test_out_of_range_is_clipped_and_monotone(a: float, b: float) -> None:
    ma, mb = gripper_to_finger_m(a), gripper_to_finger_m(b)
    assert 0.0 <= ma <= FINGER_STROKE_M
    if a <= b:
        assert ma <= mb


@pytest.fixture(scope="module")
def sim() -> tuple[mujoco.MjModel, mujoco.MjData]:
    m = mujoco.MjModel.from_xml_path(str(MJCF_PATH))
    return m, mujoco.MjData(m)


@settings(max_examples=12, deadline=None)
@given(g=units, side=st.sampled_from(["left", "right"]))
def test_mjcf_gripper_ctrl_reaches_finger_travel(sim, g: float, side: str) -> None:
    """An empty gripper commanded to g settles at gripper_to_finger_m(g) on both (coupled) fingers."""
    m, d = sim
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    d.ctrl[m.actuator(f"{side}_gripper").id] = g
    for _ in range(400):  # 0.8 s
        mujoco.mj_step(m, d)
    f1 = d.qpos[m.joint(f"{side}_gripper_finger_joint1").qposadr[0]]
    f2 = d.qpos[m.joint(f"{side}_gripper_finger_joint2").qposadr[0]]
    expected = float(gripper_to_finger_m(g))
    assert f1 == pytest.approx(expected, abs=5e-4)
    assert f2 == pytest.approx(-expected, abs=5e-4)

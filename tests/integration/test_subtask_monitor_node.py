"""subtask_monitor_node on loopback: a scripted grasp/release advances /atomvla/subtask."""

from __future__ import annotations

import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from atomvla_ros import topics
from atomvla_ros.conversions import joint_state

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_subtask_advances_on_grasp_then_release_and_services_work(ros_node, start_node, spin_until):
    proc = start_node(
        "subtask_monitor_node", grasp_hold_s=0.3, pick_lift_s=0.4, release_hold_s=0.2, subtask_timeout_s=0.0
    )
    got: list[str] = []
    ros_node.create_subscription(String, topics.SUBTASK, lambda m: got.append(m.data), topics.LATCHED_QOS)
    instr = ros_node.create_publisher(String, topics.INSTRUCTION, topics.LATCHED_QOS)
    arm = {s: ros_node.create_publisher(JointState, topics.feedback_arm(s), topics.VENDOR_QOS) for s in topics.SIDES}
    grip = {
        s: ros_node.create_publisher(JointState, topics.feedback_gripper(s), topics.VENDOR_QOS) for s in topics.SIDES
    }
    instr.publish(String(data="put the red cube into the bowl"))
    assert spin_until(ros_node, lambda: bool(got), 20), "no subtask published"
    assert got[-1] == "Pick up the red cube"

    # shoulder pitch (joint 2) 1.5 rad puts the hands 11.9 cm lower than 0 rad (the lift rule: 10 cm)
    low, high = [0.0, 1.5, 0.0, 0.0, 0.0, 0.0], [0.0] * 6

    def feed(g_left: float, moving: bool, seconds: float, arm_q: list[float] = high) -> None:
        def once() -> bool:
            t = ros_node.get_clock().now().nanoseconds * 1e-9
            for s in topics.SIDES:
                m = joint_state(arm_q, t)
                m.velocity = [0.5 if moving else 0.0] * 6
                arm[s].publish(m)
                grip[s].publish(joint_state([g_left if s == "left" else 100.0], t))
            return False

        spin_until(ros_node, once, seconds)

    feed(100.0, True, 0.5, low)
    feed(30.0, False, 1.5, low)  # closed on an object and held, far past pick_lift_s, not lifted
    assert got[-1] == "Pick up the red cube", got
    feed(30.0, True, 1.0, high)  # lifted: the hand is 11.9 cm higher
    assert got[-1] == "Place the red cube into the bowl", got
    feed(30.0, True, 0.5, high)  # no transport: the hand stays where it lifted the cube
    feed(100.0, False, 0.8, high)  # released there: a drop, so "Pick up" again (retry_on_drop)
    assert got[-1] == "Pick up the red cube", got
    feed(100.0, True, 0.5, low)
    feed(30.0, False, 1.0, low)  # grasped again
    feed(30.0, True, 1.0, high)  # lifted
    assert got[-1] == "Place the red cube into the bowl", got
    moved = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # shoulder joint 1: the hand 9.5 cm away in the table plane
    feed(30.0, True, 0.5, moved)  # transport
    n = len(got)
    feed(100.0, False, 0.8, moved)  # release after the transport: the place, the plan is done
    assert got[n - 1 :] == ["Place the red cube into the bowl"], got
    cli = ros_node.create_client(Trigger, "/subtask_monitor_node/reset")
    assert cli.wait_for_service(timeout_sec=5)
    fut = cli.call_async(Trigger.Request())
    assert spin_until(ros_node, fut.done, 5) and fut.result().success
    assert spin_until(ros_node, lambda: got[-1] == "Pick up the red cube", 3)
    adv = ros_node.create_client(Trigger, "/subtask_monitor_node/advance")
    fut = adv.call_async(Trigger.Request())
    assert spin_until(ros_node, fut.done, 5) and fut.result().success
    assert spin_until(ros_node, lambda: got[-1] == "Place the red cube into the bowl", 3)
    assert proc.poll() is None

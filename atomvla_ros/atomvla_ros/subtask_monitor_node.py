"""Subtask monitor: instruction -> subtask plan; robot signals -> progress; publishes the current
subtask on /atomvla/subtask (latched) and progress on /diagnostics.

    python -m atomvla_ros.subtask_monitor_node [--ros-args -p plan_file:=plans.yaml]

Services (std_srvs/Trigger): ~/reset (back to the first subtask), ~/advance (operator override).
Planning (atomvla_core.subtasks.plan) and progress rules (atomvla_core.subtasks.progress) are in
core; the LLM planner runs off the executor thread, since a remote call may take seconds.
"""

from __future__ import annotations

import threading
from collections import Counter
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from atomvla_core.robot import SIDES, arm_slice
from atomvla_core.subtasks.known_plans import trained_plans
from atomvla_core.subtasks.plan import PlanError, SubtaskPlan, make_plan
from atomvla_core.subtasks.progress import ProgressConfig, SubtaskProgressTracker, hand_positions

from . import topics
from .conversions import diagnostic_status
from .latest_reader import JointFeedbackReader
from .node_main import run_node
from .params import declare_defaults

NODE_NAME = "subtask_monitor_node"


class SubtaskMonitorNode(Node):
    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        p = declare_defaults(self, NODE_NAME)
        self.p = p
        timeout = float(p["subtask_timeout_s"])
        self.progress_config = ProgressConfig(
            gripper_closed_below=float(p["gripper_closed_below"]),
            gripper_open_above=float(p["gripper_open_above"]),
            grasp_hold_s=float(p["grasp_hold_s"]),
            pick_lift_s=float(p["pick_lift_s"]),
            pick_lift_m=float(p["pick_lift_m"]) if float(p["pick_lift_m"]) >= 0 else None,
            retry_on_drop=bool(p["retry_on_drop"]),
            place_min_travel_m=float(p["place_min_travel_m"]),
            release_hold_s=float(p["release_hold_s"]),
            joint_move_speed=float(p["joint_move_speed"]),
            joint_settle_speed=float(p["joint_settle_speed"]),
            settle_s=float(p["settle_s"]),
            open_close_by_grasp=bool(p["open_close_by_grasp"]),
            subtask_timeout_s=timeout if timeout > 0 else None,
            on_timeout=str(p["on_timeout"]),
        )
        self.llm_client = None
        if p["llm_base_url"]:
            from atomvla_core.subtasks.llm_client import LLMClientConfig, OpenAIChatClient

            self.llm_client = OpenAIChatClient(
                LLMClientConfig(base_url=str(p["llm_base_url"]), model=str(p["llm_model"]))
            )
        self.known_plans = trained_plans(str(p["checkpoint"])) if p["checkpoint"] else None
        if p["checkpoint"] and not self.known_plans:
            self.get_logger().warn(f"{p['checkpoint']} records no trained plans: plans come from the templates alone")
        self.tracker: SubtaskProgressTracker | None = None
        # a new plan starts its tracker at the next update: the planner may finish before a node on
        # sim time has its first /clock (now = 0), and a tracker started at 0 would time out at once
        self._new_plan: SubtaskPlan | None = None
        self.instruction = ""
        self.plan_error = ""
        self.published = ""
        self.grippers = [np.nan, np.nan]
        self.joint_vel = np.full(12, np.nan)
        self.joint_pos = np.full(14, np.nan)  # policy order; grippers unused (FK of the arms)
        from atomvla_core.robot.kinematics import R1LiteKinematics

        self.kinematics = R1LiteKinematics()  # the hands' positions for the lift and travel rules
        self.counts: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._planner = ThreadPoolExecutor(max_workers=1, thread_name_prefix="planner")

        self.subtask_pub = self.create_publisher(String, topics.SUBTASK, topics.LATCHED_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, topics.DIAGNOSTICS_QOS)
        self.create_subscription(String, topics.INSTRUCTION, self._on_instruction, topics.LATCHED_QOS)
        # feedback is taken at each update (newest sample only), not dispatched at the vendor's rate
        self._feedback_reader = JointFeedbackReader(self)
        self.create_service(Trigger, "~/reset", self._srv_reset)
        self.create_service(Trigger, "~/advance", self._srv_advance)
        self.create_timer(1.0 / float(p["update_rate_hz"]), self._update)
        self.create_timer(float(p["diagnostics_period_s"]), self._diagnostics)

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # ---- inputs
    def _on_instruction(self, msg: String) -> None:
        text = msg.data.strip()
        if not text or text == self.instruction:
            return
        self.instruction = text
        self.get_logger().info(f"planning for instruction {text!r}")
        self._planner.submit(self._plan, text)

    def _plan(self, text: str) -> None:
        try:
            plan: SubtaskPlan = make_plan(
                text,
                plan_file=self.p["plan_file"] or None,
                llm_client=self.llm_client,
                use_templates=bool(self.p["use_templates"]),
                known_plans=self.known_plans,
            )
        except PlanError as e:
            with self._lock:
                self.plan_error = str(e)
                self.tracker = self._new_plan = None
            self.get_logger().error(f"no subtask plan: {e}")
            return
        with self._lock:
            if text != self.instruction:
                return  # a newer instruction arrived while planning
            self.plan_error = ""
            self._new_plan = plan
        self.get_logger().info(f"plan ({plan.source}): {list(plan.steps)}")

    def _on_arm(self, side: str, msg: JointState) -> None:
        i, sl = SIDES.index(side), arm_slice(side)
        if len(msg.position) >= 6 and np.all(np.isfinite(msg.position[:6])):
            self.joint_pos[sl] = msg.position[:6]
        else:
            self.counts["bad_arm_position"] += 1
        if len(msg.velocity) >= 6 and np.all(np.isfinite(msg.velocity[:6])):
            self.joint_vel[6 * i : 6 * i + 6] = msg.velocity[:6]
        else:
            self.counts["arm_feedback_without_velocity"] += 1

    def _on_gripper(self, side: str, msg: JointState) -> None:
        i = SIDES.index(side)
        if len(msg.position) >= 1 and np.isfinite(msg.position[0]):
            self.grippers[i] = float(msg.position[0])
        else:
            self.counts["bad_gripper_feedback"] += 1

    # ---- progress
    def _update(self) -> None:
        self._feedback_reader.take_feedback(self._on_arm, self._on_gripper)
        with self._lock:
            if self._new_plan is not None:  # this timer runs on the node's clock, so it is running
                self.tracker, self._new_plan = (
                    SubtaskProgressTracker(self._new_plan, self._now(), self.progress_config),
                    None,
                )
            if self.tracker is None:
                return
            vel = self.joint_vel if np.all(np.isfinite(self.joint_vel)) else None
            hands = hand_positions(self.kinematics, self.joint_pos)  # NaN rows: no feedback from that arm yet
            try:
                st = self.tracker.update(
                    self._now(), grippers=tuple(self.grippers), joint_velocities=vel, hand_positions=hands
                )
            except ValueError as e:
                self.counts["bad_signals"] += 1
                self.get_logger().warn(f"progress update refused: {e}", throttle_duration_sec=5.0)
                return
        self._publish(st.instruction)

    def _publish(self, subtask: str, force: bool = False) -> None:
        if force or subtask != self.published:
            self.subtask_pub.publish(String(data=subtask))
            self.get_logger().info(f"subtask: {subtask!r}")
            self.published = subtask

    def _srv_reset(self, _req, resp):
        with self._lock:
            ok = self.tracker is not None
            if ok:
                self.tracker.reset(self._now())
                st = self.tracker.status(self._now())
        resp.success, resp.message = (True, f"reset to {st.instruction!r}") if ok else (False, "no plan yet")
        if ok:  # always republish: a policy reset for a new episode forgot the subtask
            self._publish(st.instruction, force=True)
        return resp

    def _srv_advance(self, _req, resp):
        with self._lock:
            ok = self.tracker is not None
            if ok:
                st = self.tracker.advance(self._now(), "manual advance (service)")
        resp.success, resp.message = (True, f"now {st.instruction!r}") if ok else (False, "no plan yet")
        if ok:
            self._publish(st.instruction)
        return resp

    def _diagnostics(self) -> None:
        with self._lock:
            values: dict[str, object] = {"instruction": self.instruction, **dict(self.counts)}
            if self.tracker is not None:
                st = self.tracker.status(self._now())
                values.update(st.to_diagnostics())
                values["plan"] = " | ".join(self.tracker.plan.steps)
                values["plan_source"] = self.tracker.plan.source
                level, text = (
                    (DiagnosticStatus.WARN, "subtask timed out")
                    if st.timed_out
                    else (DiagnosticStatus.OK, st.instruction)
                )
            elif self.plan_error:
                level, text = DiagnosticStatus.ERROR, self.plan_error
            else:
                level, text = DiagnosticStatus.OK, "waiting for an instruction"
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [diagnostic_status(f"{NODE_NAME}: progress", level, text, values)]
        self.diag_pub.publish(arr)

    def destroy_node(self) -> None:
        self._planner.shutdown(wait=False, cancel_futures=True)
        self._feedback_reader.destroy()
        super().destroy_node()


def main(argv: list[str] | None = None) -> None:
    run_node(SubtaskMonitorNode, argv)


if __name__ == "__main__":
    main()

"""Chunk streamer node: action chunks in, limit-safe joint commands out at the control rate.

    python -m atomvla_ros.streamer_node [--ros-args -p control_rate_hz:=100 ...]

Interface and parameters: atomvla_ros/config/streamer_node.yaml. The logic (Ruckig, safety
envelope, watchdog, e-stop, tracking guard) is atomvla_core.control.ChunkStreamer; this node
only converts messages, keeps the latest feedback and publishes. It never moves the robot
before a chunk: the streamer starts once feedback of both arms and grippers has arrived, holding
the measured pose, and nothing is published until then.

Executor: single-threaded (atomvla_ros.node_main explains why: this rclpy's MultiThreadedExecutor
starves a 100 Hz timer under the vendor feedback rate). Feedback is not dispatched per message: each
control cycle takes the newest sample of the four feedback topics (atomvla_ros.latest_reader), so
the cycle's work is bounded whatever the vendor's rate; the lock guards the streamer should a
caller add threads.

Service ~/enable (std_srvs/SetBool), for episode resets (`atomvla eval ros`): false stops
publishing commands at once and answers with the final status of the episode's streamer (JSON);
true starts a fresh streamer (new plan, counters, latches) from feedback of both arms and grippers
stamped after the call (same clock as this node), i.e. from the new pose, never the previous episode's.
"""

from __future__ import annotations

import json
import threading
import time
from collections import Counter

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from atomvla_core.control import (
    ActionChunk,
    ChunkRejected,
    ChunkStreamer,
    CycleTiming,
    SafetyConfig,
    StreamerConfig,
    StreamerState,
)
from atomvla_core.robot import SIDES, arm_slice, gripper_index, load_joint_limits

from . import topics
from .conversions import diagnostic_status, joint_state, msg_to_chunk, sec_to_stamp, stamp_to_sec
from .latest_reader import JointFeedbackReader
from .node_main import run_node
from atomvla_core.runtime.realtime import apply_realtime, parse_cpus, scheduling_summary

from .params import declare_defaults

NODE_NAME = "streamer_node"
_LEVEL = {
    StreamerState.HOLDING: DiagnosticStatus.OK,
    StreamerState.FOLLOWING: DiagnosticStatus.OK,
    StreamerState.STOPPED_BY_WATCHDOG: DiagnosticStatus.WARN,
    StreamerState.ESTOPPED: DiagnosticStatus.ERROR,
    StreamerState.TRACKING_FAULT: DiagnosticStatus.ERROR,
}


def _level(x: int | bytes) -> int:
    return x[0] if isinstance(x, (bytes, bytearray)) else int(x)


def streamer_config(p: dict) -> StreamerConfig:
    """ROS parameters (streamer_node.yaml) -> StreamerConfig."""
    thr = float(p["gripper_binarize_threshold"])
    return StreamerConfig(
        control_period=1.0 / float(p["control_rate_hz"]),
        lookahead=float(p["lookahead"]),
        coast=float(p["coast"]),
        blend=float(p["blend"]),
        chunk_timeout=float(p["chunk_timeout"]),
        gripper_binarize_threshold=thr if thr >= 0 else None,
        safety=SafetyConfig(
            position_margin=float(p["position_margin"]),
            gripper_margin=float(p["gripper_margin"]),
            limit_scale=float(p["limit_scale"]),
            max_jump=float(p["max_jump"]),
            max_step_velocity_factor=float(p["max_step_velocity_factor"]),
            max_future=float(p["max_future"]),
            tracking_error_threshold=float(p["tracking_error_threshold"]),
            tracking_error_cycles=int(p["tracking_error_cycles"]),
        ),
    )


class StreamerNode(Node):
    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        p = declare_defaults(self, NODE_NAME)
        if float(p["control_rate_hz"]) <= 0:
            raise ValueError(f"control_rate_hz must be > 0, got {p['control_rate_hz']}")
        self._config = streamer_config(p)
        for applied, line in apply_realtime(int(p["realtime_priority"]), parse_cpus(p["cpu_affinity"])):
            # one call site per severity (rclpy refuses a call site whose severity changes)
            if applied:
                self.get_logger().info(line)
            else:
                self.get_logger().warning(line)
        self._scheduling = scheduling_summary()
        self._limits = load_joint_limits(str(p["joint_limits_path"]) or None)
        self._feedback_timeout = float(p["feedback_timeout"])
        self._warn_every = float(p["warn_throttle_s"])

        self._lock = threading.Lock()
        self._streamer: ChunkStreamer | None = None
        self._pending_estop = False  # e-stop before the streamer exists: latched from its start
        self._fb = np.full(14, np.nan)
        self._fb_time: dict[str, float] = {}  # part -> monotonic receive time
        self._counts: Counter[str] = Counter()  # node-level: chunks_before_start, bad_feedback, ...
        self._last_warn: dict[str, float] = {}
        self._timing = CycleTiming()
        self._wall_timing = CycleTiming()  # the same cycles on the wall clock (differs on sim time)
        self._enabled = True
        self._activation = 1  # counts ~/enable true calls; on /diagnostics so stale status can be told apart
        self._fb_not_before = float("-inf")  # header stamp: feedback sent before ~/enable true may show the old pose

        io = MutuallyExclusiveCallbackGroup()
        control = MutuallyExclusiveCallbackGroup()
        q = topics.VENDOR_QOS
        # shadow: the commands go to /atomvla/shadow/<vendor topic>; no publisher on the vendor topics exists
        self.shadow = bool(p["shadow"])
        out = topics.shadow if self.shadow else (lambda t: t)
        self._pub_arm = {s: self.create_publisher(JointState, out(topics.command_arm(s)), q) for s in SIDES}
        self._pub_grip = {s: self.create_publisher(JointState, out(topics.command_gripper(s)), q) for s in SIDES}
        self._pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, topics.DIAGNOSTICS_QOS)
        # feedback is taken by the control cycle (newest sample only): the cycle's work does not
        # grow with the vendor's feedback rate (atomvla_ros.latest_reader)
        self._feedback_reader = JointFeedbackReader(self, q)
        self.create_subscription(
            JointTrajectory, topics.ACTION_CHUNK, self._on_chunk, topics.RELIABLE_QOS, callback_group=io
        )
        self.create_subscription(Bool, topics.ESTOP, self._on_estop, topics.ESTOP_QOS, callback_group=io)
        self._reset_service = str(p["reset_service"])
        self.create_service(Trigger, self._reset_service, self._on_reset, callback_group=io)
        self.create_service(SetBool, "~/enable", self._on_enable, callback_group=io)
        self.create_timer(self._config.control_period, self._on_cycle, callback_group=control)
        self.create_timer(float(p["diagnostics_period_s"]), self._publish_diagnostics, callback_group=io)
        self.get_logger().info(
            f"streamer ready: {1 / self._config.control_period:g} Hz, lookahead {self._config.lookahead} s, "
            f"chunk_timeout {self._config.chunk_timeout} s, reset service {self._reset_service}; "
            "waiting for feedback of both arms and grippers"
        )

    # ---- helpers
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _warn(self, key: str, text: str) -> None:
        t = time.monotonic()
        if t - self._last_warn.get(key, -1e9) >= self._warn_every:
            self._last_warn[key] = t
            self.get_logger().warning(text)

    # ---- inputs (io group; feedback is taken at the start of each control cycle)
    def _on_arm(self, side: str, msg: JointState) -> None:
        q = np.asarray(msg.position, dtype=float)
        if q.size < 6 or not np.all(np.isfinite(q[:6])):
            self._counts["bad_feedback"] += 1
            return self._warn(
                "bad_feedback", f"ignoring arm feedback of {side}: need 6 finite positions, got {q.tolist()}"
            )
        if stamp_to_sec(msg.header.stamp) < self._fb_not_before:
            return
        with self._lock:
            self._fb[arm_slice(side)] = q[:6]
            self._fb_time[f"arm_{side}"] = time.monotonic()

    def _on_gripper(self, side: str, msg: JointState) -> None:
        g = np.asarray(msg.position, dtype=float)
        if g.size < 1 or not np.isfinite(g[0]):
            self._counts["bad_feedback"] += 1
            return self._warn(
                "bad_feedback", f"ignoring gripper feedback of {side}: need 1 finite position, got {g.tolist()}"
            )
        if stamp_to_sec(msg.header.stamp) < self._fb_not_before:
            return
        with self._lock:
            self._fb[gripper_index(side)] = g[0]
            self._fb_time[f"gripper_{side}"] = time.monotonic()

    def _on_chunk(self, msg: JointTrajectory) -> None:
        try:
            positions, stamp, tfs, names = msg_to_chunk(msg)
            chunk = ActionChunk.from_arrays(positions, stamp, tfs, names)
        except Exception as e:  # a message even conversion cannot read: count it, keep going
            self._counts["unreadable_chunks"] += 1
            return self._warn("unreadable", f"unreadable action chunk ({e!r}); ignored")
        now = self._now()
        with self._lock:
            s = self._streamer
            rejected: Exception | None = None
            if not self._enabled:
                self._counts["chunks_while_disabled"] += 1
            elif s is None:
                self._counts["chunks_before_start"] += 1
            else:
                try:
                    s.submit(chunk, now)
                except ChunkRejected as e:
                    rejected, n = e, s.rejections[e.reason.value]
                except Exception as e:  # a bug, not bad input: count it, keep the current plan
                    self._counts["internal_errors"] += 1
                    rejected, n = e, self._counts["internal_errors"]
        if not self._enabled:
            return
        if s is None:
            self._warn("before_start", "action chunk before feedback of both arms and grippers: ignored")
        elif rejected is not None:
            key = rejected.reason.value if isinstance(rejected, ChunkRejected) else "internal"
            self._warn(f"reject:{key}", f"{rejected!s} [{n} so far]; continuing on the last good chunk")

    def _on_estop(self, msg: Bool) -> None:
        if not msg.data:
            return  # only the reset service releases a latched e-stop
        with self._lock:
            if self._streamer is None:
                self._pending_estop = True
            else:
                self._streamer.estop(self._now())
        self.get_logger().error(f"E-STOP: stopping and holding; call {self._reset_service} to release")

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            if self._streamer is None:
                released, self._pending_estop = self._pending_estop, False
                ok, text = (
                    released,
                    "e-stop released (streamer not started yet)" if released else "nothing to reset: not started",
                )
            else:
                ok, text = self._streamer.reset(self._now())
        response.success, response.message = ok, text
        # one call site per severity: rclpy refuses a logging line whose severity changes
        if ok:
            self.get_logger().info(f"reset: {text}")
        else:
            self.get_logger().warning(f"reset: {text}")
        return response

    def _on_enable(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        with self._lock:
            st = self._streamer.status().as_dict() if self._streamer is not None else None
            if request.data:
                self._activation += 1
                self._streamer, self._pending_estop = None, False
                self._fb_time.clear()  # only feedback from now on may seed the new streamer
                self._fb_not_before = self._now()
                self._counts.clear()
                self._timing = CycleTiming()
                self._wall_timing = CycleTiming()
            self._enabled = bool(request.data)
            activation = self._activation
        response.success = True
        response.message = json.dumps({"enabled": bool(request.data), "activation": activation, "status": st})
        self.get_logger().info(f"output {'enabled (fresh streamer)' if request.data else 'disabled'}")
        return response

    # ---- control cycle (own group)
    def _feedback(self, t: float) -> tuple[np.ndarray | None, bool]:
        """(latest 14-D feedback or None if incomplete, is it fresh)."""
        if len(self._fb_time) < 4:
            return None, False
        fresh = all(t - ts <= self._feedback_timeout for ts in self._fb_time.values())
        return self._fb.copy(), fresh

    def _on_cycle(self) -> None:
        t0 = time.monotonic()
        now = self._now()
        self._feedback_reader.take_feedback(self._on_arm, self._on_gripper)
        with self._lock:
            if not self._enabled:
                return
            fb, fresh = self._feedback(t0)
            if self._streamer is None:
                if fb is None:
                    return  # never command a robot whose pose we do not know
                self._streamer = ChunkStreamer(fb, now, self._config, self._limits)
                if self._pending_estop:
                    self._streamer.estop(now)
                self.get_logger().info("feedback complete: holding the measured pose until a chunk arrives")
            if not fresh:
                self._counts["stale_feedback_cycles"] += 1
            try:
                cmd = self._streamer.step(now, feedback=fb if fresh else None)
            except Exception as e:  # a bug, not bad input: publish nothing (the robot holds), say so
                self._counts["cycle_errors"] += 1
                cmd = None
                error = e
        if cmd is None:
            return self._warn("cycle_error", f"control cycle failed ({error!r}); nothing published this cycle")
        for s in SIDES:
            self._pub_arm[s].publish(joint_state(cmd[arm_slice(s)], now))
            self._pub_grip[s].publish(joint_state([cmd[gripper_index(s)]], now))
        compute = time.monotonic() - t0
        self._timing.record(now, compute)  # period on the node clock (sim time if use_sim_time)
        self._wall_timing.record(t0, compute)

    # ---- diagnostics (io group)
    def _publish_diagnostics(self) -> None:
        with self._lock:
            s = self._streamer
            st = s.status() if s is not None else None
            counts = dict(self._counts)
        values: dict[str, object] = {}
        if st is None:
            level, text = DiagnosticStatus.WARN, "waiting for feedback of both arms and grippers"
            values["state"] = "waiting_for_feedback"
            values["estop_pending"] = self._pending_estop
        else:
            level, text = _LEVEL[st.state], st.state.value
            values.update(st.as_dict())
            if st.rejections:
                text += f"; {sum(st.rejections.values())} chunks rejected"
        values.update({k: round(v, 3) for k, v in self._timing.summary().items()})
        wall = self._wall_timing.summary()
        values.update({f"wall_{k}": round(wall[k], 3) for k in ("period_mean_ms", "period_p99_ms", "period_max_ms")})
        values["cycles"] = self._timing.cycles
        values["activation"] = self._activation
        values["enabled"] = self._enabled
        values["mode"] = "shadow" if self.shadow else "live"
        values["control_rate_hz"] = round(1 / self._config.control_period, 3)
        values["scheduling"] = self._scheduling
        values["clock"] = "sim" if self.get_parameter("use_sim_time").value else "wall"
        for k in (
            "chunks_before_start",
            "unreadable_chunks",
            "bad_feedback",
            "stale_feedback_cycles",
            "internal_errors",
            "cycle_errors",
        ):
            values[k] = counts.get(k, 0)
        if counts.get("cycle_errors", 0) or counts.get("internal_errors", 0):
            level, text = DiagnosticStatus.ERROR, f"{text}; internal errors (see the log)"
        msg = DiagnosticArray()
        msg.header.stamp = sec_to_stamp(self._now())
        msg.status = [
            diagnostic_status(
                f"{NODE_NAME}: chunk streamer",
                _level(level),
                f"{text} (shadow: nothing on the vendor command topics)" if self.shadow else text,
                values,
                hardware_id=NODE_NAME,
            )
        ]
        self._pub_diag.publish(msg)

    def destroy_node(self) -> None:
        self._feedback_reader.destroy()
        super().destroy_node()


def main(argv: list[str] | None = None) -> None:
    run_node(StreamerNode, argv)


if __name__ == "__main__":
    main()

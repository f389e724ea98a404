"""The MuJoCo hardware shim: the R1 Lite's vendor ROS interface, backed by atomvla_core.sim.

    python -m atomvla_ros.sim_robot_node [--ros-args -p task:=cube_to_bowl -p seed:=3 ...]

Vendor interface (names, types, QoS from atomvla_ros.topics):
  publishes  /hdas/feedback_arm_{left,right}     JointState  position/velocity/effort [6]
             /hdas/feedback_gripper_{left,right} JointState  position [g] 0..100 (0 closed)
             /hdas/feedback_torso                JointState  position/velocity [3]
             head + wrist cameras                CompressedImage (JPEG)
  consumes   /motion_target/target_joint_state_arm_{side}   JointState position [6]
             /motion_target/target_position_gripper_{side}  JointState position [g]
Ground truth:
  /sim/object_poses  geometry_msgs/PoseArray (frame base_link; order = "objects" in task_info)
  /sim/task_success  std_msgs/Bool
  /sim/task_info     std_msgs/String, JSON (episode, task, seed, perturbation, arm, instruction, layout), latched
  /sim/episode_state std_msgs/String, JSON {episode, sim_time, success} at the ground-truth rate
  /clock             rosgraph_msgs/Clock, with publish_clock:=true (every stamp is then sim time)
  /sim/reset         std_srvs/Trigger: new episode from the current task/seed/perturbation params
                     (set them first with the parameter service); answers JSON incl. "episode" and "reset_stamp"
"episode" counts resets (1 at start-up), so consumers can drop messages of an earlier episode.
Malformed commands are refused (last good target held), counted on /diagnostics, and warned
about at most once per warn_throttle_s per topic and reason.

Threads: the rclpy executor (commands, service, diagnostics); a physics thread stepping at
500 Hz paced by wall clock x real_time_factor and publishing feedback; one render thread per
camera that owns its MuJoCo renderer (GL contexts are per thread) and renders a qpos snapshot,
so a slow frame never delays feedback (a frame still pending when the next is due is dropped and
counted on /diagnostics).
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported: headless rendering

import numpy as np
import simplejpeg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Pose, PoseArray
from rclpy.node import Node
from rclpy.parameter import Parameter
from rcl_interfaces.msg import SetParametersResult
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CompressedImage, JointState
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger

from atomvla_core.robot import SIDES, arm_joint_names, arm_slice, gripper_index, load_joint_limits
from atomvla_core.sim import PERTURBATIONS, TASKS, CameraConfig, RenderConfig, SceneRenderer, SimConfig, SimRobot
from atomvla_core.sim.scene import TORSO_JOINTS
from atomvla_core.sim.shim import (
    CommandRejected,
    LatestSlot,
    Periodic,
    PhysicsPacer,
    RateMeter,
    SimClock,
    WarnThrottle,
    check_arm_command,
    check_gripper_command,
)

from . import topics
from .conversions import compressed_jpeg, diagnostic_status, joint_state, sec_to_stamp
from .node_main import run_node
from .params import declare_defaults

NODE_NAME = "sim_robot_node"
RESET_SERVICE = "/sim/reset"
# Render threads run this much nicer than physics: under CPU contention feedback keeps its rate
# and frames drop first, while renders still get about 40 % of a normal thread's share.
RENDER_NICE = 4
CAMERA_FRAMES = {"head": "camera_head_left_link", "wrist_left": "left_D405_link", "wrist_right": "right_D405_link"}


class _RenderJob:
    __slots__ = ("generation", "model", "qpos", "stamp")

    def __init__(self, generation: int, model, qpos: np.ndarray, stamp: float) -> None:
        self.generation, self.model, self.qpos, self.stamp = generation, model, qpos, stamp


class SimRobotNode(Node):
    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        declare_defaults(self, NODE_NAME)  # every key of config/sim_robot_node.yaml
        p = self._param
        self._limits = load_joint_limits()
        self._cams = {
            c: CameraConfig(int(p(f"cameras.{c}.width")), int(p(f"cameras.{c}.height"))) for c in topics.CAMERAS
        }
        self._cam_rate = {c: float(p(f"cameras.{c}.rate_hz")) for c in topics.CAMERAS}
        active = {c: cfg for c, cfg in self._cams.items() if self._cam_rate[c] > 0}
        self._render_cfg = RenderConfig(cameras=active, shadows=bool(p("shadows")), antialias=bool(p("antialias")))
        self._jpeg_quality = int(p("jpeg_quality"))
        self.sim = SimRobot(
            SimConfig(render=self._render_cfg, tracker_velocity_scale=float(p("tracker_velocity_scale")))
        )
        self._check_episode_params(str(p("task")), int(p("seed")), str(p("perturbation")))
        self.add_on_set_parameters_callback(self._on_set_parameters)

        q = topics.VENDOR_QOS
        self._pub_arm = {s: self.create_publisher(JointState, topics.feedback_arm(s), q) for s in SIDES}
        self._pub_grip = {s: self.create_publisher(JointState, topics.feedback_gripper(s), q) for s in SIDES}
        self._pub_torso = self.create_publisher(JointState, topics.FEEDBACK_TORSO, q)
        self._pub_cam = {c: self.create_publisher(CompressedImage, topics.CAMERA_TOPICS[c], q) for c in active}
        self._pub_poses = self.create_publisher(PoseArray, topics.SIM_OBJECT_POSES, topics.RELIABLE_QOS)
        self._pub_success = self.create_publisher(Bool, topics.SIM_TASK_SUCCESS, topics.RELIABLE_QOS)
        self._pub_info = self.create_publisher(String, topics.SIM_TASK_INFO, topics.LATCHED_QOS)
        self._pub_state = self.create_publisher(String, topics.SIM_EPISODE_STATE, topics.RELIABLE_QOS)
        self._pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, topics.DIAGNOSTICS_QOS)
        for s in SIDES:
            self.create_subscription(JointState, topics.command_arm(s), lambda m, s=s: self._on_arm(s, m), q)
            self.create_subscription(JointState, topics.command_gripper(s), lambda m, s=s: self._on_gripper(s, m), q)
        self.create_service(Trigger, RESET_SERVICE, self._on_reset)

        # shared state between the executor, physics and render threads
        self._lock = threading.Lock()
        # latest accepted 14-D target (commands update their slice; physics applies it when dirty)
        self._command_targets = np.zeros(14)
        self._targets_dirty = False
        self._last_success = False
        self._sim_time = 0.0
        self._reset_request: threading.Event | None = None
        self._stop = threading.Event()
        self._render_slots = {c: LatestSlot() for c in active}
        self._generation = 0
        self._throttle = WarnThrottle(float(p("warn_throttle_s")))
        self._accepted = {t: 0 for t in self._command_topics()}
        self._rejected: dict[str, int] = {}
        self._fb_meter = RateMeter()
        self._cam_meter = {c: RateMeter() for c in active}
        self._render_errors = 0
        self._pacer = PhysicsPacer(self.sim.config.timestep, float(p("real_time_factor")))
        self._fb_rate = float(p("feedback_rate_hz"))
        self._gt_rate = float(p("ground_truth_rate_hz"))
        # sim time (publish_clock): stamps come from the physics, not from the wall clock
        self._sim_clock: SimClock | None = None
        if bool(p("publish_clock")):
            self._sim_clock = SimClock(self.sim.config.timestep, time.time(), float(p("clock_rate_hz")))
            self._pub_clock = self.create_publisher(Clock, "/clock", topics.CLOCK_QOS)
            self._publish_clock()

        self._reset_episode()
        self._physics = threading.Thread(target=self._physics_loop, name="physics", daemon=True)
        # one render thread per camera: each owns its renderer (GL context) and one camera
        self._renderers = [
            threading.Thread(target=self._render_loop, args=(c,), name=f"render_{c}", daemon=True) for c in active
        ]
        for th in self._renderers:
            th.start()
        self._physics.start()
        self.create_timer(float(p("diagnostics_period_s")), self._publish_diagnostics)
        self.get_logger().info(
            f"sim robot ready: task={self.sim.layout.task} seed={self.sim.layout.seed} perturbation={self.sim.layout.perturbation} "
            f"arm={self.sim.layout.arm} feedback={self._fb_rate:g} Hz rtf={self._pacer.rtf:g} "
            f"clock={'sim (/clock)' if self._sim_clock is not None else 'wall'} cameras="
            + ", ".join(f"{c} {cfg.width}x{cfg.height}@{self._cam_rate[c]:g}Hz" for c, cfg in active.items())
        )

    # ---- parameters
    def _param(self, name: str) -> object:
        return self.get_parameter(name).value

    @staticmethod
    def _check_episode_params(task: str, seed: int, perturbation: str) -> None:
        if task not in TASKS:
            raise ValueError(f"parameter task={task!r}: choose one of {sorted(TASKS)}")
        if perturbation not in PERTURBATIONS:
            raise ValueError(f"parameter perturbation={perturbation!r}: choose one of {sorted(PERTURBATIONS)}")
        if seed < 0:
            raise ValueError(f"parameter seed={seed}: must be >= 0")

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        vals = {"task": self._param("task"), "seed": self._param("seed"), "perturbation": self._param("perturbation")}
        for prm in params:
            if prm.name not in vals:
                return SetParametersResult(
                    successful=False, reason=f"{prm.name} is read at start-up only; restart the node"
                )
            vals[prm.name] = prm.value
        try:
            self._check_episode_params(str(vals["task"]), int(vals["seed"]), str(vals["perturbation"]))
        except ValueError as e:
            return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    # ---- commands (executor thread)
    @staticmethod
    def _command_topics() -> list[str]:
        return [topics.command_arm(s) for s in SIDES] + [topics.command_gripper(s) for s in SIDES]

    def _on_arm(self, side: str, msg: JointState) -> None:
        topic = topics.command_arm(side)
        try:
            q6 = check_arm_command(side, list(msg.position), self._limits)
        except CommandRejected as e:
            return self._reject(topic, e)
        with self._lock:
            self._command_targets[arm_slice(side)] = q6
            self._targets_dirty = True
        self._accepted[topic] += 1

    def _on_gripper(self, side: str, msg: JointState) -> None:
        topic = topics.command_gripper(side)
        try:
            g = check_gripper_command(side, list(msg.position))
        except CommandRejected as e:
            return self._reject(topic, e)
        with self._lock:
            self._command_targets[gripper_index(side)] = g
            self._targets_dirty = True
        self._accepted[topic] += 1

    def _reject(self, topic: str, e: CommandRejected) -> None:
        key = f"{topic}:{e.reason}"
        self._rejected[key] = self._rejected.get(key, 0) + 1
        if self._throttle.should_warn(key, time.monotonic()):
            self.get_logger().warning(
                f"rejected command on {topic} ({e}); holding the last good target "
                f"[{self._rejected[key]} so far for this reason]"
            )

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        done = threading.Event()
        with self._lock:
            self._reset_request = done
        if not done.wait(timeout=10.0):
            response.success, response.message = False, "physics thread did not reset within 10 s"
            return response
        lay = self.sim.layout
        response.success = True
        response.message = json.dumps(
            {
                "episode": self._generation,
                "task": lay.task,
                "seed": lay.seed,
                "perturbation": lay.perturbation,
                "instruction": lay.instruction,
                "reset_stamp": self._reset_stamp,
            }
        )
        return response

    # ---- physics thread
    def _reset_episode(self) -> None:
        """(physics thread, or __init__ before it starts) New episode from the current parameters."""
        task, seed, pert = str(self._param("task")), int(self._param("seed")), str(self._param("perturbation"))
        self.sim.reset(task, seed, pert, render=False)
        with self._lock:  # hold the reset pose until the first command
            self._command_targets = self.sim.targets
            self._targets_dirty = False
        self._last_success = self.sim.is_success()
        self._generation += 1
        # every message of the new episode is stamped later than this (same clock as the stamps)
        self._reset_stamp = self._now()
        self._fb_sched = Periodic(self._fb_rate)
        self._gt_sched = Periodic(self._gt_rate)
        self._cam_sched = {c: Periodic(self._cam_rate[c]) for c in self._pub_cam}
        self._pacer.start(time.monotonic(), self.sim.physics_steps)
        lay = self.sim.layout
        info = {
            "episode": self._generation,
            "task": lay.task,
            "seed": lay.seed,
            "perturbation": lay.perturbation,
            "arm": lay.arm,
            "instruction": lay.instruction,
            "objects": list(lay.object_names),
            "layout": lay.to_dict(),
            "timestep": self.sim.config.timestep,
            "real_time_factor": self._pacer.rtf,
            "sim_time": self._sim_clock is not None,
            "cameras": {
                c: {"width": cfg.width, "height": cfg.height, "rate_hz": self._cam_rate[c]}
                for c, cfg in self._render_cfg.cameras.items()
            },
        }
        self._pub_info.publish(String(data=json.dumps(info)))

    def _physics_loop(self) -> None:
        try:
            while not self._stop.is_set():
                with self._lock:
                    reset, self._reset_request = self._reset_request, None
                if reset is not None:
                    self._reset_episode()
                    reset.set()
                n = self._pacer.steps_due(time.monotonic(), self.sim.physics_steps)
                for _ in range(n):
                    self._physics_step()
                wake = self._pacer.wall_time_of_step(self.sim.physics_steps + 1)
                time.sleep(min(max(0.0, wake - time.monotonic()), 0.01))
        except Exception as e:  # never die silently: a dead physics thread means a frozen robot
            if not self.context.ok():  # Ctrl-C shut the context down under a publish: just stop
                return
            self.get_logger().fatal(f"physics thread failed: {e!r}")
            self._stop.set()
            raise

    def _physics_step(self) -> None:
        targets = None
        with self._lock:
            if self._targets_dirty:
                targets, self._targets_dirty = self._command_targets.copy(), False
        if targets is not None:
            self.sim.set_targets(targets)
        self.sim.advance(1)
        if self._sim_clock is not None and self._sim_clock.advance():
            self._publish_clock()
        t = self._sim_time = self.sim.time
        if self._fb_sched.due(t):
            self._publish_feedback()
        due = [c for c, s in self._cam_sched.items() if s.due(t)]
        if due:
            self._request_render(due)
        if self._gt_sched.due(t):
            self._publish_ground_truth()

    def _now(self) -> float:
        if self._sim_clock is not None:
            return self._sim_clock.now
        return self.get_clock().now().nanoseconds * 1e-9

    def _publish_clock(self) -> None:
        msg = Clock()
        msg.clock = sec_to_stamp(self._sim_clock.now)
        self._pub_clock.publish(msg)

    def _publish_feedback(self) -> None:
        stamp = self._now()
        q, v, f = self.sim.joint_position(), self.sim.joint_velocity(), self.sim.joint_effort()
        for s in SIDES:
            a = arm_slice(s)
            m = joint_state(q[a], stamp, arm_joint_names(s))
            m.velocity, m.effort = v[a].tolist(), f[a].tolist()
            self._pub_arm[s].publish(m)
            g = gripper_index(s)
            m = joint_state([q[g]], stamp, [f"{s}_gripper"])
            m.velocity = [float(v[g])]
            self._pub_grip[s].publish(m)
        m = joint_state(self.sim.torso_position(), stamp, TORSO_JOINTS)
        m.velocity = self.sim.torso_velocity().tolist()
        self._pub_torso.publish(m)
        self._fb_meter.tick(time.monotonic())

    def _publish_ground_truth(self) -> None:
        msg = PoseArray()
        msg.header.stamp = sec_to_stamp(self._now())
        msg.header.frame_id = "base_link"
        for pose7 in self.sim.object_poses().values():
            p = Pose()
            p.position.x, p.position.y, p.position.z = (float(x) for x in pose7[:3])
            p.orientation.w, p.orientation.x, p.orientation.y, p.orientation.z = (float(x) for x in pose7[3:])
            msg.poses.append(p)
        self._pub_poses.publish(msg)
        self._last_success = self.sim.is_success()
        self._pub_success.publish(Bool(data=self._last_success))
        self._pub_state.publish(
            String(
                data=json.dumps(
                    {"episode": self._generation, "sim_time": round(self.sim.time, 4), "success": self._last_success}
                )
            )
        )

    def _request_render(self, cameras: list[str]) -> None:
        # one snapshot for every camera due now: frames of one tick share a stamp (camera_node syncs on it)
        job = _RenderJob(self._generation, self.sim.model, self.sim.qpos(), self._now())
        for c in cameras:
            self._render_slots[c].put(job)  # replaces a frame its renderer has not started: dropped

    # ---- render threads (each owns one camera's GL context)
    def _render_loop(self, camera: str) -> None:
        try:  # on a busy CPU, rendering yields to physics + feedback (Linux: per-thread nice value)
            os.setpriority(
                os.PRIO_PROCESS, threading.get_native_id(), min(19, os.getpriority(os.PRIO_PROCESS, 0) + RENDER_NICE)
            )
        except (AttributeError, OSError):
            pass
        slot = self._render_slots[camera]
        cfg = RenderConfig(
            cameras={camera: self._render_cfg.cameras[camera]},
            shadows=self._render_cfg.shadows,
            antialias=self._render_cfg.antialias,
        )
        renderer: SceneRenderer | None = None
        generation = -1
        try:
            while not self._stop.is_set():
                job = slot.take(timeout=0.2)
                if job is None:
                    continue
                try:
                    if job.generation != generation:  # new episode, new model
                        if renderer is None:
                            renderer = SceneRenderer(job.model, cfg)
                        else:
                            renderer.rebind(job.model)  # keeps the GL render context when it can
                        generation = job.generation
                    img = renderer.render(job.qpos, [camera])[camera]
                    data = simplejpeg.encode_jpeg(img, quality=self._jpeg_quality, colorspace="RGB")
                    self._pub_cam[camera].publish(compressed_jpeg(data, job.stamp, CAMERA_FRAMES[camera]))
                    self._cam_meter[camera].tick(time.monotonic())
                except Exception as e:  # a bad frame must not take the camera down for good
                    if not self.context.ok():
                        return
                    self._render_errors += 1
                    if self._throttle.should_warn(f"render_{camera}", time.monotonic()):
                        self.get_logger().error(f"rendering {camera} failed: {e!r}")
        finally:
            if renderer is not None:
                renderer.close()

    # ---- diagnostics (executor thread)
    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        rejected_total = sum(self._rejected.values())
        values: dict[str, object] = {
            "rejected_total": rejected_total,
            **{f"rejected {k}": n for k, n in sorted(self._rejected.items())},
            **{f"accepted {k}": n for k, n in self._accepted.items()},
            "feedback_rate_hz": round(self._fb_meter.rate(now), 1),
            **{f"camera_{c}_fps": round(m.rate(now), 2) for c, m in self._cam_meter.items()},
            **{f"camera_{c}_dropped": slot.replaced for c, slot in self._render_slots.items()},
            "render_errors": self._render_errors,
            "sim_time_s": round(self._sim_time, 3),
            "physics_overruns": self._pacer.overruns,
            "physics_dropped_steps": self._pacer.dropped_steps,
            "task_success": self._last_success,
        }
        alive = self._physics.is_alive()
        if not alive:
            level, text = DiagnosticStatus.ERROR, "physics thread stopped"
        elif rejected_total:
            level, text = DiagnosticStatus.WARN, f"{rejected_total} malformed commands rejected"
        else:
            level, text = DiagnosticStatus.OK, "running"
        msg = DiagnosticArray()
        msg.header.stamp = sec_to_stamp(self._now())
        lvl = level[0] if isinstance(level, bytes) else int(level)
        msg.status = [diagnostic_status(f"{NODE_NAME}: sim robot", lvl, text, values, hardware_id="mujoco_r1lite")]
        self._pub_diag.publish(msg)

    def destroy_node(self) -> None:
        self.shutdown()
        super().destroy_node()

    def shutdown(self) -> None:
        """Stop the physics and render threads (idempotent); each renderer closes in its thread."""
        self._stop.set()
        for slot in self._render_slots.values():
            slot.close()
        self._physics.join(timeout=2.0)
        for th in self._renderers:
            th.join(timeout=5.0)
        self.sim.close()


def _make_node() -> SimRobotNode:
    try:
        return SimRobotNode()
    except (ValueError, FileNotFoundError) as e:  # bad parameters or a missing robot model: say which
        print(f"{NODE_NAME}: {e}", file=sys.stderr)
        raise SystemExit(2) from None


def main(argv: list[str] | None = None) -> None:
    run_node(_make_node, argv)


if __name__ == "__main__":
    main()

"""Policy inference, asynchronous: camera sets + joint feedback + instruction + subtask ->
/atomvla/action_chunk (JointTrajectory stamped with the observation time).

    python -m atomvla_ros.policy_node --ros-args -p checkpoint:=/path/to/ckpt [-p device:=cuda]

Inference runs in one worker thread, so the executor keeps taking messages; when to start the
next inference comes from atomvla_core.runtime.inference_scheduler (measured latency, so the new
chunk lands before the current one runs out). A camera set arriving within `fresh_frame_lead_s`
of that deadline starts the inference at once, so chunks come from fresh frames. Joint feedback is
not dispatched per message: the newest sample of each feedback topic is taken when an inference
starts (atomvla_ros.latest_reader). Stale frames are not used. A model error is logged and
counted, and the node keeps running: with no new chunk, the streamer's watchdog brings the robot
to a hold.

Service ~/reset (std_srvs/Trigger): a new episode (`atomvla eval ros`). The chunk of an inference
in flight is dropped, frames/state/instruction/subtask are forgotten (frames stamped before the
reset are ignored), and the node waits for the next instruction on /atomvla/instruction.
"""

from __future__ import annotations

from typing import Any

import threading
import time
import traceback
from collections import Counter
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from atomvla_core.robot import arm_slice, gripper_index
from atomvla_core.runtime.inference_scheduler import InferenceScheduler, SchedulerConfig
from atomvla_core.runtime.observation import Observation, ObservationBuffer

from . import topics
from .conversions import chunk_to_msg, diagnostic_status, image_to_numpy, stamp_to_sec
from .latest_reader import JointFeedbackReader
from .node_main import run_node
from .params import declare_defaults

NODE_NAME = "policy_node"


class PolicyNode(Node):
    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        p = declare_defaults(self, NODE_NAME)
        t0 = time.perf_counter()
        self.policy: Any  # AtomVLAPolicy, or RemotePolicy (the same predict_chunk / chunk_size)
        if p["policy_server"]:  # remote mode: a GPU host runs `atomvla serve`, this node only schedules
            from atomvla_core.serve.client import RemotePolicy

            self.policy = RemotePolicy(str(p["policy_server"]))
            if self.policy.image_size is None:
                raise ValueError(f"policy server {p['policy_server']} does not say its cameras' image_size")
            self._cameras, self._image_size = self.policy.cameras, self.policy.image_size
            self.get_logger().info(f"policy served by {p['policy_server']}: {self.policy.metadata}")
        else:
            if not p["checkpoint"]:
                raise ValueError(
                    "parameter 'checkpoint' is required (-p checkpoint:=/path/to/checkpoint_dir), "
                    "or policy_server (-p policy_server:=ws://HOST:8000)"
                )
            import torch

            from atomvla_core.model.checkpoint import load_policy

            if int(p["torch_threads"]) > 0:
                torch.set_num_threads(int(p["torch_threads"]))
            dtype = {"float32": torch.float32, "bfloat16": torch.bfloat16}[str(p["dtype"])]
            self.policy = load_policy(str(p["checkpoint"]), device=str(p["device"]), dtype=dtype)
            bb = self.policy.config.backbone
            self._cameras, self._image_size = tuple(bb.cameras), tuple(bb.image_size)
            self.get_logger().info(f"loaded {p['checkpoint']} on {p['device']} in {time.perf_counter() - t0:.1f} s")
        self.num_steps = int(p["num_steps"]) or None
        self._warm_up()
        self.dt = 1.0 / float(p["policy_rate_hz"])
        self.sched = InferenceScheduler(
            SchedulerConfig(
                horizon=self.policy.chunk_size,
                dt=self.dt,
                min_steps_between=int(p["min_steps_between"]),
                margin=float(p["margin_s"]),
                initial_latency=float(p["initial_latency_s"]),
            )
        )
        self.obs = ObservationBuffer(tuple(p["cameras"]), float(p["max_frame_age_s"]), float(p["max_state_age_s"]))
        self.obs.instruction = str(p["instruction"])
        self._state = np.full(14, np.nan)
        self._lock = threading.Lock()
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="inference")
        self.counts: Counter[str] = Counter()
        self.last_error = ""
        self.last_wait = ""
        self._last_obs_stamp: float | None = None
        self._seen_stamp: float | None = None  # newest camera set at the previous tick
        self.frame_lead = float(p["fresh_frame_lead_s"])
        if self.frame_lead < 0:
            raise ValueError(f"fresh_frame_lead_s must be >= 0 (0 = start at the deadline only), got {self.frame_lead}")
        self._chunk_age: list[float] = []
        self._frame_age: list[float] = []
        self._episode = 0  # bumped by ~/reset: an inference started before it publishes nothing

        self.chunk_pub = self.create_publisher(JointTrajectory, topics.ACTION_CHUNK, topics.RELIABLE_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, topics.DIAGNOSTICS_QOS)
        for cam in self.obs.cameras:
            self.create_subscription(
                Image, topics.camera_image(cam), lambda m, c=cam: self._on_image(c, m), topics.RELIABLE_QOS
            )
        # joint state is taken when an inference is about to start (newest sample only): the
        # vendor's 400 Hz feedback would otherwise cost this process CPU the model needs
        self._feedback_reader = JointFeedbackReader(self)
        self.create_subscription(String, topics.INSTRUCTION, self._on_instruction, topics.LATCHED_QOS)
        self.create_subscription(String, topics.SUBTASK, self._on_subtask, topics.LATCHED_QOS)
        self.create_service(Trigger, "~/reset", self._on_reset)
        # The scheduler tick gets its own group so message callbacks never delay it.
        self.create_timer(float(p["scheduler_period_s"]), self._tick, callback_group=MutuallyExclusiveCallbackGroup())
        self.create_timer(float(p["diagnostics_period_s"]), self._diagnostics)

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _warm_up(self, n: int = 3) -> None:
        """A few inferences on blank input: the first calls of a torch model are several times
        slower (allocations, kernel selection); without this the scheduler's first latency
        estimates are wrong and the first chunks arrive late."""
        h, w = self._image_size
        blank = {c: np.zeros((h, w, 3), np.uint8) for c in self._cameras}
        t0 = time.perf_counter()
        for _ in range(n):
            self.policy.predict_chunk(blank, np.zeros(14), "warm up", "warm up", num_steps=self.num_steps)
        self.get_logger().info(f"warm-up: {(time.perf_counter() - t0) / n * 1e3:.1f} ms per inference")

    # ---- inputs
    def _on_image(self, cam: str, msg: Image) -> None:
        try:
            img = image_to_numpy(msg)
        except ValueError:
            self.counts[f"{cam}_bad_image"] += 1
            return
        with self._lock:
            self.obs.add_image(cam, stamp_to_sec(msg.header.stamp), img)

    def _on_arm(self, side: str, msg: JointState) -> None:
        if len(msg.position) < 6:
            self.counts["bad_feedback"] += 1
            return
        self._state[arm_slice(side)] = msg.position[:6]
        self._push_state()

    def _on_gripper(self, side: str, msg: JointState) -> None:
        if len(msg.position) < 1:
            self.counts["bad_feedback"] += 1
            return
        self._state[gripper_index(side)] = msg.position[0]
        self._push_state()

    def _push_state(self) -> None:
        if np.all(np.isfinite(self._state)):
            with self._lock:
                self.obs.set_state(self._state, self._now())

    def _on_instruction(self, msg: String) -> None:
        with self._lock:
            if msg.data != self.obs.instruction:
                self.get_logger().info(f"instruction: {msg.data!r}")
            self.obs.instruction = msg.data

    def _on_subtask(self, msg: String) -> None:
        with self._lock:
            self.obs.subtask = msg.data

    def _on_reset(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        with self._lock:
            self._episode += 1
            in_flight = self.sched.busy
            self.sched.reset()
            self.obs.clear(not_before=self._now())
            self._state[:] = np.nan  # both arms and grippers must report again
            self._last_obs_stamp = None
            self.last_wait = ""
        resp.success = True
        resp.message = f"episode {self._episode}: buffers cleared" + (", in-flight chunk dropped" if in_flight else "")
        return resp

    # ---- inference
    def _tick(self) -> None:
        now = self._now()
        with self._lock:
            newest = self.obs.newest_stamp
            fresh, self._seen_stamp = newest is not None and newest != self._seen_stamp, newest
            # a camera set that just arrived may start the inference up to one frame period before
            # the deadline: the chunk then comes from a fresh frame rather than one up to a period old
            if not self.sched.should_start(now, lead=self.frame_lead if fresh else 0.0):
                return
        # only this timer starts inferences, so the decision still holds
        self._feedback_reader.take_feedback(self._on_arm, self._on_gripper)
        with self._lock:
            obs = self.obs.snapshot(now, newer_than=self._last_obs_stamp)
            if isinstance(obs, str):
                self.last_wait = obs
                return
            self.last_wait = ""
            self._frame_age.append(now - obs.stamp)  # camera stamp -> inference start
            del self._frame_age[:-200]
            self._last_obs_stamp = obs.stamp
            self.sched.started(now)
            episode = self._episode
        self._worker.submit(self._infer, obs, episode)

    def _infer(self, obs: Observation, episode: int) -> None:
        stamp: float | None = None
        try:
            chunk = self.policy.predict_chunk(
                obs.images, obs.state, obs.instruction, obs.subtask, num_steps=self.num_steps
            )
            with self._lock:
                if episode != self._episode:  # reset while computing: the chunk belongs to the previous episode
                    self.counts["chunks_dropped_by_reset"] += 1
                    return
            self.chunk_pub.publish(chunk_to_msg(chunk, obs.stamp, self.dt))
            stamp = obs.stamp
            self.counts["chunks"] += 1
            # camera stamp -> chunk on the wire; the streamer uses it from its next cycle
            self._chunk_age.append(self._now() - obs.stamp)
            del self._chunk_age[:-200]
        except Exception as e:  # a model error must not take the node down; the streamer holds the robot
            self.counts["model_errors"] += 1
            self.last_error = f"{type(e).__name__}: {e}"
            self.get_logger().error(
                f"inference failed ({self.counts['model_errors']}): {self.last_error}", throttle_duration_sec=5.0
            )
            self.get_logger().debug(traceback.format_exc())
        finally:
            with self._lock:
                self.sched.finished(self._now(), stamp)

    def _diagnostics(self) -> None:
        with self._lock:
            lat = self.sched.latency_stats()
            values: dict[str, object] = {
                **dict(self.counts),
                "starvations": self.sched.starvations,
                "instruction": self.obs.instruction,
                "subtask": self.obs.subtask,
            }
            values.update({f"latency_{k}": (f"{v * 1e3:.1f} ms" if k != "count" else v) for k, v in lat.items()})
            if self._chunk_age:
                values["obs_to_chunk_p50"] = f"{np.median(self._chunk_age) * 1e3:.1f} ms"
                values["obs_to_chunk_p90"] = f"{np.quantile(self._chunk_age, 0.9) * 1e3:.1f} ms"
            if self._frame_age:  # obs_to_chunk = frame age at the start + latency (inference) + transport
                values["frame_age_at_start_p50"] = f"{np.median(self._frame_age) * 1e3:.1f} ms"
            wait, err = self.last_wait, self.last_error
        level = (
            DiagnosticStatus.ERROR
            if err and self.counts["model_errors"] and not self.counts["chunks"]
            else (DiagnosticStatus.WARN if err or wait else DiagnosticStatus.OK)
        )
        if err:
            values["last_error"] = err
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [diagnostic_status(f"{NODE_NAME}: inference", level, wait or err or "ok", values)]
        self.diag_pub.publish(arr)

    def destroy_node(self) -> None:
        self._worker.shutdown(wait=True, cancel_futures=True)
        self._feedback_reader.destroy()
        super().destroy_node()


def main(argv: list[str] | None = None) -> None:
    run_node(PolicyNode, argv)


if __name__ == "__main__":
    main()

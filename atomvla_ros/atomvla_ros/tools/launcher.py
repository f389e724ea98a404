"""`atomvla run sim`: the whole stack as supervised processes, loopback-only, then a summary.

    shim (sim_robot_node) -> camera_node -> policy_node -> subtask_monitor_node -> streamer_node
    (+ recorder_node with --record DIR)

Every node runs as `python -m atomvla_ros.<node>` with its YAML defaults and the overrides below;
the supervisor (atomvla_core.runtime.supervisor) stops the whole group when one node exits or on
Ctrl-C. This process also runs a small observer node: it publishes the task's instruction (from
/sim/task_info) on /atomvla/instruction, starts/stops the recorder, and collects what the summary
prints (task success, subtask sequence, chunk latency, control-loop statistics, the MCAP path).
With --record, the head camera's contact sheet PNG (and an mp4 when PyAV is installed) is written
next to the MCAP from the recording (atomvla_core.data.episode_video).
"""

from __future__ import annotations

import json
import os
import re
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from atomvla_core.runtime.supervisor import ProcessSpec, Supervisor


@dataclass(frozen=True)
class SimRunConfig:
    checkpoint: str
    task: str = "cube_to_bowl"
    seed: int = 0
    perturbation: str = "none"
    instruction: str | None = None  # the user's own words instead of the task's (None: the layout's)
    duration: float = 60.0  # s wall clock; the run also ends `linger` s after task success
    record: str | None = None  # directory for the episode MCAP
    device: str = "cpu"
    real_time_factor: float = 1.0
    # Every node on the shim's /clock (use_sim_time): a machine too slow for real time slows the
    # world instead of the stack's clock running ahead of the physics. False: wall clock.
    sim_time: bool = True
    image_size: tuple[int, int] | None = None  # (H, W) for camera_node; default: the checkpoint's
    # (W, H) the shim renders every camera at: the policy sees image_size anyway, and on a CPU
    # smaller renders keep the three cameras at their rate (complete, synchronisable sets)
    sim_camera_size: tuple[int, int] = (320, 180)
    # Render the cameras the policy does not read? None: only when recording (the MCAP then has
    # every view); otherwise they are switched off (rate 0), which frees the CPU for the policy.
    render_unused_cameras: bool | None = None
    log_dir: str | None = None
    linger: float = 2.0
    quiet: bool = True  # children's output only to log_dir (when set), not the terminal
    extra_params: dict[str, dict[str, object]] = field(default_factory=dict)  # node -> {param: value}


def _checkpoint_inputs(checkpoint: str) -> tuple[tuple[int, int], list[str]]:
    """(H, W) and the cameras the checkpoint's policy reads."""
    from atomvla_core.model.checkpoint import read_checkpoint_config

    cfg, _ = read_checkpoint_config(checkpoint)
    h, w = cfg.backbone.image_size
    return (int(h), int(w)), list(cfg.backbone.cameras)


def _args(module: str, params: dict[str, object]) -> list[str]:
    argv = [sys.executable, "-m", f"atomvla_ros.{module}", "--ros-args"]
    for k, v in params.items():
        if isinstance(v, (list, tuple)):
            v = "[" + ",".join(str(x) for x in v) + "]"
        argv += ["-p", f"{k}:={v}"]
    argv += ["--log-level", "warn"]
    return argv


def build_specs(cfg: SimRunConfig) -> list[ProcessSpec]:
    size, cameras = _checkpoint_inputs(cfg.checkpoint)
    h, w = cfg.image_size or size
    render_all = bool(cfg.record) if cfg.render_unused_cameras is None else cfg.render_unused_cameras
    off = {
        f"cameras.{c}.rate_hz": 0.0
        for c in ("head", "wrist_left", "wrist_right")
        if c not in cameras and not render_all
    }
    nodes: list[tuple[str, dict[str, object]]] = [
        (
            "sim_robot_node",
            {
                "task": cfg.task,
                "seed": cfg.seed,
                "perturbation": cfg.perturbation,
                "real_time_factor": cfg.real_time_factor,
                "publish_clock": cfg.sim_time,
                **{
                    f"cameras.{c}.{k}": v
                    for c in ("head", "wrist_left", "wrist_right")
                    for k, v in zip(("width", "height"), cfg.sim_camera_size, strict=True)
                },
                **off,
            },
        ),
        # only the cameras the policy reads: a set is complete (and a chunk can start) without
        # waiting for views the model ignores
        ("camera_node", {"width": w, "height": h, "cameras": cameras}),
        ("policy_node", {"checkpoint": cfg.checkpoint, "device": cfg.device, "cameras": cameras}),
        ("subtask_monitor_node", {"checkpoint": cfg.checkpoint}),  # its trained plans (known_plans.py)
        ("streamer_node", {}),
    ]
    if cfg.record:
        # + the subtask, so the contact sheet can label each frame with it
        nodes.append(
            (
                "recorder_node",
                {
                    "out_dir": cfg.record,
                    "source": "atomvla run sim",
                    "extra_topics": ["/atomvla/subtask=std_msgs/msg/String"],
                },
            )
        )
    specs = []
    for name, params in nodes:
        params = {**params, **cfg.extra_params.get(name, {})}
        if cfg.sim_time:
            params["use_sim_time"] = True
        specs.append(ProcessSpec(name, _args(name, params)))
    return specs


@dataclass
class RunSummary:
    reason: str = ""
    instruction: str = ""
    success: bool = False
    success_time: float | None = None
    subtasks: list[tuple[float, str]] = field(default_factory=list)
    diagnostics: dict[str, dict[str, str]] = field(default_factory=dict)  # status name -> key/values
    recording: str | None = None
    media: dict[str, str] = field(default_factory=dict)  # contact_sheet / video -> path, or media_error
    exit_codes: dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0

    def lines(self) -> list[str]:
        out = [
            # run times are wall seconds since launch; the contact sheet's are the recording's stamps
            # (sim time when the nodes run on the shim's /clock, slower at --real-time-factor < 1)
            f"run ended: {self.reason} after {self.wall_s:.1f} s (wall clock)",
            f"instruction: {self.instruction!r}",
            f"task success: {'YES' if self.success else 'no'}"
            + (f" (at {self.success_time:.1f} s wall)" if self.success_time else ""),
        ]
        out.append(
            "subtask sequence (s wall): " + (" -> ".join(f"{s!r} @ {t:.1f}s" for t, s in self.subtasks) or "none")
        )
        for name, vals in sorted(self.diagnostics.items()):
            keep = {
                k: v
                for k, v in vals.items()
                if any(
                    w in k
                    for w in (
                        "latency",
                        "chunks",
                        "starv",
                        "model_errors",
                        "state",
                        "period",
                        "compute",
                        "rejected_total",
                        "watchdog",
                        "sets",
                        "dropped",
                        "obs_to_chunk",
                        "feedback_rate",
                        "fps",
                    )
                )
            }
            if keep:
                out.append(f"{name}: " + ", ".join(f"{k}={v}" for k, v in sorted(keep.items())))
        out.append(f"recorded MCAP: {self.recording or 'not recorded (use --record DIR)'}")
        for k, v in self.media.items():
            note = "  (frame times: the recording's stamps)" if k == "contact_sheet" else ""
            out.append(f"{k.replace('_', ' ')}: {v}{note}")
        bad = {n: c for n, c in self.exit_codes.items() if c not in (0, None)}
        if bad:
            out.append(f"node exit codes: {bad}")
        return out


def _episode_media(mcap: str) -> dict[str, str]:
    from atomvla_core.data.episode_video import EpisodeVideoError, write_episode_media

    try:
        return {k: str(v) for k, v in write_episode_media(mcap).items()}
    except (EpisodeVideoError, OSError, ValueError) as e:  # the run itself went fine: say what is missing
        return {"media_error": f"no contact sheet/video: {e}"}


def run_sim(cfg: SimRunConfig, out=sys.stdout, stop_when: Callable[[RunSummary], bool] | None = None) -> RunSummary:
    """Start the stack, wait for success/duration/Ctrl-C (or `stop_when(summary)`, checked as the
    diagnostics arrive: e.g. a benchmark that has its figures), shut down, return the summary."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Bool, String
    from std_srvs.srv import Trigger

    from atomvla_ros import topics

    if not Path(cfg.checkpoint).is_dir():
        raise FileNotFoundError(f"checkpoint directory {cfg.checkpoint!r} not found")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    specs = build_specs(cfg)
    devnull = open(os.devnull, "w")
    sup = Supervisor(specs, out=devnull if cfg.quiet else out, log_dir=cfg.log_dir)
    summary = RunSummary()
    t0 = time.monotonic()
    rclpy.init()
    node = rclpy.create_node("atomvla_run_observer")
    try:
        instr_pub = node.create_publisher(String, topics.INSTRUCTION, topics.LATCHED_QOS)

        def on_info(msg: String) -> None:
            try:
                info = json.loads(msg.data)
            except json.JSONDecodeError:
                return
            text = cfg.instruction or info.get("instruction", "")
            if text and text != summary.instruction:
                summary.instruction = text
                instr_pub.publish(String(data=text))

        def on_success(msg: Bool) -> None:
            if msg.data and not summary.success:
                summary.success, summary.success_time = True, time.monotonic() - t0

        def on_subtask(msg: String) -> None:
            if not summary.subtasks or summary.subtasks[-1][1] != msg.data:
                summary.subtasks.append((time.monotonic() - t0, msg.data))

        def on_diag(msg: DiagnosticArray) -> None:
            for st in msg.status:
                summary.diagnostics[st.name] = {kv.key: kv.value for kv in st.values}

        node.create_subscription(String, topics.SIM_TASK_INFO, on_info, topics.LATCHED_QOS)
        node.create_subscription(Bool, topics.SIM_TASK_SUCCESS, on_success, 10)
        node.create_subscription(String, topics.SUBTASK, on_subtask, topics.LATCHED_QOS)
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diag, topics.DIAGNOSTICS_QOS)
        sup.start()
        out.write(
            f"[run] started {', '.join(s.name for s in specs)} (ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')})\n"
        )

        recorder = None
        if cfg.record:
            recorder = {
                k: node.create_client(Trigger, f"/recorder_node/{k}") for k in ("start", "stop_success", "stop_failure")
            }

        def call(cli, timeout: float = 5.0) -> str:
            if not cli.wait_for_service(timeout_sec=timeout):
                return "service not available"
            fut = cli.call_async(Trigger.Request())
            t_end = time.monotonic() + timeout
            while not fut.done() and time.monotonic() < t_end:
                rclpy.spin_once(node, timeout_sec=0.05)
            return fut.result().message if fut.done() and fut.result() else "no answer"

        if recorder:
            out.write(f"[run] recorder: {call(recorder['start'], 20.0)}\n")

        def finished() -> bool:
            rclpy.spin_once(node, timeout_sec=0.05)
            return summary.success and time.monotonic() - t0 - (summary.success_time or 0) > cfg.linger

        last_print = 0.0

        def until() -> bool:
            nonlocal last_print
            if time.monotonic() - last_print > 5.0:
                last_print = time.monotonic()
                cur = summary.subtasks[-1][1] if summary.subtasks else "-"
                out.write(f"[run] t={time.monotonic() - t0:5.1f}s subtask={cur!r} success={summary.success}\n")
                out.flush()
            return finished() or (stop_when is not None and stop_when(summary))

        summary.reason = sup.wait(duration=cfg.duration, until=until, period=0.0)
        if recorder:
            msg = call(recorder["stop_success" if summary.success else "stop_failure"])
            summary.recording = msg
            found = re.search(r"(\S+\.mcap)", msg)
            if found and Path(found.group(1)).is_file():
                summary.media = _episode_media(found.group(1))
    finally:
        summary.exit_codes = sup.shutdown()
        summary.wall_s = time.monotonic() - t0
        node.destroy_node()
        rclpy.try_shutdown()
        devnull.close()
    return summary


# ---- `atomvla run robot`: the stack against the real R1 Lite (no shim), after a preflight
@dataclass(frozen=True)
class RobotRunConfig:
    checkpoint: str
    instruction: str
    shadow: bool = True  # commands under /atomvla/shadow/..., nothing on the vendor command topics
    duration: float | None = None  # s; None: until Ctrl-C
    device: str = "cpu"
    image_size: tuple[int, int] | None = None  # (H, W) for camera_node; default: the checkpoint's
    record: str | None = None
    log_dir: str | None = None
    quiet: bool = True
    extra_params: dict[str, dict[str, object]] = field(default_factory=dict)


def build_robot_specs(cfg: RobotRunConfig) -> list[ProcessSpec]:
    """camera_node, policy_node, subtask_monitor_node, streamer_node (shadow or live) (+ recorder)."""
    size, cameras = _checkpoint_inputs(cfg.checkpoint)
    h, w = cfg.image_size or size
    nodes: list[tuple[str, dict[str, object]]] = [
        ("camera_node", {"width": w, "height": h, "cameras": cameras}),
        ("policy_node", {"checkpoint": cfg.checkpoint, "device": cfg.device, "cameras": cameras}),
        ("subtask_monitor_node", {"checkpoint": cfg.checkpoint}),
        ("streamer_node", {"shadow": cfg.shadow}),
    ]
    if cfg.record:
        nodes.append(("recorder_node", {"out_dir": cfg.record, "source": "atomvla run robot"}))
    return [ProcessSpec(name, _args(name, {**params, **cfg.extra_params.get(name, {})})) for name, params in nodes]


def run_robot(cfg: RobotRunConfig, out=sys.stdout, until=None) -> RunSummary:
    """Start the nodes (the preflight ran before: see atomvla_ros.tools.preflight), publish the
    instruction, run until Ctrl-C / duration / `until()`, shut down, return the summary."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import String

    from atomvla_ros import topics

    if not Path(cfg.checkpoint).is_dir():
        raise FileNotFoundError(f"checkpoint directory {cfg.checkpoint!r} not found")
    specs = build_robot_specs(cfg)
    devnull = open(os.devnull, "w")
    sup = Supervisor(specs, out=devnull if cfg.quiet else out, log_dir=cfg.log_dir)
    summary = RunSummary(instruction=cfg.instruction)
    t0 = time.monotonic()
    rclpy.init()
    node = rclpy.create_node("atomvla_robot_observer")
    try:
        node.create_publisher(String, topics.INSTRUCTION, topics.LATCHED_QOS).publish(String(data=cfg.instruction))

        def on_subtask(msg: String) -> None:
            if not summary.subtasks or summary.subtasks[-1][1] != msg.data:
                summary.subtasks.append((time.monotonic() - t0, msg.data))

        def on_diag(msg: DiagnosticArray) -> None:
            for st in msg.status:
                summary.diagnostics[st.name] = {kv.key: kv.value for kv in st.values}

        node.create_subscription(String, topics.SUBTASK, on_subtask, topics.LATCHED_QOS)
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diag, topics.DIAGNOSTICS_QOS)
        sup.start()
        mode = "SHADOW (commands on /atomvla/shadow/..., the robot does not move)" if cfg.shadow else "LIVE"
        out.write(f"[robot] {mode}: started {', '.join(s.name for s in specs)}\n")
        out.flush()

        def done() -> bool:
            rclpy.spin_once(node, timeout_sec=0.05)
            return bool(until and until())

        summary.reason = sup.wait(duration=cfg.duration, until=done, period=0.0)
    finally:
        summary.exit_codes = sup.shutdown()
        summary.wall_s = time.monotonic() - t0
        node.destroy_node()
        rclpy.try_shutdown()
        devnull.close()
    return summary

"""`atomvla eval ros`: closed-loop episodes over the real node graph, started once and reset
between episodes (node start-up with model warm-up is the slow part).

    shim (sim_robot_node) -> camera_node -> policy_node -> subtask_monitor_node -> streamer_node

Between episodes, in this order (each step waits for its service's answer):
  1. streamer_node ~/enable false   no more commands; answers the episode's final streamer status
  2. sim_robot_node parameters task/seed/perturbation, then /sim/reset  (new layout, home pose;
     the shim holds that pose until the first command)
  3. policy_node ~/reset            drop an in-flight chunk, forget frames/state/instruction
  4. streamer_node ~/enable true    fresh streamer, seeded by feedback received after the call
  5. subtask_monitor_node ~/reset   back to the plan's first subtask (republished)
  6. the instruction (from the shim's task_info) on /atomvla/instruction
The episode's messages are told from the previous one's by the shim's episode counter
(/sim/episode_state, /sim/task_info), the streamer's activation counter (/diagnostics) and
header stamps later than the reset. Bookkeeping, metrics and report: atomvla_core.eval.ros_eval.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

from atomvla_core.eval.errors import EvalInputError
from atomvla_core.eval.ros_eval import (
    RosEpisodeLog,
    RosEpisodeResult,
    RosEvalConfig,
    RosEvalResult,
    config_dict,
    make_result,
)
from atomvla_core.runtime.supervisor import Supervisor

from .launcher import SimRunConfig, build_specs

STARTUP_TIMEOUT_S = 180.0  # model load + warm-up on a busy 2-core machine
SERVICE_TIMEOUT_S = 15.0


class GraphError(RuntimeError):
    """The node graph did not come up or a node died: says which and where its log is."""


def run_eval_ros(
    cfg: RosEvalConfig,
    checkpoint: str,
    *,
    device: str = "cpu",
    log_dir: str | None = None,
    progress: bool = True,
    out=sys.stdout,
    on_episode: Callable[[RosEpisodeResult], None] | None = None,
) -> RosEvalResult:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseArray
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import CompressedImage, JointState
    from std_msgs.msg import String
    from std_srvs.srv import SetBool, Trigger
    from trajectory_msgs.msg import JointTrajectory

    from atomvla_core.robot import SIDES, arm_slice, gripper_index

    from atomvla_ros import topics
    from atomvla_ros.conversions import stamp_to_sec
    from atomvla_ros.latest_reader import LatestReader

    if not Path(checkpoint).is_dir():
        raise EvalInputError(f"--checkpoint {checkpoint}: directory not found")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    runs = cfg.runs()
    first_p, first_s = runs[0]
    specs = build_specs(
        SimRunConfig(
            checkpoint=checkpoint,
            task=cfg.task,
            seed=first_s,
            perturbation=first_p,
            device=device,
            real_time_factor=cfg.real_time_factor,
            sim_time=cfg.sim_time,
            sim_camera_size=tuple(cfg.camera_size),
            log_dir=log_dir,
        )
    )
    devnull = open(os.devnull, "w")
    sup = Supervisor(specs, out=devnull, log_dir=log_dir)
    where = f" (logs: {log_dir})" if log_dir else " (pass --log-dir to keep the nodes' logs)"

    rclpy.init()
    # on the nodes' clock (sim time by default): stamps, ages and the reset instant compare
    node = rclpy.create_node(
        "atomvla_eval_ros_observer", parameter_overrides=[Parameter("use_sim_time", value=cfg.sim_time)]
    )
    now_ros = lambda: node.get_clock().now().nanoseconds * 1e-9  # noqa: E731  (the nodes' clock: stamps compare)
    st: dict = {"log": None, "episode": -1, "activation": -1, "t0": float("inf"), "info": {}, "streamer_diag": False}
    fb, cmd = np.full(14, np.nan), np.full(14, np.nan)
    episodes: list[RosEpisodeResult] = []
    t_start = time.monotonic()
    bar = None
    try:
        instr_pub = node.create_publisher(String, topics.INSTRUCTION, topics.LATCHED_QOS)

        def fresh(stamp) -> bool:
            return stamp_to_sec(stamp) > st["t0"]

        def on_info(msg: String) -> None:
            try:
                info = json.loads(msg.data)
            except json.JSONDecodeError:
                return
            st["info"][int(info.get("episode", 0))] = info

        def on_state(msg: String) -> None:
            log = st["log"]
            try:
                s = json.loads(msg.data)
            except json.JSONDecodeError:
                return
            if log is not None and s.get("episode") == st["episode"]:
                log.on_state(float(s["sim_time"]), bool(s["success"]))

        def _joint_slice(into: np.ndarray, record: str):
            """A callback that copies one arm's/gripper's JointState into `into[idx]` and logs the whole vector."""

            def on_msg(idx, msg: JointState) -> None:
                log = st["log"]
                if log is None or not fresh(msg.header.stamp) or len(msg.position) < idx.stop - idx.start:
                    return
                into[idx] = msg.position[: idx.stop - idx.start]
                getattr(log, record)(into)

            return on_msg

        on_feedback = _joint_slice(fb, "on_feedback")
        on_command = _joint_slice(cmd, "on_command")

        def on_chunk(msg: JointTrajectory) -> None:
            log = st["log"]
            if log is not None and fresh(msg.header.stamp):
                log.on_chunk(now_ros() - stamp_to_sec(msg.header.stamp))

        def on_subtask(msg: String) -> None:
            if st["log"] is not None:
                st["log"].on_subtask(msg.data)

        def on_head(msg: CompressedImage) -> None:
            if st["log"] is not None and fresh(msg.header.stamp):
                st["log"].final_jpeg = bytes(msg.data)

        def on_poses(msg: PoseArray) -> None:
            log = st["log"]
            if log is None or not fresh(msg.header.stamp):
                return
            names = st["info"].get(st["episode"], {}).get("objects", [])
            if len(names) == len(msg.poses):
                log.on_object_poses(
                    {
                        n: np.array([p.position.x, p.position.y, p.position.z])
                        for n, p in zip(names, msg.poses, strict=True)
                    }
                )

        def on_diag(msg: DiagnosticArray) -> None:
            for s in msg.status:
                if s.name.startswith("policy_node"):
                    # its latency breakdown (frame age at start, inference, camera -> chunk), last seen
                    st["policy_diag"] = {kv.key: kv.value for kv in s.values if "latency" in kv.key or "_p" in kv.key}
                    if st["log"] is not None:
                        st["policy_status"] = s.message  # why it is not inferring, when it is not
                if not s.name.startswith("streamer_node"):
                    continue
                vals = {kv.key: kv.value for kv in s.values}
                st["streamer_diag"] = True
                if st["log"] is not None and vals.get("activation") == str(st["activation"]):
                    st["log"].on_streamer_state(vals.get("state", ""))

        node.create_subscription(String, topics.SIM_TASK_INFO, on_info, topics.LATCHED_QOS)
        node.create_subscription(String, topics.SIM_EPISODE_STATE, on_state, topics.RELIABLE_QOS)
        node.create_subscription(String, topics.SUBTASK, on_subtask, topics.LATCHED_QOS)
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diag, topics.DIAGNOSTICS_QOS)
        node.create_subscription(PoseArray, topics.SIM_OBJECT_POSES, on_poses, topics.RELIABLE_QOS)
        node.create_subscription(JointTrajectory, topics.ACTION_CHUNK, on_chunk, topics.RELIABLE_QOS)
        node.create_subscription(CompressedImage, topics.CAMERA_TOPICS["head"], on_head, topics.VENDOR_QOS)
        # feedback (400 Hz) and commands (100 Hz) are taken at 100 Hz, newest sample only: the
        # observer must not take CPU from the graph it measures (atomvla_ros.latest_reader)
        reader = LatestReader(node)
        joint_topics = []
        for s in SIDES:
            a, g = arm_slice(s), slice(gripper_index(s), gripper_index(s) + 1)
            joint_topics += [
                (topics.feedback_arm(s), a, on_feedback),
                (topics.feedback_gripper(s), g, on_feedback),
                (topics.command_arm(s), a, on_command),
                (topics.command_gripper(s), g, on_command),
            ]
        for topic, _, _ in joint_topics:
            reader.subscribe(topic, JointState, topic, topics.VENDOR_QOS)

        def take_joints() -> None:
            for topic, idx, handler in joint_topics:
                if (m := reader.take(topic)) is not None:
                    handler(idx, m)

        node.create_timer(0.01, take_joints)

        cli_params = node.create_client(SetParameters, "/sim_robot_node/set_parameters")
        cli_sim = node.create_client(Trigger, "/sim/reset")
        cli_policy = node.create_client(Trigger, "/policy_node/reset")
        cli_stream = node.create_client(SetBool, "/streamer_node/enable")
        cli_monitor = node.create_client(Trigger, "/subtask_monitor_node/reset")

        def check_alive() -> None:
            dead = sup.poll()
            if dead:
                raise GraphError(f"{dead} exited with code {sup.procs[dead].returncode}{where}")

        def spin_until(cond: Callable[[], bool], timeout: float) -> bool:
            t_end = time.monotonic() + timeout
            while time.monotonic() < t_end:
                rclpy.spin_once(node, timeout_sec=0.02)
                if cond():
                    return True
                check_alive()
            return cond()

        def call(cli, req, what: str, timeout: float = SERVICE_TIMEOUT_S):
            if not spin_until(cli.service_is_ready, timeout):
                raise GraphError(f"service {cli.srv_name} ({what}) not available after {timeout:g} s{where}")
            fut = cli.call_async(req)
            if not spin_until(fut.done, timeout) or fut.result() is None:
                raise GraphError(f"service {cli.srv_name} ({what}) did not answer within {timeout:g} s{where}")
            return fut.result()

        sup.start()
        out.write(
            f"[eval ros] started {', '.join(s.name for s in specs)} (ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}); "
            "waiting for the policy's warm-up\n"
        )
        out.flush()
        # policy_node creates its services after loading + warming up the model: ready means ready
        for cli in (cli_policy, cli_params, cli_sim, cli_stream, cli_monitor):
            if not spin_until(cli.service_is_ready, STARTUP_TIMEOUT_S):
                raise GraphError(f"{cli.srv_name} not up after {STARTUP_TIMEOUT_S:g} s{where}")
        startup_s = time.monotonic() - t_start
        out.write(
            f"[eval ros] graph up in {startup_s:.1f} s; {len(runs)} episode(s) of at most {cfg.max_duration_s:g} s sim time\n"
        )
        out.flush()

        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(runs), desc=f"eval ros {cfg.task}", unit="episode", file=out)
        for pert, seed in runs:
            t_reset = time.monotonic()
            # 1. stop commanding the robot (the previous episode is over)
            call(cli_stream, SetBool.Request(data=False), "disable the streamer")
            # 2. new layout in the shim
            req = SetParameters.Request(
                parameters=[
                    Parameter(n, value=v).to_parameter_msg()
                    for n, v in (("task", cfg.task), ("seed", int(seed)), ("perturbation", pert))
                ]
            )
            res = call(cli_params, req, "set task/seed/perturbation")
            bad = [r.reason for r in res.results if not r.successful]
            if bad:
                raise EvalInputError(
                    f"sim_robot_node refused task={cfg.task!r} seed={seed} perturbation={pert!r}: {'; '.join(bad)}"
                )
            res = call(cli_sim, Trigger.Request(), "reset the sim")
            if not res.success:
                raise GraphError(f"/sim/reset failed: {res.message}{where}")
            answer = json.loads(res.message)
            ep = int(answer["episode"])
            if not spin_until(lambda ep=ep: ep in st["info"], SERVICE_TIMEOUT_S):
                raise GraphError(f"no /sim/task_info for episode {ep} after the reset{where}")
            info = st["info"][ep]
            # 3. policy forgets the old episode; 4. fresh streamer from the new pose
            # Messages stamped after the shim's reset are this episode's. Not this node's clock
            # alone: under load its /clock lags the shim's, and feedback of the old pose then looks new.
            st["t0"] = max(now_ros(), float(answer.get("reset_stamp", 0.0)))
            call(cli_policy, Trigger.Request(), "reset the policy")
            fb[:], cmd[:] = np.nan, np.nan
            en = json.loads(call(cli_stream, SetBool.Request(data=True), "enable the streamer").message)
            st["activation"], st["episode"] = int(en["activation"]), ep
            log = RosEpisodeLog(
                pert,
                seed,
                info.get("instruction", ""),
                ep,
                info.get("layout", {}),
                cfg.max_duration_s,
                cfg.stall_timeout_s,
            )
            st["log"], st["policy_status"] = log, ""
            # 5. subtask plan from the start (no plan yet before the first instruction: fine)
            call(cli_monitor, Trigger.Request(), "reset the subtask monitor")
            # 6. go
            instr_pub.publish(String(data=log.instruction))
            reset_s = time.monotonic() - t_reset
            last_note = [time.monotonic()]

            # this episode's values bound now (B023); spin_until below is the only caller, in this iteration
            def episode_over(last_note=last_note, pert=pert, seed=seed, log=log) -> bool:
                if bar is not None and time.monotonic() - last_note[0] > 5.0:  # a slow sim shows progress
                    last_note[0] = time.monotonic()
                    bar.set_postfix_str(
                        f"{pert} seed {seed}: sim {log.sim_time:.1f}/{cfg.max_duration_s:g} s, "
                        f"{len(log.chunk_times)} chunks"
                    )
                return log.end_reason() is not None

            spin_until(episode_over, float("inf"))
            reason = log.end_reason() or "timeout"
            final = json.loads(call(cli_stream, SetBool.Request(data=False), "disable the streamer").message)
            status = final.get("status")
            st["log"] = None
            notes = [] if status is not None else ["the streamer never started (no complete feedback)"]
            if not log.chunk_times:
                notes.append(f"no action chunk this episode; policy_node said: {st.get('policy_status') or 'nothing'}")
            rec = log.finish(reason, status, notes, reset_s=reset_s)
            episodes.append(rec)
            if on_episode is not None:
                on_episode(rec)
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(
                    f"{pert} seed {seed}: {'success' if rec.success else rec.end_reason}; "
                    f"{sum(e.success for e in episodes)}/{len(episodes)} ok"
                )
    finally:
        if bar is not None:
            bar.close()
        codes = sup.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        devnull.close()
    ros = {
        "ros_domain_id": os.environ.get("ROS_DOMAIN_ID", "0"),
        "startup_s": round(startup_s, 2),
        "wall_s": round(time.monotonic() - t_start, 2),
        "exit_codes": codes,
        "config": config_dict(cfg),
        "nodes": [s.name for s in specs],
        "policy_node_diagnostics": st.get("policy_diag", {}),
    }
    return make_result(cfg, episodes, checkpoint, ros)


def eval_ros_command(
    checkpoint: Path,
    out: Path,
    *,
    overwrite: bool = False,
    device: str = "cpu",
    log_dir: Path | None = None,
    progress: bool = True,
    **config,
) -> int:
    """`atomvla eval ros`: run, write metrics.json + index.html, print the summary table."""
    from rich.console import Console
    from rich.table import Table

    from atomvla_core.eval.report import prepare_report_dir
    from atomvla_core.eval.ros_eval import summary_rows, write_ros_report

    cfg = RosEvalConfig(**config)
    out = Path(out)
    prepare_report_dir(out, overwrite)
    logs = Path(log_dir) if log_dir else out / "logs"
    con = Console()
    result = run_eval_ros(cfg, str(checkpoint), device=device, log_dir=str(logs), progress=progress)
    index = write_ros_report(result, out)
    t = Table(
        title=f"eval ros: {cfg.task}, {len(result.episodes)} episode(s), graph up in {result.ros['startup_s']:.0f} s"
    )
    for c in (
        "perturbation",
        "seed",
        "outcome",
        "sim time",
        "wall",
        "chunks seen",
        "accepted",
        "rejected",
        "arm motion",
        "final subtask",
    ):
        t.add_column(c)
    for e in result.episodes:
        t.add_row(
            e.perturbation,
            str(e.seed),
            "success" if e.success else e.end_reason,
            f"{e.duration_s:.1f} s",
            f"{e.wall_s:.1f} s",
            str(e.inferences),
            str(e.chunks_accepted),
            str(sum(e.rejections.values())),
            f"{e.max_arm_motion_rad:.3f} rad",
            e.final_subtask or "-",
        )
    con.print(t)
    for line in summary_rows(result):
        con.print(line)
    con.print(f"report: {index}\nnode logs: {logs}")
    bad = {n: c for n, c in result.ros["exit_codes"].items() if c not in (0, None, -2)}
    if bad:
        con.print(f"[yellow]node exit codes at shutdown: {bad}[/yellow]")
    return 0

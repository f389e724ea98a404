"""`atomvla eval ros`, the ROS-free half: per-episode bookkeeping and the metrics/report.

The closed loop runs over the real node graph (atomvla_ros.tools.eval_ros starts it once and resets it
between episodes); this module turns what an observer saw into the same records, metrics.json
(format "atomvla-eval-sim/1", plus "runner": "ros") and index.html as `atomvla eval sim`, so
tools read both. Episode i uses seed `seed + i` under every perturbation, as eval sim does.

An episode ends at the first ground-truth state with success (the shim's SimRobot verdict), when
sim time reaches `max_duration_s`, when the streamer latches (e-stop, tracking fault), or when the
sim stops advancing for `stall_timeout_s` of wall time (a stuck graph is reported, not waited on).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import EvalInputError
from .sim_eval import SimEpisodeResult, SimEvalConfig, SimEvalResult, object_outcome

RUNNER = "ros"
LATCHED = ("estopped", "tracking_fault")


@dataclass(frozen=True)
class RosEvalConfig:
    task: str = "cube_to_bowl"
    episodes: int = 10  # per perturbation
    perturbations: tuple[str, ...] = ("none",)
    seed: int = 1000
    max_duration_s: float | None = None  # sim seconds per episode; None: the task's own (as eval sim)
    real_time_factor: float = 1.0
    sim_time: bool = True  # every node on the shim's /clock (see atomvla_ros.tools.launcher.SimRunConfig)
    stall_timeout_s: float = 60.0  # wall seconds without sim progress -> "stalled" (a starved shim is slow, not dead)
    policy_rate_hz: float = 15.0  # policy_node's default (report only)
    control_period_s: float = 0.01  # streamer_node's default (report only)
    camera_size: tuple[int, int] = (320, 180)  # (W, H) the shim renders (run sim's choice: CPU-friendly)

    def __post_init__(self) -> None:
        # the same checks (and messages) as eval sim, and its default episode length
        object.__setattr__(self, "max_duration_s", self.sim_config().max_duration_s)
        if not self.real_time_factor > 0:
            raise EvalInputError(f"--real-time-factor {self.real_time_factor}: must be > 0")

    def sim_config(self) -> SimEvalConfig:
        """The eval sim config describing the same experiment (what the report reads)."""
        return SimEvalConfig(
            task=self.task,
            episodes=self.episodes,
            perturbations=self.perturbations,
            seed=self.seed,
            max_duration_s=self.max_duration_s,
            policy_rate_hz=self.policy_rate_hz,
            control_period_s=self.control_period_s,
            camera_size=tuple(self.camera_size),
            warmup=False,
        )

    def runs(self) -> list[tuple[str, int]]:
        return [(p, self.seed + i) for p in self.perturbations for i in range(self.episodes)]


@dataclass
class RosEpisodeResult(SimEpisodeResult):
    episode_index: int = 0  # the shim's reset counter for this episode
    layout: dict = field(default_factory=dict)  # the shim's initial layout (task_info), to check resets
    max_arm_motion_rad: float = 0.0  # largest |q - q_start| of any arm joint: did the robot move
    reset_s: float = 0.0  # wall time of the reset between episodes
    start_position: list = field(default_factory=list)  # first feedback of the episode (14-D): the reset pose

    def to_dict(self) -> dict:
        d = super().to_dict()
        d.update(
            {
                "episode_index": self.episode_index,
                "layout": self.layout,
                "max_arm_motion_rad": self.max_arm_motion_rad,
                "reset_s": self.reset_s,
                "start_position": self.start_position,
            }
        )
        return d


class RosEpisodeLog:
    """What the observer saw during one episode; times are sim seconds from the shim's state topic.
    Feed it from ROS callbacks, ask `end_reason()` each spin, then `finish()`."""

    ARM = np.r_[0:6, 7:13]

    def __init__(
        self,
        perturbation: str,
        seed: int,
        instruction: str,
        episode_index: int,
        layout: dict,
        max_duration_s: float,
        stall_timeout_s: float,
        wall_clock=time.monotonic,
    ) -> None:
        self.perturbation, self.seed, self.instruction = perturbation, seed, instruction
        self.episode_index, self.layout = episode_index, layout
        self.max_duration_s, self.stall_timeout_s, self.clock = max_duration_s, stall_timeout_s, wall_clock
        self.wall0 = wall_clock()
        self.sim_time = 0.0
        self._last_progress = self.wall0
        self.success, self.time_to_success = False, None
        self.streamer_state = ""
        self.feedback: np.ndarray | None = None
        self.command: np.ndarray | None = None
        self._q0: np.ndarray | None = None
        self.max_motion = 0.0
        self.chunk_times: list[float] = []
        self.latencies: list[float] = []
        self.subtask = ""
        self.subtask_events: list[dict] = []
        self.tt: list[float] = []
        self.tc: list[np.ndarray] = []
        self.tm: list[np.ndarray] = []
        self.final_jpeg: bytes | None = None
        self._poses0: dict[str, np.ndarray] = {}  # ground truth (/sim/object_poses): first and latest
        self._poses: dict[str, np.ndarray] = {}

    # ---- inputs
    def on_object_poses(self, poses: dict[str, np.ndarray]) -> None:
        """Object name -> [x, y, z, ...] from the shim's ground truth (names from task_info)."""
        if not self._poses0:
            self._poses0 = {k: np.asarray(v, dtype=float) for k, v in poses.items()}
        self._poses = {k: np.asarray(v, dtype=float) for k, v in poses.items()}

    def on_state(self, sim_time: float, success: bool) -> None:
        if sim_time > self.sim_time:
            self._last_progress = self.clock()
        self.sim_time = max(self.sim_time, float(sim_time))
        if success and not self.success:
            self.success, self.time_to_success = True, float(sim_time)
        if self.feedback is not None and self.command is not None:
            self.tt.append(self.sim_time)
            self.tc.append(self.command.copy())
            self.tm.append(self.feedback.copy())

    def on_feedback(self, q: np.ndarray) -> None:
        if not np.all(np.isfinite(q)):
            return
        self.feedback = np.array(q, dtype=float)
        if self._q0 is None:
            self._q0 = self.feedback.copy()
        self.max_motion = max(self.max_motion, float(np.max(np.abs(self.feedback[self.ARM] - self._q0[self.ARM]))))

    def on_command(self, q: np.ndarray) -> None:
        if np.all(np.isfinite(q)):
            self.command = np.array(q, dtype=float)

    def on_chunk(self, obs_to_arrival_s: float) -> None:
        self.chunk_times.append(self.sim_time)
        self.latencies.append(max(0.0, float(obs_to_arrival_s)))

    def on_subtask(self, text: str) -> None:
        if text != self.subtask:
            self.subtask_events.append({"time_s": self.sim_time, "from": self.subtask, "to": text, "reason": "monitor"})
            self.subtask = text

    def on_streamer_state(self, state: str) -> None:
        self.streamer_state = state

    # ---- decisions
    def end_reason(self) -> str | None:
        if self.success:
            return "success"
        if self.streamer_state in LATCHED:
            return self.streamer_state
        if self.sim_time >= self.max_duration_s:
            return "timeout"
        if self.clock() - self._last_progress > self.stall_timeout_s:
            return "stalled"
        return None

    def finish(
        self, end_reason: str, streamer: dict | None, notes: list[str] | None = None, reset_s: float = 0.0
    ) -> RosEpisodeResult:
        """The record; `streamer` is the streamer's final status (ChunkStreamerStatus.as_dict)."""
        streamer = dict(streamer or {})
        rejections = {k.split(".", 1)[1]: int(v) for k, v in streamer.items() if k.startswith("rejected.") and int(v)}
        notes = list(notes or [])
        if end_reason in LATCHED:
            notes.append(f"streamer latched ({end_reason}) at {self.sim_time:.2f} s: episode ended")
        if end_reason == "stalled":
            notes.append(
                f"sim time stopped advancing at {self.sim_time:.2f} s for {self.stall_timeout_s:g} s of wall time"
            )
        if rejections:
            notes.append(f"{sum(rejections.values())} chunk(s) rejected by the safety envelope")
        task = str(self.layout.get("task", ""))
        to_target, height = object_outcome(task, self._poses, self._poses0) if task and self._poses else (None, None)
        return RosEpisodeResult(
            perturbation=self.perturbation,
            seed=self.seed,
            instruction=self.instruction,
            success=self.success,
            time_to_success_s=self.time_to_success,
            duration_s=self.sim_time,
            end_reason=end_reason,
            inferences=len(self.chunk_times),
            chunks_accepted=int(streamer.get("accepted", 0)),
            rejections=rejections,
            last_rejection="",
            streamer=streamer,
            latencies_s=self.latencies,
            subtask_events=self.subtask_events,
            final_subtask=self.subtask,
            trace_times_s=np.asarray(self.tt),
            trace_command=np.asarray(self.tc).reshape(-1, 14),
            trace_measured=np.asarray(self.tm).reshape(-1, 14),
            chunk_times_s=self.chunk_times,
            final_image=_decode_thumbnail(self.final_jpeg),
            notes=notes,
            wall_s=self.clock() - self.wall0,
            episode_index=self.episode_index,
            layout=self.layout,
            max_arm_motion_rad=self.max_motion,
            reset_s=reset_s,
            start_position=[] if self._q0 is None else [round(float(x), 6) for x in self._q0],
            object_to_target_m=to_target,
            object_height_m=height,
        )


def _decode_thumbnail(jpeg: bytes | None) -> np.ndarray | None:
    if not jpeg:
        return None
    import simplejpeg

    try:
        return simplejpeg.decode_jpeg(jpeg, colorspace="RGB")
    except ValueError:
        return None


@dataclass
class RosEvalResult(SimEvalResult):
    """SimEvalResult (so write_sim_report and readers of metrics.json take it as it is) + the ROS run's facts."""

    ros: dict = field(default_factory=dict)  # ROS_DOMAIN_ID, start-up time, node exit codes, ...

    def metrics(self) -> dict:
        doc = super().metrics()
        doc["runner"] = RUNNER
        doc["ros"] = self.ros
        # inferences/latency here are chunks seen on /atomvla/action_chunk and observation->arrival time
        doc["overall"]["latency_kind"] = "observation stamp to chunk arrival at the observer"
        return doc


def make_result(cfg: RosEvalConfig, episodes: list[RosEpisodeResult], checkpoint: str, ros: dict) -> RosEvalResult:
    return RosEvalResult(cfg.sim_config(), episodes, checkpoint, ros=ros)


def write_ros_report(result: RosEvalResult, out: str | Path) -> Path:
    from .report import write_sim_report

    index = write_sim_report(result, out)
    # the page is eval sim's; say which runner produced it
    page = index.read_text()
    page = page.replace(
        "<h1>Closed-loop evaluation in simulation</h1>",
        "<h1>Closed-loop evaluation over the ROS graph (MuJoCo shim)</h1>"
        "<div class='meta'>runner <code>ros</code>: shim, camera_node, policy_node, subtask_monitor_node and "
        "streamer_node as separate processes over DDS on loopback, wall-clock paced; latency = observation "
        "stamp to chunk arrival.</div>",
        1,
    )
    index.write_text(page)
    return index


def summary_rows(result: SimEvalResult) -> list[str]:
    rows = []
    for r in result.per_perturbation():
        rows.append(
            f"{r['perturbation']:>12}: {r['successes']}/{r['episodes']} = {100 * r['rate']:.1f} % "
            f"(95 % Wilson {100 * r['ci95'][0]:.1f}-{100 * r['ci95'][1]:.1f} %)"
        )
    return rows


def config_dict(cfg: RosEvalConfig) -> dict:
    return dataclasses.asdict(cfg)

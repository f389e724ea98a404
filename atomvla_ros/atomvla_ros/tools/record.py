"""`atomvla record`: the operator's console for teleop demonstrations.

Attaches to a running recorder_node (its ~/start, ~/stop_success, ~/stop_failure, ~/discard
Trigger services) or starts one as a subprocess, publishes the instruction on
/atomvla/instruction (latched), and reads single keys:

    s  start an episode        space / enter  stop: success        f  stop: failure
    d  discard the episode     q  quit (while recording: asks first; q again saves it as a failure)

A live line shows the state, elapsed time, per-topic rates and drops from the recorder's
/diagnostics. Without a terminal (stdin is a pipe) the same keys are read from stdin, so the
console can be scripted: `printf 's' ; sleep 10 ; printf ' q'`.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from std_msgs.msg import String
from std_srvs.srv import Trigger

from atomvla_core.runtime.supervisor import die_with_parent

from atomvla_ros import topics

SHORT = {
    "/hdas/camera_head/left_raw/image_raw_color/compressed": "head",
    "/hdas/camera_wrist_left/color/image_raw/compressed": "wrist_l",
    "/hdas/camera_wrist_right/color/image_raw/compressed": "wrist_r",
    "/hdas/feedback_arm_left": "arm_l",
    "/hdas/feedback_arm_right": "arm_r",
    "/hdas/feedback_gripper_left": "grip_l",
    "/hdas/feedback_gripper_right": "grip_r",
    "/motion_target/target_joint_state_arm_left": "cmd_arm_l",
    "/motion_target/target_joint_state_arm_right": "cmd_arm_r",
    "/motion_target/target_position_gripper_left": "cmd_grip_l",
    "/motion_target/target_position_gripper_right": "cmd_grip_r",
}
KEYS_HELP = "[s] start  [space/enter] stop: success  [f] stop: failure  [d] discard  [q] quit"


class RecorderClient(Node):
    """Service clients + /diagnostics listener for one recorder node."""

    def __init__(self, node_name: str) -> None:
        super().__init__(f"atomvla_record_cli_{os.getpid()}")
        self.target = node_name.strip("/")
        base = f"/{self.target}"
        self.clients_ = {
            k: self.create_client(Trigger, f"{base}/{k}") for k in ("start", "stop_success", "stop_failure", "discard")
        }
        self.status: dict[str, str] = {}
        self.status_level = 0
        self.status_message = ""
        self.status_time = 0.0
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag, topics.DIAGNOSTICS_QOS)
        self.instruction_pub = self.create_publisher(String, topics.INSTRUCTION, topics.LATCHED_QOS)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.hardware_id.strip("/") == self.target or st.name == f"{self.target}: recorder":
                self.status = {kv.key: kv.value for kv in st.values}
                self.status_level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
                self.status_message = st.message
                self.status_time = time.monotonic()

    def available(self, timeout_s: float) -> bool:
        """All four services answer (each client was created at construction: a client made just
        before its first call can lose the reply while DDS still matches it)."""
        end = time.monotonic() + timeout_s
        for c in self.clients_.values():
            if not c.wait_for_service(timeout_sec=max(0.01, end - time.monotonic())):
                return False
        return True

    def call(self, name: str, timeout_s: float = 35.0) -> tuple[bool, str]:
        fut = self.clients_[name].call_async(Trigger.Request())
        done = threading.Event()
        fut.add_done_callback(lambda _f: done.set())
        if not done.wait(timeout_s):
            return False, f"{name}: no answer from /{self.target} within {timeout_s:.0f} s"
        res = fut.result()
        return bool(res.success), str(res.message)

    def set_metadata(self, instruction: str, notes: str, operator: str, timeout_s: float = 5.0) -> bool:
        client = AsyncParameterClient(self, self.target)
        if not client.wait_for_services(timeout_sec=timeout_s):
            return False
        fut = client.set_parameters(
            [
                Parameter("instruction", value=instruction),
                Parameter("operator_notes", value=notes),
                Parameter("operator", value=operator),
            ]
        )
        done = threading.Event()
        fut.add_done_callback(lambda _f: done.set())
        return done.wait(timeout_s) and all(r.successful for r in fut.result().results)


@contextmanager
def _keys():
    """Yields a function returning the next key (or None after ~0.1 s); raw terminal if a TTY."""
    fd = sys.stdin.fileno()
    if sys.stdin.isatty():
        import termios
        import tty

        old = termios.tcgetattr(fd)
        tty.setcbreak(fd)
        try:
            yield lambda: _read_key(fd)
        finally:
            termios.tcsetattr(fd, termios.TCSADRAIN, old)
    else:
        yield lambda: _read_key(fd)


def _read_key(fd: int) -> str | None:
    r, _, _ = select.select([fd], [], [], 0.1)
    if not r:
        return None
    ch = os.read(fd, 1)
    if not ch:
        return "q"  # stdin closed: behave like quit
    return ch.decode(errors="replace")


def _status_line(client: RecorderClient, spawned: bool):
    from rich.text import Text

    st = client.status
    line = Text()
    if not st or time.monotonic() - client.status_time > 3.0:
        line.append("waiting for the recorder's /diagnostics ...", style="yellow")
    else:
        state = st.get("state", "?")
        style = {"recording": "bold red", "idle": "green", "error": "bold white on red"}.get(state, "")
        line.append("● REC " if state == "recording" else f"{state.upper()} ", style=style)
        if state == "recording":
            line.append(f"{Path(st.get('file', '')).name}  {float(st.get('elapsed_s', 0)):6.1f} s  ")
        rates = []
        for key, value in st.items():
            if key.startswith("rate_hz "):
                topic = key.removeprefix("rate_hz ")
                if topic == topics.INSTRUCTION:
                    continue
                rates.append(f"{SHORT.get(topic, topic)} {float(value):.0f}")
        line.append(" | ".join(rates) + "  ")
        drops = int(st.get("drops", "0") or 0)
        line.append(f"drops {drops}", style="bold red" if drops else "dim")
        line.append(f"  saved {st.get('episodes_saved', '0')}")
        if client.status_level >= 1:
            line.append(f"  {client.status_message}", style="yellow" if client.status_level == 1 else "red")
    line.append("\n" + KEYS_HELP + ("  (recorder started by this console)" if spawned else ""), style="dim")
    return line


def _spawn_recorder(
    out: Path, instruction: str, notes: str, operator: str, node_name: str
) -> tuple[subprocess.Popen, Path]:
    import yaml

    out.mkdir(parents=True, exist_ok=True)
    log = out / f"{node_name}.log"
    # A params file, not -p: free text (empty, with ':' or quotes) survives YAML quoting intact.
    params = out / f"{node_name}.params.yaml"
    values = {"out_dir": str(out.resolve()), "instruction": instruction, "operator_notes": notes, "operator": operator}
    params.write_text(yaml.safe_dump({node_name: {"ros__parameters": values}}))
    cmd = [
        sys.executable,
        "-m",
        "atomvla_ros.recorder_node",
        "--ros-args",
        "-r",
        f"__node:={node_name}",
        "--params-file",
        str(params),
    ]
    with open(log, "ab") as f:
        proc = subprocess.Popen(
            cmd,
            stdout=f,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            preexec_fn=die_with_parent,  # the recorder saves an open episode (as unknown) if the console dies
        )
    return proc, log


def attach_or_start_recorder(
    client: RecorderClient,
    console,
    out: Path,
    instruction: str,
    notes: str = "",
    operator: str = "",
    attach_wait_s: float = 3.0,
    start: bool = True,
) -> subprocess.Popen | None:
    """Attach to the running recorder of client.target (setting its instruction/notes), or start one
    writing to `out` (returns its process; None when attached). Used by `atomvla record` and
    `atomvla teleop --record`. Discovery on loopback takes well under a second: attach_wait_s
    before starting a second recorder under the same name."""
    if client.available(attach_wait_s):
        console.print(f"attached to the running /{client.target} (episodes go to its out_dir, not necessarily {out})")
        if not client.set_metadata(instruction, notes, operator):
            console.print("[yellow]could not set the recorder's instruction/notes parameters; it uses its own[/]")
        return None
    if not start:
        raise RuntimeError(
            f"no recorder node /{client.target} is running (its {'/' + client.target}/start service is absent)"
        )
    proc, log = _spawn_recorder(out, instruction, notes, operator, client.target)
    deadline = time.monotonic() + 20.0
    while not client.available(0.5):
        if proc.poll() is not None or time.monotonic() > deadline:
            tail = log.read_text(errors="replace")[-2000:] if log.exists() else ""
            raise RuntimeError(f"the recorder did not come up (see {log}):\n{tail}")
    console.print(f"started /{client.target} (log: {log}); episodes go to {out}")
    return proc


def record_command(
    out: Path,
    instruction: str,
    notes: str = "",
    operator: str = "",
    node_name: str = "recorder_node",
    attach_only: bool = False,
    publish_instruction: bool = True,
) -> int:
    """Run the operator console; returns the process exit code."""
    from rich.console import Console
    from rich.live import Live

    if not instruction.strip():
        raise ValueError("--instruction must not be empty: it is the task every episode is labelled with")
    console = Console()
    rclpy.init(args=None)
    client = RecorderClient(node_name)
    executor = SingleThreadedExecutor()
    executor.add_node(client)

    def _spin() -> None:
        try:
            executor.spin()
        except ExternalShutdownException:
            pass

    spin = threading.Thread(target=_spin, daemon=True)
    spin.start()
    proc = None
    try:
        # Discovery on loopback takes well under a second; wait longer before starting a second
        # recorder under the same name, and longer still when told to attach.
        proc = attach_or_start_recorder(
            client,
            console,
            out,
            instruction,
            notes,
            operator,
            attach_wait_s=10.0 if attach_only else 3.0,
            start=not attach_only,
        )
        time.sleep(0.5)  # let the reply channels of the services match before the first call
        if publish_instruction:
            client.instruction_pub.publish(String(data=instruction))
        console.print(f"instruction: [bold]{instruction}[/]")
        recording = False
        quit_armed = 0.0
        with (
            _keys() as next_key,
            Live(
                _status_line(client, proc is not None), console=console, refresh_per_second=4, transient=False
            ) as live,
        ):
            while True:
                key = next_key()
                live.update(_status_line(client, proc is not None))
                if key is None:
                    continue
                action = {
                    "s": "start",
                    " ": "stop_success",
                    "\n": "stop_success",
                    "\r": "stop_success",
                    "f": "stop_failure",
                    "d": "discard",
                    "q": "quit",
                }.get(key.lower())
                if action is None:
                    continue
                if action == "quit":
                    if recording and time.monotonic() - quit_armed > 3.0:
                        quit_armed = time.monotonic()
                        console.print(
                            "[yellow]an episode is recording: stop it (space / f) or discard it (d) first; q again saves it as a failure and quits[/]"
                        )
                        continue
                    if recording:
                        ok, msg = client.call("stop_failure")
                        console.print(msg, highlight=False)
                    break
                ok, msg = client.call(action)
                console.print(("[green]" if ok else "[yellow]") + msg + "[/]", highlight=False)
                if ok:
                    recording = action == "start"
        return 0
    finally:
        if proc is not None and proc.poll() is None:
            proc.send_signal(signal.SIGINT)  # the recorder saves an open episode as "unknown"
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
        if rclpy.ok():
            rclpy.shutdown()  # wakes the spinning executor
        spin.join(timeout=5)
        executor.shutdown(timeout_sec=1.0)
        client.destroy_node()

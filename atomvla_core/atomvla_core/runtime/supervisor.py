"""Start a group of processes, watch them, and shut them all down cleanly.

Used by `atomvla run sim` for the ROS nodes. Policy: every process is required; when one exits
on its own (crash or not) the whole group is stopped, because a stack missing e.g. its streamer
must not keep a robot running. Shutdown sends SIGINT (rclpy's clean path), then SIGTERM, then
SIGKILL, each after a grace period. Output of every child is prefixed with its name.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import IO, Callable


def _prctl() -> Callable[..., int] | None:
    """libc's prctl, resolved here in the parent: between fork and exec of a threaded parent (rclpy,
    DDS) the child may only make plain calls, not import or dlopen."""
    if not sys.platform.startswith("linux"):
        return None
    import ctypes

    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None


_PRCTL = _prctl()
_PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """preexec_fn for a child that must not outlive the process starting it: on Linux it gets
    SIGINT (rclpy's clean path) when the parent dies, however it dies (a closed SSH session or
    tmux pane, SIGKILL); elsewhere a no-op."""
    if _PRCTL is not None:
        _PRCTL(_PR_SET_PDEATHSIG, int(signal.SIGINT))


@dataclass(frozen=True)
class ProcessSpec:
    name: str
    argv: list[str]
    env: dict[str, str] = field(default_factory=dict)  # added to the parent's environment
    required: bool = True  # when it exits, stop the group
    ready_after: float = 0.0  # seconds to wait after starting it before the next one


@dataclass
class Supervisor:
    specs: list[ProcessSpec]
    grace_s: float = 5.0
    out: IO[str] = field(default_factory=lambda: sys.stdout)
    log_dir: str | None = None  # also tee every child's output to <log_dir>/<name>.log

    def __post_init__(self) -> None:
        names = [s.name for s in self.specs]
        if len(set(names)) != len(names):
            raise ValueError(f"process names must be unique: {names}")
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.exit_reason: str | None = None
        self._threads: list[threading.Thread] = []
        self._lock = threading.Lock()

    def _pump(self, name: str, stream: IO[bytes]) -> None:
        log = open(os.path.join(self.log_dir, f"{name}.log"), "ab") if self.log_dir else None
        try:
            for line in iter(stream.readline, b""):
                if log:
                    log.write(line)
                    log.flush()
                with self._lock:
                    self.out.write(f"[{name}] {line.decode(errors='replace')}")
                    self.out.flush()
        finally:
            if log:
                log.close()

    def start(self) -> None:
        if self.log_dir:
            os.makedirs(self.log_dir, exist_ok=True)
        for spec in self.specs:
            env = {**os.environ, **spec.env}
            p = subprocess.Popen(
                spec.argv,
                env=env,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,  # our Ctrl-C is forwarded by us, once
            )
            self.procs[spec.name] = p
            t = threading.Thread(target=self._pump, args=(spec.name, p.stdout), daemon=True)
            t.start()
            self._threads.append(t)
            if spec.ready_after:
                time.sleep(spec.ready_after)

    def poll(self) -> str | None:
        """Name of a required process that has exited, if any."""
        for spec in self.specs:
            p = self.procs.get(spec.name)
            if p is not None and spec.required and p.poll() is not None:
                return spec.name
        return None

    def wait(self, duration: float | None = None, until: Callable[[], bool] | None = None, period: float = 0.1) -> str:
        """Block until `duration` elapses, `until()` is true, a required process exits, or Ctrl-C.
        Returns why it stopped; the caller then calls shutdown()."""
        t_end = None if duration is None else time.monotonic() + duration
        try:
            while True:
                dead = self.poll()
                if dead:
                    self.exit_reason = f"{dead} exited with code {self.procs[dead].returncode}"
                    break
                if until is not None and until():
                    self.exit_reason = "done"
                    break
                if t_end is not None and time.monotonic() >= t_end:
                    self.exit_reason = "duration reached"
                    break
                time.sleep(period)
        except KeyboardInterrupt:
            self.exit_reason = "interrupted (Ctrl-C)"
        return self.exit_reason

    def shutdown(self) -> dict[str, int]:
        """Stop every child (reverse start order); returns their exit codes."""
        order = list(reversed(list(self.procs.items())))
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            alive = [(n, p) for n, p in order if p.poll() is None]
            if not alive:
                break
            for _, p in alive:
                try:
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + self.grace_s
            while time.monotonic() < deadline and any(p.poll() is None for _, p in alive):
                time.sleep(0.05)
        for t in self._threads:
            t.join(timeout=1.0)
        return {n: p.returncode for n, p in self.procs.items()}

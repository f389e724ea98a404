"""Shared fixtures for tests that run real rclpy nodes on loopback (own ROS_DOMAIN_ID: conftest)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from typing import Callable, Iterator

import pytest


@pytest.fixture
def ros_node() -> Iterator:
    """An rclpy context + one test node; spin it with `spin_until`."""
    import rclpy

    rclpy.init()
    node = rclpy.create_node(f"test_{os.getpid()}_{time.monotonic_ns() % 100000}")
    yield node
    node.destroy_node()
    rclpy.shutdown()


@pytest.fixture
def spin_until() -> Callable[..., bool]:
    """spin_until(node, cond, timeout) -> bool: spin `node` until cond() is true or time runs out."""
    return _spin_until


def _spin_until(node, cond: Callable[[], bool], timeout: float, period: float = 0.02) -> bool:
    import rclpy

    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        rclpy.spin_once(node, timeout_sec=period)
        if cond():
            return True
    return cond()


@pytest.fixture
def start_node(tmp_path) -> Iterator[Callable[..., subprocess.Popen]]:
    """start_node("camera_node", width=64) -> Popen of `python -m atomvla_ros.camera_node`;
    stopped with SIGINT (then SIGKILL) at teardown; its output is in tmp_path/<node>.log."""
    procs: list[tuple[subprocess.Popen, object]] = []

    def _start(module: str, **params: object) -> subprocess.Popen:
        # -P: the repo root (cwd of pytest) never goes on sys.path ahead of the installed packages
        args = [sys.executable, "-P", "-m", f"atomvla_ros.{module}"]
        if params:
            args.append("--ros-args")
            for k, v in params.items():
                args += ["-p", f"{k}:={v}"]
        log = open(tmp_path / f"{module}.log", "wb")
        p = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, cwd=str(tmp_path))
        procs.append((p, log))
        return p

    yield _start
    for p, log in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        log.close()

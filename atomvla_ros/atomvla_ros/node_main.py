"""The one way a node's main() runs: init, build, spin, and a quiet, clean exit on Ctrl-C/SIGTERM."""

from __future__ import annotations

import sys
import time
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.node import Node


def run_node(factory: Callable[[], Node], argv: list[str] | None = None, threads: int = 1) -> None:
    """Spin the node made by `factory` until shutdown. A node frees what it owns (threads, files)
    in its destroy_node().

    Use the default single-threaded executor: with this rclpy (Jazzy, PyPI) the
    MultiThreadedExecutor collapses under the vendor's feedback rate (measured: streamer_node
    with 4 feedback topics at 200 Hz ran its 100 Hz control timer at 4 Hz, against 100.0 Hz with
    p99 period 10.2 ms single-threaded). Work that takes long belongs in a thread of the node's
    own (policy_node's inference worker, the shim's physics thread), not in a callback."""
    rclpy.init(args=argv if argv is not None else sys.argv)
    node = None
    try:
        node = factory()
        executor = MultiThreadedExecutor(num_threads=threads) if threads > 1 else SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if not _shutting_down():
            raise
        # A signal shut the context down while the executor was waiting (rclpy raises RCLError)
        # or inside a take (seen: RuntimeError "Unable to convert call argument" at SIGINT)
    finally:
        if node is not None:
            try:
                node.destroy_node()
            except Exception:  # the context may already be gone after a signal: nothing left to free
                pass
        rclpy.try_shutdown()


def _shutting_down(wait_s: float = 1.0) -> bool:
    """Is the context going down? rclpy's signal handler shuts it down a moment after the
    signal's interrupt may already have broken a call in the executor, so wait a little."""
    end = time.monotonic() + wait_s
    while rclpy.ok():
        if time.monotonic() > end:
            return False
        time.sleep(0.02)
    return True

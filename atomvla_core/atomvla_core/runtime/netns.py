"""Loopback-only isolation for commands that start ROS processes (scripts/ros_env.sh's
`loopback_only`, for a command started without it): as root, re-run in a private network
namespace that has only `lo`, so DDS cannot leave the host whatever ROS settings say.
ATOMVLA_NO_NETNS=1 skips it; ATOMVLA_IN_NETNS marks a process that is already inside one."""

from __future__ import annotations

import os
import shutil
import subprocess
from typing import Sequence

IN_NETNS = "ATOMVLA_IN_NETNS"


def loopback_reexec_argv(argv: Sequence[str]) -> list[str] | None:
    """The argv that runs `argv` in a fresh loopback-only namespace, or None where that is not
    wanted or not possible (not root, opted out, already inside one, no unshare/ip)."""
    if os.environ.get("ATOMVLA_NO_NETNS") or os.environ.get(IN_NETNS) or os.geteuid() != 0:
        return None
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return None
    if subprocess.run(["unshare", "-n", "true"], capture_output=True).returncode != 0:
        return None  # e.g. a container without CAP_SYS_ADMIN
    return ["unshare", "-n", "sh", "-c", 'ip link set lo up && exec "$@"', "sh", *argv]


def reexec_loopback_only(argv: Sequence[str]) -> None:
    """Replace this process by `argv` inside a loopback-only namespace when root; else return."""
    new = loopback_reexec_argv(argv)
    if new is None:
        return
    os.environ[IN_NETNS] = "1"
    os.execvp(new[0], new)

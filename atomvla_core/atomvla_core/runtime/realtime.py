"""Real-time scheduling for the control loop on the robot computer: SCHED_FIFO and CPU pinning.

A 100 Hz loop in a normal (CFS) process shares its cores with inference, camera decoding and
everything else; under load its period stretches (measured here during `make demo`: p99 49.7 ms,
max 86 ms on 2 shared cores). On the robot computer give the streamer a core of its own and a
real-time priority above the other nodes' (docker/README.md, "Real-time settings"). Refusals
(no CAP_SYS_NICE, RLIMIT_RTPRIO 0, a CPU outside the allowed set) are reported, not raised: the
loop then runs as a normal process and /diagnostics says so.
"""

from __future__ import annotations

import os
from collections.abc import Sequence


def parse_cpus(value: str | int | Sequence[int]) -> list[int]:
    """ "2,3", "2-3", [2, 3] or 3 (a dynamically typed ROS parameter) -> the CPU list; "" or "any"
    -> [] (no pinning); ValueError naming a bad item."""
    if isinstance(value, (list, tuple)):
        value = ",".join(str(v) for v in value)
    text = str(value)
    cpus: list[int] = []
    if text.strip().lower() == "any":
        return cpus
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        try:
            if "-" in item:
                a, b = (int(x) for x in item.split("-", 1))
                if b < a:
                    raise ValueError
                cpus.extend(range(a, b + 1))
            else:
                cpus.append(int(item))
        except ValueError:
            raise ValueError(f"cpu_affinity item {item!r}: expected a CPU number or a range like 2-3") from None
    if any(c < 0 for c in cpus):
        raise ValueError(f"cpu_affinity {text!r}: CPU numbers are >= 0")
    return sorted(set(cpus))


def apply_realtime(priority: int = 0, cpus: Sequence[int] = ()) -> list[tuple[bool, str]]:
    """SCHED_FIFO at `priority` (1-99; 0 leaves the policy alone) and affinity to `cpus` (empty:
    leave) for the calling process; returns (applied, what happened) per request."""
    if not 0 <= priority <= 99:
        raise ValueError(f"realtime_priority {priority}: must be 0 (off) or 1-99 (SCHED_FIFO)")
    out: list[tuple[bool, str]] = []
    if cpus:
        allowed = os.sched_getaffinity(0)
        bad = sorted(set(cpus) - allowed)
        if bad:
            why = f"CPU(s) {bad} not available (allowed: {sorted(allowed)})"
            out.append((False, f"cpu_affinity {list(cpus)} not applied: {why}"))
        else:
            os.sched_setaffinity(0, set(cpus))
            out.append((True, f"pinned to CPU(s) {sorted(cpus)}"))
    if priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            out.append((True, f"SCHED_FIFO priority {priority}"))
        except PermissionError:
            fix = "`ulimit -r`, /etc/security/limits.conf, or docker run --cap-add SYS_NICE --ulimit rtprio=99"
            out.append(
                (
                    False,
                    f"SCHED_FIFO priority {priority} refused (needs CAP_SYS_NICE or an rtprio limit >= {priority}: "
                    f"{fix}); running as a normal process",
                )
            )
    return out


def scheduling_summary() -> str:
    """The calling process's policy, priority and CPUs, e.g. "SCHED_FIFO 80 on CPUs [3]"."""
    names = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR"}
    pol = os.sched_getscheduler(0)
    prio = os.sched_getparam(0).sched_priority
    return f"{names.get(pol, str(pol))} {prio} on CPUs {sorted(os.sched_getaffinity(0))}"

"""Real-time scheduling requests (atomvla_core.runtime.realtime): parsing, validation, and what a
process gets, checked in a child process so the test runner's own scheduling is never changed."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from atomvla_core.runtime.realtime import apply_realtime, parse_cpus


def test_cpu_lists_parse_numbers_and_ranges_and_name_a_bad_item():
    assert parse_cpus("") == [] and parse_cpus("any") == [] and parse_cpus(" 3, 1-2 ,2") == [1, 2, 3]
    assert parse_cpus(3) == [3] and parse_cpus([2, 1]) == [1, 2]  # what a dynamically typed parameter gives
    with pytest.raises(ValueError, match="'x'"):
        parse_cpus("1,x")
    with pytest.raises(ValueError, match="'3-1'"):
        parse_cpus("3-1")


def test_priority_out_of_range_is_refused_before_anything_changes():
    with pytest.raises(ValueError, match="realtime_priority 100"):
        apply_realtime(100)


def _child(code: str) -> str:
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return r.stdout


def test_a_child_gets_the_affinity_and_fifo_or_a_refusal_that_says_how_to_fix_it():
    cpu = min(os.sched_getaffinity(0))
    out = _child(
        "import os\n"
        "from atomvla_core.runtime.realtime import apply_realtime, scheduling_summary\n"
        f"lines = apply_realtime(10, [{cpu}])\n"
        "print('|'.join(t for _, t in lines)); print(lines[0][0]); print(scheduling_summary())\n"
    )
    lines, pinned_ok, summary = out.strip().splitlines()
    assert pinned_ok == "True"
    assert f"pinned to CPU(s) [{cpu}]" in lines and summary.endswith(f"on CPUs [{cpu}]")
    if "refused" in lines:  # an unprivileged container: the line names the fix
        assert "CAP_SYS_NICE" in lines and summary.startswith("SCHED_OTHER")
    else:
        assert "SCHED_FIFO priority 10" in lines and summary.startswith("SCHED_FIFO 10")


def test_a_cpu_outside_the_allowed_set_is_reported_not_applied():
    out = _child(
        "import os\nfrom atomvla_core.runtime.realtime import apply_realtime\n"
        "before = os.sched_getaffinity(0)\n"
        "ok, text = apply_realtime(0, [4096])[0]; print(text); print(not ok and os.sched_getaffinity(0) == before)\n"
    )
    line, unchanged = out.strip().splitlines()
    assert "not applied" in line and "4096" in line and unchanged == "True"

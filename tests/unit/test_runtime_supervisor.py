"""Supervisor with real child processes: group stops when one exits; Ctrl-C path is clean."""

from __future__ import annotations

import io
import sys
import time

from atomvla_core.runtime.supervisor import ProcessSpec, Supervisor

PY = sys.executable
SLEEPER = [
    PY,
    "-c",
    "import signal,time,sys\n"
    "def h(*a):\n print('clean exit', flush=True); sys.exit(0)\n"
    "signal.signal(signal.SIGINT, h)\nprint('up', flush=True)\nwhile True: time.sleep(0.05)",
]


def test_group_stops_when_a_required_process_exits(tmp_path):
    out = io.StringIO()
    sup = Supervisor(
        [ProcessSpec("a", SLEEPER), ProcessSpec("b", [PY, "-c", "print('bye'); raise SystemExit(3)"])],
        out=out,
        grace_s=2.0,
        log_dir=str(tmp_path),
    )
    sup.start()
    reason = sup.wait(duration=10)
    codes = sup.shutdown()
    assert reason == "b exited with code 3"
    assert codes["b"] == 3 and codes["a"] == 0  # a got SIGINT and exited through its handler
    assert "[a] clean exit" in out.getvalue() and "[b] bye" in out.getvalue()
    assert "bye" in (tmp_path / "b.log").read_text()


def test_duration_and_escalation_to_sigkill():
    stubborn = [
        PY,
        "-c",
        "import signal,time\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\n"
        "signal.signal(signal.SIGTERM, signal.SIG_IGN)\nprint('up', flush=True)\ntime.sleep(60)",
    ]
    sup = Supervisor([ProcessSpec("s", stubborn)], out=io.StringIO(), grace_s=0.5)
    sup.start()
    time.sleep(0.5)
    assert sup.wait(duration=0.2) == "duration reached"
    t0 = time.monotonic()
    codes = sup.shutdown()
    assert codes["s"] == -9 and time.monotonic() - t0 < 5

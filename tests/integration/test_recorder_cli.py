"""`atomvla record` drives a recorder it starts itself, keys scripted through stdin."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from atomvla_core.data.mcap_reader import BagReader

pytestmark = [pytest.mark.ros, pytest.mark.slow]
HERE = Path(__file__).parent


def test_record_cli_start_stop_discard(tmp_path):
    pub = subprocess.Popen(
        [
            sys.executable,
            str(HERE / "data_publisher.py"),
            "--duration",
            "60",
            "--width",
            "160",
            "--height",
            "120",
            "--joint-hz",
            "200",
            "--camera-hz",
            "15",
            "--wait-subscribers",
            "0",
            "--instruction",
            "stack the red cup on the blue cup",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    out = tmp_path / "demos"
    cli = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "atomvla_core.cli",
            "record",
            "--out",
            str(out),
            "--instruction",
            "stack the red cup on the blue cup",
            "--notes",
            "first session",
            "--node-name",
            "recorder_cli_test",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:

        def send(keys: str, wait: float) -> None:
            cli.stdin.write(keys.encode())
            cli.stdin.flush()
            time.sleep(wait)

        deadline = time.monotonic() + 30
        while not (out / "recorder_cli_test.log").exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(4.0)  # recorder up and discovered
        send("s", 2.0)  # episode 1 ...
        send(" ", 1.0)  # ... success
        send("s", 1.5)  # episode 2 ...
        send("d", 1.0)  # ... discarded
        send("s", 1.5)  # episode 3 ...
        send("f", 1.0)  # ... failure
        send("q", 0.0)
        output, _ = cli.communicate(timeout=40)
    finally:
        for p in (cli, pub):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
    text = output.decode(errors="replace")
    assert cli.returncode == 0, text
    assert "discarded" in text and "saved" in text, text
    files = sorted(out.glob("*.mcap"))
    assert len(files) == 2, (files, text)
    outcomes = []
    for f in files:
        r = BagReader(f)
        meta = r.metadata("atomvla")
        assert meta["instruction"] == "stack the red cup on the blue cup" and meta["operator_notes"] == "first session"
        counts = {ch.topic: r.message_counts.get(cid, 0) for cid, ch in r.channels.items()}
        assert counts["/hdas/feedback_arm_left"] > 100 and counts["/atomvla/instruction"] == 1
        outcomes.append(meta["outcome"])
    assert outcomes == ["success", "failure"]


def test_record_cli_attaches_to_a_running_recorder(tmp_path):
    out = tmp_path / "episodes"
    rec = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "atomvla_ros.recorder_node",
            "--ros-args",
            "-r",
            "__node:=recorder_attach",
            "-p",
            f"out_dir:={out}",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        # no recorder under that name: a clear error, exit code 2
        r = subprocess.run(
            [
                sys.executable,
                "-m",
                "atomvla_core.cli",
                "record",
                "--out",
                str(tmp_path / "x"),
                "--instruction",
                "open the drawer",
                "--node-name",
                "nobody_here",
                "--attach-only",
            ],
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert r.returncode == 2 and "no recorder node /nobody_here is running" in r.stderr + r.stdout
        cli = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "atomvla_core.cli",
                "record",
                "--out",
                str(tmp_path / "unused"),
                "--instruction",
                "open the drawer",
                "--notes",
                "attached run",
                "--node-name",
                "recorder_attach",
                "--attach-only",
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
        )
        deadline = time.monotonic() + 30
        while "attached to the running" not in _peek(cli) and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(1.0)
        for keys, wait in (("s", 1.5), ("\n", 1.0), ("q", 0.0)):
            cli.stdin.write(keys.encode())
            cli.stdin.flush()
            time.sleep(wait)
        output, _ = cli.communicate(timeout=40)
        text = _seen.pop(cli.pid, "") + output.decode(errors="replace")
        assert cli.returncode == 0 and "attached to the running /recorder_attach" in text, text
    finally:
        if rec.poll() is None:
            rec.send_signal(signal.SIGINT)
            rec.wait(timeout=15)
    files = sorted(out.glob("*.mcap"))
    assert len(files) == 1
    meta = BagReader(files[0]).metadata("atomvla")
    # the console set the recorder's parameters before the episode
    assert (
        meta["instruction"] == "open the drawer"
        and meta["operator_notes"] == "attached run"
        and meta["outcome"] == "success"
    )


_seen: dict[int, str] = {}


def _peek(p: subprocess.Popen) -> str:
    """What the process printed so far (non-blocking read of its stdout pipe)."""
    import os
    import select

    fd = p.stdout.fileno()
    while select.select([fd], [], [], 0)[0]:
        chunk = os.read(fd, 4096)
        if not chunk:
            break
        _seen[p.pid] = _seen.get(p.pid, "") + chunk.decode(errors="replace")
    return _seen.get(p.pid, "")

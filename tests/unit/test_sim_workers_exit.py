"""eval sim --workers: a worker leaves when its parent is killed (no orphan evaluating for nobody)."""

import os
import signal
import subprocess
import sys
import textwrap
import time

PARENT = textwrap.dedent(
    """
    import multiprocessing as mp, sys, threading
    from concurrent.futures import ProcessPoolExecutor
    from atomvla_core.eval.sim_workers import _exit_with_parent

    def work(path, parent):
        import os
        _exit_with_parent(parent, period_s=0.1)
        open(path, "w").write(str(os.getpid()))
        threading.Event().wait()  # an episode that would outlive the parent: never returns

    if __name__ == "__main__":
        import os
        with ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as pool:
            pool.submit(work, sys.argv[1], os.getpid())
            threading.Event().wait()  # killed by the test
    """
)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:  # a zombie waits for init to reap it: gone for our purpose
        return f.read().split(") ")[1][0] != "Z"


def test_a_worker_exits_when_its_parent_is_killed(tmp_path):
    script = tmp_path / "parent.py"
    script.write_text(PARENT)
    pid_file = tmp_path / "worker.pid"
    parent = subprocess.Popen([sys.executable, str(script), str(pid_file)])
    try:
        end = time.monotonic() + 60
        while not (pid_file.is_file() and pid_file.read_text()) and time.monotonic() < end:
            time.sleep(0.05)
        worker = int(pid_file.read_text())
        assert _alive(worker)
        parent.send_signal(signal.SIGKILL)  # no shutdown of the pool
        parent.wait(timeout=10)
        end = time.monotonic() + 10
        while _alive(worker) and time.monotonic() < end:
            time.sleep(0.05)
        assert not _alive(worker), "the worker outlived its killed parent"
    finally:
        parent.kill()

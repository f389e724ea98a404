"""Test-wide settings: ROS stays on loopback in its own domain; MuJoCo renders headless.

Under pytest-xdist each worker gets a ROS domain of its own (the run's ROS_DOMAIN_ID + worker
index), so tests in different workers never see each other's nodes. Hypothesis has a `ci` profile
(derandomised: the same draws every run, as CI needs) and the default random one for local runs;
scripts/run_tests.sh selects `ci` when CI=1 or ATOMVLA_HYPOTHESIS_PROFILE=ci.
"""

from __future__ import annotations

import os
import random


def worker_domain(base: int, worker: str | None) -> int:
    """ROS_DOMAIN_ID of an xdist worker ('gw3' -> base + 3, wrapped into 1..100)."""
    if not worker:
        return base
    return (base - 1 + int(worker.removeprefix("gw"))) % 100 + 1


# Set before anything imports rclpy / mujoco.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randint(1, 100)))
os.environ["ROS_DOMAIN_ID"] = str(
    worker_domain(int(os.environ["ROS_DOMAIN_ID"]), os.environ.get("PYTEST_XDIST_WORKER"))
)
os.environ.setdefault("MUJOCO_GL", "egl")
# One intra-op thread per process (the subprocesses tests start inherit it): the models here are
# tiny, and with several test processes on 2 cores extra OpenMP threads only spin against each
# other (a 1 s test took 80 s that way). A test that measures threads sets its own.
os.environ.setdefault("OMP_NUM_THREADS", "1")
# Caches the code writes (SFT's frame cache) go to this run's own folder, not the user's ~/.cache.
if "ATOMVLA_CACHE" not in os.environ:
    import atexit
    import shutil
    import tempfile

    os.environ["ATOMVLA_CACHE"] = tempfile.mkdtemp(prefix="atomvla_test_cache_")
    # removed by the process that made it (xdist workers inherit the variable, not this hook)
    atexit.register(shutil.rmtree, os.environ["ATOMVLA_CACHE"], ignore_errors=True)
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")

import pytest  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402

settings.register_profile("ci", derandomize=True, print_blob=True, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("dev", print_blob=True)
settings.load_profile(os.environ.get("ATOMVLA_HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "dev"))


@pytest.fixture(autouse=True)
def _ros_tests_keep_their_cpu(request):
    """Under pytest-xdist on a small machine, a test that starts ROS nodes (marker `ros`: timed
    behaviour, real rates) runs at normal CPU priority, every other test at nice +10 while it
    runs (its subprocesses inherit it): the CPU-bound tests use the cores the ROS graphs leave idle
    instead of starving them. Root only (lowering is allowed to all, raising back only to root)."""
    if not os.environ.get("PYTEST_XDIST_WORKER") or os.geteuid() != 0 or request.node.get_closest_marker("ros"):
        yield
        return
    old = os.getpriority(os.PRIO_PROCESS, 0)
    os.setpriority(os.PRIO_PROCESS, 0, min(old + 10, 19))
    try:
        yield
    finally:
        os.setpriority(os.PRIO_PROCESS, 0, old)

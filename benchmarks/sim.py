"""MuJoCo shim benchmark: physics steps/s, render fps per camera and resolution (shadows off / on),
JPEG encode time, and the feedback/camera rates the ROS shim node achieves.

    .venv/bin/python benchmarks/sim.py [--quick] [--no-node]

--quick: a smoke run (one repeat of 2 frames per figure, the node for 2 s).
Prints medians; ratios are against a baseline measured in the same run (raw mj_step for the
SimRobot step, shadows off for shadows on, the configured rate for the node). Does not assert.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import simplejpeg  # noqa: E402

from atomvla_core.sim import CameraConfig, RenderConfig, SceneRenderer, SimConfig, SimRobot  # noqa: E402

RESOLUTIONS = ((224, 224), (640, 360), (1280, 720))


def _median_rate(fn, n_inner: int, repeats: int) -> float:
    rates = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        rates.append(n_inner / (time.perf_counter() - t))
    return statistics.median(rates)


def bench_physics(sim: SimRobot, repeats: int) -> None:
    m, d = sim.model, sim.data
    raw = _median_rate(lambda: [mujoco.mj_step(m, d) for _ in range(500)], 500, repeats)
    ours = _median_rate(lambda: sim.advance(500), 500, repeats)
    print(f"physics  raw mj_step          {raw:10.0f} steps/s  ({raw * m.opt.timestep:5.1f}x real time)")
    print(
        f"physics  SimRobot.advance     {ours:10.0f} steps/s  ({ours * m.opt.timestep:5.1f}x real time, {ours / raw:.2f} of raw)"
    )
    obs_rate = _median_rate(lambda: [sim.observe(render=False) for _ in range(100)], 100, repeats)
    print(f"physics  observe (no images)  {obs_rate:10.0f} /s")


def bench_render(sim: SimRobot, frames: int, repeats: int, resolutions=RESOLUTIONS) -> None:
    print(f"render   fps per camera, median of {repeats} runs; shadows on and 4x MSAA (head) use fewer frames")
    print(
        f"         {'size':>10} {'camera':>12} {'plain':>8} {'shadows':>8} {'ratio':>6} {'msaa':>7} {'ratio':>6} {'jpeg ms':>8}"
    )
    qpos = sim.qpos()
    for w, h in resolutions:
        cams = {c: CameraConfig(w, h) for c in ("head", "wrist_left", "wrist_right")}
        fps = {}
        for variant, kw, n in (
            ("plain", {}, frames),
            ("shadows", {"shadows": True}, max(2, frames // 3)),
            ("msaa", {"antialias": True}, max(2, frames // 3)),
        ):
            r = SceneRenderer(sim.model, RenderConfig(cameras=cams, **kw))
            for c in cams if variant != "msaa" else ("head",):
                r.render(qpos, [c])  # warm-up (context, textures)
                fps[(c, variant)] = _median_rate(
                    lambda c=c, r=r, n=n: [r.render(qpos, [c]) for _ in range(n)], n, repeats
                )
            if variant == "plain":
                img = r.render(qpos, ["head"])["head"]
            r.close()
        jpeg_ms = 1000 / _median_rate(
            lambda img=img: [simplejpeg.encode_jpeg(img, quality=85, colorspace="RGB") for _ in range(frames)],
            frames,
            repeats,
        )
        for c in cams:
            off, on = fps[(c, "plain")], fps[(c, "shadows")]
            msaa = fps.get((c, "msaa"))
            extra = f"{msaa:7.1f} {msaa / off:6.2f} {jpeg_ms:8.2f}" if msaa else f"{'':7} {'':6} {'':8}"
            print(f"         {f'{w}x{h}':>10} {c:>12} {off:8.1f} {on:8.1f} {on / off:6.2f} {extra}")


def bench_node(seconds: float) -> None:
    import threading

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node
    from sensor_msgs.msg import CompressedImage, JointState

    from atomvla_ros import topics
    from atomvla_ros.params import load_defaults

    cfg = load_defaults("sim_robot_node")
    log = tempfile.NamedTemporaryFile("w+", suffix=".log", delete=False)
    proc = subprocess.Popen(
        [sys.executable, "-P", "-m", "atomvla_ros.sim_robot_node"],
        stdout=log,
        stderr=subprocess.STDOUT,
        cwd=tempfile.gettempdir(),
    )
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = Node("sim_bench_probe", context=ctx)
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    stamps: dict[str, list[float]] = {}
    diag: dict[str, str] = {}

    # best effort like the vendor QoS, but a deeper reader queue: a busy Python probe should not
    # count its own drops against the node
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    probe_qos = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=200)

    def sub(typ, topic, key):
        node.create_subscription(
            typ, topic, lambda m, k=key: stamps.setdefault(k, []).append(time.monotonic()), probe_qos
        )

    sub(JointState, topics.feedback_arm("left"), "feedback_arm_left")
    for c, t in topics.CAMERA_TOPICS.items():
        sub(CompressedImage, t, c)
    node.create_subscription(
        DiagnosticArray,
        topics.DIAGNOSTICS,
        lambda m: diag.update({kv.key: kv.value for st in m.status for kv in st.values}),
        topics.DIAGNOSTICS_QOS,
    )
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            ex.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    try:
        end = time.monotonic() + 30
        while time.monotonic() < end and "feedback_arm_left" not in stamps:
            time.sleep(0.05)
        if "feedback_arm_left" not in stamps:
            log.seek(0)
            print(f"node     did not start within 30 s:\n{log.read()}")
            return
        time.sleep(1.0)  # let the first frames and diagnostics settle
        t0 = time.monotonic()
        time.sleep(seconds)
        snapshot = {k: np.asarray(v) for k, v in stamps.items()}
        print(
            f"node     defaults, {seconds:.0f} s: received by a probe (median of 1 s windows) / self-reported on /diagnostics"
        )
        for k in ("feedback_arm_left", *topics.CAMERA_TOPICS):
            ts = snapshot.get(k, np.zeros(0))
            wins = [int(((ts >= t0 + i) & (ts < t0 + i + 1)).sum()) for i in range(int(seconds))]
            med = statistics.median(wins) if wins else 0.0
            if k.startswith("feedback"):
                want, own, size = float(cfg["feedback_rate_hz"]), diag.get("feedback_rate_hz", "?"), ""
            else:
                want, own = float(cfg[f"cameras.{k}.rate_hz"]), diag.get(f"camera_{k}_fps", "?")
                size = f" {cfg[f'cameras.{k}.width']}x{cfg[f'cameras.{k}.height']}"
            print(
                f"         {k + size:>30} received {med:6.1f} Hz  node {own:>6} Hz  (configured {want:g} Hz, ratio {med / want:.2f})"
            )
        print(
            f"         physics overruns {diag.get('physics_overruns', '?')}, dropped steps {diag.get('physics_dropped_steps', '?')}, "
            f"camera frames dropped {[diag.get(f'camera_{c}_dropped', '?') for c in topics.CAMERA_TOPICS]}"
        )
    finally:
        stop.set()
        spinner.join(timeout=2)
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
        os.unlink(log.name)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smoke run: one repeat, 2 frames at 224x224, the node for 2 s")
    ap.add_argument("--no-node", action="store_true", help="skip the ROS node measurement")
    ap.add_argument("--node-seconds", type=float, default=None, help="node measurement (default 5 s, --quick 2 s)")
    a = ap.parse_args()
    repeats, frames = (1, 2) if a.quick else (3, 9)
    if a.node_seconds is None:
        a.node_seconds = 2.0 if a.quick else 5.0
    sim = SimRobot(SimConfig(render=RenderConfig(cameras={})))
    sim.reset("cube_to_bowl", seed=0, perturbation="distractor", render=False)
    print(
        f"MuJoCo {mujoco.__version__}, MUJOCO_GL={os.environ.get('MUJOCO_GL')}, scene: cube_to_bowl + distractors, "
        f"nbody={sim.model.nbody} ngeom={sim.model.ngeom} nu={sim.model.nu}"
    )
    bench_physics(sim, repeats)
    bench_render(sim, frames, repeats, RESOLUTIONS[:1] if a.quick else RESOLUTIONS)
    if not a.no_node:
        bench_node(a.node_seconds)


if __name__ == "__main__":
    main()

"""`atomvla bag play`: publish a recorded MCAP into the live ROS graph, like `ros2 bag play`.

    python -m atomvla_ros.tools.bag_player FILE.mcap [--rate R] [--topics T ...] [--loop] [--clock [--clock-hz HZ]]

Messages go out as the recorded serialized CDR (no deserialisation) at their recorded log-time
spacing / rate, each topic with the QoS its publishers offered when it was recorded
(`offered_qos_profiles`; reliability, durability and liveliness as recorded, history keep-last
>= 10 for volatile topics, as recorded for latched ones), else the topics.py profile for the
topic. --clock publishes rosgraph_msgs/Clock on /clock with the bag time, so nodes started with
use_sim_time:=true run on the recording's clock. The timing comes from
atomvla_core.eval.playback (ROS-free); this file only sleeps and publishes.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import itertools
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from atomvla_core.data.qos import QosProfile as CoreQos
from atomvla_core.eval.errors import EvalInputError
from atomvla_core.eval.playback import PlaybackConfig, PlaybackSchedule, with_clock

from atomvla_ros import topics

CLOCK_TOPIC = "/clock"
CLOCK_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=1)
_REL = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}
_DUR = {"volatile": DurabilityPolicy.VOLATILE, "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}
_LIVE = {"automatic": LivelinessPolicy.AUTOMATIC, "manual_by_topic": LivelinessPolicy.MANUAL_BY_TOPIC}


def default_qos(topic: str) -> QoSProfile:
    """The profile the stack's own publishers use for this topic (topics.py)."""
    if topic.startswith(("/hdas/", "/motion_target/")):
        return topics.VENDOR_QOS
    if topic in (topics.INSTRUCTION, topics.SUBTASK):
        return topics.LATCHED_QOS
    if topic == topics.DIAGNOSTICS:
        return topics.DIAGNOSTICS_QOS
    return QoSProfile(depth=10)


def replay_qos(topic: str, recorded: list[CoreQos]) -> QoSProfile:
    """The publisher QoS for replaying `topic` (see the module docstring)."""
    base = default_qos(topic)
    if not recorded:
        return base
    q = recorded[0]
    rel = _REL.get(q.reliability, base.reliability)
    dur = _DUR.get(q.durability, base.durability)
    if q.history == "keep_all":
        return QoSProfile(
            reliability=rel,
            durability=dur,
            history=HistoryPolicy.KEEP_ALL,
            depth=max(1, q.depth),
            liveliness=_LIVE.get(q.liveliness, LivelinessPolicy.AUTOMATIC),
        )
    # Latched topics keep their depth (it is what a late joiner gets); volatile ones get room for bursts.
    depth = max(1, q.depth) if dur == DurabilityPolicy.TRANSIENT_LOCAL else max(10, q.depth)
    return QoSProfile(
        reliability=rel,
        durability=dur,
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        liveliness=_LIVE.get(q.liveliness, LivelinessPolicy.AUTOMATIC),
    )


def message_class(type_name: str):
    """'sensor_msgs/msg/JointState' -> the rclpy message class (ImportError if not installed)."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3:
        raise ImportError(f"not a ROS 2 message type name: {type_name!r}")
    return getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2])


@dataclass
class PlaybackStats:
    published: Counter = field(default_factory=Counter)
    clock_ticks: int = 0
    lateness_s: list[float] = field(default_factory=list)
    skipped_topics: dict[str, str] = field(default_factory=dict)
    unmatched_topics: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    loops: int = 0

    def summary(self) -> str:
        n = sum(self.published.values())
        late = np.asarray(self.lateness_s) * 1e3
        s = f"published {n} message(s) on {len(self.published)} topic(s) in {self.wall_s:.2f} s"
        if late.size:
            s += f"; publish lateness p50 {np.median(late):.2f} ms, max {late.max():.2f} ms"
        if self.clock_ticks:
            s += f"; {self.clock_ticks} /clock ticks"
        return s


class BagPlayer:
    """Publishers for the bag's topics on `node`, and the timed publishing loop."""

    def __init__(self, node: Node, schedule: PlaybackSchedule, clock_hz: float | None = None) -> None:
        self.node, self.schedule, self.clock_hz = node, schedule, clock_hz
        self.stats = PlaybackStats()
        self.publishers = {}
        for topic, ch in schedule.channels.items():
            try:
                cls = message_class(ch.type_name)
            except (ImportError, AttributeError) as e:
                self.stats.skipped_topics[topic] = f"message type {ch.type_name} not installed ({e})"
                continue
            self.publishers[topic] = node.create_publisher(cls, topic, replay_qos(topic, ch.qos))
        if not self.publishers:
            raise EvalInputError(f"none of the bag's message types is installed: {self.stats.skipped_topics}")
        self.clock_pub = node.create_publisher(Clock, CLOCK_TOPIC, CLOCK_QOS) if clock_hz else None

    def wait_for_subscribers(self, timeout_s: float) -> list[str]:
        """Wait until every topic has a matched subscriber (or time runs out); topics without one."""
        end = time.monotonic() + timeout_s
        while True:
            missing = [t for t, p in self.publishers.items() if p.get_subscription_count() == 0]
            if self.clock_pub is not None and self.clock_pub.get_subscription_count() == 0:
                missing.append(CLOCK_TOPIC)
            if not missing or time.monotonic() >= end:
                self.stats.unmatched_topics = missing
                return missing
            time.sleep(0.02)

    def _publish_clock(self, elapsed_s: float) -> None:
        ns = self.schedule.bag_time_at(elapsed_s)
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(ns, 1_000_000_000)
        self.clock_pub.publish(msg)
        self.stats.clock_ticks += 1

    def play(self, progress: bool = False) -> PlaybackStats:
        # The first item is read before the clock starts (and before a progress bar opens): opening
        # the bag and decompressing its first chunk would otherwise make the first messages late.
        items = iter(with_clock(self.schedule, self.clock_hz))
        first = next(items, None)
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(
                total=round(self.schedule.duration_s, 1),
                desc=f"play {self.schedule.path.name}",
                unit="s bag",
                bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s {postfix}",
            )
        # a short lead so the first messages are not late from the first /clock publish either
        t0 = time.monotonic() + 0.05
        last_bar = t0
        try:
            if self.clock_pub is not None:
                self._publish_clock(0.0)
            for due, item in itertools.chain([first] if first is not None else [], items):
                wait = t0 + due - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                if item is None:
                    self._publish_clock(due)
                    continue
                pub = self.publishers.get(item.topic)
                if pub is None:
                    continue
                self.stats.lateness_s.append(max(0.0, time.monotonic() - (t0 + due)))
                pub.publish(item.data)
                self.stats.published[item.topic] += 1
                self.stats.loops = item.loop + 1
                if bar is not None and time.monotonic() - last_bar > 0.2:
                    last_bar = time.monotonic()
                    bar.n = round(min((item.log_time_ns - self.schedule.start_ns) / 1e9, self.schedule.duration_s), 1)
                    bar.set_postfix_str(f"loop {item.loop + 1}" if self.schedule.config.loop else "")
        finally:
            self.stats.wall_s = max(0.0, time.monotonic() - t0)
            if bar is not None:
                bar.n = bar.total if not self.schedule.config.loop else bar.n
                bar.close()
        return self.stats


def play_command(
    file: Path,
    *,
    rate: float = 1.0,
    topics_: list[str] | None = None,
    loop: bool = False,
    clock: bool = False,
    clock_hz: float = 40.0,
    start_offset_s: float = 0.0,
    delay_s: float = 0.0,
    wait_for_subscribers_s: float = 0.0,
    progress: bool = True,
) -> int:
    """Body of `atomvla bag play` (EvalInputError for user mistakes). Returns the exit code."""
    if clock and not clock_hz > 0:
        raise EvalInputError(f"--clock-hz {clock_hz}: must be > 0")
    if delay_s < 0 or wait_for_subscribers_s < 0:
        raise EvalInputError("--delay and --wait-for-subscribers must be >= 0")
    wanted = None
    if topics_:
        wanted = tuple(t.strip() for entry in topics_ for t in entry.split(",") if t.strip())
    schedule = PlaybackSchedule(
        file, PlaybackConfig(rate=rate, topics=wanted, loop=loop, start_offset_s=start_offset_s)
    )
    if schedule.damage:
        print(f"warning: {file}: {schedule.damage}; playing the readable part", file=sys.stderr)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")  # loopback unless told otherwise
    rclpy.init()
    node = rclpy.create_node("atomvla_bag_player")
    try:
        player = BagPlayer(node, schedule, clock_hz if clock else None)
        for t, why in player.stats.skipped_topics.items():
            print(f"warning: {t} skipped: {why}", file=sys.stderr)
        if wait_for_subscribers_s > 0:
            missing = player.wait_for_subscribers(wait_for_subscribers_s)
            if missing:
                print(
                    f"warning: no subscriber after {wait_for_subscribers_s:g} s on {missing}; playing anyway",
                    file=sys.stderr,
                )
        if delay_s > 0:
            time.sleep(delay_s)
        try:
            stats = player.play(progress=progress)
        except KeyboardInterrupt:
            stats = player.stats
            print("interrupted", file=sys.stderr)
        print(stats.summary())
        # Give reliable/latched messages a moment to be acknowledged before the publishers go.
        time.sleep(0.2)
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m atomvla_ros.tools.bag_player", description=__doc__.split("\n\n")[0])
    ap.add_argument("file", type=Path)
    ap.add_argument("--rate", type=float, default=1.0)
    ap.add_argument("--topics", nargs="+", default=None)
    ap.add_argument("--loop", action="store_true")
    ap.add_argument("--clock", action="store_true")
    ap.add_argument("--clock-hz", type=float, default=40.0)
    ap.add_argument("--start-offset", type=float, default=0.0)
    ap.add_argument("--delay", type=float, default=0.0)
    ap.add_argument("--wait-for-subscribers", type=float, default=0.0)
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    try:
        code = play_command(
            a.file,
            rate=a.rate,
            topics_=a.topics,
            loop=a.loop,
            clock=a.clock,
            clock_hz=a.clock_hz,
            start_offset_s=a.start_offset,
            delay_s=a.delay,
            wait_for_subscribers_s=a.wait_for_subscribers,
            progress=not a.no_progress,
        )
    except EvalInputError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    raise SystemExit(code)


if __name__ == "__main__":
    main()

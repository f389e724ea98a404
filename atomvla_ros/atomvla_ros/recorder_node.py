"""Records the vendor topics (+ /atomvla/instruction) into one MCAP file per episode.

    python -m atomvla_ros.recorder_node [--ros-args -p out_dir:=episodes -p instruction:="..."]

Subscriptions are raw (serialized CDR, no deserialisation) with the QoS of atomvla_ros.topics;
each message goes to atomvla_core.data.recorder.EpisodeRecorder, which queues it for its writer
thread (bounded queue: a full queue drops and counts, the executor never blocks).
  services   ~/start, ~/stop_success, ~/stop_failure, ~/discard   std_srvs/Trigger
  publishes  /diagnostics   state, file, elapsed, queue depth, per-topic counts/rates/drops
The offered QoS written to each channel's `offered_qos_profiles` is read from the graph at
episode start (what the publishers offer, as rosbag2 does), else the topics.py profile.
On shutdown an open episode is saved with outcome "unknown".
"""

from __future__ import annotations

import importlib
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from atomvla_core.data.mcap_writer import ChunkPolicy, EpisodeMetadata
from atomvla_core.data.qos import INFINITE_NSEC, INFINITE_SEC, Duration
from atomvla_core.data.qos import QosProfile as CoreQos
from atomvla_core.data.recorder import EpisodeRecorder, RecorderConfig
from atomvla_core.data.recording_topics import RecordedTopic, recording_topics

from . import topics
from .conversions import diagnostic_status
from .node_main import run_node
from .params import declare_defaults

NODE_NAME = "recorder_node"


_REL = {
    ReliabilityPolicy.RELIABLE: "reliable",
    ReliabilityPolicy.BEST_EFFORT: "best_effort",
    ReliabilityPolicy.SYSTEM_DEFAULT: "system_default",
}
_DUR = {
    DurabilityPolicy.VOLATILE: "volatile",
    DurabilityPolicy.TRANSIENT_LOCAL: "transient_local",
    DurabilityPolicy.SYSTEM_DEFAULT: "system_default",
}
_HIST = {
    HistoryPolicy.KEEP_LAST: "keep_last",
    HistoryPolicy.KEEP_ALL: "keep_all",
    HistoryPolicy.SYSTEM_DEFAULT: "system_default",
}
_LIVE = {
    LivelinessPolicy.AUTOMATIC: "automatic",
    LivelinessPolicy.MANUAL_BY_TOPIC: "manual_by_topic",
    LivelinessPolicy.SYSTEM_DEFAULT: "system_default",
}
for _table, _enum in ((_REL, ReliabilityPolicy), (_DUR, DurabilityPolicy), (_LIVE, LivelinessPolicy)):
    if hasattr(_enum, "BEST_AVAILABLE"):  # Jazzy: matches whatever the other side offers
        _table[_enum.BEST_AVAILABLE] = "best_available"


def _duration(d) -> Duration:
    ns = int(d.nanoseconds)
    if ns >= 2**63 - 1:
        return Duration(INFINITE_SEC, INFINITE_NSEC)
    sec, nsec = divmod(ns, 1_000_000_000)
    return Duration(sec, nsec)


def to_core_qos(q: QoSProfile) -> CoreQos:
    """rclpy QoS (possibly as discovered on the graph: history 'unknown', depth 0) -> core profile."""
    return CoreQos(
        reliability=_REL.get(q.reliability, "unknown"),  # type: ignore[arg-type]
        history=_HIST.get(q.history, "unknown"),  # type: ignore[arg-type]
        depth=int(q.depth),
        durability=_DUR.get(q.durability, "unknown"),  # type: ignore[arg-type]
        deadline=_duration(q.deadline),
        lifespan=_duration(q.lifespan),
        liveliness=_LIVE.get(q.liveliness, "unknown"),  # type: ignore[arg-type]
        liveliness_lease_duration=_duration(q.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions),
    )


def _message_class(type_name: str):
    pkg, ns, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{ns}"), name)


def subscription_qos(topic: str, depth: int) -> QoSProfile:
    """The publishers' reliability/durability from topics.py, with a deeper history for bursts."""
    base = topics.LATCHED_QOS if topic == topics.INSTRUCTION else topics.VENDOR_QOS
    return QoSProfile(
        reliability=base.reliability, durability=base.durability, history=HistoryPolicy.KEEP_LAST, depth=max(1, depth)
    )


class RecorderNode(Node):
    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        declare_defaults(self, NODE_NAME)
        p = lambda n: self.get_parameter(n).value  # noqa: E731
        cameras = tuple(str(c) for c in p("cameras") if str(c))
        recorded = list(recording_topics(cameras))
        for entry in p("extra_topics") or []:
            if not entry:
                continue
            if "=" not in str(entry):
                raise ValueError(f"extra_topics entry {entry!r}: expected 'topic=pkg/msg/Type'")
            topic, type_name = (s.strip() for s in str(entry).split("=", 1))
            recorded.append(RecordedTopic(topic, type_name, CoreQos(), "extra"))
        config = RecorderConfig(
            out_dir=Path(str(p("out_dir"))).expanduser(),
            file_prefix=str(p("file_prefix")),
            chunking=ChunkPolicy(
                chunk_bytes=int(p("chunk_bytes")),
                max_chunk_duration_s=float(p("max_chunk_duration_s")),
                compression=str(p("compression")),  # type: ignore[arg-type]
                fsync=bool(p("fsync")),
            ),
            queue_size=int(p("queue_size")),
        )
        self.recorder = EpisodeRecorder(config, recorded)
        depth = int(p("subscription_depth"))
        self._subs = []
        for rt in recorded:
            self._subs.append(
                self.create_subscription(
                    _message_class(rt.type_name),
                    rt.topic,
                    self._callback(rt.topic),
                    subscription_qos(rt.topic, depth),
                    raw=True,
                )
            )
        self.create_service(Trigger, "~/start", self._start)
        self.create_service(Trigger, "~/stop_success", lambda req, res: self._stop(res, "success"))
        self.create_service(Trigger, "~/stop_failure", lambda req, res: self._stop(res, "failure"))
        self.create_service(Trigger, "~/discard", self._discard)
        self._diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, topics.DIAGNOSTICS_QOS)
        self.create_timer(float(p("diagnostics_period_s")), self._publish_diagnostics)
        self.get_logger().info(
            f"recording {len(recorded)} topics into {config.out_dir} (services {self.get_fully_qualified_name()}/start ...)"
        )

    def _callback(self, topic: str):
        on_message = self.recorder.on_message

        def cb(data: bytes, info: dict) -> None:
            on_message(
                topic,
                data,
                info.get("received_timestamp") or self.get_clock().now().nanoseconds,
                info.get("source_timestamp"),
                info.get("publication_sequence_number"),
            )

        return cb

    def _metadata(self) -> EpisodeMetadata:
        g = lambda n: str(self.get_parameter(n).value)  # noqa: E731
        return EpisodeMetadata(
            instruction=g("instruction"), operator_notes=g("operator_notes"), operator=g("operator"), source=g("source")
        )

    def _start(self, request, response):
        for topic in self.recorder.counters:
            try:
                offered = [to_core_qos(e.qos_profile) for e in self.get_publishers_info_by_topic(topic)]
            except Exception:  # noqa: BLE001 - graph queries can fail transiently; keep the default
                offered = []
            self.recorder.set_offered_qos(topic, offered)
        response.success, response.message = self.recorder.start(self._metadata())
        self._log_result(response)
        return response

    def _log_result(self, response) -> None:
        # rclpy refuses two severities from one call site: keep them on separate lines.
        if response.success:
            self.get_logger().info(response.message)
        else:
            self.get_logger().warning(response.message)

    def _stop(self, response, outcome: str):
        notes = str(self.get_parameter("operator_notes").value)
        response.success, response.message = self.recorder.stop(outcome, operator_notes=notes)
        self._log_result(response)
        return response

    def _discard(self, request, response):
        response.success, response.message = self.recorder.discard()
        self._log_result(response)
        return response

    def _publish_diagnostics(self) -> None:
        st = self.recorder.status()
        values: dict[str, object] = {
            "state": st.state,
            "file": st.file,
            "elapsed_s": f"{st.elapsed_s:.1f}",
            "queue_depth": st.queue_depth,
            "drops": st.drops,
            "episodes_saved": st.episodes_saved,
            "last_result": st.last_result,
        }
        silent = []
        for t, c in st.topics.items():
            values[f"rate_hz {t}"] = f"{c.rate_hz:.1f}"
            values[f"count {t}"] = c.episode if st.state == "recording" else c.received
            values[f"drops {t}"] = c.drops
            values[f"seq_gaps {t}"] = c.seq_gaps
            if st.state == "recording" and c.rate_hz == 0 and t != topics.INSTRUCTION:
                silent.append(t)
        level, msg = DiagnosticStatus.OK, st.state
        if st.drops or silent:
            level = DiagnosticStatus.WARN
            msg = f"{st.state}: {st.drops} dropped" + (f"; no data on {', '.join(silent)}" if silent else "")
        if st.error:
            level, msg = DiagnosticStatus.ERROR, st.error
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [
            diagnostic_status(f"{NODE_NAME}: recorder", level, msg, values, hardware_id=self.get_fully_qualified_name())
        ]
        self._diag.publish(arr)

    def destroy_node(self) -> None:
        self.recorder.close()  # finish the open episode file before the node goes
        super().destroy_node()


def main(argv: list[str] | None = None) -> None:
    # SingleThreadedExecutor: rclpy.experimental.EventsExecutor of this rclpy build hung here
    # (no callbacks, SIGINT ignored) even in a minimal node.
    run_node(RecorderNode, argv)


if __name__ == "__main__":
    main()
